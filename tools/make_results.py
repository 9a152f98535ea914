"""Regenerates every stored result and every generated block of the docs, from a clean commit.

A repository tool (``make results`` runs it). Each step runs the code of the working tree and
stores what it made, each stored record with its provenance (:func:`provenance`: the commit,
whether the working tree was clean, the machine, its load average before and after, the date):

* ``models``: the scenario and campaign key tables and JSON Schemas (``tools/docs_models.py``);
* ``realism``: the realism study (``benchmarks/realism_study.py``; 99 runs of 2.5 s) ->
  ``docs/data/realism/results.json`` and ``docs/figures/realism_*.png``, then docs/realism.md's
  tables (``tools/docs_tables.py``);
* ``robots``: the robots' benchmark (``benchmarks/bench_any_robot.py``: 7 runs of 5 s) ->
  ``docs/data/any_robot.json``, then docs/performance.md's table (``tools/docs_tables.py``);
* ``engines``: the engines' figures (``benchmarks/bench_engines.py``,
  ``benchmarks/bench_one_engine.py``, ``benchmarks/bench_stepping.py`` and
  ``benchmarks/bench_gym.py``, ``--json``) -> ``docs/data/engines.json``, then
  docs/performance.md's engine and stepping tables and docs/gym.md's speed table
  (``tools/docs_tables.py``);
* ``erd``: every arm of example-robot-data for 10 s (``benchmarks/bench_erd.py``, the corpus
  of tests/data/erd and tests/data/any_robot) -> ``docs/data/erd.json``, then
  docs/new-robot.md's table (``tools/docs_tables.py``);
* ``gym``: the residual policy on the robust controller found by CMA-ES
  (``examples/residual_cma.py``, a few minutes) -> ``docs/data/gym_residual.json`` and
  ``docs/figures/gym_residual.png``, then docs/gym.md's blocks (``tools/docs_tables.py``);
* ``bench``: the campaign throughput (``benchmarks/bench_campaign.py``, 2 x 200 runs) ->
  ``docs/data/bench_campaign.json``;
* ``campaign``: the robustness campaign in full (``scenarios/campaigns/paper_robustness.toml``:
  600 runs of 20 s, about 10 min on 2 workers) -> ``docs/data/paper_robustness/`` and
  ``docs/figures/campaign_*.png`` (``benchmarks/store_campaign.py``);
* ``statements``: the measured blocks of README.md and docs/*.md (``tools/docs_statements.py``:
  runs the shipped scenarios, reads the stored campaign);
* ``images``: the README's pictures (``tools/readme_images.py``; needs headless Chromium).

A working tree with changes (tracked files changed, or files git does not ignore) is refused:
what is stored must be what a commit holds. ``--allow-dirty`` runs anyway and records
``"clean": false``. After a run on a clean tree, ``git status`` shows only the stored results
(commit them).

Usage::

    .venv/bin/python tools/make_results.py                 # every step
    .venv/bin/python tools/make_results.py --only realism statements
    .venv/bin/python tools/make_results.py --skip campaign --allow-dirty
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
DATA = ROOT / "docs" / "data"
REALISM = DATA / "realism" / "results.json"
BENCH = DATA / "bench_campaign.json"
ROBOTS = DATA / "any_robot.json"
ENGINES = DATA / "engines.json"
ERD = DATA / "erd.json"
GYM = DATA / "gym_residual.json"
CAMPAIGN = DATA / "paper_robustness"
CAMPAIGN_FILE = ROOT / "scenarios" / "campaigns" / "paper_robustness.toml"


class DirtyTreeError(RuntimeError):
    """The working tree has changes: the results would not be what a commit holds."""


def _git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                          text=True).stdout


def tree_changes(cwd: Path = ROOT) -> list[str]:
    """The working tree's changes, as ``git status --porcelain`` lines (ignored files aside)."""
    return [ln for ln in _git("status", "--porcelain", "--untracked-files=all", cwd=cwd)
            .splitlines() if ln.strip()]


def check_tree(allow_dirty: bool, cwd: Path = ROOT) -> list[str]:
    """Refuses a working tree with changes unless ``allow_dirty``; returns the changes.

    Raises:
        DirtyTreeError: Naming the first changed files and how to go on.
    """
    changes = tree_changes(cwd)
    if changes and not allow_dirty:
        shown = "; ".join(changes[:8]) + ("; ..." if len(changes) > 8 else "")
        raise DirtyTreeError(
            f"the working tree has {len(changes)} uncommitted change(s) ({shown}): results made "
            f"now would not be what a commit holds; commit or stash them, run from a clean "
            f"clone, or pass --allow-dirty (the results then record \"clean\": false)")
    return changes


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _load() -> list[float] | None:
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None


