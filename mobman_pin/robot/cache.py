"""Composed robots cached by content, so that loading a robot needs yourdfpy only once.

Composing a URDF (:mod:`~mobman_pin.robot.urdf`) imports yourdfpy and trimesh, about 0.6 s,
more than the rest of a short ``mobman simulate``. :func:`cached` keeps each composition's
result (the URDF text and what the :class:`~mobman_pin.robot.Robot` reads from it) as a small
JSON file named by a SHA-256 of everything the result depends on: the input URDF texts, the
options, the source of the composing modules and the installed yourdfpy. Changing any of them
gives another name, so an entry is never stale; the XML checks of the inputs (and their
warnings) run on every load, before the cache is looked at.

The folder is ``$MOBMAN_CACHE_DIR`` if set, else ``mobman-pin/composed`` in the user's cache
folder (``$XDG_CACHE_HOME`` or ``~/.cache``; ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%``
on Windows). ``MOBMAN_NO_CACHE=1`` turns the cache off. Entries are written atomically; an
unwritable folder only costs the time; beyond :data:`MAX_ENTRIES` files the oldest are removed.

Each entry holds the SHA-256 of its value. An entry that is damaged (not JSON, truncated, nested
too deeply, larger than :data:`MAX_ENTRY_BYTES`, another key, a field missing or of the wrong
type, a value that does not match its SHA-256) is set aside, renamed ``<name>.damaged`` (not
deleted: it can be looked at), the robot is composed again, and one warning line says so (a
:class:`CacheEntryWarning`, which :func:`mobman_pin.exceptions.strict` leaves a warning: the
run's input is not at fault).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from mobman_pin.exceptions import CacheEntryWarning

__all__ = ["MAX_ENTRIES", "MAX_ENTRY_BYTES", "CacheEntryWarning", "cache_dir", "cached"]

MAX_ENTRIES = 512
"""Entries kept; writing one more removes the oldest (by modification time)."""

MAX_ENTRY_BYTES = 64 * 1024**2
"""Largest entry read [B] (a composed TIAGo is about 0.2 MB); a larger file is set aside."""

_FORMAT = "mobman-pin composed robot 2"  # 2: the entry holds its value's SHA-256

_COMPOSERS = ("urdf.py", "load.py", "robot.py", "cache.py")  # the code that makes the entries


def cache_dir() -> Path | None:
    """The cache folder, or None when ``MOBMAN_NO_CACHE`` is set (to anything but "" or "0")."""
    if os.environ.get("MOBMAN_NO_CACHE", "") not in ("", "0"):
        return None
    if os.environ.get("MOBMAN_CACHE_DIR"):
        return Path(os.environ["MOBMAN_CACHE_DIR"])
    if sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        root = Path(os.environ["LOCALAPPDATA"])
    elif sys.platform == "darwin":
        root = Path.home() / "Library" / "Caches"
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "mobman-pin" / "composed"


def _code_version() -> bytes:
    """The composing modules' source and the installed yourdfpy (its file's size and time)."""
    import importlib.util

    h = hashlib.sha256(_FORMAT.encode())
    here = Path(__file__).parent
    for name in _COMPOSERS:
        try:
            h.update((here / name).read_bytes())
        except OSError:  # no sources (a frozen install): the package version stands for them
            from mobman_pin import __version__

            h.update(str(__version__).encode())
    spec = importlib.util.find_spec("yourdfpy")
    for loc in (spec.submodule_search_locations or []) if spec is not None else []:
        try:
            st = (Path(loc) / "urdf.py").stat()
            h.update(f"{loc} {st.st_size} {st.st_mtime_ns}".encode())
        except OSError:
            pass
    return h.digest()


def _key(kind: str, parts: Sequence[str | bytes]) -> str:
    h = hashlib.sha256(_code_version())
    for p in (kind, *parts):
        b = p.encode() if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def _digest(value: Any) -> str:
    """The SHA-256 of a value's canonical JSON text."""
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()


