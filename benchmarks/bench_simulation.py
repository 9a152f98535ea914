"""Wall time of the paper scenario (scenarios/paper.toml, 2 s by default) per controller on the
python engine (the readable reference; benchmarks/bench_engines.py times the compiled one), with a
per-step breakdown.

For the PD controller (default gains) and the scenario's "robust" controller (with the
scenario's gains and options), on the Python engine (``simulate`` of mobman_pin/sim/loop.py), it
prints the wall time of an unprofiled run, the number of integrator steps and the microseconds
per step, then from a second run under cProfile the cumulative time per step of Plant.step (the
KKT solves of the plant, mobman_pin/plant/plant.py), Plant.electrical_advance (the implicit
current loop), the controller's update (called every dt_control / dt_sim steps), and the rest of
the loop (logging, fault checks, progress). A function the profile does not find (a module
moved) is an error, not a zero.

Run: ``.venv/bin/python benchmarks/bench_simulation.py [--duration 2] [--controllers pd robust]``.
"""

from __future__ import annotations

import argparse
import cProfile
import inspect
import os
import platform
import pstats
import time
from pathlib import Path

import numpy as np

from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.controller_loader import make_controller
from mobman_pin.scenarios.runner import run_scenario

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def _controller(name: str, sc):
    if name == "pd":
        return make_controller("pd")
    options = sc.controller.options if name == sc.controller.name else None
    return make_controller(name, sc.controller.gains, options)


#: where the python engine's loop and the plant's step live (the profile's file names)
LOOP = os.path.join("sim", "loop.py")
PLANT = os.path.join("plant", "plant.py")


def _cum(stats: pstats.Stats, func_name: str, file_part: str) -> tuple[float, int]:
    """Cumulative time [s] and primitive call count of a function, by name and file.

    Raises:
        SystemExit: no function of that name in such a file ran (the module moved or was
            renamed: update this benchmark).
    """
    tot, calls = 0.0, 0
    for (file, _line, name), (cc, _nc, _tt, ct, _callers) in stats.stats.items():
        if name == func_name and file.endswith(file_part):
            tot += ct
            calls += cc
    if not calls:
        raise SystemExit(f"bench_simulation: the profile has no call of {func_name} in a file "
                         f"*{file_part}: the module moved? update benchmarks/bench_simulation.py")
    return tot, calls


def run(name: str, sc, duration: float) -> None:
    ctrl = _controller(name, sc)
    t0 = time.perf_counter()
    res, summary, _ = run_scenario(sc, controller=ctrl, progress=False, duration=duration,
                                   engine="python")
    wall = time.perf_counter() - t0
    steps = int(res.info["steps"])
    sim_wall = float(res.info["wall_time_s"])
    print(f"controller {name}: {duration:g} s simulated, {steps} steps of "
          f"{res.info['dt_sim'] * 1e3:g} ms (control every {res.info['dt_control'] * 1e3:g} ms)")
    print(f"  wall time {wall:.2f} s (simulate loop {sim_wall:.2f} s, setup+summary "
          f"{wall - sim_wall:.2f} s), {1e6 * sim_wall / steps:.0f} us per step, "
          f"{duration / sim_wall:.2f}x real time")
    fin = summary["final"]
    print(f"  final tracking error {fin['tracking_error']:.4g}, force error "
          f"{fin['force_error_N']:.3g} N, peak voltage {summary['peak']['voltage_V']:.4g} V")

    pr = cProfile.Profile()
    ctrl = _controller(name, sc)
    pr.enable()
    res, _, _ = run_scenario(sc, controller=ctrl, progress=False, duration=duration,
                             engine="python")
    pr.disable()
    st = pstats.Stats(pr)
    sim_ct, _ = _cum(st, "simulate", LOOP)
    own = os.path.basename(inspect.getsourcefile(type(ctrl).update) or "?")
    parts = [("plant KKT (Plant.step)", *_cum(st, "step", PLANT)),
             ("electrics (Plant.electrical_advance)", *_cum(st, "electrical_advance", PLANT)),
             (f"controller update ({type(ctrl).__name__}.update)",
              *_cum(st, "update", os.sep + own))]
    rest = sim_ct - sum(p[1] for p in parts)
    steps = int(res.info["steps"])
    print(f"  per step under cProfile ({1e6 * sim_ct / steps:.0f} us per step profiled; the "
          "profiler inflates Python-heavy parts more):")
    for label, ct, calls in parts:
        print(f"    {label:<48} {1e6 * ct / steps:8.1f} us/step  {100 * ct / sim_ct:5.1f} %"
              f"  ({calls} calls, {1e6 * ct / max(calls, 1):.1f} us/call)")
    print(f"    {'logging, fault checks, loop (the rest)':<48} {1e6 * rest / steps:8.1f} us/step"
          f"  {100 * rest / sim_ct:5.1f} %")
    print()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--controllers", nargs="+", default=None,
                    help="default: pd, and robust when it exists")
    args = ap.parse_args(argv)
    names = args.controllers or ["pd", "robust"]
    sc = load_scenario(PAPER)
    print(f"machine: {platform.platform()}; {os.cpu_count()} CPUs; Python "
          f"{platform.python_version()}; numpy {np.__version__}")
    print(f"scenario {PAPER.name}: dt_sim {sc.simulation.dt_sim * 1e3:g} ms, dt_control "
          f"{sc.simulation.dt_control * 1e3:g} ms, log every {sc.simulation.log_every} steps")
    print()
    for name in names:
        run(name, sc, args.duration)


if __name__ == "__main__":
    main()
