"""Run folders: one folder per simulation run, written atomically and read back.

A run folder holds::

    trajectory.npz   every logged signal, plus "__manifest__" (the manifest as a JSON string)
    manifest.json    the same manifest: format, version, and per signal its shape, dtype, unit
    summary.json     the run summary (numbers, strings, lists; NaN and ±inf become null); its
                     "robot_record" is what rebuilds the run's robot exactly (:func:`robot_record`)
    scenario.toml    a copy of the scenario text, when there is one, with its relative paths
                     made absolute (:func:`scenario_copy`), so that it runs from the run folder

:func:`write_run` writes everything into a hidden temporary folder next to the target and moves
it into place only when every file is complete (:func:`mobman_pin.io.atomic_write_dir`), so a
failure never leaves a half-written run and never destroys the previous run in that folder.
"""

from __future__ import annotations

import json
import math
import os
import platform
import zipfile
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobman_pin.exceptions import ResultsError
from mobman_pin.io import atomic_write_dir
from mobman_pin.results.files import (
    FORMAT,
    FORMAT_VERSION,
    MANIFEST_FILE,
    MANIFEST_KEY,
    SCENARIO_FILE,
    SUMMARY_FILE,
    TRAJECTORY_FILE,
)

__all__ = ["FORMAT_VERSION", "MANIFEST_KEY", "ROBOT_RECORD_KEY", "ROBOT_RECORD_VERSION",
           "RunResult", "energy_markdown", "load", "load_run_robot", "package_versions",
           "read_summary", "read_trajectory", "robot_record", "scenario_copy", "to_jsonable",
           "write_run"]


_VERSIONED_PACKAGES = ("mobman-pin", "pin", "numpy", "scipy", "example-robot-data")


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages a run depends on, and of Python.

    Read once per process (the installed versions do not change under a running process;
    reading the distributions' metadata cost a campaign worker ~15 ms a run).

    Returns:
        Distribution name -> version string (:func:`importlib.metadata.version`), or None when
        it is not installed; plus "python". A new dict at each call.
    """
    if not _VERSIONS:
        _VERSIONS.append(_read_versions())
    return dict(_VERSIONS[0])


_VERSIONS: list[dict[str, str | None]] = []


def _read_versions() -> dict[str, str | None]:
    import importlib.metadata

    out: dict[str, str | None] = {}
    for name in _VERSIONED_PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    out["python"] = platform.python_version()
    return out


def to_jsonable(obj: Any, _where: str = "summary") -> Any:
    """Converts numpy scalars and arrays, tuples, paths and non-finite floats for JSON.

    Args:
        obj: Nested dicts / lists / tuples of numbers, strings, bools, None, numpy values.

    Returns:
        The same data with plain Python types; NaN and ±inf become None.

    Raises:
        ResultsError: For a value that has no JSON form (naming where it is).
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf":
            raise ResultsError(_where, f"cannot store an array of dtype {obj.dtype} as JSON")
        return to_jsonable(obj.tolist(), _where)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if isinstance(k, (np.integer, np.floating, np.bool_)):
                k = k.item()
            if not isinstance(k, (str, int, float, bool)):
                raise ResultsError(_where, f"dict key {k!r} is not a string")
            out[str(k)] = to_jsonable(v, f"{_where}.{k}")
        return out
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, f"{_where}[{i}]") for i, v in enumerate(obj)]
    raise ResultsError(_where, f"cannot store {type(obj).__name__} {obj!r:.60} as JSON")


def _json_text(obj: Any) -> str:
    return json.dumps(obj, indent=2, allow_nan=False, ensure_ascii=False) + "\n"


def _write_text(path: Path, text: str) -> None:
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def _write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    # uncompressed: full-precision signals shrink by ~16 % under zlib, which costs ~0.1 s on a
    # 20 s run (a sixth of `mobman simulate`'s whole process); np.load reads either
    with open(path, "wb") as f:
        np.savez(f, **arrays)  # type: ignore[arg-type]
        f.flush()
        os.fsync(f.fileno())


def _write_scenario(path: Path, text: str) -> None:
    _write_text(path, text)


