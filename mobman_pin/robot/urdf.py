"""URDF surgery on the XML tree: read, lock joints, add the planar root, mount an arm, write.

Everything here works on the standard library's :mod:`xml.etree.ElementTree` (a URDF is a
``<robot>`` element whose ``<link>``, ``<joint>`` and ``<material>`` children describe the robot),
so composing a robot needs no third-party URDF library. The operations:

* :func:`read_urdf` parses a file or an XML string strictly and checks the tree's references;
* :func:`normalize_joints` locks joints (they become ``fixed`` at a stated value), locks mimic
  joints at 0, and writes ``continuous`` joints as ``revolute`` with wide limits (so that
  Pinocchio gives each joint one configuration entry, ``nq == nv``);
* :func:`add_planar_root` puts ``world -> base_x -> base_y -> base_theta`` under the root link;
* :func:`mount` attaches an arm's root to a base link (renaming names that clash);
* :func:`scale_inertials` scales link masses and rotational inertias;
* :func:`to_xml` writes the tree back as URDF text (links, joints and materials only).

Joint origins are 4x4 homogeneous matrices in [m]; URDF ``rpy`` angles are roll, pitch, yaw
about the fixed x, y, z axes, R = Rz(yaw) Ry(pitch) Rx(roll) [rad].
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pinocchio as pin

from mobman_pin.exceptions import JointNotFoundError, URDFError

__all__ = [
    "BASE_JOINTS",
    "WIDE_LIMIT",
    "add_planar_root",
    "body_links",
    "child_link",
    "has_planar_root",
    "mount",
    "normalize_joints",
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
# Children of <joint> that only a moving joint has: dropped when a joint is locked.
_MOVING_JOINT_TAGS = ("axis", "limit", "mimic", "dynamics", "calibration", "safety_controller")


# -- reading --------------------------------------------------------------------------------------


def read_urdf(path_or_xml: str | Path, source: str) -> ET.Element:
    """Parses a URDF file or XML string into its ``<robot>`` element and checks it.

    Args:
        path_or_xml: A file path, or URDF XML text (anything starting with ``<``).
        source: How to name the URDF in error messages (a path or a robot name).

    Returns:
        The ``<robot>`` element (the caller may change it).

    Raises:
        URDFError: If the file is missing, the XML does not parse, the root is not
            ``<robot>``, or a link or joint is malformed (no name, a duplicate name, an unknown
            joint type, a parent or child link that does not exist).
    """
    if isinstance(path_or_xml, Path) or not path_or_xml.lstrip().startswith("<"):
        p = Path(path_or_xml)
        if not p.is_file():
            raise URDFError(source, f"no such file {str(p)!r}")
        data = p.read_bytes()
    else:
        data = path_or_xml.encode()
    try:
        # comments kept: a "massless" comment marks a deliberate massless link (validate.py)
        parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
        parser.feed(data)
        robot = parser.close()
    except ET.ParseError as e:
        raise URDFError(source, f"it does not parse (XML error: {e})") from e
    if robot.tag != "robot":
        raise URDFError(source, f"the root element is <{robot.tag}>, not <robot>")
    _check(robot, source)
    return robot


def _check(robot: ET.Element, source: str) -> None:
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
            try:
                _floats(e.get(key) if e is not None else None, 3)
            except ValueError:
                raise URDFError(source, f"joint {name!r}: <{path} {key}=...> must be 3 numbers, "
                                        f"got {e.get(key)!r}") from None  # type: ignore[union-attr]
    from mobman_pin.robot.checks import check_urdf_tree

    check_urdf_tree(robot, source)


def _parent(j: ET.Element) -> str:
    return str(j.find("parent").get("link"))  # type: ignore[union-attr]  # checked on reading


def _child(j: ET.Element) -> str:
    return str(j.find("child").get("link"))  # type: ignore[union-attr]  # checked on reading


def _joint(robot: ET.Element, name: str) -> ET.Element:
    for j in robot.findall("joint"):
        if j.get("name") == name:
            return j
    raise JointNotFoundError(name, [str(j.get("name")) for j in robot.findall("joint")])


def _link(robot: ET.Element, name: str) -> ET.Element | None:
    return next((lk for lk in robot.findall("link") if lk.get("name") == name), None)


def root_link(robot: ET.Element) -> str:
    """The name of the one link that is no joint's child.

    Raises:
        URDFError: If the links do not form one tree with one root.
    """
    children = {_child(j) for j in robot.findall("joint")}
    roots = [str(lk.get("name")) for lk in robot.findall("link") if lk.get("name") not in children]
    if len(roots) != 1:
        raise URDFError(str(robot.get("name")), f"expected one root link, found {roots}")
    return roots[0]


def child_link(robot: ET.Element, joint: str) -> str:
    """The child link of joint ``joint`` (raises :class:`JointNotFoundError`)."""
    return _child(_joint(robot, joint))


def has_planar_root(robot: ET.Element) -> bool:
    """Whether the tree already has the joints base_x, base_y, base_theta."""
    names = {j.get("name") for j in robot.findall("joint")}
    return all(n in names for n in BASE_JOINTS)


# -- origins --------------------------------------------------------------------------------------


def _floats(text: str | None, n: int, default: float = 0.0) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    vals = [float(x) for x in text.split()]
    if len(vals) != n:
        raise ValueError(f"expected {n} numbers, got {text!r}")
    return np.array(vals)


def _text(values: Iterable[float]) -> str:
    return " ".join(repr(float(v)) for v in values)


def _origin(e: ET.Element) -> np.ndarray:
    """The 4x4 pose of an element's ``<origin xyz rpy>`` (identity when absent)."""
    o = e.find("origin")
    T = np.eye(4)
    if o is not None:
        T[:3, :3] = pin.rpy.rpyToMatrix(*_floats(o.get("rpy"), 3))
        T[:3, 3] = _floats(o.get("xyz"), 3)
    return T


