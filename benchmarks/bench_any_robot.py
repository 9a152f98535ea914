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

Run: ``.venv/bin/python benchmarks/bench_any_robot.py [--duration 5] [--record FILE.json]``
(``tools/make_results.py`` records it in docs/data/any_robot.json, from which
docs/performance.md's table is written).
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


#: The table's robots: (row label, scenario file of tests/data/any_robot or None: PANDA).
LABELS = {"xarm7": "xArm7", "so101": "SO-101", "baxter": "Baxter, right arm",
          "talos": "TALOS, right arm", "tiago_dual": "TIAGo dual, right arm"}


def run(name: str, text: str, duration: float) -> dict:
    """One row: the scenario's lines and motors, the wall time [s], the errors, the drives."""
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
    d = s.get("drives")
    row = {"name": name, "lines": _lines(text),
           "motors": len(d["joints"]) if d else len(res["I"][0]), "wall_s": wall,
           "force": statistic(t, metric_series(res, "force_error_rel"), "max", 2.0),
           "tracking": statistic(t, metric_series(res, "tracking_error"), "max",
                                 float(t[-1]) - 1.0),
           "oscillating": list(s["oscillation"]["oscillating"])}
    if d:
        row.update(peak_V=max(j["peak_voltage_V"] for j in d["joints"].values()),
                   supply_V=d["supply_V"],
                   peak_I_over_rated=max(j["current_over_rated"] for j in d["joints"].values()))
    else:
        row.update(peak_V=float(np.nanmax(np.abs(res["voltage"]))), supply_V=None,
                   peak_I_over_rated=None)
    return row


def line(r: dict) -> str:
    """A row as the printed line."""
    drives = (f"{r['peak_V']:6.3g} V of {r['supply_V']:g} V, I/I_r {r['peak_I_over_rated']:5.3f}"
              if r["supply_V"] is not None else
              f"{r['peak_V']:6.3g} V, no supply limit (paper's motor)")
    osc = r["oscillating"]
    return (f"{r['name']:14s} {r['lines']:3d} lines {r['motors']:3d} motors "
            f"{r['wall_s']:6.2f} s  force {r['force']:8.2e}  tracking {r['tracking']:8.2e}  "
            f"{drives}  oscillating: {', '.join(osc) if osc else 'none'}")


def table(rows: list[dict]) -> str:
    """The robots of tests/data/any_robot as the markdown table of docs/performance.md."""
    out = ["| robot (tests/data/any_robot) | lines | motors | wall [s] | force | tracking "
           "| peak V (48 V supply) | peak I / rated |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["name"] not in LABELS:
            continue
        out.append(f"| {LABELS[r['name']]} | {r['lines']} | {r['motors']} | {r['wall_s']:.2f} "
                   f"| {r['force']:.1e} | {r['tracking']:.1e} | {r['peak_V']:.1f} "
                   f"| {r['peak_I_over_rated']:.2g} |")
    return "\n".join(out)


def main() -> None:
    """Runs the table (and with --record keeps its rows as JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--record", type=Path, default=None,
                    help="write the rows as JSON (docs/data/any_robot.json: tools/make_results.py)")
    a = ap.parse_args()
    load = os.getloadavg()[0]
    print(f"{os.cpu_count()} CPUs, load {load:.2f}; {a.duration:g} s per run")
    rows = []
    for name in ROBOTS:
        rows.append(run(name, (DATA / f"{name}.toml").read_text(), a.duration))
        print(line(rows[-1]), flush=True)
    rows.append(run("panda (sized)", PANDA, a.duration))
    print(line(rows[-1]), flush=True)
    paper = PANDA.replace("[robot]", '[plant.true.motors]\nsizing = "paper"\n[robot]')
    rows.append(run("panda (paper)", paper, a.duration))
    print(line(rows[-1]), flush=True)
    if a.record is not None:
        import json

        a.record.write_text(json.dumps({"duration_s": a.duration, "load_before": load,
                                        "rows": rows}, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
