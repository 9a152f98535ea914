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
unreadable entry is composed again, an unwritable folder only costs the time; beyond
:data:`MAX_ENTRIES` files the oldest are removed.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["MAX_ENTRIES", "cache_dir", "cached"]

MAX_ENTRIES = 512
"""Entries kept; writing one more removes the oldest (by modification time)."""

_FORMAT = "mobman-pin composed robot 1"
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


def cached(kind: str, parts: Sequence[str | bytes],
           build: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """``build()``'s result for these inputs: from the cache, or built and stored.

    Args:
        kind: What is composed ("robot", "scaled"), part of the key.
        parts: Everything else the result depends on (URDF texts, options as JSON text).
        build: Makes the result, a JSON-serializable dict; its exceptions propagate (nothing
            is stored).

    Returns:
        The result (a fresh dict, the caller may change it).
    """
    folder = cache_dir()
    if folder is None:
        return build()
    key = _key(kind, parts)
    path = folder / f"{key}.json"
    try:
        entry = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(entry, dict) and entry.get("key") == key:
            value = dict(entry["value"])
            try:
                os.utime(path)  # recently used: kept by _prune
            except OSError:
                pass
            return value
    except (OSError, ValueError, KeyError, TypeError):
        pass  # not there, or unreadable: compose it
    value = build()
    try:
        from mobman_pin.io import atomic_write_text

        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps({"key": key, "kind": kind, "value": value}))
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
