"""The URDF layer: yourdfpy's data model behind a safe XML gate.

Reading takes two steps:

* :func:`parse_urdf` parses the XML with a safe lxml parser (no entity expansion, no network
  access, no huge trees, processing instructions dropped; a document that declares XML entities
  is refused) and checks it: links and joints named once, joints of a known type between links
  that exist, origins and axes of three numbers, finite numbers in range, complete inertials and
  geometries (:func:`~mobman_pin.robot.checks.check_urdf_tree`). Every problem is a
  :class:`~mobman_pin.exceptions.URDFError` naming the link or joint. It needs no yourdfpy.
* :func:`from_element` (or :func:`read_urdf`, both steps) hands the checked document to
  yourdfpy, whose data model (``yourdfpy.Robot`` with its ``Link``, ``Joint``, ``Inertial``,
  ``Limit``, ... dataclasses) the composition works on, as a :class:`Description`.

Composing changes a :class:`Description` in place:

* :func:`normalize_joints` locks joints (they become ``fixed`` at a stated value), locks mimic
  joints at 0, and makes ``continuous`` joints ``revolute`` with limits ±:data:`WIDE_LIMIT` (so
  that Pinocchio gives each joint one configuration entry, ``nq == nv``);
* :func:`add_planar_root` puts ``world -> base_x -> base_y -> base_theta`` under the root link;
* :func:`mount` attaches an arm's root to a base link (renaming names that clash);
* :func:`scale_inertials` scales link masses and rotational inertias.

:func:`to_xml` writes the URDF text with yourdfpy's writer (``yourdfpy.URDF.write_xml``):
materials, links and joints, which Pinocchio then reads with ``pinocchio.buildModelFromXML``.

yourdfpy (with trimesh, which it imports) is imported by the functions that compose or write,
not with this module. It loads no meshes and builds no scene graph, and mesh file names are kept
as written (``yourdfpy.filename_handler_null``), so ``package://`` and relative paths reach
Pinocchio and the replay unchanged. yourdfpy keeps no comments: those inside an ``<inertial>``
(a "massless" comment marks a deliberate massless link, see
:func:`~mobman_pin.robot.checks.check_inertials`) are kept in :attr:`Description.notes` and
written back.

Joint origins are 4x4 homogeneous matrices in [m]; URDF ``rpy`` angles are roll, pitch, yaw
about the fixed x, y, z axes, R = Rz(yaw) Ry(pitch) Rx(roll) [rad].
"""

from __future__ import annotations

import copy
import io
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from mobman_pin.exceptions import JointNotFoundError, URDFError
from mobman_pin.robot.checks import (
    XmlElement,
    check_robot_size,
    check_urdf_size,
    check_urdf_tree,
    parse_robot_xml,
    urdf_byte_limit,
)

__all__ = [
    "BASE_JOINTS",
    "WIDE_LIMIT",
    "Description",
    "add_planar_root",
    "body_links",
    "child_link",
    "from_element",
    "has_planar_root",
    "joint_axis",
    "joint_origin",
    "link_radii",
    "mount",
    "normalize_joints",
    "parse_urdf",
    "read_urdf",
    "root_link",
    "scale_inertials",
    "to_xml",
    "wheel_radius",
]

BASE_JOINTS = ("base_x", "base_y", "base_theta")
"""Names of the planar root joints, the first three entries of q."""

WIDE_LIMIT = 1.0e4
"""Limit [rad or m] written for unbounded joints (continuous, or revolute without limits)."""

_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
_DEFAULT_EFFORT = 1000.0  # [N or N m], written where a joint limit has none
_DEFAULT_VELOCITY = 100.0  # [m/s or rad/s]
DEFAULT_EFFORT = _DEFAULT_EFFORT
"""The effort limit [N or N m] the loader writes where a joint's URDF limit has none."""
DEFAULT_VELOCITY = _DEFAULT_VELOCITY
"""The velocity limit [m/s or rad/s] the loader writes where a joint's URDF limit has none."""


def _yourdfpy() -> Any:
    """The yourdfpy module, imported on first use (it imports trimesh: about 0.6 s)."""
    import yourdfpy  # type: ignore[import-untyped]

    return yourdfpy