def provenance(changes: Sequence[str], cwd: Path = ROOT) -> dict[str, Any]:
    """Where and from what a result is made: the commit, the clean flag, the machine, the load.

    Args:
        changes: The working tree's changes (:func:`tree_changes`) when the step started.
        cwd: The repository.

    Returns:
        ``commit`` (HEAD's SHA), ``clean`` (no change), ``changes`` (the first 20), ``machine``
        (CPU model, cpus, OS, Python), ``load_before`` (1, 5, 15 min load averages), ``date``
        (UTC); :func:`finish` adds ``load_after`` and ``wall_s``.
    """
    return {"commit": _git("rev-parse", "HEAD", cwd=cwd).strip(), "clean": not changes,
            "changes": list(changes[:20]),
            "machine": {"cpu": _cpu(), "cpus": os.cpu_count(), "system": platform.platform(),
                        "python": platform.python_version()},
            "load_before": _load(),
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "started": datetime.datetime.now(datetime.UTC).timestamp()}


def finish(prov: dict[str, Any]) -> dict[str, Any]:
    """The provenance with ``load_after`` and the step's ``wall_s`` [s]."""
    out = dict(prov)
    started = out.pop("started", None)
    out["load_after"] = _load()
    if started is not None:
        out["wall_s"] = round(datetime.datetime.now(datetime.UTC).timestamp() - started, 1)
    return out


def _write_json(path: Path, data: Any) -> None:
    from mobman_pin.io import atomic_write_text

    atomic_write_text(path, json.dumps(data, indent=1) + "\n")


def _run(*cmd: str, log: Path | None = None) -> str:
    """Runs a command from the repository root; its output is printed (and kept in ``log``)."""
    print("$", " ".join(cmd), flush=True)
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                       text=True)
    print(p.stdout, end="", flush=True)
    if log is not None:
        log.write_text(p.stdout, encoding="utf-8")
    if p.returncode != 0:
        raise SystemExit(f"make_results: {cmd[1] if len(cmd) > 1 else cmd[0]} failed "
                         f"(exit {p.returncode})")
    return p.stdout


def _recorded(changes: Sequence[str], record_path: Path, script: str, *args: str) -> None:
    """Runs a script that writes its JSON record, then adds the record's provenance.

    ``script`` (with ``args``) writes ``record_path``; :func:`provenance` and :func:`finish`
    around the run are added to it as ``"provenance"``.
    """
    prov = provenance(changes)
    _run(PY, script, *args)
    record = json.loads(record_path.read_text(encoding="utf-8"))
    record["provenance"] = finish(prov)
    _write_json(record_path, record)


# -- the steps ------------------------------------------------------------------------------------


def step_models(changes: Sequence[str]) -> None:
    """The key tables of docs/scenarios.md and docs/campaigns.md, the shipped JSON Schemas."""
    _run(PY, "tools/docs_models.py")


def step_realism(changes: Sequence[str]) -> None:
    """The realism study, stored without its time series, then docs/realism.md's tables."""
    prov = provenance(changes)
    with tempfile.TemporaryDirectory(prefix="mobman-realism-") as tmp:
        _run(PY, "benchmarks/realism_study.py", "--out", tmp,
             "--figures", str(ROOT / "docs" / "figures"))
        data = json.loads((Path(tmp) / "results.json").read_text(encoding="utf-8"))
    results = [{k: v for k, v in r.items() if k not in ("series", "text")}
               for r in data["results"]]
    REALISM.parent.mkdir(parents=True, exist_ok=True)
    _write_json(REALISM, {"provenance": finish(prov), "meta": data["meta"], "results": results})
    _run(PY, "tools/docs_tables.py")


def step_robots(changes: Sequence[str]) -> None:
    """The robots' benchmark, then docs/performance.md's table."""
    _recorded(changes, ROBOTS, "benchmarks/bench_any_robot.py", "--record", str(ROBOTS))
    _run(PY, "tools/docs_tables.py")


