"""Checks of a run before it starts (its size, its output folder) and after it ends.

The URDF checks are :mod:`mobman_pin.robot.checks`.

Every check raises a :class:`~mobman_pin.exceptions.MobmanError` subclass whose message names
what is wrong (the link, joint, key or file) and how to fix it, or warns with a
:class:`~mobman_pin.exceptions.MobmanWarning` (an error under :func:`mobman_pin.exceptions.strict`).

* Run sizes (:func:`check_run_size`): the step count, log memory and run time of a run,
  refused before anything is allocated when they are absurd.
* Outputs (:func:`check_output`, :func:`check_out_dir` and the other ``check_*_out``): an
  ``--out`` is written only when it is new, an empty folder, or a previous output of the same
  kind as its own marker says (:func:`output_kind`); any other file or folder, one of the
  command's inputs or a folder holding one, and a path that cannot be written are refused
  before any work, saying what is there and how to choose another.
* Finished runs (:func:`joint_limit_report`, :func:`drift_report`): the URDF's joint position,
  velocity and effort limits along the run, and a tracking or force error that ended far
  outside the scenario's request.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mobman_pin.exceptions import ResultsError, ScenarioError

__all__ = ["MAX_LOG_BYTES", "MAX_STEPS", "OUTPUT_KINDS", "check_force_feasible", "check_out_dir",
           "check_output", "check_replaceable", "check_replay_out", "check_reproduce_out",
           "check_run_size", "describe_folder", "drift_report", "joint_limit_report",
           "limit_messages", "limits_line", "output_kind", "row_values"]

MAX_STEPS = 200_000_000
"""Most integration steps a run may have (~40 min on the compiled engine, ~3 days on python)."""

MAX_LOG_BYTES = 8 * 1024**3
"""Most bytes the logs of one run may take in memory [B] (8 GiB)."""

#: seconds a step takes, for the run-time estimate of refused runs (measured: docs/performance.md)
STEP_SECONDS = {"compiled": 12e-6, "python": 1.4e-3}


# -- run sizes and output folders -----------------------------------------------------------------


def _fmt_bytes(b: float) -> str:
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= f:
            return f"{b / f:.3g} {unit}"
    return f"{b:.0f} B"


def _fmt_seconds(s: float) -> str:
    for unit, f in (("years", 3.15e7), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= f:
            return f"{s / f:.3g} {unit}"
    return f"{s:.3g} s"


def check_run_size(duration: float, dt_sim: float, log_every: int, n_values: int,
                   key: str = "simulation", source: str | None = None) -> dict[str, float]:
    """Refuses a run whose step count or log memory would be absurd, before anything is allocated.

    Args:
        duration: run length [s].
        dt_sim: integration step [s].
        log_every: steps per logged row.
        n_values: floats in one logged row (q, v, I, ... together).
        key: the scenario table to name in errors.
        source: the scenario file, for errors.

    Returns:
        The estimates: ``steps``, ``log_bytes`` [B], ``seconds_compiled`` and
        ``seconds_python`` [s].

    Raises:
        ScenarioError: dt_sim larger than the duration, more than :data:`MAX_STEPS` steps, or
            logs beyond :data:`MAX_LOG_BYTES`; the message gives the estimates.
    """
    if dt_sim > duration:
        raise ScenarioError(f"{key}.dt_sim", f"the step dt_sim = {dt_sim:g} s is larger than the "
                                             f"duration = {duration:g} s: the run would have no "
                                             f"step; make dt_sim smaller than the duration",
                            source)
    steps = duration / dt_sim
    rows = steps / max(1, log_every) + 1
    log_bytes = rows * n_values * 8.0
    est = {"steps": steps, "log_bytes": log_bytes,
           "seconds_compiled": steps * STEP_SECONDS["compiled"],
           "seconds_python": steps * STEP_SECONDS["python"]}
    what = (f"{steps:.3g} steps (duration {duration:g} s / dt_sim {dt_sim:g} s), log memory "
            f"{_fmt_bytes(log_bytes)} (log_every = {log_every}), run time about "
            f"{_fmt_seconds(est['seconds_compiled'])} compiled, "
            f"{_fmt_seconds(est['seconds_python'])} python")
    if steps > MAX_STEPS:
        raise ScenarioError(f"{key}.dt_sim", f"the run is too long: {what}; the limit is "
                                             f"{MAX_STEPS:.3g} steps: shorten the duration or "
                                             f"take a larger dt_sim", source)
    if log_bytes > MAX_LOG_BYTES:
        raise ScenarioError(f"{key}.log_every", f"the logs would not fit in memory: {what}; the "
                                                f"limit is {_fmt_bytes(MAX_LOG_BYTES)}: raise "
                                                f"log_every or shorten the run", source)
    return est


def check_out_dir(path: str | os.PathLike[str], *,
                  inputs: Sequence[tuple[str | os.PathLike[str] | None, str]] = ()) -> Path:
    """Refuses a run folder ``--out`` that would destroy files, or cannot be written.

    :func:`check_output` with kind ``"run"``: the folder may be new, empty, or a previous run
    (its manifest.json says so; it is replaced as a whole at the end); any other folder, a
    file, one of ``inputs`` or a folder holding one, the current folder, and a previous run
    whose ``OUT.interrupted`` sibling is not a run are refused before the run starts.

    Args:
        path: The run folder.
        inputs: The run's input files, as (path, what it is), e.g.
            ``[("s.toml", "the scenario you are running")]``; None paths are skipped.

    Returns:
        The absolute path.

    Raises:
        ResultsError: Saying what is there and how to choose another folder.
    """
    return check_output(path, "run", inputs=inputs)


# -- outputs never destroy inputs -----------------------------------------------------------------

#: What each kind of output is, in messages.
OUTPUT_KINDS = {
    "run": "a mobman-pin run folder",
    "reproduce": "a folder written by mobman reproduce",
    "campaign": "a mobman-pin campaign folder",
    "replay": "a replay page written by mobman replay",
    "compose": "a URDF file written by mobman compose",
}
_FOLDER_KINDS = ("run", "reproduce", "campaign")

#: What each kind of output may be written over, in messages.
_RULES = {
    "run": "a run is written only to a new or empty folder, or over a previous run",
    "reproduce": "reproduce writes only into a new or empty folder, or one it wrote before",
    "campaign": "a campaign writes only into a new or empty folder, or its own campaign "
                "folder (with --resume)",
    "replay": "a replay is written only to a new path, or over a previous replay",
    "compose": "compose writes only to a new path, or over a URDF it wrote",
}
_NOT_OURS = {"run": "that {are} not a mobman-pin run", "reproduce": "that reproduce did not write",
             "campaign": "that {are} not a mobman-pin campaign"}

#: The marker file of a folder written by ``mobman reproduce`` (a JSON object whose
#: ``"format"`` is :data:`REPRODUCE_FORMAT`).
REPRODUCE_MARKER = ".mobman-reproduce.json"
REPRODUCE_FORMAT = "mobman-pin-reproduce"

#: The line in the ``<head>`` of every replay page (:mod:`mobman_pin.replay.page`).
REPLAY_MARKER = '<meta name="generator" content="mobman-pin replay">'
#: What replay pages written before :data:`REPLAY_MARKER` hold near their start.
_LEGACY_REPLAY = '<script type="application/json" id="mobman-replay-meta">'

#: How every URDF written by ``mobman compose`` starts (after its XML declaration).
COMPOSE_MARKER = "<!-- written by mobman compose"

_HEAD_BYTES = 64 * 1024  # of a file, read to find its marker
_MARKER_JSON_BYTES = 16 * 1024**2  # largest manifest.json / campaign.json / marker read
_LIST_LIMIT = 10_000  # entries of a folder counted for a message
_NAMES_SHOWN = 6


def _json_object(path: Path) -> dict[str, Any] | None:
    """A small JSON file's object, or None (missing, too large, unreadable, not an object)."""
    import json

    try:
        if not path.is_file() or path.stat().st_size > _MARKER_JSON_BYTES:
            return None
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return obj if isinstance(obj, dict) else None


