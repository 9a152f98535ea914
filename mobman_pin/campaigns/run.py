"""Running a campaign on Dask distributed, and its results table.

The client (this process) checks the samples' scenarios, connects to the cluster, and submits
one task per run that is not in the results yet (a bounded number at a time), and writes the
rows the workers return to Parquet part files as they come back. A worker runs one scenario
(:meth:`~mobman_pin.campaigns.spec.Campaign.run_text`, which names the run's controller) with
:func:`mobman_pin.scenarios.runner.run_scenario`, judges it against the bounds and returns only
its summary row; the trajectory is dropped when the task ends (or written to a run folder
first, for the runs that keep one). The base scenario's own files (its URDF, a controller file)
travel with the tasks: a worker writes them to a folder of its own, next to the run's scenario.

A row is a result: the run finished, diverged, or raised (an error of the scenario, the
controller or the simulation: ``status = "error"``). A failure of the cluster (the scheduler or
a worker lost, a task cancelled, ``KilledWorker``) is never a row: the run is submitted again
while the cluster is there, else left un-run; the campaign then ends with
:class:`~mobman_pin.exceptions.CampaignIncompleteError` (``mobman campaign`` exits non-zero),
saying how many runs are missing and the ``--resume`` command that runs them.

A campaign folder::

    campaign.toml         the campaign file as given
    campaign.json         the parsed campaign (parameters, bounds, the definition --resume checks)
    results.parquet       every row (consolidated at the end of a campaign)
    parts/part-*.parquet  rows not consolidated yet (a killed campaign leaves them; load reads them)
    parts/corrupt/        results files that could not be read, set aside by --resume
    runs/<run id>/        full run folders of the runs that keep one (with the scenario's files)
    summary.md, figures/  the report (mobman_pin.campaigns.report)

Each file is written to a temporary name and moved into place with ``os.replace``, so a killed
campaign leaves complete files only (and temporary ones, which ``--resume`` removes);
``--resume`` reads the rows present and runs the rest. A results file that cannot be read all
the same (a truncated copy) is moved to ``parts/corrupt/`` with a warning, and its runs run
again.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import json
import logging
import os
import shlex
import shutil
import socket
import sys
import tempfile
import time
import traceback
import uuid
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from mobman_pin.campaigns import table as results_table
from mobman_pin.campaigns.spec import Campaign, RunSpec, load_campaign
from mobman_pin.campaigns.table import (
    CAMPAIGN_JSON,
    CAMPAIGN_TOML,
    LOCK_FILE,
    RESULTS_FILE,
    RUNS_DIR,
    SUMMARY_COLUMNS,
    clean_temporary,
    consolidate,
    current_runs,
    load_results,
    read_campaign_json,
    read_table,
    table_files,
    write_part,
)
from mobman_pin.exceptions import CampaignError, CampaignIncompleteError
from mobman_pin.extras import require
from mobman_pin.io import atomic_write_dir, atomic_write_text, through_links
from mobman_pin.results.bounds import Bound, evaluate_bounds
from mobman_pin.results.files import SCENARIO_FILE
from mobman_pin.results.metrics import metric_series

__all__ = ["CampaignRun", "evaluate_bounds", "load_results", "metric_series", "run_campaign",
           "run_task"]

# ====================================================================== on the worker


def _get(d: Any, path: Sequence[str]) -> Any:
    for k in path:
        if not isinstance(d, Mapping) or k not in d:
            return None
        d = d[k]
    return d


_FALLBACK_ROOT: list[Path] = []


def _files_root() -> Path:
    """Where a process keeps the scenarios' files of its tasks.

    The Dask worker's local directory, or (outside a worker) a private temporary folder
    removed at exit.
    """
    try:
        from distributed import get_worker

        return Path(get_worker().local_directory) / "mobman-files"
    except (ImportError, ValueError, AttributeError):  # not on a Dask worker
        if not _FALLBACK_ROOT:
            root = Path(tempfile.mkdtemp(prefix="mobman-campaign-files-"))
            atexit.register(shutil.rmtree, root, True)
            _FALLBACK_ROOT.append(root)
        return _FALLBACK_ROOT[0]


def _check_name(name: str) -> str:
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise ValueError(f"not a plain file name: {name!r}")
    return name


def _add_files(folder: Path, files: Mapping[str, bytes]) -> None:
    """Writes a run's own files (the scenario's URDF, a controller file) into ``folder``."""
    for name, data in files.items():
        (folder / _check_name(name)).write_bytes(data)


def materialize_files(files: Mapping[str, bytes]) -> Path:
    """The folder that holds a run's own files on this machine, written once per content.

    The folder is named by the SHA-256 of the names and contents, so every task of a campaign
    (and every worker process of a machine that shares the folder) writes it once; it is built
    under a temporary name and renamed into place.

    Args:
        files: File name -> content, as :meth:`Campaign.own_files` names them.

    Returns:
        The folder; a run's scenario is parsed as if it were ``FOLDER/scenario.toml``.

    Raises:
        OSError: If the folder cannot be written (the worker's disk: not the run's fault).
        ValueError: For a name that is not a plain file name.
    """
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(_check_name(name).encode("utf-8", "surrogateescape") + b"\0")
        h.update(hashlib.sha256(files[name]).digest())
    root = _files_root()
    folder = root / h.hexdigest()[:32]
    if folder.is_dir():
        return folder
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.tmp-", dir=root))
    try:
        _add_files(tmp, files)
        os.replace(tmp, folder)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if not folder.is_dir():  # else another process made it first
            raise
    return folder


def _remove(folder: Path) -> None:
    """Removes a run folder of this campaign (a previous attempt's) before it is rewritten."""
    if folder.is_symlink() or folder.is_file():
        folder.unlink()
    elif folder.is_dir():
        shutil.rmtree(folder)


def _write_error_folder(folder: Path, scenario_text: str, message: str,
                        files: Mapping[str, bytes]) -> None:
    def fill(tmp: Path) -> None:
        (tmp / "scenario.toml").write_text(scenario_text, encoding="utf-8")
        (tmp / "error.txt").write_text(message, encoding="utf-8")
        _add_files(tmp, files)

    atomic_write_dir(folder, fill)


def _identity(x: Any) -> Any:
    """The scenario's files as a task of their own: sent to each worker once."""
    return x


def run_task(task: Mapping[str, Any], files: Mapping[str, bytes] | None = None
             ) -> dict[str, Any]:
    """Runs one campaign run (on a Dask worker) and returns its result columns.

    Never raises for a problem of the run itself: an exception of the scenario, the controller
    or the simulation becomes ``status = "error"`` with its message, a diverged simulation
    ``status = "diverged"``. A problem of the worker (its disk, writing the scenario's files)
    raises, so that the run is not a row and runs again.

    Args:
        task: run_id, controller (the campaign's name of it), scenario_text, own_controller
            (the scenario names the run's controller: True for the tasks of
            :func:`run_campaign`; else ``controller`` is built for the scenario, as
            ``mobman simulate --controller`` would), scenario_path (for a text without its
            files), bounds (list of Bound fields), keep_always, keep_failed, out_dir, campaign
            (JSON-able provenance for the summary), reuse (default True: the run takes what
            this process kept of its earlier runs' set-ups, and keeps its own:
            :mod:`mobman_pin.scenarios.reuse`; the row is the same either way).
        files: The scenario's own files, name -> content (:meth:`Campaign.own_files`); written
            to a folder of this machine, which the scenario's relative paths resolve against,
            and into each kept run folder.

    Returns:
        status, error, engine, host, folder, wall_time_s, sim_time_s, the
        :data:`SUMMARY_COLUMNS`, saturated_steps and ``bound.*`` / ``pass.*``.

    Raises:
        OSError: The scenario's files cannot be written on this machine.
    """
    t0 = time.perf_counter()
    out: dict[str, Any] = {"status": "ok", "error": None, "engine": None, "folder": None,
                           "host": socket.gethostname()}
    folder = Path(task["out_dir"]) / RUNS_DIR / task["run_id"]
    rel = f"{RUNS_DIR}/{task['run_id']}"
    bounds = [Bound(**b) for b in task["bounds"]]
    keep_always, keep_failed = bool(task["keep_always"]), bool(task["keep_failed"])
    files = dict(files or {})
    # outside the run's try: a worker that cannot write is the cluster's failure, not the run's
    where = materialize_files(files) / "scenario.toml" if files else task.get("scenario_path")
    controller = None if task.get("own_controller") else task["controller"]
    sc = None
    try:
        from mobman_pin.exceptions import SimulationDivergedError
        from mobman_pin.results.rundir import write_run
        from mobman_pin.scenarios import parse_scenario
        from mobman_pin.scenarios.reuse import worker_cache
        from mobman_pin.scenarios.runner import run_scenario

        cache = worker_cache() if task.get("reuse", True) else None
        sc = parse_scenario(task["scenario_text"], path=where)
        try:
            res, summary, _ = run_scenario(sc, None, controller=controller, progress=False,
                                           reuse=cache)
        except SimulationDivergedError as e:
            out.update(status="diverged", error=str(e), sim_time_s=e.time,
                       engine=e.info.get("engine"))
            if keep_always or keep_failed:
                # the data up to the divergence: run again into the folder (a diverged run
                # stops early, so this costs at most the time it took)
                _remove(folder)
                try:
                    run_scenario(sc, folder, controller=controller, progress=False,
                                 reuse=cache)
                except SimulationDivergedError:
                    # the run's own text, as a kept run that passed has it: it names the
                    # files beside it (run_scenario's copy names this worker's copies of them)
                    atomic_write_text(folder / SCENARIO_FILE, task["scenario_text"])
                    _add_files(folder, files)
                    out["folder"] = rel
        else:
            info = summary.get("info") or {}
            out["engine"] = info.get("engine")
            loop = info.get("wall_time_s")  # the simulation loop alone
            out["loop_time_s"] = float(loop) if isinstance(loop, (int, float)) else None
            out["sim_time_s"] = summary.get("duration_s")
            out["saturated_steps"] = info.get("saturated_steps")
            for col, path in SUMMARY_COLUMNS.items():
                v = _get(summary, path)
                out[col] = float(v) if isinstance(v, (int, float)) else None
            out.update(evaluate_bounds(res, bounds))
            failed = any(v is False for k, v in out.items() if k.startswith("pass."))
            if keep_always or (failed and keep_failed):
                summary["campaign"] = task.get("campaign")
                _remove(folder)
                write_run(folder, res.signals, summary, sc.source_text,
                          extra=lambda tmp: _add_files(tmp, files))
                out["folder"] = rel
            del res  # nothing of the trajectory outlives the task
    except (Exception, SystemExit) as e:  # a run that raises is a row, never the end of the campaign
        out.update(status="error", error=f"{type(e).__name__}: {e}")
        if keep_always or keep_failed:
            try:
                _remove(folder)
                _write_error_folder(folder, task["scenario_text"], traceback.format_exc(), files)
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
        n_done_before: Runs of the campaign already in the results when it started (--resume).
        n_ran: Runs completed now.
        n_failed: Of those, runs that did not pass (a bound failed, diverged or raised).
        n_errors: Of those, runs that diverged or raised.
        n_missing: Runs of the campaign not in the results at the end: not run because the
            cluster failed them (or the call was interrupted).
        missing_reasons: Why, one line per kind of cluster failure, with its count of runs.
        n_checked: Samples whose scenario was checked before the first run.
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
    n_missing: int = 0
    missing_reasons: tuple[str, ...] = field(default=())
    n_checked: int = 0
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
            what = ", ".join(_changed_part(k, was.get(k), new.get(k)) for k in changed)
            raise CampaignError(str(out), f"cannot resume: the campaign changed since it was "
                                f"started ({what}); only samples, controllers and keep may "
                                f"change. Choose another --out for the new campaign")
        edited = _edited_controllers(old.get("controller_files") or {},
                                     campaign.controller_files())
        if edited:
            raise CampaignError(str(out), f"cannot resume: {edited} changed since the campaign "
                                "was started, and its rows ran the old code; restore the "
                                "file, choose another --out for the new code, or leave that "
                                "controller out of controllers to resume the others")
    table, _ = read_table(out)
    return 0 if table is None else table.num_rows


def _changed_part(key: str, was: Any, new: Any) -> str:
    """A changed entry of a campaign's definition, in words (its files by name)."""
    if key == "scenario_sha256":
        return "the base scenario"
    if key == "files_sha256" and isinstance(was, dict) and isinstance(new, dict):
        names = sorted(n for n in set(was) | set(new) if was.get(n) != new.get(n))
        return "the base scenario's file" + ("s " if len(names) > 1 else " ") + ", ".join(names)
    return key


def _edited_controllers(was: Mapping[str, Any], new: Mapping[str, Any]) -> str | None:
    """The controller files whose content changed since a campaign started, in words, or None.

    Args:
        was: campaign.json's ``controller_files`` (controller -> path, sha256).
        new: The campaign's :meth:`~mobman_pin.campaigns.spec.Campaign.controller_files`.
    """
    files: dict[str, list[str]] = {}
    for name, entry in new.items():
        old = was.get(name)
        if isinstance(old, dict) and old.get("sha256") != entry["sha256"]:
            files.setdefault(entry["path"], []).append(name)
    if not files:
        return None
    return "; ".join(f"the controller file {path} (of {', '.join(map(repr, names))})"
                     for path, names in files.items())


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


#: Most attempts of one run when the cluster fails it but is still there (a cancelled task, a
#: broken connection); a worker's death is retried by Dask itself
#: (``distributed.scheduler.allowed-failures``), and ``KilledWorker`` is final.
MAX_ATTEMPTS = 3

#: How long the campaign waits for a worker when the cluster has none [s], before it stops and
#: leaves the rest for --resume.
NO_WORKER_TIMEOUT_S = 120.0


def _connect_timeout() -> float:
    """Dask's ``distributed.comm.timeouts.connect`` [s].

    How long the client tries to reach the scheduler, at the start and again after a lost
    connection.
    """
    try:
        import dask
        from dask.utils import parse_timedelta

        return float(parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"),
                                     default="seconds") or 30.0)
    except (ImportError, KeyError, TypeError, ValueError):  # pragma: no cover
        return 30.0