@dataclass
class Description:
    """A robot description being composed.

    Attributes:
        robot: yourdfpy's model of it (``yourdfpy.Robot``: ``name``, ``links``, ``joints``,
            ``materials``), changed in place by the composing functions.
        notes: link name -> the comments inside that link's ``<inertial>`` (yourdfpy keeps no
            comments), written back by :func:`to_xml`.
    """

    robot: Any
    notes: dict[str, list[str]] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The robot's name."""
        return str(self.robot.name)


# -- reading --------------------------------------------------------------------------------------


def parse_urdf(path_or_xml: str | bytes | os.PathLike[str], source: str) -> XmlElement:
    """Parses a URDF file or XML text safely and checks it (no yourdfpy needed).

    The XML is parsed by :func:`~mobman_pin.robot.checks.parse_robot_xml` (no entities, no
    network: a document that declares XML entities is refused).

    Args:
        path_or_xml: A file path, or URDF XML text (a ``str`` starting with ``<``, or ``bytes``).
        source: How to name the URDF in error messages (a path or a robot name).

    Returns:
        The ``<robot>`` element (an lxml element, comments kept).

    Raises:
        URDFError: If the file is missing, the XML does not parse or declares entities, the
            root is not ``<robot>``, or a link or joint is malformed (no name, a duplicate name,
            an unknown joint type, a parent or child link that does not exist, a malformed or
            non-finite number, an incomplete inertial or geometry).
    """
    if isinstance(path_or_xml, bytes):
        data = path_or_xml
    elif isinstance(path_or_xml, str) and path_or_xml.lstrip().startswith("<"):
        data = path_or_xml.encode()
    else:
        p = Path(path_or_xml)
        if not p.is_file():
            raise URDFError(source, f"no such file {str(p)!r}")
        check_urdf_size(p.stat().st_size, source)  # before it is read
        with open(p, "rb") as f:  # at most the limit + 1 bytes (a file that grows)
            data = f.read(urdf_byte_limit() + 1)
    check_urdf_size(len(data), source)
    robot = parse_robot_xml(data, source)
    check_robot_size(robot, source)  # before anything walks the tree or Pinocchio reads it
    _check(robot, source)
    return robot


def _check(robot: XmlElement, source: str) -> None:
    links = robot.findall("link")
    if not links:
        raise URDFError(source, "it has no links")
    names: set[str] = set()
    for lk in links:
        name = lk.get("name")
        if not name:
            raise URDFError(source, "a <link> has no name")
        if name in names:
            raise URDFError(source, f"the link name {name!r} is used twice")
        names.add(name)
    joint_names: set[str] = set()
    for j in robot.findall("joint"):
        name = j.get("name")
        if not name:
            raise URDFError(source, "a <joint> has no name")
        if name in joint_names:
            raise URDFError(source, f"the joint name {name!r} is used twice")
        joint_names.add(name)
        if j.get("type") not in _JOINT_TYPES:
            raise URDFError(source, f"joint {name!r} has type {j.get('type')!r}; expected one "
                                    f"of {', '.join(_JOINT_TYPES)}")
        for tag in ("parent", "child"):
            e = j.find(tag)
            link = e.get("link") if e is not None else None
            if link is None:
                raise URDFError(source, f"joint {name!r} has no <{tag} link=...>")
            if link not in names:
                raise URDFError(source, f"joint {name!r}: its {tag} link {link!r} does not exist")
        for path, key in (("origin", "xyz"), ("origin", "rpy"), ("axis", "xyz")):
            e = j.find(path)
            text = e.get(key) if e is not None else None
            if text is not None and len(text.split()) != 3:
                raise URDFError(source, f"joint {name!r}: <{path} {key}=...> must be 3 numbers, "
                                        f"got {text!r}")
    check_urdf_tree(robot, source)


def _yourdfpy_failure(e: Exception, what: str, source: str) -> URDFError:
    """A failure inside yourdfpy as one line naming the element and the link or joint.

    The element is read off the traceback: the innermost yourdfpy function ``_parse_<tag>`` or
    ``_write_<tag>``, and the nearest ``link`` or ``joint`` (or ``material``) being handled.
    """
    tag, owners = None, {}
    tb = e.__traceback__
    while tb is not None:
        frame = tb.tb_frame
        if "yourdfpy" in frame.f_code.co_filename:
            m = re.match(r"_(?:parse|write)_(\w+)$", frame.f_code.co_name)
            if m:
                tag = m.group(1)
            for kind in ("material", "link", "joint"):
                obj = frame.f_locals.get(kind)
                name = getattr(obj, "name", None)
                if name is None and obj is not None and hasattr(obj, "get"):
                    name = obj.get("name")
                if isinstance(name, str):
                    owners[kind] = f"{kind} {name!r}"
        tb = tb.tb_next
    where = (f" at <{tag}>" if tag else "") + "".join(
        f" {'of' if i == 0 else 'in'} {o}" for i, o in enumerate(owners[k] for k in
                                                   ("material", "link", "joint") if k in owners))
    return URDFError(source, f"yourdfpy cannot {what} it{where}: {type(e).__name__}: {e}")


