"""Microseconds per model call: the compiled core (mobman_pin._core) beside the Pinocchio calls
it makes (the floor) and the Python reference, on the shipped scenarios' robots.

For each robot (the true plant of scenarios/<name>.toml, at its consistent initial state with a
velocity on the manifolds) it prints, best of ``--repeat`` runs:

* evaluate: every term (ConstrainedModel.evaluate):
    C++ loop      the C++ method called in a C++ loop (``time_calls``)
    floor         only its Pinocchio calls (crba, Coriolis, gravity, Jacobians and their time
                  variations, frames, the 6 getters) in the same C++ loop
    via Python    the bound method called from Python (the dict of copies included)
    Python        mobman_pin.model.projections.ConstrainedModel.evaluate
* kkt: the KKT forward dynamics (forward_dynamics), same columns (floor: crba,
  nonLinearEffects, Jacobians, frames, getters);
* step: kkt + project + acceleration_change, what a closed-loop step asks of the plant model
  (Python: Plant.step + PlantStep.project + acceleration_change).

Usage: python benchmarks/bench_compiled.py [--robots paper ur5 ...] [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from mobman_pin.model.constraints import PlaneContact  # noqa: E402
from mobman_pin.model.initial import consistent_initial_state  # noqa: E402
from mobman_pin.model.projections import ConstrainedModel  # noqa: E402
from mobman_pin.plant.plant import Plant  # noqa: E402
from mobman_pin.robot.chains import load_scenario_robot  # noqa: E402
from mobman_pin.scenarios import load_scenario  # noqa: E402
from mobman_pin.sim import _engine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _best(fn, n: int, repeat: int) -> float:
    """Best mean seconds per call of fn() over ``repeat`` loops of n calls."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def _setup(name: str):
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    robot = load_scenario_robot(sc, warn=False)  # the scenario's robot, as a run builds it
    c = sc.contact
    model = ConstrainedModel(robot, PlaneContact(robot, c.frame, c.normal, c.offset, c.point),
                             independent=list(sc.coordinates.independent) or None,
                             dependent=list(sc.coordinates.dependent) or None)
    q = robot.q_home.copy()
    for j, val in sc.initial.position.items():
        q[robot.joint_index(j)] = val
    zd = np.linspace(0.1, 0.3, model.p - model.k)
    q0, v0 = consistent_initial_state(model, q, zd)
    motors = sc.plant_true.motors.parameters(len(robot.actuated_joints))
    plant = Plant(model, motors, None, sc.simulation.baumgarte_alpha)
    return model, plant, q0, v0


def bench_robot(name: str, repeat: int):
    """(nv, rows): per call (name, C++ loop, floor, via Python, Python) in seconds."""
    model, plant, q, v = _setup(name)
    cm = _engine.compiled_model(model)
    I = np.full(cm.m, 0.2)
    gain = plant.motors.G_r * plant.motors.K_N
    tau = gain * I
    dI = np.full(cm.m, 0.01)
    a = plant.baumgarte

    def cpp(kind):
        return min(cm.time_calls(kind, q, v, tau, a, 20000) for _ in range(repeat))

    def py_step():
        st = plant.step(q, v, I, 0.0, project=False)
        st.project(v)
        st.acceleration_change(dI)

    def bound_step():
        cm.kkt(q, v, tau, None, a)
        cm.project(v)
        cm.acceleration_change(gain * dI)

    n_py = 300
    rows = [
        ("evaluate", cpp("evaluate"), cpp("pinocchio_evaluate"),
         _best(lambda: cm.evaluate(q, v), 2000, repeat),
         _best(lambda: model.evaluate(q, v), n_py, repeat)),
        ("kkt", cpp("kkt"), cpp("pinocchio_kkt"),
         _best(lambda: cm.kkt(q, v, tau, None, a), 2000, repeat),
         _best(lambda: model.forward_dynamics(q, v, tau, baumgarte=a), n_py, repeat)),
        ("step", cpp("kkt_step"), cpp("pinocchio_kkt"),
         _best(bound_step, 2000, repeat), _best(py_step, n_py, repeat)),
    ]
    return model.n, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="+", default=["paper", "ur5", "panda", "tiago"])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    if _engine.load_core() is None:
        raise SystemExit(f"compiled engine unavailable: {_engine.unavailable_reason()}")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"python {platform.python_version()}; µs per call, best of {args.repeat}")
    head = (f"{'robot':<7} {'nv':>3} {'call':<9} {'C++ loop':>9} {'floor':>8} {'ratio':>6} "
            f"{'via Python':>11} {'Python':>9} {'speed-up':>9}")
    print(head)
    print("-" * len(head))
    for name in args.robots:
        n, rows = bench_robot(name, args.repeat)
        for call, c, floor, bound, py in rows:
            print(f"{name:<7} {n:>3} {call:<9} {c * 1e6:>9.2f} {floor * 1e6:>8.2f} "
                  f"{c / floor:>6.2f} {bound * 1e6:>11.2f} {py * 1e6:>9.1f} {py / c:>8.0f}x")

if __name__ == "__main__":
    main()
