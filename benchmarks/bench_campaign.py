"""Campaign throughput: the per-run cost against the loop, and 2 local workers against 1.

The campaign is scenarios/campaigns/paper_robustness.toml (the paper scenario, its uncertainty
set, the robust, non-robust and computed-torque laws, 20 s each) cut to its first ``--runs``
runs (the first ceil(runs / 3) samples x 3 controllers; keep = "none", so no run folder is
written; engine = "compiled"). It runs on a LocalCluster of 1 worker, then of 2 workers. Printed:

1. **per-run cost on one worker against the loop**: the steady wall time per run (between the
   first and the last finished run: leaves out the cluster's start and the workers' first
   imports) against the mean simulation loop of the same runs (the rows' ``loop_time_s``, the
   engine's ``info["wall_time_s"]``), and their ratio (issue 23: <= 1.3); the mean wall time
   of a run inside its task (``wall_time_s``: parse, build, loop, summary, bounds) beside it;
2. **2 workers against 1**: the steady throughput ratio (issue 23: >= 1.8 on 200 runs) and the
   ratio of the whole calls (cluster start included).

Other processes on the machine slow both (the load average is printed before and after); on a
2-core machine shared with other jobs the 2-worker ratio measures the cores left free.

Run: ``.venv/bin/python benchmarks/bench_campaign.py [--runs 200] [--duration 20] [--record F]``
(``--record docs/data/bench_campaign.json`` keeps the figures for docs/campaigns.md, whose
statement ``campaign-bench`` writes them).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import tempfile
import time
from pathlib import Path

from mobman_pin.campaigns import parse_campaign
from mobman_pin.campaigns.run import run_campaign

CAMPAIGN = Path(__file__).resolve().parents[1] / "scenarios" / "campaigns" / "paper_robustness.toml"
N_CONTROLLERS = 3


def _campaign(runs: int, duration: float | None):
    text = CAMPAIGN.read_text(encoding="utf-8")
    samples = math.ceil(runs / N_CONTROLLERS)
    text = text.replace("samples = 200", f"samples = {samples}")
    # the compiled engine, or an error: "auto" falls back to the python engine (37 s a run)
    # when the extension cannot be loaded, e.g. while it is being rebuilt
    run = '[run]\nkeep = "none"\nengine = "compiled"' + (
        f"\nduration = {duration!r}" if duration else "")
    text = text.replace('[run]\nkeep = "failed"', run)
    c = parse_campaign(text, path=CAMPAIGN)
    assert c.n_runs == samples * N_CONTROLLERS, "paper_robustness.toml changed: adapt the bench"
    return c


def measure(workers: int, runs: int, duration: float | None) -> dict:
    """One campaign on ``workers`` local workers: wall time, steady throughput, per-run times."""
    c = _campaign(runs, duration)
    stamps: list[float] = []
    walls: list[float] = []
    loops: list[float] = []

    def on_row(row):
        stamps.append(time.perf_counter())
        walls.append(row["wall_time_s"])
        if row.get("loop_time_s") is not None:
            loops.append(row["loop_time_s"])

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = run_campaign(c, Path(d) / "out", workers=workers, progress=False, log=None,
                           report=False, on_row=on_row)
        wall = time.perf_counter() - t0
    assert res.n_ran == c.n_runs and res.n_errors == 0, res
    steady = (stamps[-1] - stamps[0]) / (len(stamps) - 1) if len(stamps) > 1 else math.nan
    return {"workers": workers, "runs": c.n_runs, "wall_s": wall, "steady_s_per_run": steady,
            "task_s": sum(walls) / len(walls), "loop_s": sum(loops) / max(len(loops), 1)}


def main() -> None:
    """Runs the two measurements and prints them (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200,
                    help="runs per measurement (rounded up to whole samples; default 200)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds per run (default: the scenario's 20 s)")
    ap.add_argument("--record", type=Path, default=None,
                    help="write the measurements to this JSON file")
    args = ap.parse_args()
    # the runs' warnings (joint limits, oscillation) are the campaign's business, not the
    # bench's: the workers inherit this and stay quiet
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    load_before = os.getloadavg()[0]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f} (other processes slow the runs)")
    c = _campaign(args.runs, args.duration)
    print(f"campaign: the first {c.n_runs} runs of paper_robustness.toml "
          f"({c.n_samples} samples x {', '.join(c.controllers)}), "
          f"{args.duration or 'the scenario'}{' s' if args.duration else ''} simulated each")
    one = measure(1, args.runs, args.duration)
    ratio = one["steady_s_per_run"] / one["loop_s"]
    print("1. per-run cost on one worker against the loop (target <= 1.3x):")
    print(f"   {one['steady_s_per_run']:.3f} s a run (steady, {one['runs']} runs, "
          f"{one['wall_s']:.1f} s wall in all), its loop {one['loop_s']:.3f} s: {ratio:.2f}x "
          f"{'(met)' if ratio <= 1.3 else '(MISSED)'}; inside its task {one['task_s']:.3f} s",
          flush=True)
    two = measure(2, args.runs, args.duration)
    speed = one["steady_s_per_run"] / two["steady_s_per_run"]
    total = one["wall_s"] / two["wall_s"]
    print("2. 2 workers against 1 (target >= 1.8x):")
    print(f"   2 workers: {two['steady_s_per_run']:.3f} s a run steady, {two['wall_s']:.1f} s "
          f"wall; speed-up {speed:.2f}x steady {'(met)' if speed >= 1.8 else '(MISSED)'}, "
          f"{total:.2f}x of the whole calls")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    if args.record is not None:
        rec = {"runs": one["runs"], "duration_s": args.duration, "one_worker": one,
               "two_workers": two, "per_run_over_loop": ratio, "speedup_steady": speed,
               "speedup_whole": total, "load_before": load_before,
               "load_after": os.getloadavg()[0], "cpus": os.cpu_count(),
               "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")}
        args.record.write_text(json.dumps(rec, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