def _check_signals(
    signals: Mapping[str, tuple[ArrayLike, str]],
) -> dict[str, tuple[np.ndarray, str]]:
    out: dict[str, tuple[np.ndarray, str]] = {}
    for name, item in signals.items():
        where = f"signals[{name!r}]"
        if not isinstance(name, str) or not name or name == MANIFEST_KEY or "/" in name:
            raise ResultsError(where, f"a signal name must be a non-empty string without '/', "
                                      f"other than {MANIFEST_KEY!r}")
        if not isinstance(item, tuple) or len(item) != 2 or not isinstance(item[1], str):
            raise ResultsError(where, "expected a pair (array, unit string), e.g. (q, 'rad')")
        arr = np.asarray(item[0])
        if arr.dtype.kind not in "biufc":
            raise ResultsError(where, f"expected a numeric array, got dtype {arr.dtype}")
        out[name] = (arr, item[1])
    return out


def _manifest(signals: Mapping[str, tuple[np.ndarray, str]]) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "signals": {
            name: {"shape": list(arr.shape), "dtype": arr.dtype.str, "unit": unit}
            for name, (arr, unit) in signals.items()
        },
    }


def write_run(
    out_dir: str | os.PathLike[str],
    signals: Mapping[str, tuple[ArrayLike, str]],
    summary: Mapping[str, Any],
    scenario_text: str | None = None,
    *,
    extra: Callable[[Path], None] | None = None,
) -> Path:
    """Writes a run folder atomically.

    Everything goes into a temporary folder next to ``out_dir``, which is renamed into place at
    the end. An existing ``out_dir`` is moved aside first and deleted only once the new folder is
    in place; if anything fails, the temporary folder is removed and the previous run is left as
    it was. Only a previous run (its manifest.json names the run format) or an empty folder is
    replaced: any other folder is refused before anything is written, and checked again just
    before the swap (:func:`mobman_pin.results.checks.check_replaceable`).

    Args:
        out_dir: The run folder to create or replace (new, empty, or a previous run).
        signals: Signal name → (array, unit), e.g. ``{"t": (t, "s"), "q": (q, "m|rad")}``.
        summary: The run summary (JSON-able, numpy values allowed).
        scenario_text: The scenario's TOML text, copied as scenario.toml; None for none. A
            text above the TOML size limit (:func:`mobman_pin.toml_io.max_toml_bytes`, which
            ``load_scenario`` could not read back) is not copied: the manifest records its
            size and SHA-256 under ``"scenario_omitted"`` and a warning says so.
        extra: Called with the temporary folder before it is moved into place, to add more
            files (figures, replay HTML) atomically with the rest.

    Returns:
        The run folder.

    Raises:
        ResultsError: If ``out_dir`` is a file or a folder that is not a run (saying what it
            holds), a signal or the summary cannot be stored, or the folder cannot be
            written; the previous run (if any) is kept.
    """
    from mobman_pin.results.checks import check_replaceable

    target = Path(out_dir).absolute()

    def replaceable(folder: Path) -> None:
        check_replaceable(folder, "run", option="the run folder")

    replaceable(target)
    checked = _check_signals(signals)
    manifest = _manifest(checked)
    omitted = None
    if scenario_text is not None:
        from mobman_pin.toml_io import max_toml_bytes

        size, limit = len(scenario_text.encode("utf-8")), max_toml_bytes()
        if size > limit:
            import hashlib

            omitted = {"bytes": size, "limit_bytes": limit,
                       "sha256": hashlib.sha256(scenario_text.encode("utf-8")).hexdigest()}
            manifest["scenario_omitted"] = omitted
            scenario_text = None
    summary_json = _json_text(to_jsonable(dict(summary)))
    manifest_json = _json_text(manifest)

    arrays = {name: arr for name, (arr, _) in checked.items()}
    arrays[MANIFEST_KEY] = np.array(manifest_json)

    def fill(tmp: Path) -> None:
        _write_npz(tmp / TRAJECTORY_FILE, arrays)
        _write_text(tmp / MANIFEST_FILE, manifest_json)
        _write_text(tmp / SUMMARY_FILE, summary_json)
        if scenario_text is not None:
            _write_scenario(tmp / SCENARIO_FILE, scenario_text)
        if extra is not None:
            extra(tmp)

    try:
        atomic_write_dir(target, fill, check=replaceable)
    except OSError as e:
        raise ResultsError(str(target), f"cannot write the run: {e}") from e
    if omitted is not None:  # after the write: under --strict the warning is an error
        from mobman_pin.exceptions import warn
        from mobman_pin.toml_io import MAX_TOML_BYTES_ENV

        warn(f"the scenario text ({omitted['bytes']:,} bytes) is above the limit of "
             f"{omitted['limit_bytes']:,} bytes of a TOML file: it is not copied into "
             f"{target / SCENARIO_FILE} (manifest.json: scenario_omitted has its SHA-256; "
             f"{MAX_TOML_BYTES_ENV} raises the limit)")
    return target