def _drop_empty_textures(robot: XmlElement) -> XmlElement:
    """A copy of ``robot`` without ``<texture>`` elements that name no file (iCub has them).

    Pinocchio (urdfdom) ignores such an element; yourdfpy reads it as a texture with no file
    name and then cannot write it.
    """
    empty = [t for t in robot.iter("texture") if not t.get("filename")]
    if not empty:
        return robot
    robot = copy.deepcopy(robot)
    for t in list(robot.iter("texture")):
        if not t.get("filename"):
            parent = t.getparent()
            if parent is not None:
                parent.remove(t)
    return robot


def from_element(robot: XmlElement, source: str | None = None) -> Description:
    """The yourdfpy model of a ``<robot>`` element that :func:`parse_urdf` returned.

    The element is written out (without any DOCTYPE) and read by ``yourdfpy.URDF.load``
    without meshes or scene graphs, mesh file names untouched. A robot without a name is
    named "robot"; fixed joints get no axis; ``<texture>`` elements without a file name (which
    Pinocchio ignores) are left out.

    Args:
        robot: The checked ``<robot>`` element (not changed).
        source: How to name the URDF in error messages (default: the robot's name).

    Returns:
        The :class:`Description`, with the comments of each ``<inertial>`` as its notes.

    Raises:
        URDFError: If yourdfpy fails on it: one line naming the element and its link or joint.
    """
    from lxml import etree  # type: ignore[import-untyped]

    ydp = _yourdfpy()
    source = source or str(robot.get("name") or "robot")
    notes: dict[str, list[str]] = {}
    for lk in robot.findall("link"):
        inertial = lk.find("inertial")
        if inertial is not None:
            texts = [str(c.text) for c in inertial.iter(etree.Comment)]
            if texts:
                notes[str(lk.get("name"))] = texts
    robot = _drop_empty_textures(robot)
    if not robot.get("name"):
        robot = copy.deepcopy(robot)
        robot.set("name", "robot")
    try:
        model = ydp.URDF.load(io.BytesIO(etree.tostring(robot)), build_scene_graph=False,
                              build_collision_scene_graph=False, load_meshes=False,
                              load_collision_meshes=False,
                              filename_handler=ydp.filename_handler_null)
    except Exception as e:  # yourdfpy's own failures (a quirk Pinocchio accepts)
        raise _yourdfpy_failure(e, "read", source) from None
    for j in model.robot.joints:
        if j.type == "fixed":
            j.axis = None  # yourdfpy's default x axis: a fixed joint has none
    return Description(model.robot, notes)


def read_urdf(path_or_xml: str | bytes | os.PathLike[str], source: str) -> Description:
    """Parses and checks a URDF (:func:`parse_urdf`), as yourdfpy's model (:func:`from_element`).

    Args:
        path_or_xml: A file path, or URDF XML text.
        source: How to name the URDF in error messages (a path or a robot name).

    Returns:
        The :class:`Description` (the caller may change it).

    Raises:
        URDFError: As :func:`parse_urdf`.
    """
    return from_element(parse_urdf(path_or_xml, source), source)


def _joint(desc: Description, name: str) -> Any:
    for j in desc.robot.joints:
        if j.name == name:
            return j
    raise JointNotFoundError(name, [j.name for j in desc.robot.joints])


def _link(desc: Description, name: str) -> Any:
    return next((lk for lk in desc.robot.links if lk.name == name), None)


def root_link(desc: Description) -> str:
    """The name of the one link that is no joint's child.

    Raises:
        URDFError: If the links do not form one tree with one root.
    """
    children = {j.child for j in desc.robot.joints}
    roots = [lk.name for lk in desc.robot.links if lk.name not in children]
    if len(roots) != 1:
        raise URDFError(desc.name, f"expected one root link, found {roots}")
    return str(roots[0])