def _head(path: Path) -> str:
    """The start of a file as text ("" when it cannot be read)."""
    try:
        with open(path, "rb") as f:
            return f.read(_HEAD_BYTES).decode("utf-8", errors="replace")
    except OSError:
        return ""


def _is_run(folder: Path) -> bool:
    from mobman_pin.results.files import FORMAT, MANIFEST_FILE

    manifest = _json_object(folder / MANIFEST_FILE)
    return manifest is not None and manifest.get("format") == FORMAT


def _is_legacy_reproduce(folder: Path) -> bool:
    """Whether a folder is a reproduce folder of a version without the marker.

    Such a folder holds summary.md (checked by its title line), figures/, and run folders,
    nothing else.
    """
    import re

    summary = folder / "summary.md"
    first = _head(summary).split("\n", 1)[0] if summary.is_file() else ""
    if not re.fullmatch(r"# .+ scenario: controllers compared\s*", first):
        return False
    try:
        entries = list(itertools.islice(folder.iterdir(), _LIST_LIMIT))
    except OSError:
        return False
    return all(e.name == "summary.md" or (e.name == "figures" and e.is_dir())
               or (e.is_dir() and _is_run(e)) for e in entries)


def _is_reproduce(folder: Path) -> bool:
    marker = _json_object(folder / REPRODUCE_MARKER)
    if marker is not None:
        return marker.get("format") == REPRODUCE_FORMAT
    return _is_legacy_reproduce(folder)