def _set_origin(e: ET.Element, T: np.ndarray) -> None:
    o = e.find("origin")
    if o is None:
        o = ET.Element("origin")
        e.insert(0, o)
    o.set("xyz", _text(T[:3, 3]))
    o.set("rpy", _text(pin.rpy.matrixToRpy(np.asarray(T[:3, :3]))))


def _axis(j: ET.Element) -> np.ndarray:
    a = j.find("axis")
    if a is None or a.get("xyz") is None:
        return np.array([1.0, 0.0, 0.0])  # the URDF default
    axis = _floats(a.get("xyz"), 3)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-12:
        raise URDFError(str(j.get("name")), "the joint axis is zero")
    return axis / norm


# -- joints ---------------------------------------------------------------------------------------


def _lock(j: ET.Element, value: float) -> None:
    """Turns a joint into a fixed joint at ``value`` [rad or m], keeping the child's pose."""
    kind = j.get("type")
    motion = np.eye(4)
    if kind in ("revolute", "continuous"):
        motion[:3, :3] = pin.AngleAxis(value, _axis(j)).matrix()
    elif kind == "prismatic":
        motion[:3, 3] = _axis(j) * value
    elif kind != "fixed":
        raise URDFError(str(j.get("name")), f"cannot lock a joint of type {kind!r}")
    _set_origin(j, _origin(j) @ motion)
    j.set("type", "fixed")
    for tag in _MOVING_JOINT_TAGS:
        for e in j.findall(tag):
            j.remove(e)


def _limit(j: ET.Element, *, wide: bool) -> None:
    """Gives a joint a complete ``<limit>``.

    Bounds ±WIDE_LIMIT when ``wide`` or when they are missing; a default effort and velocity
    where they are missing.
    """
    lim = j.find("limit")
    if lim is None:
        lim = ET.SubElement(j, "limit")
    if wide or lim.get("lower") is None or lim.get("upper") is None:
        lim.set("lower", repr(-WIDE_LIMIT))
        lim.set("upper", repr(WIDE_LIMIT))
    lim.set("effort", lim.get("effort") or repr(_DEFAULT_EFFORT))
    lim.set("velocity", lim.get("velocity") or repr(_DEFAULT_VELOCITY))