def _damage(path: Path, key: str, kind: str,
            fields: Mapping[str, type | tuple[type, ...]]) -> tuple[dict[str, Any] | None, str]:
    """An entry's value, or None and why the entry is damaged ("" when it is missing).

    Raises:
        OSError: When the entry exists but cannot be read (it is left where it is).
    """
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return None, ""
    if size > MAX_ENTRY_BYTES:
        return None, f"{size:,} bytes, more than the {MAX_ENTRY_BYTES:,} an entry may have"
    text = path.read_bytes()
    try:
        entry = json.loads(text)
    except RecursionError:
        return None, "its JSON is nested too deeply"
    except ValueError as e:  # also UnicodeDecodeError
        return None, f"not JSON ({e}; cut short?)"
    if not isinstance(entry, dict):
        return None, f"a JSON {type(entry).__name__}, not an entry"
    for name, want in (("key", key), ("kind", kind), ("format", _FORMAT)):
        if entry.get(name) != want:
            return None, (f"its {name} is missing" if name not in entry
                          else f"its {name} is not this file's")
    value, digest = entry.get("value"), entry.get("sha256")
    if not isinstance(value, dict):
        return None, "its value is missing" if "value" not in entry else "its value is no object"
    if not isinstance(digest, str):
        return None, "its sha256 is missing"
    for name, types in fields.items():
        if name not in value:
            return None, f"the field {name!r} of its value is missing"
        if not isinstance(value[name], types):
            return None, f"the field {name!r} of its value has the wrong type"
    if _digest(value) != digest:
        return None, "its value does not match its SHA-256 (changed after it was written)"
    return value, ""


def _set_aside(path: Path, why: str) -> None:
    """Renames a damaged entry to ``<name>.damaged`` (``-2``, ``-3``... when taken) and warns."""
    aside = path.with_name(path.name + ".damaged")
    n = 1
    while aside.exists():
        n += 1
        aside = path.with_name(f"{path.name}.damaged-{n}")
    try:
        os.rename(path, aside)
        done = f"set aside as {aside.name}"
    except OSError as e:
        done = f"could not be set aside ({e.strerror})"
    with warnings.catch_warnings():  # one line, and a warning even under strict()
        warnings.simplefilter("always", CacheEntryWarning)
        warnings.warn(f"the composed-robot cache entry {path} is damaged ({why}): {done}; the "
                      f"robot is composed again", CacheEntryWarning, stacklevel=4)


def cached(kind: str, parts: Sequence[str | bytes], build: Callable[[], dict[str, Any]], *,
           fields: Mapping[str, type | tuple[type, ...]] | None = None) -> dict[str, Any]:
    """``build()``'s result for these inputs: from the cache, or built and stored.

    A damaged entry (see the module's docstring) is renamed ``<name>.damaged``, the result
    built again and stored, and a :class:`CacheEntryWarning` says so in one line.

    Args:
        kind: What is composed ("robot", "scaled"), part of the key.
        parts: Everything else the result depends on (URDF texts, options as JSON text).
        build: Makes the result, a JSON-serializable dict; its exceptions propagate (nothing
            is stored).
        fields: The keys the result must hold and their types (e.g. ``{"urdf": str}``); an
            entry without one is damaged.

    Returns:
        The result (a fresh dict, the caller may change it).
    """
    folder = cache_dir()
    if folder is None:
        return build()
    key = _key(kind, parts)
    path = folder / f"{key}.json"
    try:
        value, why = _damage(path, key, kind, fields or {})
    except OSError:  # there but unreadable (permissions): compose it, leave the file
        value, why = None, ""
    if value is not None:
        try:
            os.utime(path)  # recently used: kept by _prune
        except OSError:
            pass
        return value
    if why:
        _set_aside(path, why)
    value = build()
    try:
        from mobman_pin.io import atomic_write_text

        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps({"format": _FORMAT, "key": key, "kind": kind,
                                            "sha256": _digest(value), "value": value}))
        _prune(folder)
    except OSError:
        pass  # a read-only or full disk: the next load composes again
    return value


def _prune(folder: Path) -> None:
    """Removes the least recently used entries beyond :data:`MAX_ENTRIES`."""
    files = list(folder.glob("*.json"))
    if len(files) <= MAX_ENTRIES:
        return

    def mtime(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except OSError:
            return 0.0
    for p in sorted(files, key=mtime)[:len(files) - MAX_ENTRIES]:
        try:
            p.unlink()
        except OSError:
            pass