def _is_campaign(folder: Path) -> bool:
    meta = _json_object(folder / "campaign.json")  # mobman_pin.campaigns.table.CAMPAIGN_JSON
    return meta is not None and "definition" in meta and "controllers" in meta


def output_kind(path: str | os.PathLike[str]) -> str | None:
    """Which mobman-pin output a path is, as its own marker says.

    A run folder: its manifest.json names the run format; a reproduce folder: its
    :data:`REPRODUCE_MARKER` (or, from a version without one, nothing but summary.md,
    figures/ and run folders); a campaign folder: its campaign.json; a replay: an HTML file
    with :data:`REPLAY_MARKER` (or the replay's metadata script of older versions) near its
    start; a composed URDF: :data:`COMPOSE_MARKER` near its start.

    Args:
        path: A file or folder.

    Returns:
        A key of :data:`OUTPUT_KINDS`, or None (not an output of mobman-pin, or missing).
    """
    p = Path(path)
    if p.is_dir():
        if _is_run(p):
            return "run"
        if _is_reproduce(p):
            return "reproduce"
        if _is_campaign(p):
            return "campaign"
        return None
    if p.is_file():
        head = _head(p)
        if REPLAY_MARKER in head or _LEGACY_REPLAY in head:
            return "replay"
        if COMPOSE_MARKER in head[:4096]:
            return "compose"
    return None


def _plural(n: int, word: str) -> str:
    return f"{n:,} {word}" if n == 1 else f"{n:,} {word}s"


def describe_folder(folder: Path) -> tuple[str, str]:
    """What a folder holds, for a message: ``("2 files and 1 folder", "data/, notes.txt, s.toml")``.

    Args:
        folder: The folder.

    Returns:
        The counts of files and folders, and the first names (folders end with ``/``).
    """
    try:
        with os.scandir(folder) as it:
            entries = sorted(itertools.islice(it, _LIST_LIMIT + 1), key=lambda e: e.name)
    except OSError as e:
        return "entries", f"that cannot be listed ({e.strerror})"
    more = len(entries) > _LIST_LIMIT
    entries = entries[:_LIST_LIMIT]

    def is_dir(e: os.DirEntry[str]) -> bool:
        try:
            return e.is_dir()
        except OSError:
            return False

    n_dirs = sum(is_dir(e) for e in entries)
    n_files = len(entries) - n_dirs
    counts = " and ".join(c for c in (_plural(n_files, "file") if n_files else "",
                                      _plural(n_dirs, "folder") if n_dirs else "") if c)
    names = [e.name + ("/" if is_dir(e) else "") for e in entries]
    shown = ", ".join(names[:_NAMES_SHOWN]) + (", ..." if len(names) > _NAMES_SHOWN else "")
    return ("more than " if more else "") + counts, shown


def _free_path(base: Path) -> Path:
    """``base``, or ``base-2``, ``base-3``... : the first that does not exist."""
    if not base.exists():
        return base
    for i in itertools.count(2):
        p = base.with_name(f"{base.stem}-{i}{base.suffix}")
        if not p.exists():
            return p
    raise AssertionError  # pragma: no cover


#: The name suggested for a new output of each kind.
_NEW_NAMES = {"run": "run", "reproduce": "paper", "campaign": "campaign", "replay": "replay.html",
              "compose": "robot.urdf"}


def _suggest(target: Path, kind: str, option: str) -> str:
    """A new path for the output, as ``"e.g. --out PATH"``."""
    name = _NEW_NAMES[kind]
    if target.is_dir() and output_kind(target) is None:  # a new one inside a user's folder
        new = _free_path(target / name)
    elif kind in _FOLDER_KINDS:
        new = _free_path(target.with_name(f"{target.stem}-{name}"))
    else:
        new = _free_path(target.with_name(name))
    try:
        shown = new.relative_to(Path.cwd())
    except (ValueError, OSError):
        shown = new
    return f"e.g. {option} {shown}" if option.startswith("-") else f"e.g. {shown}"


def _real(path: Path) -> Path:
    """The absolute path with symbolic links resolved (also for a path that does not exist)."""
    return Path(os.path.realpath(path))