@dataclass(frozen=True)
class RunResult:
    """A run folder read back.

    Attributes:
        path: The run folder.
        signals: Signal name → array.
        units: Signal name → unit string.
        summary: The summary.
        manifest: The manifest.
        scenario_text: The scenario copy, or None.
    """

    path: Path
    signals: dict[str, np.ndarray]
    units: dict[str, str]
    summary: dict[str, Any]
    manifest: dict[str, Any] = field(repr=False)
    scenario_text: str | None = field(default=None, repr=False)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; the run has {', '.join(self.signals)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self.signals

    def __iter__(self) -> Iterator[str]:
        return iter(self.signals)

    def keys(self) -> list[str]:
        """Signal names, in the order written."""
        return list(self.signals)


MAX_JSON_BYTES = 256 * 1024**2
"""Largest summary.json or manifest entry read back [B] (a summary is a few kB to a few MB)."""


def _read_text(path: Path, limit: int, what: str, hint: str = "") -> str:
    """A text file of a run folder, refused above ``limit`` bytes before it is read."""
    try:
        size = path.stat().st_size
        if size > limit:
            raise ResultsError(str(path), f"{what} is {size:,} bytes, above the limit of "
                                          f"{limit:,} bytes{hint}")
        data = path.read_bytes()
    except OSError as e:
        raise ResultsError(str(path), f"cannot read {what}: {e.strerror or e}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ResultsError(str(path), f"cannot read {what}: byte {e.start} is not UTF-8 "
                                      f"text") from None


def _json_kind(obj: Any) -> str:
    names = {list: "a list", str: "a string", bool: "a boolean", int: "a number",
             float: "a number", type(None): "null"}
    return names.get(type(obj), type(obj).__name__)


def read_summary(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Reads a run folder's summary.json: a JSON object, or an error naming the file.

    Args:
        path: The run folder.

    Returns:
        The summary.

    Raises:
        ResultsError: The file is missing, above :data:`MAX_JSON_BYTES`, not JSON, nested too
            deeply to read, or not a JSON object.
    """
    summary_path = Path(path) / SUMMARY_FILE
    text = _read_text(summary_path, MAX_JSON_BYTES, "the summary")
    try:
        obj = json.loads(text)
    except RecursionError:
        raise ResultsError(str(summary_path), "cannot read the summary: nested too deeply"
                           ) from None
    except ValueError as e:
        raise ResultsError(str(summary_path), f"cannot read the summary: not JSON ({e})"
                           ) from None
    if not isinstance(obj, dict):
        raise ResultsError(str(summary_path), f"the summary must be a JSON object ({{...}}), "
                                              f"got {_json_kind(obj)}")
    return obj


def _npy_header(zf: zipfile.ZipFile, name: str) -> tuple[tuple[int, ...], np.dtype]:
    """The shape and dtype of one .npy member, from its header (no data is read)."""
    with zf.open(name) as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"npy format version {version} is not one numpy writes here")
    return tuple(int(s) for s in shape), np.dtype(dtype)


def _check_version(version: Any, key: str, what: str, newest: int, where: str) -> None:
    """Refuses a format version that is no integer >= 1 or newer than ``newest``."""
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ResultsError(where, f"{key} must be an integer >= 1, got {version!r:.40}")
    if version > newest:
        raise ResultsError(where, f"written by a newer mobman-pin ({what} {version}; this one "
                                  f"reads versions up to {newest}): upgrade mobman-pin to read it")


def _check_manifest(manifest: Any, where: str) -> dict[str, dict[str, Any]]:
    """The manifest's signal entries, after checking its format, version and entries."""
    if not isinstance(manifest, dict):
        raise ResultsError(where, f"the manifest must be a JSON object, got "
                                  f"{_json_kind(manifest)}")
    if manifest.get("format") != FORMAT:
        raise ResultsError(where, f"not a {FORMAT} file (format {manifest.get('format')!r})")
    _check_version(manifest.get("version"), "the manifest's version", "run format version",
                   FORMAT_VERSION, where)
    entries = manifest.get("signals")
    if not isinstance(entries, dict):
        raise ResultsError(where, f"the manifest's signals must be an object, got "
                                  f"{_json_kind(entries)}")
    for name, e in entries.items():
        ok = (isinstance(e, dict) and isinstance(e.get("shape"), list)
              and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                      for s in e["shape"])
              and isinstance(e.get("dtype"), str) and isinstance(e.get("unit"), str))
        if ok:
            try:
                np.dtype(e["dtype"])
            except (TypeError, ValueError):
                ok = False
        if not ok:
            raise ResultsError(where, f"the manifest's entry for {name!r} must be "
                                      f'{{"shape": [n, ...], "dtype": "<f8", "unit": "..."}}, '
                                      f"got {e!r:.80}")
    return entries


def read_trajectory(path: str | os.PathLike[str], *, require_manifest: bool = True
                    ) -> tuple[dict[str, np.ndarray], dict[str, Any] | None]:
    """Reads a run folder's trajectory.npz, checking it before its arrays are allocated.

    From each array's .npy header (before any data is read): the arrays against the manifest
    (names, shapes, dtypes), the manifest's format and version, numeric dtypes, one row per
    logged time (every array of one dimension or more has as many rows as ``t``) and the
    total size (at most :data:`mobman_pin.results.checks.MAX_LOG_BYTES`).

    Args:
        path: The run folder.
        require_manifest: Refuse a file without its manifest entry (False: such a file, as
            written by hand, passes the checks that need no manifest).

    Returns:
        (signal name -> array, the manifest or None).

    Raises:
        ResultsError: Naming trajectory.npz and what is wrong.
    """
    from mobman_pin.results.checks import MAX_LOG_BYTES

    folder = Path(path)
    npz_path = folder / TRAJECTORY_FILE
    where = str(npz_path)
    if not npz_path.is_file():
        raise ResultsError(str(folder), f"not a run folder: {TRAJECTORY_FILE} is missing")
    corrupt = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
    manifest = None
    try:
        with zipfile.ZipFile(npz_path) as zf:
            members = zf.namelist()
            odd = [m for m in members if not m.endswith(".npy")]
            if odd:
                raise ResultsError(where, f"holds {odd[0]!r}, not an array (.npy)")
            headers = {m[:-4]: _npy_header(zf, m) for m in members}
            if MANIFEST_KEY in headers:
                shape, dtype = headers.pop(MANIFEST_KEY)
                if shape != () or dtype.kind != "U" or dtype.itemsize > MAX_JSON_BYTES:
                    raise ResultsError(where, f"the {MANIFEST_KEY!r} entry is not a JSON text "
                                              f"(shape {shape}, dtype {dtype.str})")
                with zf.open(MANIFEST_KEY + ".npy") as f:
                    text = str(np.lib.format.read_array(f, allow_pickle=False))
                try:
                    manifest = json.loads(text)
                except (ValueError, RecursionError):
                    raise ResultsError(where, f"the {MANIFEST_KEY!r} entry is not JSON"
                                       ) from None
    except ResultsError:
        raise
    except corrupt as e:
        raise ResultsError(where, f"cannot read: the file is truncated or corrupt "
                                  f"({type(e).__name__}: {e})") from None
    if manifest is None and require_manifest:
        raise ResultsError(where, f"no {MANIFEST_KEY!r} entry")
    if manifest is not None:
        entries = _check_manifest(manifest, where)
        if set(entries) != set(headers):
            raise ResultsError(where, f"manifest lists {sorted(entries)} but the file holds "
                                      f"{sorted(headers)}")
        for name, entry in entries.items():
            shape, dtype = headers[name]
            if list(shape) != list(entry["shape"]):
                raise ResultsError(where, f"signal {name!r} has shape {shape}, manifest "
                                          f"{entry['shape']}")
            if dtype != np.dtype(entry["dtype"]):
                raise ResultsError(where, f"signal {name!r} has dtype {dtype.str}, manifest "
                                          f"{entry['dtype']}")
        order = list(entries)
    else:
        order = list(headers)
    for name, (_, dtype) in headers.items():
        if dtype.kind not in "biufc":
            raise ResultsError(where, f"signal {name!r} has dtype {dtype.str}: not numbers")
    if "t" in headers:
        t_shape = headers["t"][0]
        if len(t_shape) != 1:
            raise ResultsError(where, f"signal 't' has shape {t_shape}: the times are one "
                                      f"column")
        rows = [(n, s[0]) for n, (s, _) in headers.items() if s and s[0] != t_shape[0]]
        if rows:
            name, k = rows[0]
            raise ResultsError(where, f"signal {name!r} has {k} rows but 't' has "
                                      f"{t_shape[0]}: a run's arrays have one row per logged "
                                      f"time")
    nbytes = sum(math.prod(s) * d.itemsize for s, d in headers.values())
    if nbytes > MAX_LOG_BYTES:
        raise ResultsError(where, f"the arrays take {nbytes / 1e9:.3g} GB, above the limit of "
                                  f"{MAX_LOG_BYTES / 1e9:.3g} GB of a run's logs")
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in order}
    except corrupt as e:
        raise ResultsError(where, f"cannot read: the file is truncated or corrupt "
                                  f"({type(e).__name__}: {e})") from None
    return arrays, manifest


