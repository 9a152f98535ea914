""":func:`load_robot`: from a robot name or a URDF path to a :class:`~mobman_pin.robot.Robot`.

:class:`RobotRecipe` is what rebuilds a robot exactly (the arguments of :func:`load_robot`, its
path absolute): every command builds its robot from one (:meth:`RobotRecipe.from_robot_spec`
for a scenario's ``[robot]`` table, a run folder's record for a replay), and every robot that
:func:`load_robot` returns carries its own (:attr:`Robot.recipe`).

It looks the name up in :mod:`~mobman_pin.robot.registry`, checks the URDF
(:func:`~mobman_pin.robot.urdf.parse_urdf` and :mod:`~mobman_pin.robot.checks`, on every load),
and composes it on yourdfpy's data model with :mod:`~mobman_pin.robot.urdf`: a whole mobile
robot gets the planar root; an arm is mounted on a base first. The composition is cached by
content (:mod:`~mobman_pin.robot.cache`), so yourdfpy is imported only when a robot is composed
for the first time.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mobman_pin.exceptions import PrefixNotFoundError, UnknownRobotError, URDFError
from mobman_pin.robot import urdf
from mobman_pin.robot.cache import cached
from mobman_pin.robot.registry import (
    ARMS,
    DEFAULT_EE_FRAMES,
    ERD_PREFIX,
    SHIPPED,
    TIAGO,
    example_robot_data_dir,
    resolve_erd,
    robot_names,
    shipped_urdf_dir,
)
from mobman_pin.robot.robot import Robot

__all__ = ["RobotRecipe", "canonical_name", "load_robot"]


@dataclass(frozen=True)
class RobotRecipe:
    """What rebuilds a robot exactly: the arguments of :func:`load_robot`, every path absolute.

    Build one from a scenario's ``[robot]`` table with :meth:`from_robot_spec`, read one back
    with :meth:`from_dict` (a run folder's record), and build its robot with :meth:`load`.

    Attributes:
        spec: A robot name (:func:`~mobman_pin.robot.robot_names`) or the absolute path of a
            URDF (or XML) file.
        locked: Joints locked at a value [rad or m], on top of a named robot's defaults.
        locked_prefixes: Every moving joint whose name starts with one of these is locked.
        wheel_joints: (left, right) wheel joint names, or () to find them by name.
        wheel_radius: Wheel radius [m] overriding the URDF's, or None.
        arm_on_base: Mount the URDF on the base (True), use it whole (False), or decide (None).
        ee_frame: The default end-effector frame, or None for the robot's own.
        base: The absolute path of the base URDF an arm is mounted on, or None for the shipped
            one.
        mount_link: The base link an arm is attached to.
        srdf: The absolute path of the SRDF whose disabled pairs the start-pose check leaves
            out, or None (the one beside the URDF); recorded, not read by :meth:`load`.
        given: The spec as the user wrote it (a scenario's ``[robot] spec``), for messages and
            to find an ``example-robot-data:`` file again on another machine; "" when
            ``spec`` is what was written.
    """

    spec: str
    locked: Mapping[str, float] = field(default_factory=dict)
    locked_prefixes: tuple[str, ...] = ()
    wheel_joints: tuple[str, ...] = ()
    wheel_radius: float | None = None
    arm_on_base: bool | None = None
    ee_frame: str | None = None
    base: str | None = None
    mount_link: str = "arm_mount"
    srdf: str | None = None
    given: str = ""

    @classmethod
    def from_robot_spec(cls, rs: Any, base_dir: str | os.PathLike[str] | None = None
                        ) -> RobotRecipe:
        """The recipe of a scenario's ``[robot]`` table (a :class:`~mobman_pin.scenarios.RobotSpec`).

        The URDF is the spec's resolved ``urdf_path`` when it has one; a spec that is not a
        robot name is a file path relative to ``base_dir`` (the scenario file's folder), never
        to the working directory.

        Args:
            rs: The parsed table: ``spec``, ``urdf_path`` (absolute, or None for a name),
                ``locked_joints``, ``locked_prefixes``, ``wheel_joints``, ``wheel_radius``,
                ``srdf``.
            base_dir: The scenario file's folder (None: the working directory, for a scenario
                that has no file).

        Raises:
            UnknownRobotError: A spec that is neither a robot name nor an existing file and
                does not look like a path (a misspelt name: the message has the near names).
        """
        given = str(rs.spec)
        urdf_path = getattr(rs, "urdf_path", None)
        if urdf_path is not None:
            spec = str(Path(urdf_path).resolve())
        else:
            spec = canonical_name(given) or ""
            if not spec:
                erd = resolve_erd(given)
                path = erd if erd is not None else Path(given).expanduser()
                if not path.is_absolute():
                    path = Path(base_dir if base_dir is not None else Path.cwd()) / path
                if not path.is_file() and not _looks_like_path(given):
                    raise UnknownRobotError(given, robot_names())
                spec = str(path.resolve())
        srdf = getattr(rs, "srdf", None)
        return cls(spec=spec, locked=dict(rs.locked_joints),
                   locked_prefixes=tuple(str(p) for p in getattr(rs, "locked_prefixes", ())),
                   wheel_joints=tuple(rs.wheel_joints), wheel_radius=rs.wheel_radius,
                   srdf=str(Path(srdf).resolve()) if srdf is not None else None,
                   given=given if given != spec else "")

    def load(self, *, strict: bool = False) -> Robot:
        """The robot: :func:`load_robot` with this recipe's arguments.

        Args:
            strict: Make the URDF's warnings errors (as :func:`load_robot`).

        Returns:
            The robot; its :attr:`~mobman_pin.robot.Robot.recipe` is this recipe (with the
            file's absolute path).

        Raises:
            As :func:`load_robot` (a locked or wheel joint or a prefix the URDF does not have:
            :class:`~mobman_pin.exceptions.JointNotFoundError`,
            :class:`~mobman_pin.exceptions.PrefixNotFoundError`).
        """
        spec = self.spec
        if (self.given.startswith(ERD_PREFIX) and not Path(spec).is_file()):
            spec = self.given  # a record from another machine: its example-robot-data here
        robot = load_robot(spec, arm_on_base=self.arm_on_base, locked=dict(self.locked) or None,
                           wheel_joints=tuple(self.wheel_joints) or None,
                           wheel_radius=self.wheel_radius, ee_frame=self.ee_frame,
                           base=self.base, mount_link=self.mount_link, strict=strict,
                           locked_prefixes=self.locked_prefixes)
        made = robot.recipe  # load_robot's: the name, or the file's absolute path
        if made is not None:
            robot.recipe = dataclasses.replace(
                made, srdf=self.srdf, given=self.given or (self.spec if self.spec != made.spec
                                                           else ""))
        return robot

    def to_dict(self) -> dict[str, Any]:
        """The recipe as JSON-ready data (:meth:`from_dict` reads it back)."""
        d = dataclasses.asdict(self)
        d["locked"] = {str(k): float(v) for k, v in self.locked.items()}
        d["locked_prefixes"] = list(self.locked_prefixes)
        d["wheel_joints"] = list(self.wheel_joints)
        return d

    @classmethod
    def from_dict(cls, data: Any, where: str = "robot recipe") -> RobotRecipe:
        """A recipe from :meth:`to_dict`'s data.

        Args:
            data: The dict.
            where: What names it in errors (a file and key).

        Raises:
            ValueError: ``data`` is not such a dict (the message names ``where`` and the
                entry).
        """
        if not isinstance(data, Mapping) or not isinstance(data.get("spec"), str):
            raise ValueError(f"{where}: expected an object with a string 'spec', got "
                             f"{data!r:.80}")
        known = {f.name for f in dataclasses.fields(cls)}
        extra = sorted(set(data) - known)
        if extra:
            raise ValueError(f"{where}: unknown entries {extra} (known: {sorted(known)}); "
                             f"written by a newer mobman-pin?")
        try:
            kw = dict(data)
            kw["locked"] = {str(k): float(v) for k, v in dict(kw.get("locked") or {}).items()}
            kw["locked_prefixes"] = tuple(str(x) for x in kw.get("locked_prefixes") or ())
            kw["wheel_joints"] = tuple(str(x) for x in kw.get("wheel_joints") or ())
            if kw.get("wheel_radius") is not None:
                kw["wheel_radius"] = float(kw["wheel_radius"])
            for k in ("spec", "mount_link", "given"):
                if k in kw and not isinstance(kw[k], str):
                    raise TypeError(k)
            for k in ("ee_frame", "base", "srdf"):
                if kw.get(k) is not None and not isinstance(kw[k], str):
                    raise TypeError(k)
            if kw.get("arm_on_base") is not None and not isinstance(kw["arm_on_base"], bool):
                raise TypeError("arm_on_base")
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: a malformed entry ({e}) in {dict(data)!r:.200}"
                             ) from None
        return cls(**kw)

    def describe(self) -> str:
        """One line: the spec and what is locked (for messages)."""
        parts = [self.given or self.spec]
        if self.locked_prefixes:
            parts.append(f"locked_prefixes {list(self.locked_prefixes)}")
        if self.locked:
            parts.append(f"locked_joints {dict(self.locked)}")
        if self.wheel_joints:
            parts.append(f"wheel_joints {list(self.wheel_joints)}")
        if self.wheel_radius is not None:
            parts.append(f"wheel_radius {self.wheel_radius:g} m")
        return ", ".join(parts)


def canonical_name(spec: str) -> str | None:
    """The robot name ``spec`` means (matched case-insensitively when unambiguous), or None.

    Unlike :func:`load_robot`, no file is looked at: a scenario's spec that is not a name is a
    path relative to the scenario's folder.
    """
    names = robot_names()
    if spec in names:
        return spec
    same = [n for n in names if n.lower() == spec.lower()]
    return same[0] if len(same) == 1 else None


def _looks_like_path(spec: str) -> bool:
    """Whether a spec is written as a file path (a URDF or XML suffix, or a folder in it)."""
    return (Path(spec).suffix.lower() in (".urdf", ".xml") or "/" in spec or os.sep in spec
            or spec.startswith(ERD_PREFIX))


def load_robot(spec: str | os.PathLike[str], *, arm_on_base: bool | None = None,
               locked: Mapping[str, float] | None = None,
               wheel_joints: Sequence[str] | None = None, wheel_radius: float | None = None,
               ee_frame: str | None = None, base: str | os.PathLike[str] | None = None,
               mount_link: str = "arm_mount", strict: bool = False,
               locked_prefixes: Sequence[str] = ()) -> Robot:
    """Loads a mobile manipulator.

    Args:
        spec: One of

            * a shipped name: ``"paper"`` (the paper's robot), ``"diff_base"`` (the bare base);
            * an example-robot-data arm mounted on the shipped base: ``"ur5"``, ``"panda"``;
            * ``"tiago"``: the whole TIAGo from example-robot-data with its own wheels, head and
              hand joints locked at 0;
            * ``example-robot-data:<path>``: a URDF under example-robot-data's ``robots/``
              folder, as a path below;
            * the path of a URDF file. A URDF that already has the joints base_x, base_y,
              base_theta (as :meth:`Robot.to_urdf` writes) is used as it is; one whose root link
              has wheel joints is taken as a whole mobile robot; otherwise (no wheel joints) it is
              taken as an arm and mounted on the shipped base (``arm_on_base`` forces either).
        arm_on_base: Mount the URDF at ``spec`` on the base (True) or use it whole (False).
        locked: Joints to lock, name -> value [rad or m], on top of the defaults.
        wheel_joints: (left, right) wheel joint names, when the names lack "wheel".
        wheel_radius: Wheel radius [m], when the wheel links carry no cylinder geometry.
        ee_frame: The default end-effector frame.
        base: URDF path of another base to mount arms on (default: the shipped diff_base).
        mount_link: The base link an arm is attached to.
        strict: Make the URDF's warnings (inertias that are not physically valid, a massless
            link with inertia not marked deliberate) errors.
        locked_prefixes: Every moving joint whose name starts with one of these is locked at 0
            (or at its value in ``locked``), on top of the robot's default prefixes.

    Returns:
        The :class:`Robot`; its :attr:`~mobman_pin.robot.Robot.recipe` rebuilds it (the
        URDF's absolute path, or the name).

    Raises:
        UnknownRobotError: ``spec`` is neither a known name nor an existing file.
        URDFError: The URDF does not parse or lacks what a mobile manipulator needs.
        JointNotFoundError: A joint of ``locked`` or ``wheel_joints`` the URDF does not have.
        PrefixNotFoundError: A ``locked_prefixes`` entry that starts no moving joint's name
            (with the near prefixes).
        WheelConfigurationError: The base does not have two wheels on one axle.
    """
    given_locked = dict(locked or {})
    locked = dict(given_locked)
    prefixes: tuple[str, ...] = ()
    erd = None
    q_home: dict[str, float] = {}
    s = str(spec)
    s = s if Path(s).exists() else (canonical_name(s) or s)  # "Paper" -> "paper"
    recorded = s  # a name; the absolute path of a file
    whole: bool | None
    if s in SHIPPED:
        path = shipped_urdf_dir() / SHIPPED[s]
        whole, name = True, s
    elif s in ARMS or s == "tiago":
        erd = example_robot_data_dir()
        arm = ARMS[s] if s in ARMS else TIAGO
        path = erd / arm.urdf
        whole, name = s == "tiago", s
        prefixes = arm.locked_prefixes
        locked = {**arm.locked, **locked}
        ee_frame = ee_frame or arm.ee_frame
        q_home = dict(arm.q_home)
    else:
        path = resolve_erd(s) or Path(s)
        if not path.is_file():
            if path.suffix.lower() in (".urdf", ".xml") or os.sep in s:
                raise URDFError(s, f"no such file {s!r}")
            raise UnknownRobotError(s, robot_names())
        name = path.stem
        whole = None
        recorded = str(path.resolve())
    own_prefixes = tuple(str(x) for x in locked_prefixes if str(x))
    prefixes = (*prefixes, *own_prefixes)
    if erd is None:
        try:
            erd = example_robot_data_dir()
        except URDFError:
            erd = None
    pkg_dirs = [str(erd.parent)] if erd is not None else []  # package://example-robot-data/...
    pkg_dirs.append(str(Path(path).resolve().parent))
    if not Path(path).is_file():
        raise URDFError(str(path), f"no such file {str(path)!r}")
    data = Path(path).read_bytes()
    tree = urdf.parse_urdf(data, str(path))  # the safe XML gate and its checks: every load
    _check_prefixes(tree, own_prefixes)
    from mobman_pin.exceptions import strict as _strict
    from mobman_pin.robot.checks import check_inertials, check_mesh_paths

    check_mesh_paths(tree, str(path), Path(path).resolve().parent, pkg_dirs)
    if strict or whole is None:  # a user's URDF (the named robots' known flaws stay quiet:
        with _strict(strict):   # TIAGo's antenna links have inertias that are not valid)
            check_inertials(tree, str(path))
    base_path = Path(base) if base is not None else shipped_urdf_dir() / "diff_base.urdf"
    options = {"name": name, "whole": whole, "arm_on_base": arm_on_base, "locked": locked,
               "prefixes": list(prefixes), "mount_link": mount_link,
               "wheel_joints": list(wheel_joints) if wheel_joints is not None else None}
    parts: list[str | bytes] = [json.dumps(options, sort_keys=True), data]
    if whole is not True:  # it may be mounted on the base
        parts.append(base_path.read_bytes() if base_path.is_file() else str(base_path))
    composed = cached("robot", parts, lambda: _compose(
        tree, str(path), whole=whole, arm_on_base=arm_on_base, locked=locked, prefixes=prefixes,
        wheel_joints=wheel_joints, base_path=base_path, mount_link=mount_link, name=name),
        fields={"urdf": str, "locked": dict, "link_radii": dict,
                "wheel_joints": (list, type(None))})
    found = composed["wheel_joints"]
    recipe = RobotRecipe(
        spec=recorded, locked=given_locked,
        locked_prefixes=own_prefixes,
        wheel_joints=tuple(wheel_joints) if wheel_joints is not None else (),
        wheel_radius=wheel_radius, arm_on_base=arm_on_base, ee_frame=ee_frame,
        base=str(Path(base).resolve()) if base is not None else None, mount_link=mount_link)
    ee_frame = ee_frame or DEFAULT_EE_FRAMES.get(s)
    robot = Robot(name, composed["urdf"], wheel_joints=tuple(found) if found else None,
                  wheel_radius=wheel_radius, locked=composed["locked"], ee_frame=ee_frame,
                  package_dirs=pkg_dirs, q_home=q_home, source=str(path),
                  link_radii=composed["link_radii"])
    robot.recipe = recipe
    return robot


def _check_prefixes(tree: Any, prefixes: Sequence[str]) -> None:
    """Every prefix starts the name of a moving joint of the URDF (its XML element).

    Raises:
        PrefixNotFoundError: For the first that starts none, with the near prefixes (the
            joint names cut after an underscore).
    """
    if not prefixes:
        return
    moving = [str(j.get("name")) for j in tree.iter("joint")
              if j.get("type") not in (None, "fixed") and j.get("name")]
    for p in prefixes:
        if not any(n.startswith(p) for n in moving):
            cands = ({n[:i + 1] for n in moving for i, ch in enumerate(n) if ch == "_"}
                     | {n[:len(p)] for n in moving} | set(moving))
            same = [c for c in cands if c.count("_") == p.count("_")]  # arm_lft_ -> arm_left_
            raise PrefixNotFoundError(p, sorted(same or cands))


def _compose(tree: Any, source: str, *, whole: bool | None, arm_on_base: bool | None,
             locked: dict[str, float], prefixes: tuple[str, ...],
             wheel_joints: Sequence[str] | None, base_path: Path, mount_link: str,
             name: str) -> dict[str, Any]:
    """Composes a checked URDF (:func:`urdf.parse_urdf`'s element) on yourdfpy's model.

    Returns:
        ``urdf`` (the composed text), ``locked`` (the joints to lock: ``locked`` and those
        named with ``prefixes``), ``wheel_joints`` (as given or detected, or None) and
        ``link_radii`` (:func:`urdf.link_radii` of the composed robot), JSON-serializable for
        the cache.
    """
    desc = urdf.from_element(tree, source)
    if prefixes:  # e.g. TIAGo's head and hand: every moving joint so named is locked at 0
        locked = {**{j.name: 0.0 for j in desc.robot.joints
                     if j.type != "fixed" and j.name.startswith(prefixes)}, **locked}
    if urdf.has_planar_root(desc):
        urdf.normalize_joints(desc, locked)
    else:
        if whole is None:
            if arm_on_base is not None:
                whole = not arm_on_base
            else:
                whole = any("wheel" in j.name.lower() and j.type in ("revolute", "continuous")
                            for j in desc.robot.joints)
                if not whole and wheel_joints is None:
                    found = detect_wheels(desc, source)
                    if found is not None:
                        whole, wheel_joints = True, found
        if whole:
            urdf.normalize_joints(desc, locked)
        else:
            base_desc = urdf.read_urdf(base_path, str(base_path))
            urdf.normalize_joints(desc, locked)
            urdf.normalize_joints(base_desc, {})
            urdf.mount(base_desc, desc, mount_link, prefix=f"{name}_")
            base_desc.robot.name = f"{name}_on_{base_desc.name}"
            desc = base_desc
        urdf.add_planar_root(desc)
    return {"urdf": urdf.to_xml(desc, source), "locked": locked, "link_radii": urdf.link_radii(desc),
            "wheel_joints": list(wheel_joints) if wheel_joints is not None else None}


def detect_wheels(desc: urdf.Description, source: str) -> tuple[str, str] | None:
    """The drive wheels of a URDF whose wheel joints are not named ``*wheel*``.

    Candidates: ``continuous`` joints out of the root link whose child link has a cylinder
    (collision or visual geometry). Two candidates whose axes are collinear in the root frame
    (one axle) are the wheels, (left, right): with the axle along y (forward +x, ROS
    convention) left is the larger y; with the axle along x (forward +y, as the paper's robot)
    left is the smaller x.

    Args:
        desc: the robot (yourdfpy's model).
        source: the URDF's name for errors.

    Returns:
        (left, right) joint names, or None when there are no candidates (an arm).

    Raises:
        WheelConfigurationError: candidates exist but not exactly one axle pair (e.g. four
            drive joints of a skid-steer base, or one); the message lists them and says how to
            name the wheels (``wheel_joints=(left, right)``, or joint names containing "wheel").
    """
    import numpy as np

    from mobman_pin.exceptions import WheelConfigurationError

    root = urdf.root_link(desc)
    links = {lk.name: lk for lk in desc.robot.links}
    cands = []
    for j in desc.robot.joints:
        if j.type != "continuous" or j.parent != root:
            continue
        lk = links.get(j.child)
        if lk is None or not any(e.geometry is not None and e.geometry.cylinder is not None
                                 for e in (*lk.visuals, *lk.collisions)):
            continue
        T = urdf.joint_origin(j)
        axis = T[:3, :3] @ urdf.joint_axis(j)
        cands.append((str(j.name), axis / np.linalg.norm(axis), T[:3, 3]))
    if not cands:
        return None
    pairs = []
    for a in range(len(cands)):
        for b in range(a + 1, len(cands)):
            (na, xa, ca), (nb, xb, cb) = cands[a], cands[b]
            d = cb - ca
            if (np.linalg.norm(np.cross(xa, xb)) < 1e-6
                    and np.linalg.norm(np.cross(xa, d)) < 1e-6 * max(1.0, float(np.linalg.norm(d)))):
                pairs.append((na, nb, d))
    names = [c[0] for c in cands]
    if len(cands) == 2 and len(pairs) == 1:
        na, nb, d = pairs[0]
        a_left = d[1] < 0 if abs(d[1]) >= abs(d[0]) else d[0] > 0
        return (na, nb) if a_left else (nb, na)
    pair = f'["{names[0]}", "{names[1] if len(names) > 1 else "RIGHT"}"]'
    raise WheelConfigurationError(
        f"{source}: no joint is named '*wheel*', and the joints that look like drive wheels "
        f"(continuous joints out of the root link with cylinder links) are {names}, "
        f"{'not one pair on one axle' if len(cands) != 2 else 'not on one axle'}; name the two "
        f"drive wheels, [robot] wheel_joints = {pair} "
        f"(Python: load_robot(..., wheel_joints=(left, right), arm_on_base=False)), rename "
        f"them '*wheel*', or lock the others")
