"""The compiled engine's speed against its targets, each figure beside its floor, and the AB2
integrator's error against a 4x finer reference.

The three targets of issue 21 (met without start-up tricks, or the miss printed): the paper
loop <= 0.25 s, the whole ``mobman simulate paper`` process <= 0.8 s, ``mobman --help`` <= 0.3 s.

Printed (best of ``--repeat``; a loaded machine inflates every figure, the floors too, so read
the ratios):

1. the paper scenario, 20 s, robust law: the simulation loop (info["wall_time_s"]) on the
   compiled engine with the default integrator (ab2) and with heun, beside the floor (the
   Pinocchio calls those steps make: ClosedLoop.pinocchio_floor x steps; issue 33's target
   0.1 s, 5x a hand-written closed-form C model's 0.019 s), the same run with every realism
   model on against the ideal one (bench_one_engine.py's scenario, median of the pairs'
   ratios; target 1.5x), and the python engine's loop extrapolated from a 0.5 s run;
2. ``mobman simulate scenarios/paper.toml --out D --quiet``: the whole process (fresh process),
   with the composed robot in its cache (mobman_pin/robot/cache.py: every run after the
   first), and with an empty cache (the robot composed by yourdfpy: a first run);
3. microseconds per 0.5 ms step on the compiled engine, ur5 / panda / tiago (and paper), ab2 and
   heun, beside the floor and the ratio (issue 33's target: ab2 within 2.5x the floor);
4. ``mobman --help``: the whole process;
5. where a step's time goes (paper, ab2): the C++ step's parts from ConstrainedModel.time_calls;
6. AB2 (and heun, euler) at dt_sim = 0.5 ms against heun at 0.125 ms (substeps = 4, the
   controller at 2 kHz in both): the final tracking and force errors, relative (issue: within
   0.5 % for AB2 to be the default).

Run: ``.venv/bin/python benchmarks/bench_engines.py [--repeat 3] [--no-accuracy] [--json PATH]``
(``--json``: every printed row also stored, for docs/performance.md's generated table; see
``tools/make_results.py``'s ``engines`` step).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"
MOBMAN = str(Path(sys.executable).with_name("mobman"))


def setup(name: str):
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import build

    sc = load_scenario(SCEN / f"{name}.toml")
    return sc, build(sc)


def loop_time(name: str, integrator: str, duration: float | None, repeat: int,
              engine: str = "compiled") -> tuple[float, int, float]:
    """(best loop seconds, steps, floor seconds per step) of one scenario run."""
    from mobman_pin.sim.compiled import prepare, simulate_compiled
    from mobman_pin.sim.loop import simulate

    best, steps = math.inf, 0
    floor = math.nan
    for _ in range(repeat):
        sc, st = setup(name)
        s = sc.simulation
        dur = duration or s.duration
        st.reference.tabulate(s.dt_control, int(math.ceil(dur / s.dt_control)) + 1)
        fn = simulate_compiled if engine == "compiled" else simulate
        res = fn(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0, dur,
                 dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=s.log_every,
                 residual_bound=s.residual_bound, progress=False, integrator=integrator)
        best = min(best, res.info["wall_time_s"])
        steps = res.info["steps"]
    if engine == "compiled":
        sc, st = setup(name)
        s = sc.simulation
        st.reference.tabulate(s.dt_control, 2000)
        run = prepare(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0, 0.5,
                      dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=s.log_every,
                      integrator=integrator)
        run.advance(200)  # a state inside the run
        floor = min(run.sim.pinocchio_floor(2000) for _ in range(repeat))
    return best, steps, floor


def cold_cache_process_time(args: list[str], repeat: int) -> float:
    """Best wall time [s] of a command whose robot is composed anew: an empty composition cache
    (MOBMAN_CACHE_DIR) for every run, so yourdfpy (and trimesh) are imported; bytecode warm."""
    best = math.inf
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    subprocess.run(args, check=True, capture_output=True, env=env)  # the bytecode cache
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as cache:
            env["MOBMAN_CACHE_DIR"] = cache
            t0 = time.perf_counter()
            subprocess.run(args, check=True, capture_output=True, env=env)
            best = min(best, time.perf_counter() - t0)
    return best


def process_time(args: list[str], repeat: int) -> float:
    """Best wall time [s] of ``repeat`` runs of a command, after one warm-up run, with Python's
    bytecode cache on as an installed package has it (this sandbox sets
    PYTHONDONTWRITEBYTECODE, which makes every edited module compile again in every process)."""
    best = math.inf
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    subprocess.run(args, check=True, capture_output=True, env=env)  # writes the bytecode cache
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(args, check=True, capture_output=True, env=env)
        best = min(best, time.perf_counter() - t0)
    return best


#: Every row printed by :func:`row`, in order (``--json`` stores them).
ROWS: list[dict[str, str]] = []


def row(what: str, value: str, target: str, floor: str = "", note: str = "") -> None:
    """Prints one figure beside its target and floor, and keeps it in :data:`ROWS`."""
    ROWS.append({"what": what, "measured": value, "target": target, "floor": floor,
                 "note": note})
    print(f"  {what:52s} {value:>12s} {target:>10s} {floor:>12s}  {note}")


def write_json(path: str | None, repeat: int) -> None:
    """Prints the machine's load at the end; stores :data:`ROWS` with the load in ``path``
    (nothing when ``path`` is None)."""
    print(f"\nload average at the end {os.getloadavg()[0]:.2f} (1 min), "
          f"{os.getloadavg()[1]:.2f} (5 min)")
    if path is None:
        return
    from mobman_pin.io import atomic_write_text

    record = {"script": "benchmarks/bench_engines.py", "repeat": repeat,
              "load": [round(x, 2) for x in os.getloadavg()], "rows": ROWS}
    atomic_write_text(Path(path), json.dumps(record, indent=1) + "\n")


def verdict(value: float, target: float, unit: str = " s") -> str:
    """``met`` or ``MISSED by X s`` for a time [s] (or a ratio, ``unit="x"``) against its
    target."""
    return "met" if value <= target else f"MISSED by {value - target:.3f}{unit}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-accuracy", action="store_true", help="skip the AB2 accuracy runs")
    ap.add_argument("--json", metavar="PATH", help="also store every row in PATH (JSON)")
    args = ap.parse_args()
    import bench_one_engine as one_engine  # benchmarks/ (this script's directory)

    from mobman_pin.sim import _engine

    if _engine.load_core() is None:
        sys.exit(f"the compiled engine is unavailable: {_engine.unavailable_reason()}")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load average {os.getloadavg()[0]:.2f}")
    print(f"\n  {'what':52s} {'measured':>12s} {'target':>10s} {'floor':>12s}")

    # 1. paper 20 s loop (issue 33: <= 0.1 s, 5x a hand-written closed-form C model's 0.019 s)
    for integ in ("ab2", "heun"):
        t, n, fl = loop_time("paper", integ, None, args.repeat)
        default = integ == "ab2"
        row(f"paper 20 s robust, loop, compiled {integ}" + (" (default)" if default else ""),
            f"{t:.3f} s", "0.1 s" if default else "", f"{fl * n:.3f} s",
            f"{t / (fl * n):.1f}x floor" + (f"; {verdict(t, 0.1)}" if default else ""))
    # the same run with every realism model on (issue 33: <= 1.5x the ideal loop), pairwise
    ratios, t_real = [], math.inf
    for _ in range(args.repeat):
        t_i = one_engine.run(one_engine.paper(False), None, 20.0, "compiled")[0]
        t_r = one_engine.run(one_engine.paper(True), None, 20.0, "compiled")[0]
        ratios.append(t_r / t_i)
        t_real = min(t_real, t_r)
    ratio = float(np.median(ratios))
    row("paper 20 s, every realism model on / ideal (pairs)", f"{ratio:.2f}x", "1.5x", "",
        f"{t_real:.3f} s; {verdict(ratio, 1.5, 'x')}; its extra: the controller's Pinocchio pass "
        "at the measured state, the contact stepper, the sensors")
    t, n, _ = loop_time("paper", "ab2", 0.5, 1, engine="python")
    row("paper 20 s robust, loop, python ab2 (from 0.5 s)", f"{t / n * 40000:.1f} s", "",
        "", f"{t / n * 1e6:.0f} us/step")

    # 2. the whole mobman simulate process
    with tempfile.TemporaryDirectory() as d:
        t = process_time([MOBMAN, "simulate", str(SCEN / "paper.toml"), "--out",
                          str(Path(d) / "run"), "--quiet"], args.repeat)
    row("mobman simulate scenarios/paper.toml --quiet (process)", f"{t:.3f} s", "0.8 s", "",
        verdict(t, 0.8))
    with tempfile.TemporaryDirectory() as d:
        t = cold_cache_process_time([MOBMAN, "simulate", str(SCEN / "paper.toml"), "--out",
                                     str(Path(d) / "run"), "--quiet"], args.repeat)
    row("same, the robot composed anew (empty cache)", f"{t:.3f} s", "", "",
        "yourdfpy + trimesh imported: a first run")

    # 3. per step
    # (issue 33: ur5, panda, tiago <= 2.5x their floor with the default integrator)
    for name in ("ur5", "panda", "tiago", "paper"):
        for integ in ("ab2", "heun"):
            t, n, fl = loop_time(name, integ, 2.0, args.repeat)
            judged = integ == "ab2" and name != "paper"
            row(f"{name} us per 0.5 ms step, compiled {integ}", f"{t / n * 1e6:.1f} us",
                "2.5x floor" if judged else "", f"{fl * 1e6:.1f} us",
                f"{t / n / fl:.1f}x floor" + (f"; {verdict(t / n / fl, 2.5, 'x')}" if judged else ""))

    # 4. --help
    t = process_time([MOBMAN, "--help"], 5)
    row("mobman --help (process)", f"{t:.3f} s", "0.3 s", "", verdict(t, 0.3))
    row("python -c pass (the interpreter alone)",
        f"{process_time([sys.executable, '-c', 'pass'], 5):.3f} s", "")

    # 5. where the paper step goes (ab2: one projected KKT solve, the controller, electrics)
    sc, st = setup("paper")
    cm = _engine.compiled_model(st.plant.model)
    tau = np.ones(cm.m)
    v = st.v0 + 0.01
    parts = {k: min(cm.time_calls(k, st.q0, v, tau, 20.0, 20000) for _ in range(args.repeat))
             for k in ("kkt_step", "pinocchio_kkt", "evaluate", "pinocchio_evaluate")}
    row("paper: plant KKT + projection + acceleration change", f"{parts['kkt_step'] * 1e6:.2f} us",
        "", f"{parts['pinocchio_kkt'] * 1e6:.2f} us", "one call, its Pinocchio calls as the floor")
    row("paper: every model term (ModelTerms, Coriolis matrix)",
        f"{parts['evaluate'] * 1e6:.2f} us", "", f"{parts['pinocchio_evaluate'] * 1e6:.2f} us",
        "one call, its Pinocchio calls as the floor")
    print("\n  paper, parts (us per call): "
          f"plant kkt+project+acceleration change {parts['kkt_step'] * 1e6:.2f} "
          f"(its Pinocchio calls {parts['pinocchio_kkt'] * 1e6:.2f}); every model term "
          f"(ModelTerms, with the Coriolis matrix) {parts['evaluate'] * 1e6:.2f} "
          f"(Pinocchio {parts['pinocchio_evaluate'] * 1e6:.2f}); the controller's own terms "
          "come from the plant's Pinocchio results when the nominal model equals the plant's")

    if args.no_accuracy:
        write_json(args.json, args.repeat)
        return
    # 6. AB2 accuracy on the paper scenario
    from mobman_pin.scenarios.runner import run_scenario

    print("\n  integrator accuracy, paper 20 s (final errors against heun at 0.125 ms):")
    out = {}
    for label, integ, sub in (("reference heun x4", "heun", 4), ("ab2", "ab2", 1),
                              ("heun", "heun", 1), ("euler", "euler", 1)):
        res, summ, _ = run_scenario(SCEN / "paper.toml", progress=False, engine="compiled",
                                    integrator=integ, substeps=sub)
        out[label] = (summ["final"], res)
    ref, rres = out["reference heun x4"]
    for label, (fin, res) in out.items():
        lam = res["lambda_h"][:, 0]
        lam_ref = rres["lambda_h"][:, 0]  # run_scenario logs the same instants
        k = min(lam.size, lam_ref.size)
        dmax = float(np.abs(lam[:k] - lam_ref[:k]).max())
        print(f"    {label:18s} tracking {fin['tracking_error']:.6g} "
              f"({100 * (fin['tracking_error'] / ref['tracking_error'] - 1):+.3f} %)  force "
              f"{fin['force_error_N']:.6g} N "
              f"({100 * (fin['force_error_N'] / ref['force_error_N'] - 1):+.3f} %)  "
              f"max |lambda_h - ref| {dmax:.3g} N")
        if label != "reference heun x4":
            d_track = 100 * (fin["tracking_error"] / ref["tracking_error"] - 1)
            d_force = 100 * (fin["force_error_N"] / ref["force_error_N"] - 1)
            ROWS.append({"what": f"paper 20 s, {label} at 0.5 ms against heun at 0.125 ms",
                         "measured": f"tracking {d_track:+.3f} %, force {d_force:+.3f} %",
                         "target": "0.5 %" if label == "ab2" else "", "floor": "",
                         "note": f"max abs(lambda_h - ref) {dmax:.3g} N"})
    write_json(args.json, args.repeat)


if __name__ == "__main__":
    main()
