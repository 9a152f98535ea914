"""A robot's own collision rules: the disabled pairs of its SRDF.

An SRDF (the semantic description MoveIt and Pinocchio read beside a URDF) lists link pairs that
never collide or always touch (``<disable_collisions link1="a" link2="b" reason="Adjacent"/>``).
The start-pose search (:mod:`mobman_pin.robot.startpose`) leaves those pairs out of its
self-collision check, as ``pinocchio.removeCollisionPairs(model, geom_model, srdf)`` would; the
file is read here with the same safe XML parser as the URDFs (no entities, no network), so that
an SRDF whose links the composed robot renamed or locked away is not an error: such pairs are
simply not present.

:func:`find_srdf` finds the SRDF that example-robot-data ships beside a URDF
(``robots/<pkg>/urdf/<name>.urdf`` -> ``robots/<pkg>/srdf/<name>.srdf``, or the package's only
SRDF); a scenario names another with ``[robot] srdf = "file.srdf"``.
"""

from __future__ import annotations

import os
from pathlib import Path

from mobman_pin.exceptions import URDFError

__all__ = ["MAX_SRDF_BYTES", "disabled_pairs", "find_srdf"]

MAX_SRDF_BYTES = 16_000_000
"""Largest SRDF read [B] (16 MB; PR2's is 0.1 MB)."""


def find_srdf(urdf_path: str | os.PathLike[str] | None) -> Path | None:
    """The SRDF shipped beside a URDF, or None.

    Looks for ``<stem>.srdf`` in the URDF's folder, then in ``../srdf/``; else the only
    ``.srdf`` file in ``../srdf/`` whose stem starts the URDF's stem (``baxter.urdf`` ->
    ``baxter_manipulation.srdf``), else None.

    Args:
        urdf_path: The URDF file, or None.

    Returns:
        The SRDF path, or None.
    """
    if urdf_path is None:
        return None
    p = Path(urdf_path)
    stem = p.stem
    cands = [p.with_suffix(".srdf"), p.parent.parent / "srdf" / f"{stem}.srdf"]
    for c in cands:
        if c.is_file():
            return c
    folder = p.parent.parent / "srdf"
    if folder.is_dir():
        near = sorted(f for f in folder.glob("*.srdf")
                      if f.stem.startswith(stem) or stem.startswith(f.stem.split("_")[0]))
        if len(near) == 1:
            return near[0]
    return None


def disabled_pairs(path: str | os.PathLike[str]) -> set[frozenset[str]]:
    """The link pairs an SRDF disables (``<disable_collisions link1 link2>``).

    Args:
        path: The SRDF file.

    Returns:
        The pairs, each a frozenset of two link names.

    Raises:
        URDFError: The file is missing, too large, does not parse, declares entities, or its
            root is not ``<robot>``.
    """
    from mobman_pin.robot.checks import parse_robot_xml

    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise URDFError(src, f"no such SRDF file {src!r}")
    if p.stat().st_size > MAX_SRDF_BYTES:
        raise URDFError(src, f"the SRDF is {p.stat().st_size:,} bytes, above the limit of "
                             f"{MAX_SRDF_BYTES:,}")
    root = parse_robot_xml(p.read_bytes(), src, "the SRDF", "SRDF")
    out: set[frozenset[str]] = set()
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if a and b and a != b:
            out.add(frozenset((a, b)))
    return out