def _check_inputs(target: Path, inputs: Sequence[tuple[str | os.PathLike[str] | None, str]],
                  kind: str, option: str, error: Callable[[str, str], Exception]) -> None:
    real = _real(target)
    for given, role in inputs:
        if given is None:
            continue
        inp = _real(Path(given).absolute())
        if inp == real:
            raise error(str(target), f"{option} is {role}: the output would be written "
                                     f"over it; give another path "
                                     f"({_suggest(target, kind, option)})")
        if real in inp.parents:
            raise error(str(target), f"{option} holds {role} ({inp.relative_to(real)}): the "
                                     f"output would be written over it; give a new folder "
                                     f"for the output ({_suggest(target, kind, option)})")


def _cwd_reason(target: Path, option: str) -> str | None:
    """Why a folder replaced as a whole may not be ``target``, or None.

    The reason is that it is the current folder or holds it; None when it is neither.
    """
    try:
        cwd = Path.cwd().resolve()
    except OSError:  # the current folder was deleted
        return None
    real = _real(target)
    if real == cwd:
        return f"{option} is the current folder"
    if real in cwd.parents:
        return f"{option} holds the current folder"
    return None


def _check_not_cwd(target: Path, option: str, error: Callable[[str, str], Exception]) -> None:
    """Refuses a folder to be replaced as a whole that is the current folder or holds it."""
    reason = _cwd_reason(target, option)
    if reason is not None:
        raise error(str(target), f"{reason}: a run replaces its folder as a whole, which would "
                                 f"remove the folder this process (and your shell) is in; give "
                                 f"a new folder, e.g. {option} run, or run the command from "
                                 f"another folder")


def _is_empty(folder: Path) -> bool:
    """Whether a folder has no entry (hidden ones count)."""
    with os.scandir(folder) as entries:
        return next(entries, None) is None


def _reason(target: Path, kind: str, option: str) -> tuple[str, str | None] | None:
    """Why ``kind`` may not be written over ``target``, or None when it may.

    The reason is (what is there, the kind of output it is or None); ``kind`` may be written
    over a new path, an empty folder, or a previous ``kind``.
    """
    folder = kind in _FOLDER_KINDS
    if not target.exists():
        if target.is_symlink() and not _real(target).parent.is_dir():
            # written through, the link would create its target's folders: on the disk
            # below a mount point that is missing, for instance
            return (f"{option} is a symbolic link to {_real(target)}, whose folder "
                    f"{_real(target).parent} does not exist (a disk not mounted?); mobman "
                    f"writes through a link into what it points to: create that folder "
                    f"first"), None
        return None
    if folder and not target.is_dir():
        return f"{option} exists and is not a folder (it is a file)", None
    if not folder and target.is_dir():
        return f"{option} is a folder", None
    if folder:
        try:
            if _is_empty(target):
                return None
        except OSError as e:
            return f"{option} cannot be listed ({e.strerror})", None
    found = output_kind(target)
    if found == kind:
        return None
    if found is not None:
        return f"{option} is {OUTPUT_KINDS[found]}", found
    if folder:
        counts, names = describe_folder(target)
        are = "is" if counts in ("1 file", "1 folder") else "are"
        return (f"{option} holds {counts} {_NOT_OURS[kind].format(are=are)}: {names}", None)
    return (f"{option} is an existing file that is not {OUTPUT_KINDS[kind]} (mobman marks the "
            f"files it writes in their first lines)"), None


def check_replaceable(path: str | os.PathLike[str], kind: str, *, option: str = "--out",
                      error: Callable[[str, str], Exception] = ResultsError) -> None:
    """Refuses to write an output over a path that is not a previous output of the same kind.

    A path that does not exist and an empty folder pass; an existing file or folder passes
    only when :func:`output_kind` says it is ``kind``.

    Args:
        path: The output path.
        kind: A key of :data:`OUTPUT_KINDS`.
        option: How to name the path in messages (``"--out"``).
        error: The exception class raised, called with (path, message).

    Raises:
        ResultsError: (or ``error``) Saying what is at the path (its files and folders, or
            the kind of output it is) and how to choose another.
    """
    target = Path(path).absolute()
    why = _reason(target, kind, option)
    if why is None:
        return
    reason, found = why
    folder = kind in _FOLDER_KINDS
    hint = _suggest(target, kind, option)
    if folder and not target.is_dir():
        how = f"give a folder path ({hint})"
    elif not folder and target.is_dir():
        how = f"give the path of the {Path(_NEW_NAMES[kind]).suffix} file to write, {hint}"
    elif folder and found is None and target.is_dir():
        fate = ("a run replaces its folder as a whole, deleting what it holds, so "
                if kind == "run" else "")
        how = (f"{fate}{_RULES[kind]}; give a new or empty folder ({hint}), or move those "
               f"away yourself")
    else:
        how = (f"{_RULES[kind]}; give a new {'or empty folder' if folder else 'path'} "
               f"({hint}), or remove it yourself")
    raise error(str(target), f"{reason}; {how}")


