"""Running a campaign on Dask distributed, and its results table.

The client (this process) validates every sample's scenario, submits one task per run that is
not in the results yet, and writes the rows the workers return to Parquet part files as they
come back. A worker runs one scenario with :func:`mobman_pin.scenarios.runner.run_scenario`, judges it
against the bounds and returns only its summary row; the trajectory is dropped when the task
ends (or written to a run folder first, for the runs that keep one).

A campaign folder::

    campaign.toml         the campaign file as given
    campaign.json         the parsed campaign (parameters, bounds, the definition --resume checks)
    results.parquet       every row (consolidated at the end of a campaign)
    parts/part-*.parquet  rows not consolidated yet (a killed campaign leaves them; load reads them)
    runs/<run id>/        full run folders of the runs that keep one
    summary.md, figures/  the report (mobman_pin.campaigns.report)

Each file is written to a temporary name and moved into place with ``os.replace``, so a killed
campaign leaves complete files only; ``--resume`` reads the rows present and runs the rest.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import sys
import tempfile
import time
import traceback
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mobman_pin.campaigns import table as results_table
from mobman_pin.campaigns.spec import Bound, Campaign, CampaignError, RunSpec, load_campaign
from mobman_pin.campaigns.table import (
    CAMPAIGN_JSON,
    CAMPAIGN_TOML,
    LOCK_FILE,
    RESULTS_FILE,
    RUNS_DIR,
    SUMMARY_COLUMNS,
    consolidate,
    load_results,
    read_campaign_json,
    read_table,
    table_files,
    write_part,
)
from mobman_pin.extras import require
from mobman_pin.io import atomic_write_text
from mobman_pin.results.bounds import evaluate_bounds, metric_series

__all__ = ["CampaignRun", "evaluate_bounds", "load_results", "metric_series", "run_campaign",
           "run_task"]

# ====================================================================== on the worker


def _get(d: Any, path: Sequence[str]) -> Any:
    for k in path:
        if not isinstance(d, Mapping) or k not in d:
            return None
        d = d[k]
    return d


def _write_error_folder(folder: Path, scenario_text: str, message: str) -> None:
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.tmp-", dir=folder.parent))
    try:
        (tmp / "scenario.toml").write_text(scenario_text, encoding="utf-8")
        (tmp / "error.txt").write_text(message, encoding="utf-8")
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Runs one campaign run (on a Dask worker) and returns its result columns.

    Never raises for a problem of the run itself: an exception becomes ``status = "error"``
    with its message, a diverged simulation ``status = "diverged"``.

    Args:
        task: run_id, controller, scenario_text, scenario_path, bounds (list of Bound fields),
            keep_always, keep_failed, out_dir, campaign (JSON-able provenance for the summary).

    Returns:
        status, error, engine, host, folder, wall_time_s, sim_time_s, the
        :data:`SUMMARY_COLUMNS`, saturated_steps and ``bound.*`` / ``pass.*``.
    """
    t0 = time.perf_counter()
    out: dict[str, Any] = {"status": "ok", "error": None, "engine": None, "folder": None,
                           "host": socket.gethostname()}
    folder = Path(task["out_dir"]) / RUNS_DIR / task["run_id"]
    rel = f"{RUNS_DIR}/{task['run_id']}"
    bounds = [Bound(**b) for b in task["bounds"]]
    keep_always, keep_failed = bool(task["keep_always"]), bool(task["keep_failed"])
    sc = None
    try:
        from mobman_pin.controllers import controller_for_scenario
        from mobman_pin.exceptions import SimulationDivergedError
        from mobman_pin.results.rundir import write_run
        from mobman_pin.scenarios import parse_scenario
        from mobman_pin.scenarios.runner import run_scenario

        sc = parse_scenario(task["scenario_text"], path=task["scenario_path"])
        try:
            res, summary, _ = run_scenario(
                sc, None, controller=controller_for_scenario(task["controller"], sc),
                progress=False)
        except SimulationDivergedError as e:
            out.update(status="diverged", error=str(e), sim_time_s=e.time,
                       engine=e.info.get("engine"))
            if keep_always or keep_failed:
                # the data up to the divergence: run again into the folder (a diverged run
                # stops early, so this costs at most the time it took)
                try:
                    run_scenario(sc, folder, progress=False,
                                 controller=controller_for_scenario(task["controller"], sc))
                except SimulationDivergedError:
                    out["folder"] = rel
        else:
            info = summary.get("info") or {}
            out["engine"] = info.get("engine")
            out["sim_time_s"] = summary.get("duration_s")
            out["saturated_steps"] = info.get("saturated_steps")
            for col, path in SUMMARY_COLUMNS.items():
                v = _get(summary, path)
                out[col] = float(v) if isinstance(v, (int, float)) else None
            out.update(evaluate_bounds(res, bounds))
            failed = any(v is False for k, v in out.items() if k.startswith("pass."))
            if keep_always or (failed and keep_failed):
                summary["campaign"] = task.get("campaign")
                write_run(folder, res.signals, summary, sc.source_text)
                out["folder"] = rel
            del res  # nothing of the trajectory outlives the task
    except Exception as e:  # a run that raises is a row, never the end of the campaign
        out.update(status="error", error=f"{type(e).__name__}: {e}")
        if keep_always or keep_failed:
            try:
                _write_error_folder(folder, task["scenario_text"], traceback.format_exc())
                out["folder"] = rel
            except OSError:
                pass
    if out["engine"] is None:  # the run raised before it started: the engine it asked for
        out["engine"] = getattr(getattr(sc, "simulation", None), "engine", None) or "auto"
    out["wall_time_s"] = time.perf_counter() - t0
    return out


