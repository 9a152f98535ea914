"""Campaign throughput: runs per minute of the paper scenario on 1 and 2 local Dask workers.

The same small campaign (the uncertainty set of scenarios/campaigns/paper_small.toml, ``--samples``
samples x the robust controller, ``--duration`` simulated seconds each) runs on a LocalCluster
of 1 worker, then of 2 workers. For each it prints the wall time of the whole call (cluster
start, worker imports, runs, table), the steady throughput (runs per minute between the first
and the last finished run, which leaves out the start-up) and the mean wall time of one run on
a worker, then the 2-worker / 1-worker throughput ratio (issue 12 asks for >= 1.7 on 2 cores;
other processes on the machine lower it).

Run: ``.venv/bin/python benchmarks/bench_campaign.py [--samples 8] [--duration 0.5]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from mobman_pin.campaigns import parse_campaign
from mobman_pin.campaigns.run import run_campaign

CAMPAIGN = Path(__file__).resolve().parents[1] / "scenarios" / "campaigns/paper_small.toml"


def _campaign(samples: int, duration: float):
    text = CAMPAIGN.read_text(encoding="utf-8")
    text = text.replace('controllers = ["robust", "nonrobust"]', 'controllers = ["robust"]')
    text = text.replace("samples = 8", f"samples = {samples}")
    text = text.replace("duration = 2.0", f"duration = {duration}")
    text = text.replace("keep_samples = [0]", "keep_samples = []").replace(
        'keep = "failed"', 'keep = "none"')
    return parse_campaign(text, path=CAMPAIGN)


def measure(workers: int, samples: int, duration: float) -> dict:
    """One campaign on ``workers`` local workers: wall time, steady throughput, per-run time."""
    c = _campaign(samples, duration)
    stamps: list[float] = []
    walls: list[float] = []

    def on_row(row):
        stamps.append(time.perf_counter())
        walls.append(row["wall_time_s"])

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = run_campaign(c, Path(d) / "out", workers=workers, progress=False, log=None,
                           report=False, on_row=on_row)
        wall = time.perf_counter() - t0
    assert res.n_ran == c.n_runs and res.n_errors == 0, res
    # runs per minute between the first and the last finished run (leaves out the cluster's
    # start and the workers' first imports)
    steady = (len(stamps) - 1) / (stamps[-1] - stamps[0]) * 60 if len(stamps) > 1 else float("nan")
    return {"workers": workers, "runs": c.n_runs, "wall_s": wall,
            "runs_per_min_total": c.n_runs / wall * 60, "runs_per_min_steady": steady,
            "run_wall_s": sum(walls) / len(walls)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=8, help="runs per measurement (default 8)")
    ap.add_argument("--duration", type=float, default=0.5,
                    help="simulated seconds per run (default 0.5)")
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f} (other processes slow the runs)")
    print(f"campaign: {args.samples} samples of the paper scenario x robust, "
          f"{args.duration:g} s simulated each")
    out = {}
    for w in (1, 2):
        m = measure(w, args.samples, args.duration)
        out[w] = m
        print(f"  {w} worker{'s' if w > 1 else ' '}: {m['wall_s']:6.1f} s wall for "
              f"{m['runs']} runs: {m['runs_per_min_total']:6.1f} runs/min overall, "
              f"{m['runs_per_min_steady']:6.1f} runs/min steady; one run {m['run_wall_s']:.2f} s "
              f"on its worker")
    print(f"  2 workers / 1 worker: {out[2]['runs_per_min_steady'] / out[1]['runs_per_min_steady']:.2f}x "
          f"steady, {out[2]['runs_per_min_total'] / out[1]['runs_per_min_total']:.2f}x overall")


if __name__ == "__main__":
    main()