def _check_interrupted_sibling(target: Path, option: str,
                               error: Callable[[str, str], Exception]) -> None:
    """Refuses a previous run as ``--out`` when a Ctrl-C would save over a non-run sibling.

    The partial run of a Ctrl-C is saved to the sibling ``OUT.interrupted``; it is refused
    when that is not a run (or is the current folder).
    """
    sibling = target.with_name(target.name + ".interrupted")
    why = _reason(sibling, "run", sibling.name)
    reason = why[0] if why is not None else _cwd_reason(sibling, sibling.name)
    if reason is not None:
        raise error(str(target), f"{option} holds a previous run, kept until the new run is "
                                 f"complete: a Ctrl-C during the run saves the partial run to "
                                 f"{sibling.name} beside it, in place of what is there, and "
                                 f"{reason}; move {sibling.name} away, or give a new or empty "
                                 f"{option} ({_suggest(target, 'run', option)})")


def _check_writable(target: Path, into: bool, option: str,
                    error: Callable[[str, str], Exception]) -> None:
    """Refuses a path whose folder cannot be written.

    The folder is the path's parent, or with ``into`` the path itself when it is a folder
    (the nearest one that exists, for a path not made yet).
    """
    parent = target if (into and target.is_dir()) else target.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise error(str(target), f"{option} cannot be made: {parent} is not a folder "
                                 "(it is a file)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise error(str(target), f"{option} is not writable: this process cannot write "
                                 f"into {parent}")
    probe = parent / f".mobman-write-check-{os.getpid()}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as e:
        raise error(str(target), f"{option} is not writable: cannot create a folder in "
                                 f"{parent} ({e.strerror})") from None


def check_output(path: str | os.PathLike[str], kind: str, *,
                 inputs: Sequence[tuple[str | os.PathLike[str] | None, str]] = (),
                 option: str = "--out",
                 error: Callable[[str, str], Exception] = ResultsError) -> Path:
    """Refuses an output path that would destroy files, before any work is done.

    In order: the path may not be one of ``inputs`` nor a folder holding one; it must be new,
    an empty folder, or a previous output of the same ``kind`` (:func:`check_replaceable`);
    a run folder (replaced as a whole) may not be the current folder nor hold it, and when it
    holds a previous run, its ``OUT.interrupted`` sibling (where a Ctrl-C saves the partial
    run) must pass the same checks; and the folder it is written in must be writable. A
    symbolic link is written through (:mod:`mobman_pin.io`), so what it points to is checked
    (a link into a folder that does not exist is refused, and so is a run folder that is a
    mount point).

    Args:
        path: The output path (``--out``).
        kind: A key of :data:`OUTPUT_KINDS`: ``"run"``, ``"reproduce"``, ``"campaign"``
            (folders), ``"replay"``, ``"compose"`` (files).
        inputs: The command's inputs as (path, what it is), e.g. ``[(scenario, "the scenario
            you are running")]``; None paths are skipped.
        option: How to name the path in messages.
        error: The exception class raised, called with (path, message).

    Returns:
        The absolute path.

    Raises:
        ResultsError: (or ``error``) Saying what is wrong, what is there, and how to choose
            another path.
    """
    if kind not in OUTPUT_KINDS:
        raise ValueError(f"kind must be one of {sorted(OUTPUT_KINDS)}, got {kind!r}")
    target = Path(path).absolute()
    _check_inputs(target, inputs, kind, option, error)
    check_replaceable(target, kind, option=option, error=error)
    if kind == "run":
        _check_not_cwd(target, option, error)
        if target.is_dir() and not _is_empty(target):
            _check_interrupted_sibling(target, option, error)
    # a symbolic link is written through (mobman_pin.io): what it points to is replaced, so
    # the folder written in is the target's
    real = _real(target) if target.is_symlink() else target
    if kind == "run" and real.is_dir() and os.path.ismount(real):
        raise error(str(target), f"{option} is a mount point ({real}): a run replaces its "
                                 f"folder as a whole, and a mount point cannot be replaced; "
                                 f"give a new folder inside it (e.g. {option} "
                                 f"{Path(str(target)) / 'run'})")
    _check_writable(real, kind in ("reproduce", "campaign"), option, error)
    if kind == "run" and real.is_dir() and not os.access(real, os.W_OK | os.X_OK):
        raise error(str(target), f"{option} is not writable: this process cannot replace the "
                                 f"previous run in it")
    return target