def load(path: str | os.PathLike[str]) -> RunResult:
    """Reads a run folder written by :func:`write_run`, checking every file as it goes.

    Args:
        path: The run folder.

    Returns:
        The run.

    Raises:
        ResultsError: Naming the file: a file missing, truncated or corrupt; the npz against
            its manifest (names, shapes, dtypes), a manifest of a newer format version, arrays
            of different lengths (:func:`read_trajectory`); a summary.json that is not a JSON
            object (:func:`read_summary`); a scenario.toml above the TOML size limit.
    """
    folder = Path(path)
    arrays, manifest = read_trajectory(folder)
    manifest = manifest if manifest is not None else {}  # (required by read_trajectory)
    entries: dict[str, Any] = manifest.get("signals", {})
    summary = read_summary(folder)
    scenario_path = folder / SCENARIO_FILE
    scenario_text = None
    if scenario_path.is_file():
        from mobman_pin.toml_io import MAX_TOML_BYTES_ENV, max_toml_bytes

        scenario_text = _read_text(scenario_path, max_toml_bytes(), "the scenario copy",
                                   f" for a TOML file ({MAX_TOML_BYTES_ENV} raises it)")
    return RunResult(
        path=folder,
        signals=arrays,
        units={name: str(entry["unit"]) for name, entry in entries.items()},
        summary=summary,
        manifest=manifest,
        scenario_text=scenario_text,
    )


