"""Cost of one model evaluation and one KKT forward-dynamics step, against the Pinocchio calls
they make.

For each robot (paper, ur5, tiago) with its end-effector frame on a horizontal plane at the
home height, it times (median of repeats, timeit-style):

* ``ConstrainedModel.evaluate(q, v)``: all terms (M, C, G, A, Adot, h, J, Jdot, H, Hdot, L,
  Ldot, Z, the reduced matrices);
* ``ConstrainedModel.forward_dynamics(q, v, tau)``: one KKT step;

beside the summed time of the Pinocchio calls each one makes (crba, computeCoriolisMatrix,
computeGeneralizedGravity / nonLinearEffects, computeJointJacobiansTimeVariation,
updateFramePlacements, and the Jacobian getters, counted by wrapping them during one call),
their ratio (what the Python around Pinocchio costs), and a cProfile breakdown (top 8 by own
time).

Run: ``.venv/bin/python benchmarks/bench_model.py [--robots paper ur5 tiago]``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import statistics
import timeit
from collections import Counter
from contextlib import contextmanager

import numpy as np
import pinocchio as pin

from mobman_pin.model.constraints import PlaneContact
from mobman_pin.model.projections import ConstrainedModel
from mobman_pin.robot import load_robot

GETTERS = ("getJointJacobian", "getJointJacobianTimeVariation", "getFrameJacobian",
           "getFrameJacobianTimeVariation")
EVAL_CALLS = ("crba", "computeCoriolisMatrix", "computeGeneralizedGravity",
              "computeJointJacobiansTimeVariation", "updateFramePlacements") + GETTERS
KKT_CALLS = ("crba", "nonLinearEffects", "computeJointJacobiansTimeVariation",
             "updateFramePlacements") + GETTERS


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (f"machine: {platform.platform()}; CPU: {cpu}; {os.cpu_count()} CPUs; "
            f"Python {platform.python_version()}; numpy {np.__version__}; "
            f"pinocchio {pin.__version__}")


def median_time(fn, repeat: int = 7, min_time: float = 0.2) -> float:
    """Median over ``repeat`` runs of the time of one call [s] (timeit's autorange per run)."""
    t = timeit.Timer(fn)
    number, _ = t.autorange()
    number = max(number, int(number * min_time / 0.2))
    return statistics.median(x / number for x in t.repeat(repeat=repeat, number=number))


@contextmanager
def counting(names):
    """Count calls of the named pinocchio functions (the modules call them as pin.<name>)."""
    counts: Counter[str] = Counter()
    saved = {n: getattr(pin, n) for n in names}

    def wrap(n, f):
        def w(*a, **k):
            counts[n] += 1
            return f(*a, **k)
        return w

    for n, f in saved.items():
        setattr(pin, n, wrap(n, f))
    try:
        yield counts
    finally:
        for n, f in saved.items():
            setattr(pin, n, f)


def pinocchio_sequence(model, data, q, v, counts: Counter, frame_id: int, wheel_ids):
    """A closure making the same Pinocchio calls, as many times each, as ``counts`` says."""
    rf = pin.LOCAL_WORLD_ALIGNED
    n_jj = counts["getJointJacobian"]
    n_jjd = counts["getJointJacobianTimeVariation"]
    n_fj = counts["getFrameJacobian"]
    n_fjd = counts["getFrameJacobianTimeVariation"]
    jids = [wheel_ids[i % len(wheel_ids)] for i in range(max(n_jj, n_jjd))]
    c = counts

    def run():
        for _ in range(c["crba"]):
            pin.crba(model, data, q)
        for _ in range(c["nonLinearEffects"]):
            pin.nonLinearEffects(model, data, q, v)
        for _ in range(c["computeCoriolisMatrix"]):
            pin.computeCoriolisMatrix(model, data, q, v)
        for _ in range(c["computeGeneralizedGravity"]):
            pin.computeGeneralizedGravity(model, data, q)
        for _ in range(c["computeJointJacobiansTimeVariation"]):
            pin.computeJointJacobiansTimeVariation(model, data, q, v)
        for _ in range(c["updateFramePlacements"]):
            pin.updateFramePlacements(model, data)
        for i in range(n_jj):
            pin.getJointJacobian(model, data, jids[i], rf)
        for i in range(n_jjd):
            pin.getJointJacobianTimeVariation(model, data, jids[i], rf)
        for _ in range(n_fj):
            pin.getFrameJacobian(model, data, frame_id, rf)
        for _ in range(n_fjd):
            pin.getFrameJacobianTimeVariation(model, data, frame_id, rf)

    return run


def profile_top(fn, n_calls: int, top: int = 8) -> str:
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(n_calls):
        fn()
    pr.disable()
    s = io.StringIO()
    st = pstats.Stats(pr, stream=s)
    st.sort_stats("tottime").print_stats(top)
    lines = s.getvalue().splitlines()
    # keep the header line of the table and the rows
    start = next(i for i, ln in enumerate(lines) if ln.strip().startswith("ncalls"))
    rows = [ln.replace(os.getcwd() + os.sep, "") for ln in lines[start:start + top + 1]]
    total = st.total_tt
    return (f"    cProfile, {n_calls} calls, {1e6 * total / n_calls:.1f} us/call under the "
            "profiler (Pinocchio's Boost.Python calls are counted in their Python callers):\n"
            + "\n".join("    " + ln for ln in rows))


def bench(name: str, repeat: int) -> tuple[list, list[str]]:
    robot = load_robot(name)
    cm0 = ConstrainedModel(robot)
    st = cm0.state(robot.q_home, np.zeros(robot.nv), dynamics=False)
    z = float(st.frame_placement(robot.frame_id(robot.ee_frame)).translation[2])
    cm = ConstrainedModel(robot, PlaneContact(robot, robot.ee_frame, (0, 0, 1), z))
    rng = np.random.default_rng(0)
    q = robot.q_home + rng.uniform(-0.2, 0.2, robot.nq)
    v = rng.uniform(-0.5, 0.5, robot.nv)
    tau = rng.uniform(-1.0, 1.0, len(robot.actuated_joints))
    wheel_ids = [robot.model.getJointId(w) for w in robot.wheel_joints]
    fid = robot.frame_id(robot.ee_frame)

    def ev():
        cm.evaluate(q, v)

    def fd():
        cm.forward_dynamics(q, v, tau, baumgarte=20.0)

    rows, profiles = [], []
    for label, fn, names in (("evaluate", ev, EVAL_CALLS), ("KKT step", fd, KKT_CALLS)):
        fn()
        with counting(names) as counts:
            fn()
        seq = pinocchio_sequence(cm.model, cm.model.createData(), q, v, counts, fid, wheel_ids)
        t_full = median_time(fn, repeat)
        t_pin = median_time(seq, repeat)
        calls = ", ".join(f"{k} x{c}" if c > 1 else k for k, c in counts.items() if c)
        rows.append((name, robot.nv, label, t_full, t_pin, calls))
        profiles.append(f"  {name} {label}:\n" + profile_top(fn, 300))
    return rows, profiles


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="+", default=["paper", "ur5", "tiago"])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    print(machine())
    print()
    all_rows, all_prof = [], []
    for name in args.robots:
        rows, prof = bench(name, args.repeat)
        all_rows += rows
        all_prof += prof
    print(f"{'robot':<7} {'nv':>3} {'call':<9} {'full [us]':>10} {'pinocchio [us]':>15} "
          f"{'ratio':>6}  Pinocchio calls made")
    for name, nv, label, tf, tp, calls in all_rows:
        print(f"{name:<7} {nv:>3} {label:<9} {1e6 * tf:>10.1f} {1e6 * tp:>15.1f} "
              f"{tf / tp:>6.2f}  {calls}")
    print()
    print("where the time goes (top 8 functions by own time):")
    for p in all_prof:
        print(p)
        print()


if __name__ == "__main__":
    main()