def step_engines(changes: Sequence[str]) -> None:
    """The engines' benchmarks, then docs/performance.md's engine table."""
    prov = provenance(changes)
    parts = []
    with tempfile.TemporaryDirectory(prefix="mobman-engines-") as tmp:
        for script in ("benchmarks/bench_engines.py", "benchmarks/bench_one_engine.py",
                       "benchmarks/bench_stepping.py", "benchmarks/bench_gym.py"):
            out = Path(tmp) / f"{Path(script).stem}.json"
            _run(PY, script, "--repeat", "3", "--json", str(out))
            parts.append(json.loads(out.read_text(encoding="utf-8")))
    _write_json(ENGINES, {"provenance": finish(prov), "parts": parts})
    _run(PY, "tools/docs_tables.py")


def step_erd(changes: Sequence[str]) -> None:
    """The example-robot-data corpus for 10 s a robot, then docs/new-robot.md's table."""
    _recorded(changes, ERD, "benchmarks/bench_erd.py", "--record", str(ERD))
    _run(PY, "tools/docs_tables.py")


def step_gym(changes: Sequence[str]) -> None:
    """The residual-policy example, its figure, then docs/gym.md's blocks."""
    _recorded(changes, GYM, "examples/residual_cma.py", "--record", str(GYM),
              "--figure", str(ROOT / "docs" / "figures" / "gym_residual.png"))
    _run(PY, "tools/docs_tables.py")


def step_bench(changes: Sequence[str]) -> None:
    """The campaign throughput record of docs/campaigns.md."""
    _recorded(changes, BENCH, "benchmarks/bench_campaign.py", "--record", str(BENCH))


def step_campaign(changes: Sequence[str]) -> None:
    """The robustness campaign in full, stored with its report's figures and run record."""
    prov = provenance(changes)
    load = (prov["load_before"] or [0.0])[0]
    mobman = str(Path(PY).with_name("mobman"))
    with tempfile.TemporaryDirectory(prefix="mobman-campaign-") as tmp:
        out, log = Path(tmp) / "campaign", Path(tmp) / "campaign.log"
        _run(mobman, "campaign", str(CAMPAIGN_FILE), "--out", str(out), "--workers", "2",
             "--quiet", log=log)
        _run(PY, "benchmarks/store_campaign.py", str(out), str(log), "--load-before", str(load),
             "--commit", prov["commit"], "--command",
             "mobman campaign scenarios/campaigns/paper_robustness.toml --out DIR --workers 2"
             " (tools/make_results.py)")
    record = json.loads((CAMPAIGN / "run.json").read_text(encoding="utf-8"))
    record["provenance"] = finish(prov)
    record["clean"] = record["provenance"]["clean"]
    _write_json(CAMPAIGN / "run.json", record)


def step_statements(changes: Sequence[str]) -> None:
    """The measured blocks of README.md and docs/*.md."""
    _run(PY, "tools/docs_statements.py")


def step_images(changes: Sequence[str]) -> None:
    """The README's figure and replay frame (headless Chromium)."""
    if not (shutil.which("chromium") or shutil.which("chromium-browser")):
        raise SystemExit("make_results: the images step needs chromium and chromedriver "
                         "(make browser), or --skip images")
    _run(PY, "tools/readme_images.py")


#: The steps in the order they run (the statements read the stored campaign).
STEPS: dict[str, Callable[[Sequence[str]], None]] = {
    "models": step_models, "realism": step_realism, "robots": step_robots,
    "engines": step_engines, "erd": step_erd, "gym": step_gym, "bench": step_bench,
    "campaign": step_campaign, "statements": step_statements, "images": step_images}


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the steps asked for (all by default) on a clean tree; returns the exit code."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=list(STEPS), help="run only these steps")
    ap.add_argument("--skip", nargs="+", choices=list(STEPS), default=[],
                    help="leave these steps out")
    ap.add_argument("--allow-dirty", action="store_true",
                    help="run on a working tree with changes (recorded as \"clean\": false)")
    args = ap.parse_args(argv)
    try:
        changes = check_tree(args.allow_dirty)
    except DirtyTreeError as e:
        print(f"error: make_results: {e}", file=sys.stderr)
        return 1
    for name, step in STEPS.items():
        if (args.only and name not in args.only) or name in args.skip:
            continue
        print(f"== {name}: {(step.__doc__ or '').strip()}", flush=True)
        step(changes)
    left = tree_changes()
    print("done; the working tree now differs from the commit in:" if left else
          "done; nothing changed")
    for line in left:
        print("  " + line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