# ====================================================================== the client


@dataclass
class CampaignRun:
    """What :func:`run_campaign` did.

    Attributes:
        out_dir: The campaign folder.
        n_runs: Runs in the campaign.
        n_done_before: Runs already in the results when it started (--resume).
        n_ran: Runs completed now.
        n_failed: Of those, runs that did not pass (a bound failed, diverged or raised).
        n_errors: Of those, runs that diverged or raised.
        interrupted: True if it stopped before every run was done.
        wall_time_s: Wall time of the whole call [s].
        workers: Number of Dask workers at the start.
        scheduler: The scheduler's address.
        summary: summary.md, or None when no report was written.
    """

    out_dir: Path
    n_runs: int
    n_done_before: int
    n_ran: int = 0
    n_failed: int = 0
    n_errors: int = 0
    interrupted: bool = False
    wall_time_s: float = 0.0
    workers: int = 0
    scheduler: str = ""
    summary: Path | None = None


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _check_folder(campaign: Campaign, out: Path, resume: bool) -> int:
    """Checks the output folder against the campaign; returns the rows already there.

    The folder must be new, empty, or a campaign folder (its campaign.json), and may not be
    the campaign file or its base scenario, nor hold them
    (:func:`mobman_pin.results.checks.check_output`); a campaign folder is resumed (with
    ``resume``, when the campaign has not changed) or refused.

    Args:
        campaign: The campaign to run.
        out: The campaign folder (absolute).
        resume: Whether to continue the campaign in ``out``.

    Returns:
        The number of rows already in ``out``.

    Raises:
        CampaignError: Saying what is in the folder and how to choose another.
    """
    from mobman_pin.results.checks import check_output

    scenario = getattr(campaign.scenario, "path", None)
    check_output(out, "campaign", error=CampaignError,
                 inputs=[(campaign.path, "the campaign file"),
                         (scenario, "the campaign's base scenario")])
    old = read_campaign_json(out)
    files = table_files(out)
    if (old is not None or files) and not resume:
        raise CampaignError(str(out), "holds a campaign already; pass --resume to run only "
                            "what is missing, or choose another --out")
    if old is not None:
        new = json.loads(json.dumps(campaign.definition()))
        was = old.get("definition", {})
        changed = [k for k in sorted(set(new) | set(was)) if new.get(k) != was.get(k)]
        if changed:
            what = ", ".join("the base scenario" if k == "scenario_sha256" else k
                             for k in changed)
            raise CampaignError(str(out), f"cannot resume: the campaign changed since it was "
                                f"started ({what}); only samples, controllers and keep may "
                                f"change. Choose another --out for the new campaign")
    table, _ = read_table(out)
    return 0 if table is None else table.num_rows