@contextlib.contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's own log lines off.

    A lost scheduler makes its client log tracebacks while it reconnects and closes; the
    campaign says what happened itself.
    """
    # each of Dask's loggers: some have levels of their own (distributed.client: warning)
    names = [n for n in list(logging.root.manager.loggerDict)
             if n.split(".")[0] in ("distributed", "tornado")]
    loggers = [logging.getLogger(n) for n in ["distributed", "tornado", *names]]
    old = [(lg, lg.disabled) for lg in loggers]
    try:
        for lg in loggers:
            lg.disabled = True
        yield
    finally:
        for lg, was in old:
            lg.disabled = was


@contextlib.contextmanager
def _dask_errors() -> Iterator[list[str]]:
    """Dask's log lines of the block held back; its errors (one line each) in the list yielded.

    A local cluster whose worker process fails to start logs a traceback from its nanny, then
    raises; the campaign says it in one message that names the cause.
    """
    got: list[str] = []

    def keep(record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            exc = record.exc_info[1] if record.exc_info else None
            got.append(f"{record.getMessage()}: {type(exc).__name__}: {exc}" if exc is not None
                       else record.getMessage())
        return False

    loggers = [logging.getLogger(n) for n in ["distributed", *list(logging.root.manager.loggerDict)]
               if n.split(".")[0] == "distributed"]
    for lg in loggers:
        lg.addFilter(keep)
    try:
        yield got
    finally:
        for lg in loggers:
            lg.removeFilter(keep)


@contextlib.contextmanager
def _level(name: str, level: int) -> Iterator[None]:
    """The logger ``name`` at ``level`` or above inside the block."""
    lg = logging.getLogger(name)
    old = lg.level
    lg.setLevel(max(level, old))
    try:
        yield
    finally:
        lg.setLevel(old)


def _probe(scheduler: str) -> None:
    """Refuses a ``tcp://host:port`` scheduler address that refuses connections.

    Dask's client retries a refused connection until its timeout (30 s by default); a port
    where nothing listens is known at the first attempt. Other addresses (another protocol, a
    host that does not answer) are left to the client and its timeout.

    Raises:
        CampaignError: the address refuses TCP connections (nothing is written).
    """
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(scheduler)
        host, port = parts.hostname, parts.port
    except ValueError:
        return
    if parts.scheme != "tcp" or host is None or port is None:
        return
    try:
        socket.create_connection((host, port), timeout=5.0).close()
    except ConnectionRefusedError:
        raise CampaignError("--scheduler", f"cannot reach the Dask scheduler at {scheduler!r}: "
                                           f"the connection is refused (no scheduler listens "
                                           f"there); nothing was written") from None
    except OSError:
        return  # unreachable host, timeout: the client's own attempt says so


def quiet_worker_logs() -> None:
    """Dask's own error lines off in a local cluster's worker process (run there by the client).

    A worker's heartbeat that races the scheduler's close at the end of a campaign logs a
    traceback ("Failed to communicate with scheduler during heartbeat") from the worker process,
    after every run has finished and been written. What a run raises reaches the campaign as its
    task's error, so nothing the campaign reports is lost.
    """
    for name in ("distributed.worker", "distributed.core", "distributed.comm",
                 "distributed.nanny", "distributed.utils_perf"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


class _Cluster:
    """The Dask client of a campaign, and the local cluster it started (if any)."""

    def __init__(self, scheduler: str | None, workers: int | None) -> None:
        from distributed import Client, LocalCluster

        self.cluster = None
        self.lost = False
        if scheduler is None:
            n = workers or _cpu_count()
            try:
                with _dask_errors() as logged:
                    self.cluster = LocalCluster(n_workers=n, threads_per_worker=1,
                                                processes=True, dashboard_address=":0",
                                                silence_logs=logging.ERROR)
            except (RuntimeError, OSError, TimeoutError) as e:  # a worker process that died
                why = "; ".join(dict.fromkeys([*logged, f"{type(e).__name__}: {e}"]))
                raise CampaignError("--workers", f"the local Dask cluster of {n} worker "
                                    f"process{'es' if n != 1 else ''} did not start ({why}); "
                                    "nothing was written (a worker's own messages, if it "
                                    "printed any, are above; --scheduler ADDRESS uses a "
                                    "cluster started elsewhere)") from e
            self.client = Client(self.cluster)
            try:
                self.client.run(quiet_worker_logs)
            except Exception:  # noqa: BLE001 - a worker gone already: the run says it itself
                pass
            return
        timeout = _connect_timeout()
        _probe(scheduler)  # a refused TCP connection is an error at once, not after the timeout
        try:
            with _quiet_dask():
                self.client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as e:
            raise CampaignError("--scheduler", f"cannot reach the Dask scheduler at "
                                f"{scheduler!r} within {timeout:g} s: {e}; nothing was "
                                f"written") from e
        try:
            self.client.wait_for_workers(1, timeout=NO_WORKER_TIMEOUT_S)
        except TimeoutError as e:
            self.close()
            raise CampaignError("--scheduler", f"no Dask worker attached to {scheduler} within "
                                f"{NO_WORKER_TIMEOUT_S:g} s; start some with `dask worker "
                                f"{scheduler} --nthreads 1`; nothing was written") from e
        except BaseException:
            self.close()
            raise

    @property
    def address(self) -> str:
        s = self.client.scheduler
        return str(s.address) if s is not None else ""

    def running(self) -> bool:
        return self.client.status == "running"

    def alive(self, timeout: float) -> bool:
        """Whether the client is connected.

        While it reconnects to a lost scheduler, waits up to ``timeout`` [s] for it to come
        back.
        """
        deadline = time.monotonic() + timeout
        while self.client.status == "connecting" and time.monotonic() < deadline:
            time.sleep(0.1)
        return self.running()

    def nthreads(self) -> int | None:
        """Threads of the workers attached now (None when the scheduler does not answer)."""
        if not self.running():
            return None
        try:
            return int(sum(self.client.nthreads().values()))
        except Exception:  # noqa: BLE001 - the connection broke meanwhile
            return None

    def close(self) -> None:
        with _quiet_dask():
            try:
                self.client.close(timeout=10)
            except Exception:  # noqa: BLE001 - the cluster is going away anyway
                pass
            if self.cluster is not None:
                try:
                    self.cluster.close(timeout=20)
                except Exception:  # noqa: BLE001
                    pass


def _resume_command(campaign: Campaign, out: Path, scheduler: str | None,
                    workers: int | None) -> str:
    argv = ["mobman", "campaign", str(campaign.path) if campaign.path else "CAMPAIGN.toml",
            "--out", str(out), "--resume"]
    if scheduler is not None:
        argv += ["--scheduler", scheduler]
    if workers is not None:
        argv += ["--workers", str(workers)]
    return shlex.join(argv)


def run_campaign(campaign: Campaign | str | os.PathLike, out_dir: str | os.PathLike, *,
                 scheduler: str | None = None, workers: int | None = None,
                 resume: bool = False, progress: bool = True, flush_seconds: float = 5.0,
                 on_row: Callable[[dict[str, Any]], None] | None = None,
                 report: bool = True, log: Callable[..., None] | None = print,
                 reuse: bool = True) -> CampaignRun:
    """Runs a campaign on Dask distributed and writes its folder (see the module docstring).

    Before anything is written: the campaign is checked (:meth:`Campaign.check`), and the
    cluster is reached (a scheduler that cannot be reached, or has no worker, is an error and
    leaves no folder).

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
        reuse: Let each worker keep what it built for a run (the robot, the start pose, the
            models, the feasibility needs, the gains, the tabulated reference) and reuse it
            for the next runs whose inputs it shares (:mod:`mobman_pin.scenarios.reuse`:
            bounded, never shared between runs' models; the rows are the same). False builds
            every run afresh (``mobman campaign --no-reuse``).

    Returns:
        A :class:`CampaignRun`.

    Raises:
        CampaignError: A bad campaign, an output folder that holds another campaign (or this
            one, without ``resume``), or a scheduler that cannot be reached.
        CampaignIncompleteError: At the end, when the cluster failed some runs (the scheduler
            or a worker lost, ``KilledWorker``): they have no row, the rest is saved (and the
            report written); the error says how many and the --resume command. Its
            ``result`` is the :class:`CampaignRun`.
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
    n_checked = campaign.check()
    table, _ = read_table(out) if out.is_dir() else (None, [])
    done = current_runs(table, campaign)
    del table
    # the cluster before anything is written: an unreachable scheduler leaves no folder
    cluster = _Cluster(scheduler, workers) if len(done) < campaign.n_runs else None
    result = CampaignRun(out, campaign.n_runs, n_before, n_checked=n_checked)
    resume_cmd = _resume_command(campaign, out, scheduler, workers)
    try:
        through_links(out).mkdir(parents=True, exist_ok=True)  # a link: its target made
        lock = _lock(out)
    except BaseException:
        if cluster is not None:
            cluster.close()
        raise
    try:
        left = clean_temporary(out)
        if left:
            say(f"removed {len(left)} temporary file(s) a killed campaign left in {out}")
        atomic_write_text(out / CAMPAIGN_TOML, campaign.source_text)
        meta = campaign.to_dict()
        # the hashes of controllers a resumption left out stay: listed again, they are checked
        old_meta = read_campaign_json(out) or {}
        meta["controller_files"] = {**(old_meta.get("controller_files") or {}),
                                    **meta["controller_files"]}
        atomic_write_text(out / CAMPAIGN_JSON, json.dumps(meta, indent=2) + "\n")
        table, _ = read_table(out, on_corrupt="set_aside")  # with the lock: set aside, warned
        done = current_runs(table, campaign)
        del table
        result.n_done_before = len(done)
        if cluster is None or len(done) >= campaign.n_runs:
            say(f"campaign {campaign.name}: all {campaign.n_runs} runs are done already")
        else:
            _execute(campaign, out, result, cluster, done, progress, flush_seconds, on_row, say,
                     reuse)
    except BaseException:
        result.interrupted = True
        raise
    finally:
        try:
            if cluster is not None:
                cluster.close()
        finally:
            try:
                if consolidate(out, campaign.controllers) > 0 and report:
                    result.summary = _report(out, say)
            finally:
                lock.unlink(missing_ok=True)
                result.wall_time_s = time.perf_counter() - t0
    say(f"{result.n_ran} runs in {result.wall_time_s:.1f} s ({result.n_failed} did not pass, "
        f"{result.n_errors} diverged or raised"
        + (f", {result.n_missing} not run" if result.n_missing else "")
        + f"); results: {out / RESULTS_FILE}"
        + (f"; report: {result.summary}" if result.summary else ""))
    if result.n_missing:
        result.interrupted = True
        raise CampaignIncompleteError(str(out), result.n_missing, campaign.n_runs,
                                      result.missing_reasons, resume_cmd, result)
    return result


def _report(out: Path, say: Callable[..., None]) -> Path | None:
    """Writes the report; a failure is a warning (the results are written already)."""
    from mobman_pin.campaigns.report import write_report
    from mobman_pin.exceptions import MissingExtraError, warn

    try:
        return write_report(out, log=None)
    except MissingExtraError:
        raise
    except Exception as e:  # noqa: BLE001 - the rows matter more than the report
        warn(f"the report of {out} could not be written ({type(e).__name__}: {e}); the "
             f"results are in {out / RESULTS_FILE}; write it again with "
             f"mobman_pin.campaigns.write_report({str(out)!r})")
        return (out / "summary.md") if (out / "summary.md").is_file() else None


def _task(campaign: Campaign, out: Path, spec: RunSpec, values: Mapping[str, float],
          reuse: bool = True) -> dict[str, Any]:
    return {
        "reuse": bool(reuse),
        "run_id": spec.run_id, "sample": spec.sample, "controller": spec.controller,
        "own_controller": True,
        "scenario_text": campaign.run_text(spec.sample, spec.controller, values),
        "scenario_path": None,
        "bounds": [b.__dict__ for b in campaign.bounds], "out_dir": str(out),
        "keep_always": campaign.keeps(spec.sample, failed=False),
        "keep_failed": campaign.keeps(spec.sample, failed=True),
        "campaign": {"name": campaign.name, "run_id": spec.run_id, "sample": spec.sample,
                     "parameters": dict(values)},
    }


def _tasks(campaign: Campaign, out: Path, todo: Sequence[RunSpec], reuse: bool = True
           ) -> list[dict[str, Any]]:
    """The tasks of some runs (what :func:`run_task` gets, with ``campaign.own_files()``)."""
    values: dict[int, dict[str, float]] = {}
    tasks = []
    for spec in todo:
        if spec.sample not in values:
            values[spec.sample] = campaign.sample_values(spec.sample)
        tasks.append(_task(campaign, out, spec, values[spec.sample], reuse))
    return tasks


def _failure(e: BaseException, address: str) -> tuple[str, bool]:
    """What a cluster failure of a task was, in words, and whether to submit it again."""
    from concurrent.futures import CancelledError

    name = type(e).__name__
    if name == "KilledWorker":
        return ("a worker died while running it, as many times as Dask allows "
                "(KilledWorker: out of memory, a crash in native code, or a killed process)"
                ), False
    if isinstance(e, CancelledError):
        why = getattr(e, "reason", "") or ""
        if "connection-lost" in why:
            return f"the connection to the Dask scheduler at {address} was lost", True
        return f"the task was cancelled ({why or name})", True
    if isinstance(e, (OSError, TimeoutError)):
        return f"the cluster failed it ({name}: {str(e)[:160]})", True
    return f"the task failed outside the run ({name}: {str(e)[:160]})", False


def _next_done(ac: Any, timeout: float) -> Any:
    """The next completed future of ``ac``, or None after ``timeout`` [s] or when it is empty."""
    deadline = time.monotonic() + timeout
    while not ac.has_ready():
        left = deadline - time.monotonic()
        if ac.is_empty() or left <= 0:
            return None
        cond = getattr(ac, "thread_condition", None)
        if cond is not None:
            with cond:
                cond.wait(timeout=min(left, 0.1))
        else:  # pragma: no cover - another distributed
            time.sleep(min(left, 0.05))
    return next(ac)


def _execute(campaign: Campaign, out: Path, result: CampaignRun, cluster: _Cluster,
             done: set[str], progress: bool, flush_seconds: float,
             on_row: Callable[[dict[str, Any]], None] | None, say: Callable[..., None],
             reuse: bool = True) -> None:
    from distributed import as_completed

    client = cluster.client
    schema = results_table.schema(campaign)
    todo_n = campaign.n_runs - len(done)
    todo: Iterator[RunSpec] = (r for r in campaign.runs() if r.run_id not in done)
    files = {name: f.read_bytes() for name, f in campaign.own_files().items()}
    values = lru_cache(maxsize=64)(campaign.sample_values)
    result.workers = len(client.nthreads())
    result.scheduler = cluster.address
    threads = cluster.nthreads() or result.workers
    say(f"campaign {campaign.name}: {campaign.n_runs} runs ({campaign.n_samples} samples x "
        f"{len(campaign.controllers)} controllers), {result.n_done_before} done already, "
        f"{todo_n} to run on {result.workers} workers ({result.scheduler})")

    buffer: list[dict[str, Any]] = []
    inflight: dict[Any, tuple[RunSpec, int]] = {}
    retry: deque[tuple[RunSpec, int]] = deque()
    failures: Counter[str] = Counter()
    ac = as_completed([], loop=client.loop)
    files_future: list[Any] = []
    state = {"gone": False, "told": False, "window": max(32, 4 * threads)}
    quiet = contextlib.ExitStack()
    # the client's batched comm logs the moment its connection closes (an INFO line with a
    # traceback), in its own thread, before this loop can notice: off from the start (the
    # campaign says what happened itself)
    quiet.enter_context(_level("distributed.batched", logging.WARNING))
    timeout = _connect_timeout() + 1.0

    def files_arg() -> Any:
        if not files:
            return None
        if not files_future or files_future[0].status in ("cancelled", "lost", "error"):
            files_future[:] = [client.submit(_identity, files, pure=False,
                                             key=f"mobman-files-{uuid.uuid4().hex[:12]}")]
        return files_future[0]

    def fill() -> None:
        while not state["gone"] and len(inflight) < state["window"] and cluster.running():
            if retry:
                spec, attempt = retry.popleft()
            else:
                nxt = next(todo, None)
                if nxt is None:
                    return
                spec, attempt = nxt, 1
            task = _task(campaign, out, spec, values(spec.sample), reuse)
            key = f"mobman-run-{spec.run_id}-{uuid.uuid4().hex[:8]}"
            fut = client.submit(run_task, task, files_arg(), key=key, pure=False)
            inflight[fut] = (spec, attempt)
            ac.add(fut)

    def give_up(reason: str) -> None:
        """The cluster is gone: what is in flight is not run; nothing more is submitted."""
        state["gone"] = True
        failures[reason] += len(inflight) + len(retry)
        if inflight and cluster.running():
            with contextlib.suppress(Exception):
                client.cancel(list(inflight))
        inflight.clear()
        retry.clear()

    bar = None
    try:
        from tqdm import tqdm

        bar = tqdm(total=campaign.n_runs, initial=result.n_done_before, unit="run",
                   desc=f"campaign {campaign.name}", disable=not progress, file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.1)
        bar.set_postfix_str("failed 0, raised 0")
        last_flush = last_watch = time.monotonic()
        no_worker_since: float | None = None
        fill()
        while inflight or retry:
            fut = _next_done(ac, 1.0)
            now = time.monotonic()
            if buffer and now - last_flush >= flush_seconds:
                write_part(out, buffer, schema)
                buffer.clear()
                last_flush = now
            if fut is None:  # nothing finished for a second: is the cluster still there?
                if not cluster.running() and not cluster.alive(timeout):
                    with _quiet_dask():
                        give_up(f"the connection to the Dask scheduler at {result.scheduler} "
                                f"was lost")
                elif now - last_watch >= 5.0:
                    last_watch = now
                    n = cluster.nthreads()
                    if n:
                        no_worker_since = None
                        state["window"] = max(32, 4 * n)
                    elif n == 0:
                        no_worker_since = no_worker_since or now
                        if now - no_worker_since > NO_WORKER_TIMEOUT_S:
                            give_up(f"no Dask worker for {NO_WORKER_TIMEOUT_S:g} s")
                fill()
                continue
            if fut not in inflight:  # given up on already
                continue
            spec, attempt = inflight.pop(fut)
            try:
                res = fut.result()
            except Exception as e:  # noqa: BLE001 - the cluster's failure, never the run's
                with contextlib.suppress(Exception):
                    fut.release()
                reason, again = _failure(e, result.scheduler)
                if again and isinstance(e, OSError) and not cluster.running():
                    # a broken connection of a gather once the scheduler is gone: say that
                    reason = f"the connection to the Dask scheduler at {result.scheduler} was lost"
                if not cluster.running() and not state["told"]:
                    state["told"] = True
                    quiet.enter_context(_quiet_dask())  # its reconnection's log lines
                    if cluster.client.status == "connecting":
                        say(f"the connection to the Dask scheduler at {result.scheduler} was "
                            f"lost; waiting up to {timeout:.0f} s for it to come back")
                if again and attempt < MAX_ATTEMPTS and cluster.alive(timeout):
                    retry.append((spec, attempt + 1))
                else:
                    failures[reason] += 1
                    if not cluster.running():
                        give_up(reason)
                fill()
                continue
            with contextlib.suppress(Exception):
                fut.release()
            row = results_table.row(campaign, spec, values(spec.sample), res)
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
            fill()
    except BaseException:
        result.interrupted = True
        raise
    finally:
        if bar is not None:
            bar.close()
        if buffer:
            write_part(out, buffer, schema)
        if inflight and cluster.running():
            with contextlib.suppress(Exception):
                client.cancel(list(inflight))
        quiet.close()
        result.n_missing = todo_n - result.n_ran
        if result.n_missing and not result.interrupted:
            counted = sum(failures.values())
            reasons = [f"{n} run{'s' if n != 1 else ''}: {why}" for why, n in
                       failures.most_common()]
            if result.n_missing > counted:
                reasons.append(f"{result.n_missing - counted} not submitted before that")
            result.missing_reasons = tuple(reasons)