def normalize_joints(robot: ET.Element, locked: Mapping[str, float]) -> dict[str, float]:
    """Locks the requested and the mimic joints and makes every moving joint one-DoF-bounded.

    ``continuous`` joints become ``revolute`` with limits ±:data:`WIDE_LIMIT`; revolute and
    prismatic joints without bounds get the same; a missing effort or velocity limit gets a
    default.

    Args:
        robot: The ``<robot>`` element, changed in place.
        locked: Joint name -> value [rad or m] to lock at.

    Returns:
        The joints locked, with their values [rad or m] (mimic joints at 0).

    Raises:
        JointNotFoundError: If a joint in ``locked`` does not exist.
        URDFError: For a ``floating`` or ``planar`` joint.
    """
    names = [str(j.get("name")) for j in robot.findall("joint")]
    for name in locked:
        if name not in names:
            raise JointNotFoundError(name, names)
    applied: dict[str, float] = {}
    for j in robot.findall("joint"):
        name, kind = str(j.get("name")), j.get("type")
        if name in locked:
            _lock(j, float(locked[name]))
            applied[name] = float(locked[name])
        elif j.find("mimic") is not None:
            _lock(j, 0.0)
            applied[name] = 0.0
        elif kind == "continuous":
            j.set("type", "revolute")
            _limit(j, wide=True)
        elif kind in ("floating", "planar"):
            raise URDFError(str(robot.get("name")), f"joint {name!r} of type {kind!r} is not "
                            "supported: the base's planar motion is added as joints base_x, "
                            "base_y, base_theta")
        elif kind in ("revolute", "prismatic"):
            _limit(j, wide=False)
    return applied


def _new_joint(name: str, kind: str, parent: str, child: str, origin: np.ndarray,
               axis: tuple[float, float, float] | None = None) -> ET.Element:
    j = ET.Element("joint", name=name, type=kind)
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    _set_origin(j, origin)
    if axis is not None:
        ET.SubElement(j, "axis", xyz=_text(axis))
        ET.SubElement(j, "limit", lower=repr(-WIDE_LIMIT), upper=repr(WIDE_LIMIT),
                      effort=repr(1.0e4), velocity=repr(100.0))
    return j


def add_planar_root(robot: ET.Element) -> None:
    """Puts the planar root above the robot's root link, in place.

    world -> base_x (prismatic along x) -> base_y (prismatic along y) -> base_theta (revolute
    about z) -> the root link.

    Raises:
        URDFError: If a name the root needs is taken, or the tree has no single root.
    """
    root = root_link(robot)
    existing = ({str(j.get("name")) for j in robot.findall("joint")}
                | {str(lk.get("name")) for lk in robot.findall("link")})
    for n in (*BASE_JOINTS, "world", "base_x_link", "base_y_link"):
        if n in existing:
            raise URDFError(str(robot.get("name")),
                            f"the name {n!r} is reserved for the planar base root")
    eye = np.eye(4)
    new = [ET.Element("link", name="world"), ET.Element("link", name="base_x_link"),
           ET.Element("link", name="base_y_link"),
           _new_joint("base_x", "prismatic", "world", "base_x_link", eye, (1.0, 0.0, 0.0)),
           _new_joint("base_y", "prismatic", "base_x_link", "base_y_link", eye, (0.0, 1.0, 0.0)),
           _new_joint("base_theta", "revolute", "base_y_link", root, eye, (0.0, 0.0, 1.0))]
    for k, e in enumerate(new):
        robot.insert(k, e)


