"""The stepping API's speed on the paper task (issue 31, point 4): raw Simulation.step rates.

Printed for the paper scenario (dt_control = dt_sim = 0.5 ms: one control period is one
integration step), on one core, best of ``--repeat`` (the load average is printed with each
figure: a loaded machine inflates every one of them):

1. ``Simulation.step(None)``: the scenario's own controller (the robust law, in C++ on the
   compiled engine) stopping at every control instant, steps per second;
2. ``Simulation.step(voltages)``: an external voltage command (a VoltageOutput) each period,
   steps per second (what a policy's action costs); goal >= 20,000 (50 us a step), the
   Gymnasium wrapper's overhead comes on top (benchmarks/bench_gym.py); and
   ``Simulation.step(PICurrentLoop)``, a current-reference action (the general path: the
   loop's parameters read and checked in Python);
3. the same loop without stepping (``simulate_compiled`` of the same steps), per step: the
   floor the stepping adds to;
4. where a stepped external step's time goes (cProfile of the Python side, top entries).

The python engine's rates are printed too (``--python-steps`` of them; it is 100-200 times
slower). Run: ``.venv/bin/python benchmarks/bench_stepping.py [--steps 4000] [--repeat 3]``
(``make bench`` runs it).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def _rate(sim, steps: int, command) -> float:
    """Steps per second of ``steps`` calls of sim.step(command) (after a reset)."""
    sim.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        s = sim.step(command)
        if s.done:
            raise RuntimeError("the run ended early: raise its duration")
    return steps / (time.perf_counter() - t0)


def main() -> None:
    """Print the figures (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000, help="steps per compiled measurement")
    ap.add_argument("--python-steps", type=int, default=200, help="steps on the python engine")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many")
    ap.add_argument("--profile", action="store_true", help="print a cProfile of a voltage step")
    ap.add_argument("--json", metavar="PATH", help="also store the rows in PATH (JSON; "
                    "tools/make_results.py's engines step: docs/performance.md's table)")
    args = ap.parse_args()
    rows: list[dict[str, str]] = []
    warnings.simplefilter("ignore")
    from mobman_pin import Simulation
    from mobman_pin.sim import _engine

    volts = np.array([1.0, -1.0, 0.5, -0.5])
    engines = [("compiled", args.steps)] if _engine.available() else []
    engines.append(("python", args.python_steps))
    print(f"stepping the paper task, one control period (0.5 ms) a step, {os.cpu_count()} CPUs")
    for engine, steps in engines:
        dur = (steps + 10) * 5e-4
        sim = Simulation(ROOT / "scenarios" / "paper.toml", engine=engine, duration=dur)
        from mobman_pin.control.current_loops import PICurrentLoop

        pi = PICurrentLoop(np.zeros(4), np.full(4, 0.1), 20.0, 400.0)
        for what, cmd in (("step(None)    ", None), ("step(voltages)", volts),
                          ("step(PI loop) ", pi)):
            best = max(_rate(sim, steps, cmd) for _ in range(args.repeat))
            goal = ("  (goal >= 20,000)" if isinstance(cmd, np.ndarray) and engine == "compiled"
                    else "")
            print(f"  {engine:8s} {what}: {best:10,.0f} steps/s  {1e6 / best:7.1f} us/step  "
                  f"[{_load()}]{goal}")
            rows.append({"what": f"{engine} `{what.strip()}`",
                         "measured": f"{best:,.0f} steps/s ({1e6 / best:.1f} us a step)",
                         "target": "20,000 steps/s" if goal else "", "floor": "",
                         "note": (("met" if best >= 20_000 else "missed") if goal else "")
                         + f" ({_load()})"})
        if engine == "compiled":
            from mobman_pin.scenarios.runner import build
            from mobman_pin.sim.compiled import simulate_compiled

            sc = sim.scenario
            st = build(sc, until=dur)
            st.reference.tabulate(5e-4, steps + 20)
            best = 0.0
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                simulate_compiled(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0,
                                  steps * 5e-4, dt_sim=5e-4, dt_control=5e-4, progress=False)
                best = max(best, steps / (time.perf_counter() - t0))
            print(f"  compiled simulate()      : {best:10,.0f} steps/s  {1e6 / best:7.1f} us/step  "
                  f"[{_load()}]  (the loop without stepping, prepare included)")
            rows.append({"what": "compiled `simulate()` of the same steps (no stepping)",
                         "measured": f"{best:,.0f} steps/s ({1e6 / best:.1f} us a step)",
                         "target": "", "floor": "", "note": f"prepare included ({_load()})"})
            if args.profile:
                import cProfile
                import pstats

                sim.reset()
                prof = cProfile.Profile()
                prof.enable()
                for _ in range(steps):
                    sim.step(volts)
                prof.disable()
                pstats.Stats(prof).sort_stats("tottime").print_stats(12)
    if args.json:
        import json

        from mobman_pin.io import atomic_write_text

        record = {"script": "benchmarks/bench_stepping.py", "repeat": args.repeat,
                  "load": [round(x, 2) for x in os.getloadavg()], "rows": rows}
        atomic_write_text(Path(args.json), json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