def _lock(out: Path) -> Path:
    lock = out / LOCK_FILE
    host = socket.gethostname()
    if lock.is_file():
        try:
            info = json.loads(lock.read_text(encoding="utf-8"))
            pid, lhost = int(info["pid"]), info.get("host")
        except (ValueError, KeyError, OSError):
            pid, lhost = -1, None
        alive = False
        if lhost == host and pid > 0:
            try:
                os.kill(pid, 0)
                alive = True
            except ProcessLookupError:
                alive = False
            except PermissionError:
                alive = True
        if alive:
            raise CampaignError(str(out), f"another campaign process (pid {pid}) is writing "
                                          f"this folder; wait for it or stop it first")
    atomic_write_text(lock, json.dumps({"pid": os.getpid(), "host": host}))
    return lock


def run_campaign(campaign: Campaign | str | os.PathLike, out_dir: str | os.PathLike, *,
                 scheduler: str | None = None, workers: int | None = None,
                 resume: bool = False, progress: bool = True, flush_seconds: float = 5.0,
                 on_row: Callable[[dict[str, Any]], None] | None = None,
                 report: bool = True, log: Callable[..., None] | None = print) -> CampaignRun:
    """Runs a campaign on Dask distributed and writes its folder (see the module docstring).

    Args:
        campaign: A :class:`Campaign` or the path of its file.
        out_dir: The campaign folder.
        scheduler: Address of a running Dask scheduler (``tcp://host:8786``); None starts a
            ``distributed.LocalCluster`` with ``workers`` single-threaded worker processes.
        workers: Local worker processes (default: one per core); only without ``scheduler``.
        resume: Continue a campaign in ``out_dir``: run only the runs not in its results.
        progress: Show a progress bar (runs done, failed, time left).
        flush_seconds: Write the finished rows to a part file at least this often [s] (0:
            after every run).
        on_row: Called with each finished row (after it is counted, before it is flushed).
        report: Write summary.md and the figures at the end.
        log: Where messages go (None: nowhere).

    Returns:
        A :class:`CampaignRun`.

    Raises:
        CampaignError: A bad campaign, or an output folder that holds another campaign (or
            this one, without ``resume``).
        MissingExtraError: Before anything runs, when the ``campaigns`` extra (Dask
            distributed, pyarrow, pandas) is not installed, or, with ``report``, the
            ``figures`` extra (matplotlib).
        KeyboardInterrupt: Re-raised after the finished rows are written, the pending runs
            cancelled and the cluster closed.
    """
    require(("campaigns", "figures") if report else "campaigns", what="run_campaign",
            hints={"figures": "or pass report=False (no summary.md and figures)"})
    t0 = time.perf_counter()
    say = log or (lambda *a, **k: None)
    if not isinstance(campaign, Campaign):
        campaign = load_campaign(Path(campaign))
    if scheduler is not None and workers is not None:
        raise CampaignError("--workers", "applies to the local cluster only; with --scheduler "
                                         "the workers are those attached to the scheduler")
    if workers is not None and workers < 1:
        raise CampaignError("--workers", f"expected a number >= 1, got {workers}")
    out = Path(out_dir).absolute()
    if out.exists() and not out.is_dir():
        raise CampaignError(str(out), "exists and is not a folder")
    n_before = _check_folder(campaign, out, resume)
    campaign.check()
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    result = CampaignRun(out, campaign.n_runs, n_before)
    try:
        atomic_write_text(out / CAMPAIGN_TOML, campaign.source_text)
        atomic_write_text(out / CAMPAIGN_JSON, json.dumps(campaign.to_dict(), indent=2) + "\n")
        _execute(campaign, out, result, scheduler, workers, progress, flush_seconds, on_row, say)
    finally:
        try:
            if consolidate(out, campaign.controllers) > 0 and report:
                from mobman_pin.campaigns.report import write_report

                result.summary = write_report(out, log=None)
        finally:
            lock.unlink(missing_ok=True)
            result.wall_time_s = time.perf_counter() - t0
    say(f"{result.n_ran} runs in {result.wall_time_s:.1f} s ({result.n_failed} did not pass, "
        f"{result.n_errors} diverged or raised); results: {out / RESULTS_FILE}"
        + (f"; report: {result.summary}" if result.summary else ""))
    return result