def child_link(desc: Description, joint: str) -> str:
    """The child link of joint ``joint`` (raises :class:`JointNotFoundError`)."""
    return str(_joint(desc, joint).child)


def has_planar_root(desc: Description) -> bool:
    """Whether the robot already has the joints base_x, base_y, base_theta."""
    names = {j.name for j in desc.robot.joints}
    return all(n in names for n in BASE_JOINTS)


# -- origins --------------------------------------------------------------------------------------


def joint_origin(joint: Any) -> np.ndarray:
    """The 4x4 pose [m] of a yourdfpy ``Joint``'s frame in its parent link's frame.

    The identity when the URDF gives no ``<origin>``.
    """
    return np.eye(4) if joint.origin is None else np.array(joint.origin, dtype=float)


def joint_axis(joint: Any) -> np.ndarray:
    """The unit axis of a yourdfpy ``Joint``, in the joint's frame (URDF default: x).

    Raises:
        URDFError: If the axis is zero.
    """
    if joint.axis is None:
        return np.array([1.0, 0.0, 0.0])
    axis = np.asarray(joint.axis, dtype=float)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-12:
        raise URDFError(str(joint.name), "the joint axis is zero")
    return axis / norm


# -- joints ---------------------------------------------------------------------------------------


def _lock(j: Any, value: float) -> None:
    """Turns a joint into a fixed joint at ``value`` [rad or m], keeping the child's pose."""
    motion = np.eye(4)
    if j.type in ("revolute", "continuous"):
        motion[:3, :3] = pin.AngleAxis(value, joint_axis(j)).matrix()
    elif j.type == "prismatic":
        motion[:3, 3] = joint_axis(j) * value
    elif j.type != "fixed":
        raise URDFError(str(j.name), f"cannot lock a joint of type {j.type!r}")
    j.origin = joint_origin(j) @ motion
    j.type = "fixed"
    # what only a moving joint has
    j.axis = j.limit = j.mimic = j.dynamics = j.calibration = j.safety_controller = None


def _limit(j: Any, *, wide: bool) -> None:
    """Gives a joint a complete limit.

    Bounds ±WIDE_LIMIT when ``wide`` or when they are missing; a default effort and velocity
    where they are missing.
    """
    if j.limit is None:
        j.limit = _yourdfpy().Limit()
    lim = j.limit
    if wide or lim.lower is None or lim.upper is None:
        lim.lower, lim.upper = -WIDE_LIMIT, WIDE_LIMIT
    if lim.effort is None:
        lim.effort = _DEFAULT_EFFORT
    if lim.velocity is None:
        lim.velocity = _DEFAULT_VELOCITY


def normalize_joints(desc: Description, locked: Mapping[str, float]) -> dict[str, float]:
    """Locks the requested and the mimic joints and makes every moving joint one-DoF-bounded.

    ``continuous`` joints become ``revolute`` with limits ±:data:`WIDE_LIMIT`; revolute and
    prismatic joints without bounds get the same; a missing effort or velocity limit gets a
    default (1000 N or N m, 100 m/s or rad/s). Fixed joints lose what only a moving joint has
    (axis, limit, dynamics, ...).

    Args:
        desc: The robot, changed in place.
        locked: Joint name -> value [rad or m] to lock at.

    Returns:
        The joints locked, with their values [rad or m] (mimic joints at 0).

    Raises:
        JointNotFoundError: If a joint in ``locked`` does not exist.
        URDFError: For a ``floating`` or ``planar`` joint.
    """
    names = [j.name for j in desc.robot.joints]
    for name in locked:
        if name not in names:
            raise JointNotFoundError(name, names)
    applied: dict[str, float] = {}
    for j in desc.robot.joints:
        if j.name in locked:
            _lock(j, float(locked[j.name]))
            applied[j.name] = float(locked[j.name])
        elif j.mimic is not None:
            _lock(j, 0.0)
            applied[j.name] = 0.0
        elif j.type == "continuous":
            j.type = "revolute"
            _limit(j, wide=True)
        elif j.type in ("floating", "planar"):
            raise URDFError(desc.name, f"joint {j.name!r} of type {j.type!r} is not "
                            "supported: the base's planar motion is added as joints base_x, "
                            "base_y, base_theta")
        elif j.type in ("revolute", "prismatic"):
            _limit(j, wide=False)
        elif j.type == "fixed":  # a limit (or axis, ...) of a fixed joint means nothing
            _lock(j, 0.0)
    return applied