def check_replay_out(path: str | os.PathLike[str], run_dir: str | os.PathLike[str]) -> Path:
    """Refuses a replay ``--out`` that would destroy a file, before the run is read.

    :func:`check_output` with kind ``"replay"``; the inputs are the run folder and its files
    (a new file inside the run folder, such as ``RUN/replay.html``, is fine).

    Args:
        path: The HTML file to write.
        run_dir: The run folder replayed.

    Returns:
        The absolute path.

    Raises:
        ResultsError: Saying what is wrong and how to choose another path.
    """
    from mobman_pin.results.files import (
        MANIFEST_FILE,
        SCENARIO_FILE,
        SUMMARY_FILE,
        TRAJECTORY_FILE,
    )

    run = Path(run_dir)
    inputs: list[tuple[str | os.PathLike[str] | None, str]] = [
        (run, "the run folder being replayed")]
    inputs += [(run / f, f"the run's {f}, which the replay reads")
               for f in (TRAJECTORY_FILE, SUMMARY_FILE, MANIFEST_FILE, SCENARIO_FILE)]
    return check_output(path, "replay", inputs=inputs)


def check_reproduce_out(path: str | os.PathLike[str], controllers: Sequence[str], *,
                        scenario: str | os.PathLike[str] | None = None) -> Path:
    """Refuses a reproduce ``--out`` that would destroy files, before anything runs.

    :func:`check_output` with kind ``"reproduce"`` (new, empty, or written by an earlier
    ``mobman reproduce``), then each controller's run folder in it (new, empty or a run) and
    ``figures`` (a folder) and ``summary.md`` (a file), when present.

    Args:
        path: The output folder.
        controllers: The controllers to run (one run folder each).
        scenario: The scenario file run (an input).

    Returns:
        The absolute path.

    Raises:
        ResultsError: Saying what is wrong and how to choose another folder.
    """
    out = check_output(path, "reproduce", inputs=[(scenario, "the scenario being reproduced")])
    for name in controllers:
        run = out / name
        why = _reason(run, "run", f"{name}/")
        reason = why[0] if why is not None else _cwd_reason(run, f"{name}/")
        if reason is not None:
            raise ResultsError(str(out), f"--out holds {name}/, where reproduce writes the run "
                                         f"of the {name} controller (replacing it as a whole), "
                                         f"and {reason}; move it away, or give a new or empty "
                                         f"--out ({_suggest(out, 'reproduce', '--out')})")
    figures, table = out / "figures", out / "summary.md"
    if figures.exists() and not figures.is_dir():
        raise ResultsError(str(figures), "is a file, where reproduce writes its figures folder;"
                                         " move it away or give another --out")
    if table.is_dir():
        raise ResultsError(str(table), "is a folder, where reproduce writes its table; move it "
                                       "away or give another --out")
    return out


# -- finished runs --------------------------------------------------------------------------------


def joint_limit_report(robot: Any, signals: Any, *, wide: float = 1e4) -> dict[str, Any]:
    """The URDF's joint limits checked along a run.

    Positions q against [lower, upper], speeds |v| against the velocity limit, and each motor's
    joint torque |tau| against the effort limit of its joint; joints without a limit (written
    as +-``wide`` or more) are skipped. Limits of the planar root joints are not checked.

    Args:
        robot: the run's :class:`~mobman_pin.robot.Robot`.
        signals: a mapping with the logged "t", "q", "v" and "tau" arrays.
        wide: bounds at or beyond this magnitude count as no bound.

    Returns:
        ``{"position": [...], "velocity": [...], "effort": [...]}``: one entry per joint that
        passed its limit, ``{"joint", "limit", "worst", "first_time_s"}`` [m, rad, m/s, rad/s,
        N, N m, s].
    """
    import numpy as np

    t = np.asarray(signals["t"], float)
    q = np.asarray(signals["q"], float)
    v = np.asarray(signals["v"], float)
    tau = np.asarray(signals["tau"], float)
    model = robot.model
    names = list(robot.joint_names)
    out: dict[str, list[dict[str, Any]]] = {"position": [], "velocity": [], "effort": []}
    if t.size == 0:
        return out
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    vel = np.asarray(model.velocityLimit)
    eff = np.asarray(model.effortLimit)
    tol = 1e-9
    for i, n in enumerate(names):
        if n in ("base_x", "base_y", "base_theta"):
            continue
        if abs(lo[i]) < wide:
            below = q[:, i] < lo[i] - tol
            if below.any():
                out["position"].append({"joint": n, "limit": float(lo[i]), "worst":
                                        float(q[:, i].min()),
                                        "first_time_s": float(t[np.argmax(below)])})
        if abs(hi[i]) < wide:
            above = q[:, i] > hi[i] + tol
            if above.any():
                out["position"].append({"joint": n, "limit": float(hi[i]), "worst":
                                        float(q[:, i].max()),
                                        "first_time_s": float(t[np.argmax(above)])})
        if 0 < vel[i] < wide:
            fast = np.abs(v[:, i]) > vel[i] * (1 + tol)
            if fast.any():
                out["velocity"].append({"joint": n, "limit": float(vel[i]),
                                        "worst": float(np.abs(v[:, i]).max()),
                                        "first_time_s": float(t[np.argmax(fast)])})
    for k, n in enumerate(robot.actuated_joints):
        i = names.index(n)
        if 0 < eff[i] < wide and tau.shape[1] > k:
            big = np.abs(tau[:, k]) > eff[i] * (1 + tol)
            if big.any():
                out["effort"].append({"joint": n, "limit": float(eff[i]),
                                      "worst": float(np.abs(tau[:, k]).max()),
                                      "first_time_s": float(t[np.argmax(big)])})
    return out


