"""Run folders: one folder per simulation run, written atomically and read back.

A run folder holds::

    trajectory.npz   every logged signal, plus "__manifest__" (the manifest as a JSON string)
    manifest.json    the same manifest: format, version, and per signal its shape, dtype, unit
    summary.json     the run summary (numbers, strings, lists; NaN and ±inf become null)
    scenario.toml    a copy of the scenario text, when there is one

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

__all__ = [
    "MANIFEST_KEY",
    "RunResult",
    "load",
    "package_versions",
    "to_jsonable",
    "write_run",
]

#: Name of the manifest entry inside trajectory.npz.
MANIFEST_KEY = "__manifest__"
FORMAT = "mobman-pin-run"
FORMAT_VERSION = 1

TRAJECTORY_FILE = "trajectory.npz"
MANIFEST_FILE = "manifest.json"
SUMMARY_FILE = "summary.json"
SCENARIO_FILE = "scenario.toml"

_VERSIONED_PACKAGES = ("mobman-pin", "pin", "numpy", "scipy", "example-robot-data")


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages a run depends on, and of Python.

    Returns:
        Distribution name -> version string (:func:`importlib.metadata.version`), or None when
        it is not installed; plus "python".
    """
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
    it was.

    Args:
        out_dir: The run folder to create or replace.
        signals: Signal name → (array, unit), e.g. ``{"t": (t, "s"), "q": (q, "m|rad")}``.
        summary: The run summary (JSON-able, numpy values allowed).
        scenario_text: The scenario's TOML text, copied as scenario.toml; None for none.
        extra: Called with the temporary folder before it is moved into place, to add more
            files (figures, replay HTML) atomically with the rest.

    Returns:
        The run folder.

    Raises:
        ResultsError: If a signal or the summary cannot be stored, or the folder cannot be
            written; the previous run (if any) is kept.
    """
    target = Path(out_dir).absolute()
    if target.exists() and not target.is_dir():
        raise ResultsError(str(target), "exists and is not a folder")
    checked = _check_signals(signals)
    manifest = _manifest(checked)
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
        atomic_write_dir(target, fill)
    except OSError as e:
        raise ResultsError(str(target), f"cannot write the run: {e}") from e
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


def load(path: str | os.PathLike[str]) -> RunResult:
    """Reads a run folder written by :func:`write_run`.

    Args:
        path: The run folder.

    Returns:
        The run.

    Raises:
        ResultsError: If a file is missing or the npz does not match its manifest.
    """
    folder = Path(path)
    npz_path = folder / TRAJECTORY_FILE
    if not npz_path.is_file():
        raise ResultsError(str(folder), f"not a run folder: {TRAJECTORY_FILE} is missing")
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            if MANIFEST_KEY not in data.files:
                raise ResultsError(str(npz_path), f"no {MANIFEST_KEY!r} entry")
            manifest = json.loads(str(data[MANIFEST_KEY]))
            arrays = {k: data[k] for k in data.files if k != MANIFEST_KEY}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
        raise ResultsError(str(npz_path), f"cannot read: the file is truncated or corrupt "
                                          f"({type(e).__name__}: {e})") from None
    if manifest.get("format") != FORMAT:
        found = manifest.get("format")
        raise ResultsError(str(npz_path), f"not a {FORMAT} file (format {found!r})")
    entries: dict[str, Any] = manifest.get("signals", {})
    if set(entries) != set(arrays):
        raise ResultsError(
            str(npz_path),
            f"manifest lists {sorted(entries)} but the file holds {sorted(arrays)}",
        )
    for name, entry in entries.items():
        if list(arrays[name].shape) != list(entry["shape"]):
            raise ResultsError(str(npz_path), f"signal {name!r} has shape "
                                              f"{arrays[name].shape}, manifest {entry['shape']}")
    signals = {name: arrays[name] for name in entries}
    summary_path = folder / SUMMARY_FILE
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ResultsError(str(summary_path), f"cannot read the summary: {e}") from e
    scenario_path = folder / SCENARIO_FILE
    scenario_text = scenario_path.read_text(encoding="utf-8") if scenario_path.is_file() else None
    return RunResult(
        path=folder,
        signals=signals,
        units={name: str(entry["unit"]) for name, entry in entries.items()},
        summary=summary,
        manifest=manifest,
        scenario_text=scenario_text,
    )
