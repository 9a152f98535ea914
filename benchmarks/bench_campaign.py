"""Campaign throughput: the per-run cost against the loop, and 2 local workers against 1.

Two campaigns, each on a LocalCluster of 1 worker (workers keep what they built:
mobman_pin/scenarios/reuse.py):

* **paper**: scenarios/campaigns/paper_robustness.toml (the paper scenario, its uncertainty set:
  true link masses and inertias, nominal motors, disturbance and start offsets, for the robust,
  non-robust and computed-torque laws, 20 s each) cut to its first ``--runs`` runs (the first
  ceil(runs / 3) samples x 3 controllers; keep = "none", so no run folder is written;
  engine = "compiled");
* **humanoid**: TALOS with ``locked_prefixes`` (tests/data/any_robot/talos.toml: start pose
  solved, drives sized, automatic gains) at its 10 s, the force set-point drawn per sample,
  robust and non-robust laws, ``--humanoid-runs`` runs.

Printed:

1. **per-run cost on one worker against the loop**, for each campaign: the steady wall time per
   run (between the first and the last finished run: leaves out the cluster's start and the
   workers' first imports and builds) against the mean simulation loop of the same runs (the
   rows' ``loop_time_s``, the engine's ``info["wall_time_s"]``), and their ratio (issue 33:
   <= 1.1x; issue 23: <= 1.3x for the paper's);
2. **where a run's time goes** (the same tasks run in this process after one warm-up run, as a
   worker runs them): parsing its scenario, the build (robot, start pose, models, feasibility
   check, gains, controller: what the worker's cache does not hold), the compiled engine's
   set-up around the loop, the loop, the summary and the run's checks, the bounds and the row;
   the client's writing of the rows (Parquet parts) per run, from the one-worker campaign; and
   the same tasks built afresh (no cache: what a run cost before the worker kept its builds);
3. **2 workers against 1** (paper): the steady throughput ratio (issue 23: >= 1.8 on 200 runs)
   and the ratio of the whole calls (cluster start included).

Other processes on the machine slow both (the load average is printed before and after); on a
2-core machine shared with other jobs the 2-worker ratio measures the cores left free.

Run: ``.venv/bin/python benchmarks/bench_campaign.py [--runs 200] [--humanoid-runs 8]
[--duration 20] [--record F]`` (``--record docs/data/bench_campaign.json`` keeps the figures
for docs/campaigns.md, whose statement ``campaign-bench`` writes them).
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

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "scenarios" / "campaigns" / "paper_robustness.toml"
N_CONTROLLERS = 3
TALOS = ROOT / "tests" / "data" / "any_robot" / "talos.toml"
HUMANOID = """\
name = "talos-force"
description = "TALOS (locked_prefixes) pressing with its right arm: the force set-point drawn"
scenario = "{scenario}"
controllers = ["robust", "nonrobust"]
samples = {samples}
seed = 33
[run]
keep = "none"
engine = "compiled"
[parameters.force]
setpoint = {{ kind = "uniform", low = 8.0, high = 12.0 }}
"""
#: issue 33's target for the per-run cost against the loop, issue 23's for the paper's
TARGET, TARGET_23 = 1.1, 1.3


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


def _humanoid(runs: int):
    text = HUMANOID.format(scenario=TALOS, samples=math.ceil(runs / 2))
    return parse_campaign(text, path=ROOT / "benchmarks" / "talos_force.toml")


def measure(workers: int, runs: int, duration: float | None, campaign=None) -> dict:
    """One campaign on ``workers`` local workers: wall time, steady throughput, per-run times.

    Also the client's time writing the rows (``write_s``, per run) [s].
    """
    from mobman_pin.campaigns import run as crun

    c = campaign if campaign is not None else _campaign(runs, duration)
    writes: list[float] = []
    write_part = crun.write_part

    def timed_write(*a, **k):
        t0 = time.perf_counter()
        try:
            return write_part(*a, **k)
        finally:
            writes.append(time.perf_counter() - t0)

    stamps: list[float] = []
    walls: list[float] = []
    loops: list[float] = []

    def on_row(row):
        stamps.append(time.perf_counter())
        walls.append(row["wall_time_s"])
        if row.get("loop_time_s") is not None:
            loops.append(row["loop_time_s"])

    crun.write_part = timed_write
    try:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            res = run_campaign(c, Path(d) / "out", workers=workers, progress=False, log=None,
                               report=False, on_row=on_row)
            wall = time.perf_counter() - t0
    finally:
        crun.write_part = write_part
    assert res.n_ran == c.n_runs and res.n_errors == 0, res
    steady = (stamps[-1] - stamps[0]) / (len(stamps) - 1) if len(stamps) > 1 else math.nan
    # the loop of the runs the steady time spans (the first finished run is its start)
    steady_loop = sum(loops[1:]) / max(len(loops) - 1, 1) if len(loops) > 1 else math.nan
    return {"workers": workers, "runs": c.n_runs, "wall_s": wall, "steady_s_per_run": steady,
            "task_s": sum(walls) / len(walls), "loop_s": sum(loops) / max(len(loops), 1),
            "steady_loop_s": steady_loop, "write_s": sum(writes) / c.n_runs}


def breakdown(campaign, runs: int, reuse: bool = True) -> dict:
    """Where a run's time goes: the campaign's first ``runs`` tasks in this process [s a run].

    They run as a worker runs them (:func:`mobman_pin.campaigns.run.run_task`, with this
    process's cache), after one warm-up task (its first build, not counted). Returns the means
    of ``parse``, ``build``, ``engine_setup`` (the compiled engine around its loop), ``loop``,
    ``summary`` (the summary and the run's checks after the loop), ``bounds_row`` (the bounds
    and the row) and ``task`` (the whole task). ``reuse=False``: every task built afresh (the
    cost without the worker's cache).
    """
    import mobman_pin.scenarios as scenarios
    import mobman_pin.scenarios.runner as runner
    import mobman_pin.sim.compiled as compiled
    from mobman_pin.campaigns.run import _tasks, run_task

    spent: dict[str, float] = dict.fromkeys(("parse", "build", "simulate", "scenario"), 0.0)
    patched = [(scenarios, "parse_scenario", "parse"), (runner, "build", "build"),
               (compiled, "simulate_compiled", "simulate"), (runner, "run_scenario", "scenario")]
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in patched]

    def timed(f, label):
        def g(*a, **k):
            t0 = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                spent[label] += time.perf_counter() - t0
        return g

    files = {name: f.read_bytes() for name, f in campaign.own_files().items()}
    with tempfile.TemporaryDirectory() as d:
        tasks = _tasks(campaign, Path(d), list(campaign.runs())[: runs + 1], reuse=reuse)
        run_task(tasks[0], files)  # the warm-up: imports, the robot composed, the first build
        for mod, name, label in patched:
            setattr(mod, name, timed(getattr(mod, name), label))
        try:
            loop = task = 0.0
            for t in tasks[1:]:
                row = run_task(t, files)
                assert row["status"] == "ok", row["error"]
                loop += row["loop_time_s"]
                task += row["wall_time_s"]
        finally:
            for mod, name, f in saved:
                setattr(mod, name, f)
    n = len(tasks) - 1
    return {"runs": n, "parse": spent["parse"] / n, "build": spent["build"] / n,
            "engine_setup": (spent["simulate"] - loop) / n, "loop": loop / n,
            "summary": (spent["scenario"] - spent["build"] - spent["simulate"]) / n,
            "bounds_row": (task - spent["scenario"] - spent["parse"]) / n, "task": task / n}


def _say_cost(name: str, m: dict, b: dict, target: float, fresh: dict | None = None) -> float:
    """Prints a campaign's per-run cost against its loop and where it goes; returns the ratio."""
    ratio = m["steady_s_per_run"] / m["steady_loop_s"]
    print(f"   {name}: {m['steady_s_per_run']:.3f} s a run (steady, {m['runs']} runs, "
          f"{m['wall_s']:.1f} s wall in all), its loop {m['steady_loop_s']:.3f} s: "
          f"{ratio:.2f}x (target <= {target:g}x: {'met' if ratio <= target else 'MISSED'})",
          flush=True)
    parts = ", ".join(f"{k.replace('_', ' ')} {1e3 * b[k]:.1f}" for k in
                      ("parse", "build", "engine_setup", "loop", "summary", "bounds_row"))
    print(f"      where a run goes (ms, {b['runs']} runs in one process): {parts}; "
          f"writing the rows {1e3 * m['write_s']:.2f} (the client); "
          f"beside the loop {1e3 * (b['task'] - b['loop']):.1f} ms = "
          f"{b['task'] / b['loop']:.2f}x the loop")
    if fresh is not None:
        print(f"      without the worker's cache (every run built afresh): build "
              f"{1e3 * fresh['build']:.1f} ms, beside the loop "
              f"{1e3 * (fresh['task'] - fresh['loop']):.1f} ms = "
              f"{fresh['task'] / fresh['loop']:.2f}x the loop")
    return ratio


def main() -> None:
    """Runs the measurements and prints them (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200,
                    help="paper runs per measurement (rounded up to whole samples; default 200)")
    ap.add_argument("--humanoid-runs", type=int, default=8,
                    help="humanoid (TALOS) runs (rounded up to whole samples; default 8)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds per paper run (default: the scenario's 20 s)")
    ap.add_argument("--record", type=Path, default=None,
                    help="write the measurements to this JSON file")
    args = ap.parse_args()
    # the runs' warnings (joint limits, oscillation) are the campaign's business, not the
    # bench's: the workers inherit this and stay quiet
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    import warnings

    warnings.simplefilter("ignore")
    load_before = os.getloadavg()[0]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f} (other processes slow the runs)")
    c = _campaign(args.runs, args.duration)
    h = _humanoid(args.humanoid_runs)
    print(f"campaigns: the first {c.n_runs} runs of paper_robustness.toml "
          f"({c.n_samples} samples x {', '.join(c.controllers)}), "
          f"{args.duration or 'the scenario'}{' s' if args.duration else ''} simulated each; "
          f"{h.n_runs} runs of TALOS with locked_prefixes ({h.n_samples} force set-points x "
          f"{', '.join(h.controllers)}), {h.scenario.simulation.duration:g} s each")
    one = measure(1, args.runs, args.duration)
    b_one = breakdown(c, min(12, c.n_runs - 1))
    f_one = breakdown(c, min(12, c.n_runs - 1), reuse=False)
    hum = measure(1, args.humanoid_runs, None, campaign=h)
    b_hum = breakdown(h, min(4, h.n_runs - 1))
    f_hum = breakdown(h, min(4, h.n_runs - 1), reuse=False)
    print(f"1. per-run cost on one worker against the loop (target <= {TARGET:g}x; the paper's "
          f"issue-23 target <= {TARGET_23:g}x):")
    ratio = _say_cost("paper", one, b_one, TARGET, f_one)
    ratio_h = _say_cost("humanoid", hum, b_hum, TARGET, f_hum)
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
               "speedup_whole": total, "target": TARGET, "breakdown": b_one,
               "breakdown_fresh": f_one,
               "humanoid": {"runs": hum["runs"], "samples": h.n_samples,
                            "controllers": list(h.controllers),
                            "duration_s": h.scenario.simulation.duration, "one_worker": hum,
                            "per_run_over_loop": ratio_h, "breakdown": b_hum,
                            "breakdown_fresh": f_hum},
               "load_before": load_before,
               "load_after": os.getloadavg()[0], "cpus": os.cpu_count(),
               "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")}
        args.record.write_text(json.dumps(rec, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
