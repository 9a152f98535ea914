"""Any robot from ten lines (issue 24): the short scenarios of tests/data/any_robot, and Panda by
path with its sized drives and with the paper's motors.

Each scenario runs ``--duration`` seconds (default 5) on the default engine; printed per robot:
the scenario's non-comment lines, the motors, the build + run wall time [s] (the composition
cache warm after the first run of a robot), the largest force error relative to the set-point
over t >= 2 s, the largest tracking error |zeta - zeta_d| over the last second, the peak drive
voltage against the supply, the peak current against the rated one (the URDF's effort), and
the coordinates the oscillation check flags (over the run's second half). The last two rows are
Panda (panda.urdf by path, its fingers locked, a 5-line minimal scenario) with its drives sized
from the URDF and with ``sizing = "paper"`` (the paper's motor on every joint, no supply).

Run: ``.venv/bin/python benchmarks/bench_any_robot.py [--duration 5]``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "any_robot"
ROBOTS = ["xarm7", "so101", "baxter", "talos", "tiago_dual"]
PANDA = ('contact = { frame = "panda_hand_tcp", normal = [0.0, 0.0, 1.0], offset = 0.35 }\n'
         'force = { setpoint = 10.0 }\n[robot]\n'
         'spec = "example-robot-data:panda_description/urdf/panda.urdf"\n'
         'locked_prefixes = ["panda_finger_"]\n')


def _lines(text: str) -> int:
    return sum(1 for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#"))


def run(name: str, text: str, duration: float) -> str:
    """One row of the table."""
    from mobman_pin.scenarios import parse_scenario
    from mobman_pin.scenarios.runner import run_scenario

    sc = parse_scenario(text, path=DATA / f"{name}.toml")
    sc = sc.replace(simulation=sc.simulation.replace(duration=duration))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, s, _ = run_scenario(sc, None, progress=False)
    wall = time.perf_counter() - t0
    from mobman_pin.results.metrics import metric_series, statistic

    t = res["t"]
    f = statistic(t, metric_series(res, "force_error_rel"), "max", 2.0)
    e = statistic(t, metric_series(res, "tracking_error"), "max", float(t[-1]) - 1.0)
    d = s.get("drives")
    if d:
        pv = max(j["peak_voltage_V"] for j in d["joints"].values())
        pi = max(j["current_over_rated"] for j in d["joints"].values())
        drives = f"{pv:6.3g} V of {d['supply_V']:g} V, I/I_r {pi:5.3f}"
    else:
        v = res["voltage"]
        drives = f"{np.nanmax(np.abs(v)):6.3g} V, no supply limit (paper's motor)"
    osc = s["oscillation"]["oscillating"]
    motors = len(d["joints"]) if d else len(res["I"][0])
    return (f"{name:14s} {_lines(text):3d} lines {motors:3d} motors "
            f"{wall:6.2f} s  force {f:8.2e}  tracking {e:8.2e}  {drives}  "
            f"oscillating: {', '.join(osc) if osc else 'none'}")


def main() -> None:
    """Runs the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    a = ap.parse_args()
    print(f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}; {a.duration:g} s per run")
    for name in ROBOTS:
        print(run(name, (DATA / f"{name}.toml").read_text(), a.duration))
    print(run("panda (sized)", PANDA, a.duration))
    paper = PANDA.replace("[robot]", '[plant.true.motors]\nsizing = "paper"\n[robot]')
    print(run("panda (paper)", paper, a.duration))


if __name__ == "__main__":
    main()