#: The summary.json entry that records the run's robot (:func:`robot_record`).
ROBOT_RECORD_KEY = "robot_record"
#: The version of that record this package writes and reads.
ROBOT_RECORD_VERSION = 1


def _file_sha256(path: str | None) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(Path(str(path)).read_bytes()).hexdigest()
    except (OSError, TypeError, ValueError):
        return None


#: A robot spec that names a file (the others are robot names or ``example-robot-data:`` paths).
_ROBOT_FILE_SUFFIXES = (".urdf", ".xml")
_ERD_PREFIX = "example-robot-data:"


def _relative_file(value: object) -> bool:
    return isinstance(value, str) and bool(value) and not Path(value).expanduser().is_absolute()


def scenario_copy(text: str, scenario_path: str | os.PathLike[str] | None) -> str:
    """The text of a run folder's scenario.toml: the scenario with its relative paths absolute.

    A scenario's relative paths (``[robot] spec`` when it names a URDF or MJCF file, ``[robot]
    srdf``, a ``[controller] name = "file.py:Class"``) are relative to the scenario file's
    folder, which the copy in the run folder is not in. They are written absolute, so that
    ``mobman describe RUN/scenario.toml`` and ``mobman simulate RUN/scenario.toml`` read the
    same files as the run; a controller file gets ``allow_outside = true`` with it (the file is
    outside the run folder; the run itself checked it against the scenario's folder). Only
    those values change: the rest of the text (comments, layout) is kept as written. When the
    values cannot be replaced in place (the same string elsewhere in the file, an escape), the
    copy is the scenario's table written anew with tomli-w, after a comment that says so.

    Args:
        text: The scenario's TOML text (valid: the run parsed it).
        scenario_path: The scenario file (its folder is what relative paths are relative to);
            None for a text without a file (relative to the working directory, as it was read).

    Returns:
        The text to copy (``text`` itself when it has no relative path).
    """
    import copy
    import tomllib

    base = Path(scenario_path).absolute().parent if scenario_path is not None else Path.cwd()

    def absolute(value: str) -> str:
        return str((base / Path(value).expanduser()).resolve())

    doc = tomllib.loads(text)
    want = copy.deepcopy(doc)
    changes: list[tuple[str, str]] = []  # (as written, absolute)
    robot = want.get("robot")
    if isinstance(robot, dict):
        spec = robot.get("spec")
        if (_relative_file(spec) and str(spec).lower().endswith(_ROBOT_FILE_SUFFIXES)
                and not str(spec).startswith(_ERD_PREFIX)):
            robot["spec"] = absolute(str(spec))
            changes.append((str(spec), robot["spec"]))
        if _relative_file(robot.get("srdf")):
            robot["srdf"] = absolute(str(robot["srdf"]))
            changes.append((str(doc["robot"]["srdf"]), robot["srdf"]))
    controller = want.get("controller")
    add_outside = False
    if isinstance(controller, dict) and isinstance(controller.get("name"), str):
        where, colon, attr = controller["name"].rpartition(":")
        if colon and where.endswith(".py") and _relative_file(where):
            controller["name"] = f"{absolute(where)}:{attr}"
            changes.append((doc["controller"]["name"], controller["name"]))
            add_outside = controller.get("allow_outside") is not True
            controller["allow_outside"] = True
    if not changes:
        return text
    out = text
    for old, new in changes:
        for quote in ('"', "'"):
            out = out.replace(f"{quote}{old}{quote}", json.dumps(new))
    if add_outside:  # after the name's value: a key of the same table
        name = json.dumps(want["controller"]["name"])
        i = out.find(name)
        if i >= 0:
            j = i + len(name)
            line_end = out.find("\n", j)
            rest = out[j:line_end if line_end >= 0 else len(out)]
            if rest.strip().startswith(("}", ",")):  # an inline table
                out = out[:j] + ", allow_outside = true" + out[j:]
            elif line_end >= 0:
                out = out[:line_end] + "\nallow_outside = true" + out[line_end:]
            else:
                out += "\nallow_outside = true\n"
    try:
        if tomllib.loads(out) == want:
            return out
    except tomllib.TOMLDecodeError:
        pass
    import tomli_w

    where = f" {scenario_path}" if scenario_path is not None else ""
    return (f"# the scenario{where} with its relative paths made absolute (mobman wrote this "
            f"copy anew:\n# its comments are in the original file)\n" + tomli_w.dumps(want))