def _new_joint(name: str, kind: str, parent: str, child: str, origin: np.ndarray,
               axis: tuple[float, float, float] | None = None) -> Any:
    ydp = _yourdfpy()
    j = ydp.Joint(name=name, type=kind, parent=parent, child=child, origin=np.array(origin))
    if axis is not None:
        j.axis = np.array(axis, dtype=float)
        j.limit = ydp.Limit(effort=1.0e4, velocity=100.0, lower=-WIDE_LIMIT, upper=WIDE_LIMIT)
    return j


def add_planar_root(desc: Description) -> None:
    """Puts the planar root above the robot's root link, in place.

    world -> base_x (prismatic along x) -> base_y (prismatic along y) -> base_theta (revolute
    about z) -> the root link.

    Raises:
        URDFError: If a name the root needs is taken, or the tree has no single root.
    """
    root = root_link(desc)
    existing = {j.name for j in desc.robot.joints} | {lk.name for lk in desc.robot.links}
    for n in (*BASE_JOINTS, "world", "base_x_link", "base_y_link"):
        if n in existing:
            raise URDFError(desc.name, f"the name {n!r} is reserved for the planar base root")
    ydp, eye = _yourdfpy(), np.eye(4)
    desc.robot.links[:0] = [ydp.Link(name=n) for n in ("world", "base_x_link", "base_y_link")]
    desc.robot.joints[:0] = [
        _new_joint("base_x", "prismatic", "world", "base_x_link", eye, (1.0, 0.0, 0.0)),
        _new_joint("base_y", "prismatic", "base_x_link", "base_y_link", eye, (0.0, 1.0, 0.0)),
        _new_joint("base_theta", "revolute", "base_y_link", root, eye, (0.0, 0.0, 1.0))]


def mount(base: Description, arm: Description, mount_link: str, prefix: str) -> None:
    """Attaches ``arm``'s root link to ``base``'s ``mount_link`` with a fixed joint, in place.

    An empty root link (no inertial, no visual) with one fixed joint out of it (UR5's
    ``world -> base_link``) is dropped, and that joint's origin becomes the mount's. Arm link
    and joint names that clash with the base's get ``prefix``. Arm materials whose names the
    base does not define are added.

    Args:
        base: The base, changed in place.
        arm: The arm (not changed).
        mount_link: The base link the arm is attached to.
        prefix: Prepended to clashing arm names.

    Raises:
        URDFError: If the base has no link ``mount_link``.
    """
    if _link(base, mount_link) is None:
        raise URDFError(base.name, f"the base has no mount link {mount_link!r}")
    links = copy.deepcopy(list(arm.robot.links))
    joints = copy.deepcopy(list(arm.robot.joints))
    notes = copy.deepcopy(arm.notes)
    root = root_link(arm)
    mount_origin = np.eye(4)
    root_el = next(lk for lk in links if lk.name == root)
    if root_el.inertial is None and not root_el.visuals:
        outs = [j for j in joints if j.parent == root]
        if len(outs) == 1 and outs[0].type == "fixed":
            mount_origin = joint_origin(outs[0])
            links.remove(root_el)
            joints.remove(outs[0])
            root = outs[0].child
    taken = {lk.name for lk in base.robot.links} | {j.name for j in base.robot.joints}
    clash = ({lk.name for lk in links} | {j.name for j in joints}) & taken
    if clash:
        ren = {n: prefix + n for n in clash}
        for e in (*links, *joints):
            e.name = ren.get(e.name, e.name)
        for j in joints:
            j.parent, j.child = ren.get(j.parent, j.parent), ren.get(j.child, j.child)
        notes = {ren.get(n, n): t for n, t in notes.items()}
        root = ren.get(root, root)
    known = {m.name for m in base.robot.materials}
    base.robot.materials.extend(copy.deepcopy(m) for m in arm.robot.materials
                                if m.name not in known)
    base.robot.links.extend(links)
    base.robot.joints.append(_new_joint("arm_mount_fixed", "fixed", mount_link, root,
                                        mount_origin))
    base.robot.joints.extend(joints)
    base.notes.update({n: t for n, t in notes.items() if any(lk.name == n for lk in links)})


# -- inertials and geometry -----------------------------------------------------------------------