def limit_messages(report: dict[str, Any]) -> list[str]:
    """One line per limit a run passed (:func:`joint_limit_report`)."""
    unit = {"position": "m or rad", "velocity": "m/s or rad/s", "effort": "N or N m"}
    lines = []
    for kind in ("position", "velocity", "effort"):
        for e in report.get(kind, []):
            lines.append(f"joint {e['joint']!r} passed its {kind} limit {e['limit']:.4g} "
                         f"[{unit[kind]}] (worst {e['worst']:.4g}, first at t = "
                         f"{e['first_time_s']:.4g} s)")
    return lines


def limits_line(report: dict[str, Any], shown: int = 3) -> str | None:
    """The limits a run passed in one line, for a run that diverged (None: it passed none).

    A diverging run passes the limits of most of its joints just before it stops; one line per
    joint (:func:`limit_messages`) would bury the divergence message, so it is folded, e.g.
    ``"before that it passed 4 of the URDF's joint limits: velocity of elbow_joint,
    wrist_1_joint; effort of elbow_joint, wrist_1_joint; the first at t = 0.0035 s
    (summary.json: joint_limits)"``.

    Args:
        report: :func:`joint_limit_report`'s result.
        shown: Joints named per kind of limit (the rest are counted).

    Returns:
        The line, or None.
    """
    parts, n, first = [], 0, None
    for kind in ("position", "velocity", "effort"):
        joints = list(dict.fromkeys(e["joint"] for e in report.get(kind, [])))
        n += len(report.get(kind, []))
        for e in report.get(kind, []):
            first = e["first_time_s"] if first is None else min(first, e["first_time_s"])
        if joints:
            more = f" and {len(joints) - shown} more" if len(joints) > shown else ""
            parts.append(f"{kind} of {', '.join(joints[:shown])}{more}")
    if not parts:
        return None
    return (f"before that it passed {_plural(n, 'joint limit')} of the URDF: "
            f"{'; '.join(parts)}; the first at t = {first:.4g} s (summary.json: joint_limits)")


#: a final tracking error above this [m, rad] that is also worse than at the start is a drift
DRIFT_TRACKING = 0.1
#: a final force error above this [N] and above half the desired force is a drift
DRIFT_FORCE = 1.0


def drift_report(signals: Any) -> list[str]:
    """Messages for a run whose tracking or force error ended far outside the request.

    Tracking: the final |zeta - zeta_d| is above :data:`DRIFT_TRACKING` and above 1.5x its
    initial value (the controller lost the trajectory instead of converging). Force: the final
    |lambda_h - lambda_d| is above :data:`DRIFT_FORCE` N and above half of |lambda_d|.

    Returns:
        One message per drifted quantity (empty: the run ended where it was asked to).
    """
    import numpy as np

    from mobman_pin.results.metrics import metric_series

    t = np.asarray(signals["t"], float)
    if t.size < 2:
        return []
    out = []
    e = metric_series(signals, "tracking_error")
    if e[-1] > DRIFT_TRACKING and e[-1] > 1.5 * e[0]:
        z = np.abs(np.asarray(signals["zeta"])[-1] - np.asarray(signals["zeta_d"])[-1])
        out.append(f"the tracking error ended at {e[-1]:.4g} (started at {e[0]:.4g}; the worst "
                   f"coordinate is entry {int(np.argmax(z))} of zeta, off by {z.max():.4g}): the "
                   f"motion drifted away from the trajectory")
    ef = float(metric_series(signals, "force_error")[-1])  # NaN without a contact
    ld = float(np.abs(np.asarray(signals["lambda_d"], float)[-1]).max(initial=0.0))
    if ef > DRIFT_FORCE and ef > 0.5 * ld:
        out.append(f"the force error ended at {ef:.4g} N (desired {ld:.4g} N): the contact "
                   f"force drifted away from its set-point")
    return out