def robot_record(robot: Any) -> dict[str, Any] | None:
    """What rebuilds a run's robot exactly, as summary.json records it (``robot_record``).

    Args:
        robot: The run's :class:`~mobman_pin.robot.Robot`, as loaded (its ``recipe``).

    Returns:
        ``{"version", "recipe"`` (:meth:`~mobman_pin.robot.load.RobotRecipe.to_dict`: the
        robot name or the URDF's absolute path, the locks, prefixes, wheel joints and radius,
        the SRDF), ``"name", "nq", "nv", "joint_names"`` (what the rebuilt robot must have),
        ``"source"`` (the URDF file read) and ``"source_sha256"`` (its SHA-256, to say when it
        changed)``}``; None for a robot without a recipe (built from URDF text by hand).
    """
    recipe = getattr(robot, "recipe", None)
    if recipe is None:
        return None
    source = Path(str(robot.source))
    source = source.resolve() if source.is_file() else source
    return {"version": ROBOT_RECORD_VERSION, "recipe": recipe.to_dict(), "name": robot.name,
            "nq": int(robot.nq), "nv": int(robot.nv), "joint_names": list(robot.joint_names),
            "source": str(source), "source_sha256": _file_sha256(str(source))}


def _q_columns(folder: Path) -> int | None:
    """The number of columns of the run's logged q (from its .npy header), or None.

    None when trajectory.npz is missing or cannot be read (reading the run says why).
    """
    try:
        with zipfile.ZipFile(folder / TRAJECTORY_FILE) as zf:
            if "q.npy" not in zf.namelist():
                return None
            shape, _ = _npy_header(zf, "q.npy")
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error):
        return None
    return shape[1] if len(shape) == 2 else None


