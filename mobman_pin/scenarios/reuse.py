"""What a process keeps of the runs it built, for the next run of another sample.

A campaign worker runs one scenario after another that differ only in a few sampled values.
:class:`BuildCache` keeps what :func:`mobman_pin.scenarios.runner.build` made, each piece under
a key made of exactly the scenario inputs it depends on (:func:`fingerprint` of them), so a run
whose inputs match takes it instead of making it again:

* ``robot``: the composed robot, keyed by ``[robot]`` (the resolved URDF and SRDF paths with
  their sizes and modification times), ``[initial] allow_collisions`` and the load options:
  composed once per process;
* ``task``: the start pose, coordinates and held trajectory that
  :func:`~mobman_pin.scenarios.auto.resolve_task` finds, keyed by the robot and ``[initial]``,
  ``[contact]``, ``[coordinates]`` and ``[trajectory]`` (not ``[simulation] seed``: the
  search's restarts have a seed of their own, ``auto.START_POSE_SEED``);
* ``models``: the true and nominal constrained models, keyed by the robot, the plants' mass
  and inertia scales, the motors' armature, ``[contact]`` and the coordinates; a run gets a
  detached copy of each (:meth:`~mobman_pin.model.projections.ConstrainedModel.detached`: its
  own Pinocchio model and data), never the kept one, so what a run (or its controller, through
  ``set_body_inertia``) changes in its models reaches no other run;
* ``path``: where the robot is along the reference at the feasibility check's instants
  (:func:`~mobman_pin.scenarios.feasibility.task_path`), keyed by the models,
  ``[trajectory]``, the start configuration and the duration (not the force: a sample that
  changes only the force keeps it);
* ``needs``: the feasibility check's needs along the reference
  (:func:`~mobman_pin.scenarios.feasibility.task_needs`), keyed by the models, the true
  motors, the reference, the start configuration, the duration and the disturbance;
* ``evaluations``: the trajectory's values at the times the checks and the gains ask
  (t -> values, at most :data:`~mobman_pin.scenarios.runner.MEMO_TIMES`), keyed by
  ``[trajectory]``;
* ``gains``: the automatic gains (:func:`~mobman_pin.scenarios.auto.resolve_gains`), keyed by
  the whole scenario, the models, the start configuration and the drives' limits;
* ``table``: the reference tabulated at the control instants, keyed by ``[trajectory]``,
  ``[force]``, the motion coordinates and the grid;
* ``disturbance``: the disturbance tabulated at the step times (the compiled engine's tables),
  keyed by ``[disturbance]`` and its joints: made once for a sample's controllers.

A kept piece is only read (arrays handed out are read-only or copies), and every key holds
every input its piece is computed from, so a run built from kept pieces equals the same run
built afresh (tests/test_reuse.py compares their signals and summaries over campaigns whose
samples change masses, motors, the start pose, the force and gains). The warnings that making
a piece gives (a robot's URDF warnings, say) are given by the run that made it only.

The cache is bounded: at most ``max_entries`` pieces of each kind, the least recently used
dropped first. ``MOBMAN_NO_REUSE=1`` in a worker's environment, ``run_campaign(...,
reuse=False)`` or ``mobman campaign --no-reuse`` turn it off (every run built afresh).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections import Counter, OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

__all__ = ["MAX_ENTRIES", "BuildCache", "fingerprint", "reuse_enabled", "worker_cache"]

T = TypeVar("T")

MAX_ENTRIES = 8
"""Pieces of each kind a :class:`BuildCache` keeps (a composed humanoid is about 10 MB)."""


def _part(x: Any) -> Any:
    """What JSON does not write itself, as data that tells apart every value a key must."""
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        return {"__array__": str(a.dtype), "shape": list(a.shape),
                "sha": hashlib.sha256(a.tobytes()).hexdigest()}
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, (set, frozenset)):
        return {"__set__": sorted(json.dumps(v, sort_keys=True, default=_part) for v in x)}
    if isinstance(x, Path):
        return {"__path__": str(x)}
    if isinstance(x, bytes):
        return {"__bytes__": hashlib.sha256(x).hexdigest()}
    raise TypeError(f"fingerprint: cannot key a {type(x).__name__}")


def fingerprint(*parts: Any) -> str:
    """A key made of ``parts``: equal exactly when the parts are equal.

    Dicts with string keys, lists, tuples (as lists), sets, strings, numbers (floats by their
    shortest exact repr: -0.0, 0.0 and NaN apart), None, paths, bytes and numpy arrays (dtype,
    shape and bytes) are keyed.

    Raises:
        TypeError: a part of another type.
    """
    text = json.dumps(parts, sort_keys=True, separators=(",", ":"), default=_part)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def file_stamp(path: Any) -> Any:
    """A file's path, size and modification time [ns] (None for no file): a key's part."""
    if path is None:
        return None
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return str(p)
    return [str(p), st.st_size, st.st_mtime_ns]


class BuildCache:
    """Pieces of built runs by kind and key, at most ``max_entries`` of each kind (LRU).

    Args:
        max_entries: Pieces kept per kind (>= 1).

    Attributes:
        hits, misses: Per kind, how often :meth:`get` found a piece or made one.
    """

    def __init__(self, max_entries: int = MAX_ENTRIES) -> None:  # noqa: D107 - above
        if int(max_entries) < 1:
            raise ValueError(f"max_entries must be >= 1, got {max_entries}")
        self.max_entries = int(max_entries)
        self._kinds: dict[str, OrderedDict[str, Any]] = {}
        self.hits: Counter[str] = Counter()
        self.misses: Counter[str] = Counter()

    def get(self, kind: str, key: str, make: Callable[[], T]) -> T:
        """The piece of ``kind`` kept under ``key``, else ``make()`` (kept unless it raises)."""
        entries = self._kinds.setdefault(kind, OrderedDict())
        if key in entries:
            entries.move_to_end(key)
            self.hits[kind] += 1
            return entries[key]
        value = make()
        self.misses[kind] += 1
        entries[key] = value
        while len(entries) > self.max_entries:
            entries.popitem(last=False)
        return value

    def __len__(self) -> int:
        """Pieces kept, of every kind."""
        return sum(len(e) for e in self._kinds.values())

    def sizes(self) -> dict[str, int]:
        """Pieces kept per kind."""
        return {k: len(e) for k, e in self._kinds.items()}

    def clear(self) -> None:
        """Drops every piece (the counts stay)."""
        self._kinds.clear()


_WORKER: list[BuildCache] = []


def reuse_enabled() -> bool:
    """False when ``MOBMAN_NO_REUSE`` is set (to anything but "" or "0")."""
    return os.environ.get("MOBMAN_NO_REUSE", "") in ("", "0")


def worker_cache() -> BuildCache | None:
    """This process's cache (made at the first call), or None when reuse is off."""
    if not reuse_enabled():
        return None
    if not _WORKER:
        _WORKER.append(BuildCache())
    return _WORKER[0]
