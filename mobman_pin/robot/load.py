""":func:`load_robot`: from a robot name or a URDF path to a :class:`~mobman_pin.robot.Robot`.

It looks the name up in :mod:`~mobman_pin.robot.registry`, reads the URDF, and composes it with
:mod:`~mobman_pin.robot.urdf`: a whole mobile robot gets the planar root; an arm is mounted on a
base first.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

from mobman_pin.exceptions import UnknownRobotError, URDFError
from mobman_pin.robot import urdf
from mobman_pin.robot.registry import (
    ARMS,
    DEFAULT_EE_FRAMES,
    SHIPPED,
    TIAGO,
    example_robot_data_dir,
    robot_names,
    shipped_urdf_dir,
)
from mobman_pin.robot.robot import Robot

__all__ = ["load_robot"]


def load_robot(spec: str | os.PathLike[str], *, arm_on_base: bool | None = None,
               locked: Mapping[str, float] | None = None,
               wheel_joints: Sequence[str] | None = None, wheel_radius: float | None = None,
               ee_frame: str | None = None, base: str | os.PathLike[str] | None = None,
               mount_link: str = "arm_mount", strict: bool = False) -> Robot:
    """Loads a mobile manipulator.

    Args:
        spec: One of

            * a shipped name: ``"paper"`` (the paper's robot), ``"diff_base"`` (the bare base);
            * an example-robot-data arm mounted on the shipped base: ``"ur5"``, ``"panda"``;
            * ``"tiago"``: the whole TIAGo from example-robot-data with its own wheels, head and
              hand joints locked at 0;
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

    Returns:
        The :class:`Robot`.

    Raises:
        UnknownRobotError: ``spec`` is neither a known name nor an existing file.
        URDFError: The URDF does not parse or lacks what a mobile manipulator needs.
        WheelConfigurationError: The base does not have two wheels on one axle.
    """
    locked = dict(locked or {})
    prefixes: tuple[str, ...] = ()
    erd = None
    q_home: dict[str, float] = {}
    s = str(spec)
    s = _case_insensitive_name(s)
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
        path = Path(s)
        if not path.is_file():
            if path.suffix.lower() in (".urdf", ".xml") or os.sep in s:
                raise URDFError(s, f"no such file {s!r}")
            raise UnknownRobotError(s, robot_names())
        name = path.stem
        whole = None
    if erd is None:
        try:
            erd = example_robot_data_dir()
        except URDFError:
            erd = None
    pkg_dirs = [str(erd.parent)] if erd is not None else []  # package://example-robot-data/...
    pkg_dirs.append(str(Path(path).resolve().parent))
    tree = urdf.read_urdf(path, str(path))
    from mobman_pin.exceptions import strict as _strict
    from mobman_pin.robot.checks import check_inertials, check_mesh_paths

    check_mesh_paths(tree, str(path), Path(path).resolve().parent, pkg_dirs)
    if strict or whole is None:  # a user's URDF (the named robots' known flaws stay quiet:
        with _strict(strict):   # TIAGo's antenna links have inertias that are not valid)
            check_inertials(tree, str(path))
    if prefixes:  # e.g. TIAGo's head and hand: every moving joint so named is locked at 0
        locked = {**{str(j.get("name")): 0.0 for j in tree.findall("joint")
                     if j.get("type") != "fixed" and str(j.get("name")).startswith(prefixes)},
                  **locked}
    if urdf.has_planar_root(tree):
        urdf.normalize_joints(tree, locked)
    else:
        if whole is None:
            if arm_on_base is not None:
                whole = not arm_on_base
            else:
                whole = any("wheel" in str(j.get("name")).lower()
                            and j.get("type") in ("revolute", "continuous")
                            for j in tree.findall("joint"))
                if not whole and wheel_joints is None:
                    found = detect_wheels(tree, str(path))
                    if found is not None:
                        whole, wheel_joints = True, found
        if whole:
            urdf.normalize_joints(tree, locked)
        else:
            base_path = Path(base) if base is not None else shipped_urdf_dir() / "diff_base.urdf"
            base_tree = urdf.read_urdf(base_path, str(base_path))
            urdf.normalize_joints(tree, locked)
            urdf.normalize_joints(base_tree, {})
            urdf.mount(base_tree, tree, mount_link, prefix=f"{name}_")
            base_tree.set("name", f"{name}_on_{base_tree.get('name')}")
            tree = base_tree
        urdf.add_planar_root(tree)
    ee_frame = ee_frame or DEFAULT_EE_FRAMES.get(s)
    return Robot(name, urdf.to_xml(tree), wheel_joints=wheel_joints, wheel_radius=wheel_radius,
                 locked=locked, ee_frame=ee_frame, package_dirs=pkg_dirs, q_home=q_home,
                 source=str(path))


def _case_insensitive_name(spec: str) -> str:
    """A robot name matched case-insensitively ("Paper" -> "paper") when it is not a file and
    exactly one known name matches; otherwise ``spec`` unchanged."""
    names = robot_names()
    if spec in names or Path(spec).exists():
        return spec
    same = [n for n in names if n.lower() == spec.lower()]
    return same[0] if len(same) == 1 else spec


def detect_wheels(tree: ET.Element, source: str) -> tuple[str, str] | None:
    """The drive wheels of a URDF whose wheel joints are not named ``*wheel*``.

    Candidates: ``continuous`` joints out of the root link whose child link has a cylinder
    (collision or visual geometry). Two candidates whose axes are collinear in the root frame
    (one axle) are the wheels, (left, right): with the axle along y (forward +x, ROS
    convention) left is the larger y; with the axle along x (forward +y, as the paper's robot)
    left is the smaller x.

    Args:
        tree: the ``<robot>`` element.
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

    root = urdf.root_link(tree)
    cands = []
    for j in tree.findall("joint"):
        if j.get("type") != "continuous" or urdf._parent(j) != root:
            continue
        lk = urdf._link(tree, urdf._child(j))
        if lk is None or next(lk.iter("cylinder"), None) is None:
            continue
        T = urdf._origin(j)
        axis = T[:3, :3] @ urdf._axis(j)
        cands.append((str(j.get("name")), axis / np.linalg.norm(axis), T[:3, 3]))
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
    raise WheelConfigurationError(
        f"{source}: no joint is named '*wheel*', and the joints that look like drive wheels "
        f"(continuous joints out of the root link with cylinder links) are {names}, "
        f"{'not one pair on one axle' if len(cands) != 2 else 'not on one axle'}; name the two "
        f"drive wheels with wheel_joints=(left, right) (and arm_on_base=False), rename them "
        f"'*wheel*', or lock the others")