def load_run_robot(path: str | os.PathLike[str], summary: Mapping[str, Any] | None = None
                   ) -> Any:
    """The robot of a run folder, rebuilt exactly from what the run recorded.

    From summary.json's ``robot_record`` (:func:`robot_record`); a run written before there was
    one, from its summary's ``scenario.robot`` (the URDF path resolved when it ran), else its
    ``robot`` name. The rebuilt robot must have the recorded nq, nv and joint names, and as
    many coordinates as the logged q has columns.

    Args:
        path: The run folder.
        summary: Its summary, when already read (default: read here).

    Returns:
        The :class:`~mobman_pin.robot.Robot`.

    Raises:
        ResultsError: naming summary.json: the record is malformed, the robot cannot be
            rebuilt (its URDF is gone, a locked joint is not in it any more), or the rebuilt
            robot is not the run's (the URDF file changed since the run: the message says which
            joints differ and whether the file's content changed).
    """
    from mobman_pin.exceptions import MobmanError
    from mobman_pin.robot.load import RobotRecipe, canonical_name

    folder = Path(path)
    where = str(folder / SUMMARY_FILE)
    summary = read_summary(folder) if summary is None else summary
    rec = summary.get(ROBOT_RECORD_KEY)
    if rec is not None:
        if not isinstance(rec, Mapping):
            raise ResultsError(where, f"{ROBOT_RECORD_KEY} must be an object, got "
                                      f"{_json_kind(rec)}")
        _check_version(rec.get("version"), f"{ROBOT_RECORD_KEY}.version",
                       f"{ROBOT_RECORD_KEY} version", ROBOT_RECORD_VERSION, where)
        try:
            recipe = RobotRecipe.from_dict(rec.get("recipe"), f"{ROBOT_RECORD_KEY}.recipe")
        except ValueError as e:
            raise ResultsError(where, str(e)) from None
    else:  # a run written before the record
        sc = summary.get("scenario")
        rs = sc.get("robot") if isinstance(sc, Mapping) else None
        if isinstance(rs, Mapping) and isinstance(rs.get("spec"), str) and rs["spec"]:
            spec = str(rs.get("urdf_path") or rs["spec"])
            spec = canonical_name(spec) or spec
            if canonical_name(spec) is None and not Path(spec).is_absolute():
                raise ResultsError(where, f"the run names its robot by the relative path "
                                          f"{spec!r} (written before run folders recorded the "
                                          f"absolute one): run its scenario again")
            recipe = RobotRecipe(
                spec=spec, locked=dict(rs.get("locked_joints") or {}),
                locked_prefixes=tuple(rs.get("locked_prefixes") or ()),
                wheel_joints=tuple(rs.get("wheel_joints") or ()),
                wheel_radius=rs.get("wheel_radius"), srdf=rs.get("srdf"))
        elif isinstance(summary.get("robot"), str) and canonical_name(summary["robot"]):
            recipe = RobotRecipe(spec=str(canonical_name(summary["robot"])))
        else:
            raise ResultsError(where, f"no {ROBOT_RECORD_KEY} (nor scenario.robot, nor a robot "
                                      f"name: robot is {summary.get('robot')!r:.60}); cannot "
                                      f"tell which robot the run used")
        rec = {}
    recipe = _own_copy(recipe, folder)
    try:
        robot = recipe.load()
    except MobmanError as e:
        raise ResultsError(where, f"cannot rebuild the run's robot ({recipe.describe()}): "
                                  f"{e}") from None
    _check_rebuilt(robot, rec, _q_columns(folder), where)
    return robot


def _own_copy(recipe: Any, folder: Path) -> Any:
    """The recipe with the run folder's own copy of its robot file, when the recorded one is gone.

    A campaign's kept run was made from the files its worker wrote in a scratch folder (gone
    after the campaign); the run folder holds them under the names its scenario.toml gives
    (``given``). The checks of the rebuilt robot apply as for the recorded file.
    """
    import dataclasses

    from mobman_pin.robot.load import canonical_name

    spec = Path(recipe.spec)
    if canonical_name(recipe.spec) is not None or spec.is_file():
        return recipe
    names = [recipe.given] if recipe.given and not Path(recipe.given).is_absolute() else []
    for name in (*names, spec.name):
        local = folder / name
        if local.is_file() and folder.resolve() in local.resolve().parents:
            return dataclasses.replace(recipe, spec=str(local.resolve()))
    return recipe