def mount(base: ET.Element, arm: ET.Element, mount_link: str, prefix: str) -> None:
    """Attaches ``arm``'s root link to ``base``'s ``mount_link`` with a fixed joint, in place.

    An empty root link (no inertial, no visual) with one fixed joint out of it (UR5's
    ``world -> base_link``) is dropped, and that joint's origin becomes the mount's. Arm link
    and joint names that clash with the base's get ``prefix``. Arm materials whose names the
    base does not define are added.

    Args:
        base: The base's ``<robot>`` element, changed in place.
        arm: The arm's ``<robot>`` element (not changed).
        mount_link: The base link the arm is attached to.
        prefix: Prepended to clashing arm names.

    Raises:
        URDFError: If the base has no link ``mount_link``.
    """
    if _link(base, mount_link) is None:
        raise URDFError(str(base.get("name")), f"the base has no mount link {mount_link!r}")
    links = [copy.deepcopy(e) for e in arm.findall("link")]
    joints = [copy.deepcopy(e) for e in arm.findall("joint")]
    root = root_link(arm)
    mount_origin = np.eye(4)
    root_el = next(lk for lk in links if lk.get("name") == root)
    if root_el.find("inertial") is None and root_el.find("visual") is None:
        outs = [j for j in joints if _parent(j) == root]
        if len(outs) == 1 and outs[0].get("type") == "fixed":
            mount_origin = _origin(outs[0])
            links.remove(root_el)
            joints.remove(outs[0])
            root = _child(outs[0])
    taken = ({str(lk.get("name")) for lk in base.findall("link")}
             | {str(j.get("name")) for j in base.findall("joint")})
    clash = ({str(lk.get("name")) for lk in links} | {str(j.get("name")) for j in joints}) & taken
    if clash:
        ren = {n: prefix + n for n in clash}
        for e in (*links, *joints):
            e.set("name", ren.get(str(e.get("name")), str(e.get("name"))))
        for j in joints:
            for tag in ("parent", "child"):
                ref = j.find(tag)
                assert ref is not None  # checked on reading
                ref.set("link", ren.get(str(ref.get("link")), str(ref.get("link"))))
        root = ren.get(root, root)
    known = {m.get("name") for m in base.findall("material")}
    for m in arm.findall("material"):
        if m.get("name") not in known:
            base.append(copy.deepcopy(m))
    base.extend(links)
    base.append(_new_joint("arm_mount_fixed", "fixed", mount_link, root, mount_origin))
    base.extend(joints)


# -- inertials and geometry -----------------------------------------------------------------------


def body_links(robot: ET.Element, joint: str) -> list[str]:
    """The links of joint ``joint``'s body, the child link first.

    The child link and the links fixed to it (through fixed joints only): the links Pinocchio
    merges into that joint's body.
    """
    fixed_children: dict[str, list[str]] = {}
    for j in robot.findall("joint"):
        if j.get("type") == "fixed":
            fixed_children.setdefault(_parent(j), []).append(_child(j))
    out = [child_link(robot, joint)]
    k = 0
    while k < len(out):
        out.extend(fixed_children.get(out[k], []))
        k += 1
    return out


def scale_inertials(robot: ET.Element, mass_scale: float, inertia_scale: float,
                    links: Iterable[str] | None = None) -> None:
    """Scales link masses [kg] and rotational inertias [kg m^2] in place.

    Each link's ``<mass value>`` is multiplied by ``mass_scale`` and its ``<inertia>`` (about
    the link's centre of mass) by ``inertia_scale``; centres of mass stay.

    Args:
        robot: The ``<robot>`` element, changed in place.
        mass_scale: Factor on masses [-], > 0.
        inertia_scale: Factor on rotational inertias [-], > 0.
        links: The links to scale; None for every link.
    """
    chosen = None if links is None else set(links)
    for lk in robot.findall("link"):
        if chosen is not None and lk.get("name") not in chosen:
            continue
        inertial = lk.find("inertial")
        if inertial is None:
            continue
        mass = inertial.find("mass")
        if mass is not None and mass.get("value") is not None:
            mass.set("value", repr(float(str(mass.get("value"))) * mass_scale))
        inertia = inertial.find("inertia")
        if inertia is not None:
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if inertia.get(key) is not None:
                    inertia.set(key, repr(float(str(inertia.get(key))) * inertia_scale))


def wheel_radius(robot: ET.Element, link: str) -> float | None:
    """The radius [m] of a link's first cylinder or sphere, or None when it has neither.

    Collision geometry is searched first, then visual geometry.
    """
    lk = _link(robot, link)
    if lk is None:
        return None
    for kind in ("collision", "visual"):
        for g in lk.findall(f"{kind}/geometry"):
            shape = g.find("cylinder")
            if shape is None:
                shape = g.find("sphere")
            if shape is not None and shape.get("radius") is not None:
                return float(str(shape.get("radius")))
    return None


# -- writing --------------------------------------------------------------------------------------


def to_xml(robot: ET.Element) -> str:
    """The robot as URDF text: its materials, links and joints, indented.

    Other top-level elements (``<transmission>``, ``<gazebo>``) are left out: the text describes
    exactly the model that is simulated.
    """
    out = ET.Element("robot", name=str(robot.get("name", "robot")))
    for tag in ("material", "link", "joint"):
        out.extend(copy.deepcopy(e) for e in robot.findall(tag))
    ET.indent(out, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(out, encoding="unicode") + "\n"