def _null_space_terms(model: Any, q: Any, v: Any) -> tuple[Any, Any]:
    """H (n, p) and J1 (k, p) of a constrained model at (q [m, rad], v [m/s, rad/s]).

    From the compiled engine's mirror of the model when the extension can build it (the
    engine a run uses anyway; the Python model's LAPACK calls would import scipy.linalg, ~0.2 s,
    on a path that does not need it), else from the Python model.
    """
    from mobman_pin.sim import _engine

    if _engine.load_core() is not None and _engine.unsupported_reason(model) is None:
        d = _engine.compiled_model(model).evaluate(q, v)
        return d["H"], d["J1"]
    t = model.evaluate(q, v)
    return t.H, t.J1


def check_force_feasible(model: Any, motors: Any, q: Any, v: Any, force: float,
                         key: str = "force.setpoint", source: str | None = None,
                         *, wide: float = 1e4) -> None:
    """Refuses a desired contact force the motors or the joints cannot hold.

    A static lower bound at the initial state (gravity and motion left out): the motor torques
    tau (m,) that hold ``force`` on the surface solve H^T B G_r K_N I = J1^T lambda (least
    squares, smallest currents). Each motor needs at least R_a |I| volts at rest, checked
    against its voltage limit ``v_max``; each joint's torque G_r K_N |I| is checked against the
    URDF's effort limit of its joint (limits of ``wide`` or more count as none). Without
    either limit the motors are ideal and any force passes.

    Args:
        model: the plant's :class:`~mobman_pin.model.projections.ConstrainedModel`.
        motors: its :class:`~mobman_pin.plant.motors.MotorParameters`.
        q: the initial configuration (n,) [m, rad].
        v: the initial velocity (n,) [m/s, rad/s].
        force: the largest desired contact force [N].
        key: the scenario key named in the error.
        source: the scenario file named in the error.
        wide: effort limits at or above this [N m, N] are no limit (as in
            :func:`joint_limit_report`).

    Raises:
        ScenarioError: the voltage needed passes the limit, or the torque needed passes a
            joint's effort limit; the message gives it and the largest force that holds.
    """
    import numpy as np

    if not force > 0 or model.k == 0:
        return
    robot = model.robot
    names = list(robot.joint_names)
    effort = np.asarray(robot.model.effortLimit, float)
    eff = np.array([effort[names.index(j)] if j in names else np.inf
                    for j in robot.actuated_joints])
    eff = np.where((eff > 0) & (eff < wide), eff, np.inf)
    if motors.v_max is None and not np.isfinite(eff).any():
        return
    H, J1 = _null_space_terms(model, np.asarray(q, float), np.asarray(v, float))
    gk = np.asarray(motors.G_r) * np.asarray(motors.K_N) * np.ones(len(eff))
    B = robot.B * gk[None, :]
    HtB = H.T @ B
    rhs = J1.T @ np.full(model.k, float(force) / max(1, model.k))
    I, *_ = np.linalg.lstsq(HtB, rhs, rcond=None)
    if motors.v_max is not None:
        volts = np.abs(np.asarray(motors.R_a) * I)
        ratio = volts / np.asarray(motors.v_max)
        worst = int(np.argmax(ratio))
        if ratio[worst] > 1.0:
            joint = robot.actuated_joints[worst]
            raise ScenarioError(key, f"the desired force {force:g} N is beyond the motors: "
                                     f"holding it needs at least {volts[worst]:.4g} V on the "
                                     f"motor of {joint!r} ({abs(I[worst]):.4g} A), above its "
                                     f"voltage limit v_max = "
                                     f"{np.asarray(motors.v_max)[worst]:g} V; the motors hold "
                                     f"at most about {force / ratio[worst]:.4g} N here", source)
    tau = np.abs(gk * I)
    ratio = tau / eff
    worst = int(np.argmax(ratio))
    if ratio[worst] > 1.0:
        joint = robot.actuated_joints[worst]
        raise ScenarioError(key, f"the desired force {force:g} N is beyond the joints: holding "
                                 f"it needs at least {tau[worst]:.4g} N m (N on a prismatic "
                                 f"joint) on {joint!r}, above its effort limit "
                                 f"{eff[worst]:g} in the URDF; the joints hold at most about "
                                 f"{force / ratio[worst]:.4g} N here (a larger effort limit in "
                                 f"the URDF allows more)", source)


def row_values(model: Any, n_motors: int) -> int:
    """Floats in one logged row of a run on ``model`` (for :func:`check_run_size`)."""
    n, k, l_, nz = model.n, model.k, model.l, len(model.motion)
    return 1 + 2 * n + 4 * n_motors + 2 * k + 3 * nz + 2 * k + l_ + 3 + 1 + (3 * nz + 2 * k
                                                                             + n_motors + 1)