def body_links(desc: Description, joint: str) -> list[str]:
    """The links of joint ``joint``'s body, the child link first.

    The child link and the links fixed to it (through fixed joints only): the links Pinocchio
    merges into that joint's body.
    """
    fixed_children: dict[str, list[str]] = {}
    for j in desc.robot.joints:
        if j.type == "fixed":
            fixed_children.setdefault(j.parent, []).append(j.child)
    out = [child_link(desc, joint)]
    k = 0
    while k < len(out):
        out.extend(fixed_children.get(out[k], []))
        k += 1
    return out


def scale_inertials(desc: Description, mass_scale: float, inertia_scale: float,
                    links: Iterable[str] | None = None) -> None:
    """Scales link masses [kg] and rotational inertias [kg m^2] in place.

    Each link's mass is multiplied by ``mass_scale`` and its inertia (about the link's centre of
    mass) by ``inertia_scale``; centres of mass stay.

    Args:
        desc: The robot, changed in place.
        mass_scale: Factor on masses [-], > 0.
        inertia_scale: Factor on rotational inertias [-], > 0.
        links: The links to scale; None for every link.
    """
    chosen = None if links is None else set(links)
    for lk in desc.robot.links:
        if (chosen is not None and lk.name not in chosen) or lk.inertial is None:
            continue
        if lk.inertial.mass is not None:
            lk.inertial.mass = float(lk.inertial.mass) * mass_scale
        if lk.inertial.inertia is not None:
            lk.inertial.inertia = np.asarray(lk.inertial.inertia, dtype=float) * inertia_scale


def wheel_radius(desc: Description, link: str) -> float | None:
    """The radius [m] of a link's first cylinder or sphere, or None when it has neither.

    Collision geometry is searched first, then visual geometry.
    """
    lk = _link(desc, link)
    if lk is None:
        return None
    for g in (e.geometry for e in (*lk.collisions, *lk.visuals)):
        if g is not None and g.cylinder is not None:
            return float(g.cylinder.radius)
        if g is not None and g.sphere is not None:
            return float(g.sphere.radius)
    return None


def link_radii(desc: Description) -> dict[str, float]:
    """Link name -> :func:`wheel_radius` [m], for the links that have a cylinder or sphere."""
    out = {lk.name: wheel_radius(desc, lk.name) for lk in desc.robot.links}
    return {str(n): r for n, r in out.items() if r is not None}


# -- writing --------------------------------------------------------------------------------------


def to_xml(desc: Description, source: str | None = None) -> str:
    """The robot as URDF text, written by yourdfpy: its links, joints and materials, indented.

    Other top-level elements (``<transmission>``, ``<gazebo>``) are left out, and so are the
    joints' ``<calibration>`` and ``<safety_controller>``, which yourdfpy does not write: the
    text describes exactly the model that is simulated. Mesh file names are written as they were
    read; the comments of :attr:`Description.notes` go back into their links' ``<inertial>``.

    Args:
        desc: The robot.
        source: How to name the URDF in error messages (default: the robot's name).

    Returns:
        The URDF text (with an XML declaration), for ``pinocchio.buildModelFromXML``.

    Raises:
        URDFError: If yourdfpy's validation (``yourdfpy.URDF.validate``) fails, e.g. a joint
            limit without effort or velocity, or its writer fails (one line naming the element
            and its link or joint).
    """
    from lxml import etree

    ydp = _yourdfpy()
    model = ydp.URDF(robot=desc.robot, build_scene_graph=False,
                     build_collision_scene_graph=False, load_meshes=False,
                     load_collision_meshes=False, filename_handler=ydp.filename_handler_null)
    if not model.validate():  # what a URDF reader requires (a limit's effort, velocity, ...)
        raise URDFError(source or desc.name, "yourdfpy finds it incomplete: "
                        + "; ".join(str(e) for e in model.errors))
    try:
        root = model.write_xml().getroot()
    except Exception as e:  # yourdfpy's own failures: one line naming the element
        raise _yourdfpy_failure(e, "write", source or desc.name) from None
    for lk in root.findall("link"):
        inertial = lk.find("inertial")
        if inertial is not None:
            for k, text in enumerate(desc.notes.get(str(lk.get("name")), [])):
                inertial.insert(k, etree.Comment(text))
    etree.indent(root, space="  ")
    return ('<?xml version="1.0" encoding="utf-8"?>\n' + str(etree.tostring(root, encoding="unicode"))
            + "\n")