def _check_rebuilt(robot: Any, rec: Mapping[str, Any], q_columns: int | None,
                   where: str) -> None:
    """The rebuilt robot against the record (nq, nv, joint names) and the logged q's columns."""
    wrong: list[str] = []
    names = rec.get("joint_names")
    if isinstance(names, list) and names != list(robot.joint_names):
        gone = [n for n in names if n not in robot.joint_names]
        new = [n for n in robot.joint_names if n not in names]
        what = "; ".join(x for x in (
            f"the run's joints {gone[:8]} are gone" if gone else "",
            f"{new[:8]} are new" if new else "",
            "the same joints in another order" if not gone and not new else "") if x)
        wrong.append(f"its joints differ from the run's ({what})")
    for key in ("nq", "nv"):
        if isinstance(rec.get(key), int) and rec[key] != getattr(robot, key):
            wrong.append(f"{key} = {getattr(robot, key)}, the run's {rec[key]}")
    if q_columns is not None and q_columns != robot.nq:
        wrong.append(f"nq = {robot.nq}, but the run logged q with {q_columns} columns")
    if not wrong:
        return
    sha = rec.get("source_sha256")
    now = _file_sha256(str(Path(str(robot.source)).resolve()))
    changed = (f"; the URDF file {robot.source} changed since the run (its SHA-256 differs)"
               if sha and now and sha != now else "")
    recipe = getattr(robot, "recipe", None)
    raise ResultsError(where, f"the robot rebuilt from the run's record "
                              f"({recipe.describe() if recipe else robot.name}) is not the "
                              f"run's robot: {'; '.join(dict.fromkeys(wrong))}{changed}. "
                              f"Restore the robot files the run used, or run its scenario "
                              f"again")


def _joules(x: Any) -> str:
    return "n/a" if x is None else f"{float(x):.4g}"


def energy_markdown(summaries: Mapping[str, Mapping[str, Any]]) -> str:
    """The energy-ledger section of a summary.md: one table per run.

    Args:
        summaries: Run label -> its summary (``summary["info"]["energy"]``, as the loops put it
            in ``info["energy"]``: :func:`mobman_pin.sim.signals.energy_dict`).

    Returns:
        The markdown section (empty when no run has a ledger): per motor the input, resistive
        loss, magnetic energy change, back-EMF work and residual [J] with the residual over the
        largest term; the mechanics' line (motor, disturbance and friction work, impact loss,
        kinetic and potential change, residual [J]).
    """
    runs = {name: s.get("info", {}).get("energy") for name, s in summaries.items()}
    runs = {name: e for name, e in runs.items() if isinstance(e, Mapping) and e.get("motors")}
    if not runs:
        return ""
    out = ["## Energy ledger", "",
           "Per motor, accumulated by the loop over every electrical substep (exact integrals "
           "for each substep's held voltage and back-EMF): input ∫ v I dt = resistive "
           "∫ R_a I² dt + magnetic ½ L_a ΔI² + back-EMF ∫ K_e ω I dt + residual [J]; the "
           "relative residual is over the largest term. The mechanics' ledger: the work the loop "
           "accumulates over every step (the motors' mean torque and the disturbance times "
           "each step's displacement, the friction power times the step) = impact loss + "
           "kinetic change + potential change (between the first and the last rows) + "
           "residual [J].", ""]
    for name, e in runs.items():
        out += [f"### {name}", "",
                "| motor | input | resistive | magnetic | back-EMF | residual | residual / largest |",
                "|---|---|---|---|---|---|---|"]
        for motor, d in e["motors"].items():
            out.append(f"| {motor} | {_joules(d.get('input_J'))} | {_joules(d.get('resistive_J'))} "
                       f"| {_joules(d.get('magnetic_J'))} | {_joules(d.get('back_emf_J'))} "
                       f"| {_joules(d.get('residual_J'))} | {_joules(d.get('residual_rel'))} |")
        mech = e.get("mechanics")
        if isinstance(mech, Mapping) and "motor_work_J" in mech:
            out += ["", "Mechanics:", "",
                    "| motor work | disturbance work | friction work | impact loss | kinetic "
                    "change | potential change | residual | residual / largest |",
                    "|---|---|---|---|---|---|---|---|",
                    "| " + " | ".join(_joules(mech.get(k)) for k in (
                        "motor_work_J", "disturbance_work_J", "friction_work_J", "impact_loss_J",
                        "kinetic_change_J", "potential_change_J", "residual_J",
                        "residual_rel")) + " |"]
        out.append("")
    return "\n".join(out)
