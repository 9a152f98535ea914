"""Every arm of example-robot-data for 10 s (issue 32, point 6): the corpus of
tests/data/erd and tests/data/any_robot, one short scenario a robot (at most ten lines, the
base moving 0.3 m in 4 s), each run ``--duration`` seconds (default 10) on the default engine in
its own process, two at a time.

Printed per robot: the scenario's non-comment lines, the motors, the build + run wall time [s],
the largest force error relative to the set-point over t >= 2 s, the largest tracking error
|zeta - zeta_d| over t >= 5 s against the acceptance bound, the peak drive voltage against the
supply, the peak current against the rated one, the coordinates the oscillation check flags,
and the verdict (force within 2 % after 2 s, tracking below the bound after 5 s, no oscillation,
every drive within its supply and rated current). The machine's CPU count and load come first.

Run: ``.venv/bin/python benchmarks/bench_erd.py [--duration 10] [--record PATH]``; with
``--record`` the rows are stored (JSON) too: ``make results`` stores them in docs/data/erd.json
with their provenance, and docs/new-robot.md's table is a block written from that file
(``tools/docs_tables.py``, source ``erd``). ``make bench`` runs it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
CORPUS = sorted([*(DATA / "erd").glob("*.toml"), *(DATA / "any_robot").glob("*.toml")])


def _lines(path: Path) -> int:
    return sum(1 for ln in path.read_text().splitlines()
               if ln.strip() and not ln.strip().startswith("#"))


def one(path: Path, duration: float) -> dict:
    """One robot's run, as JSON-ready numbers (called in a process of its own)."""
    import numpy as np

    from mobman_pin.results.bounds import DEFAULT_BOUNDS
    from mobman_pin.results.metrics import metric_series, statistic
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import run_scenario

    bound = next(b for b in DEFAULT_BOUNDS if b.metric == "tracking_error")
    sc = load_scenario(path)
    sc = sc.replace(simulation=sc.simulation.replace(duration=duration))
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res, s, _ = run_scenario(sc, None, progress=False)
    except Exception as e:  # a refusal or a divergence is a row of the table
        return {"name": path.stem, "error": f"{type(e).__name__}: {str(e)[:120]}"}
    wall = time.perf_counter() - t0
    t = res["t"]
    f = statistic(t, metric_series(res, "force_error_rel"), "max", 2.0)
    e = statistic(t, metric_series(res, "tracking_error"), "max", bound.after)
    d = s.get("drives") or {}
    joints = d.get("joints") or {}
    pv = max((j["peak_voltage_V"] for j in joints.values()), default=float("nan"))
    pi = max((j["current_over_rated"] for j in joints.values()), default=float("nan"))
    osc = list(s["oscillation"]["oscillating"])
    ok = (f is not None and f < 0.02 and e is not None and e < bound.limit and not osc
          and not d.get("over"))
    return {"name": path.stem, "lines": _lines(path), "motors": int(np.shape(res["I"])[1]),
            "wall_s": wall, "force_rel": f, "tracking": e, "bound": bound.limit,
            "peak_V": pv, "supply_V": d.get("supply_V"), "I_over_rated": pi, "oscillating": osc,
            "over": list(d.get("over") or []), "ok": bool(ok)}


def _run(args: tuple[Path, float]) -> dict:
    path, duration = args
    p = subprocess.run([sys.executable, __file__, "--one", str(path), "--duration",
                        str(duration)], capture_output=True, text=True, timeout=3600)
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"name": path.stem, "error": (p.stderr.strip().splitlines() or ["?"])[-1][:120]}


def _num(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def header(record: dict) -> str:
    """The table's first line: the robots, how many pass, the machine and its load."""
    rows, load = record["rows"], record["load"]
    n_ok = sum(1 for r in rows if r.get("ok"))
    return (f"{len(rows)} robots, {record['duration_s']:g} s each, {n_ok} pass; "
            f"{record['cpus']} CPUs, load {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1, 5, "
            f"15 min) at the start, {record['wall_s']:.0f} s in all, two runs at a "
            f"time (python benchmarks/bench_erd.py)")


def table(rows: list[dict], duration: float, header: str) -> str:
    """The markdown table of the rows."""
    out = [header, "",
           "| robot | lines | motors | wall [s] | force err. (t >= 2 s) | tracking (t >= 5 s) "
           "| peak V / supply | I / I_rated | oscillating | verdict |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['name']} | | | | | | | | | refused: {r['error']} |")
            continue
        out.append(
            f"| {r['name']} | {r['lines']} | {r['motors']} | {r['wall_s']:.1f} "
            f"| {_num(r['force_rel'], '.2e')} | {_num(r['tracking'], '.2e')} "
            f"(bound {r['bound']:g}) | {r['peak_V']:.3g} / {_num(r['supply_V'], 'g')} "
            f"| {r['I_over_rated']:.3f} | {', '.join(r['oscillating']) or 'none'} "
            f"| {'pass' if r['ok'] else 'FAIL'} |")
    return "\n".join(out)


def main() -> None:
    """Runs the table (and stores its rows with --record)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--record", type=Path, help="also store the rows in this JSON file")
    ap.add_argument("--one", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one is not None:
        print(json.dumps(one(a.one, a.duration)))
        return
    load = os.getloadavg()
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=2) as pool:
        rows = list(pool.map(_run, [(p, a.duration) for p in CORPUS]))
    record = {"duration_s": a.duration, "cpus": os.cpu_count(),
              "load": [round(x, 2) for x in load], "wall_s": time.perf_counter() - t0,
              "rows": rows}
    print(table(rows, a.duration, header(record)))
    if a.record is not None:
        from mobman_pin.io import atomic_write_text

        atomic_write_text(a.record, json.dumps(record, indent=1) + "\n")
        print(f"stored the rows in {a.record}")


if __name__ == "__main__":
    main()