def _tasks(campaign: Campaign, out: Path, todo: Sequence[RunSpec]) -> list[dict[str, Any]]:
    bounds = [b.__dict__ for b in campaign.bounds]
    texts: dict[int, str] = {}
    tasks = []
    for spec in todo:
        if spec.sample not in texts:
            texts[spec.sample] = campaign.scenario_text(spec.sample)
        tasks.append({
            "run_id": spec.run_id, "sample": spec.sample, "controller": spec.controller,
            "scenario_text": texts[spec.sample],
            "scenario_path": str(campaign.scenario.path) if campaign.scenario.path else None,
            "bounds": bounds, "out_dir": str(out),
            "keep_always": campaign.keeps(spec.sample, failed=False),
            "keep_failed": campaign.keeps(spec.sample, failed=True),
            "campaign": {"name": campaign.name, "run_id": spec.run_id, "sample": spec.sample,
                         "parameters": campaign.sample_values(spec.sample)},
        })
    return tasks


def _execute(campaign: Campaign, out: Path, result: CampaignRun, scheduler: str | None,
             workers: int | None, progress: bool, flush_seconds: float,
             on_row: Callable[[dict[str, Any]], None] | None, say: Callable[..., None]) -> None:
    table, _ = read_table(out)
    done = set(table.column("run_id").to_pylist()) if table is not None else set()
    todo = [r for r in campaign.runs() if r.run_id not in done]
    result.n_done_before = len(set(r.run_id for r in campaign.runs()) & done)
    if not todo:
        say(f"campaign {campaign.name}: all {campaign.n_runs} runs are done already")
        return
    schema = results_table.schema(campaign)
    values = {i: campaign.sample_values(i) for i in {r.sample for r in todo}}
    tasks = _tasks(campaign, out, todo)

    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        n = workers or _cpu_count()
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="30s")
        except OSError as e:
            raise CampaignError("--scheduler", f"cannot reach the Dask scheduler at "
                                               f"{scheduler!r}: {e}") from e
    buffer: list[dict[str, Any]] = []
    pending: dict[Any, RunSpec] = {}
    bar = None
    try:
        if scheduler is not None:
            try:
                client.wait_for_workers(1, timeout=120)
            except TimeoutError as e:
                raise CampaignError("--scheduler", f"no Dask worker attached to {scheduler} "
                                    "within 120 s; start some with `dask worker "
                                    f"{scheduler} --nthreads 1`") from e
        result.workers = len(client.scheduler_info().get("workers", {}))
        result.scheduler = str(client.scheduler.address) if client.scheduler else str(scheduler)
        say(f"campaign {campaign.name}: {campaign.n_runs} runs ({campaign.n_samples} samples x "
            f"{len(campaign.controllers)} controllers), {result.n_done_before} done already, "
            f"{len(todo)} to run on {result.workers} workers ({result.scheduler})")
        for spec, task in zip(todo, tasks, strict=True):
            key = f"mobman-run-{spec.run_id}-{uuid.uuid4().hex[:8]}"
            pending[client.submit(run_task, task, key=key, pure=False)] = spec
        del tasks
        from tqdm import tqdm

        bar = tqdm(total=campaign.n_runs, initial=result.n_done_before, unit="run",
                   desc=f"campaign {campaign.name}", disable=not progress, file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.1)
        bar.set_postfix_str("failed 0, raised 0")
        last_flush = time.monotonic()
        for fut in as_completed(list(pending)):
            spec = pending.pop(fut)
            try:
                res = fut.result()
            except Exception as e:  # the worker died (KilledWorker) or the task was lost
                res = {"status": "error", "error": f"{type(e).__name__}: {e}",
                       "engine": campaign.run.engine or "python"}
            fut.release()
            row = results_table.row(campaign, spec, values[spec.sample], res)
            buffer.append(row)
            result.n_ran += 1
            result.n_failed += not row["passed"]
            result.n_errors += row["status"] != "ok"
            bar.set_postfix_str(f"failed {result.n_failed}, raised {result.n_errors}",
                                refresh=False)
            bar.update(1)
            if on_row is not None:
                on_row(row)
            if time.monotonic() - last_flush >= flush_seconds:
                write_part(out, buffer, schema)
                buffer.clear()
                last_flush = time.monotonic()
    except BaseException:
        result.interrupted = True
        raise
    finally:
        if bar is not None:
            bar.close()
        if buffer:
            write_part(out, buffer, schema)
        if pending:
            result.interrupted = True
            try:
                client.cancel(list(pending))
            except Exception:  # pragma: no cover - the cluster is going away anyway
                pass
        client.close()
        if cluster is not None:
            cluster.close()
