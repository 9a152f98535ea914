"""Checks of a URDF document before yourdfpy and Pinocchio read it.

Non-finite numbers, negative masses, zero axes, inverted limits, incomplete inertials and
geometries; physically invalid inertias (a warning); mesh references that leave the URDF's
folder or a package root (refused). Every check raises a
:class:`~mobman_pin.exceptions.URDFError` naming the link or joint. The checks read the XML
elements that :func:`~mobman_pin.robot.urdf.parse_urdf` gives (lxml elements; the standard
library's ``xml.etree`` elements have the same interface).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mobman_pin.exceptions import URDFError, warn

__all__ = ["MAX_LINKS", "MAX_MOVING_JOINTS", "MAX_URDF_BYTES", "XmlElement", "check_inertials",
           "check_mesh_paths", "check_robot_size", "check_urdf_size", "check_urdf_tree", "parse_robot_xml",
           "urdf_byte_limit"]

MAX_URDF_BYTES = 32_000_000
"""Largest URDF text read [B] (32 MB; TIAGo's is 0.2 MB). Raise with MOBMAN_MAX_URDF_BYTES."""

MAX_LINKS = 1000
"""Most links (and joints) a URDF may have. Pinocchio's URDF reader recurses along the tree and
crashed the process (segmentation fault) on chains of 5000 links here. Raise with
MOBMAN_MAX_LINKS."""

MAX_MOVING_JOINTS = 200
"""Most moving (non-fixed) joints. Pinocchio's ``Data`` grows about as the cube of the number of
degrees of freedom (measured with pin 4.1: +68 MB at 100, +513 MB at 200, +1.7 GB at 300, out of
memory under 8 GB at 500), and a run builds several. Raise with MOBMAN_MAX_MOVING_JOINTS."""

XmlElement = Any
"""An XML element of a URDF document (lxml ships no type information): ``tag``, ``get``,
``find``, ``findall``, ``iter``."""

_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
_SHAPE_KEYS = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",),
               "mesh": ("filename",)}


def parse_robot_xml(data: bytes, source: str, what: str = "it", kind: str = "URDF") -> XmlElement:
    """The ``<robot>`` root of URDF or SRDF XML, parsed safely.

    lxml expands no entity, reads nothing from the network, keeps libxml2's size limits.

    Raises:
        URDFError: Naming ``source``: the XML does not parse or declares entities (an
            entity-expansion bomb, an external entity), or its root is not ``<robot>``;
            ``what`` ("it", "the SRDF") and ``kind`` ("URDF", "SRDF") name it in the message.
    """
    from lxml import etree  # type: ignore[import-untyped]

    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False,
                             load_dtd=False, remove_pis=True)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        raise URDFError(source, f"{what} does not parse (XML error: {e})") from None
    dtd = root.getroottree().docinfo.internalDTD
    if dtd is not None and any(True for _ in dtd.iterentities()):
        raise URDFError(source, f"{what} does not parse (XML error: it declares XML entities "
                                f"(<!ENTITY ...>), which a {kind} needs none of; write their "
                                f"values out and remove the DOCTYPE)")
    if root.tag != "robot":
        raise URDFError(source, f"the root element is <{root.tag}>, not <robot>")
    return root


# -- sizes ----------------------------------------------------------------------------------------


def _limit(name: str, default: int) -> int:
    """A size limit: the environment variable ``name`` if a positive integer, else ``default``."""
    text = os.environ.get(name, "").strip()
    return int(text) if text.isdigit() and int(text) > 0 else default


def urdf_byte_limit() -> int:
    """The largest URDF text read [B]: MOBMAN_MAX_URDF_BYTES, else :data:`MAX_URDF_BYTES`."""
    return _limit("MOBMAN_MAX_URDF_BYTES", MAX_URDF_BYTES)


def check_urdf_size(size: int, source: str) -> None:
    """Refuses a URDF text above the size limit, before it is read or parsed.

    Args:
        size: the text's size [B].
        source: how to name the URDF in the message.

    Raises:
        URDFError: the size and the limit, and how to raise it.
    """
    limit = urdf_byte_limit()
    if size > limit:
        raise URDFError(source, f"it is {size:,} bytes, above the limit of {limit:,} bytes for a "
                                f"URDF (set MOBMAN_MAX_URDF_BYTES=<bytes> to raise it)")


def check_robot_size(robot: XmlElement, source: str) -> None:
    """Refuses a URDF with more links or moving joints than the limits, before Pinocchio.

    Args:
        robot: the ``<robot>`` element.
        source: how to name the URDF in the message.

    Raises:
        URDFError: the count, the limit, why it exists and how to raise it.
    """
    links = len(robot.findall("link"))
    joints = robot.findall("joint")
    max_links = _limit("MOBMAN_MAX_LINKS", MAX_LINKS)
    if max(links, len(joints)) > max_links:
        raise URDFError(source, f"it has {links} links and {len(joints)} joints, above the limit "
                                f"of {max_links} (Pinocchio's URDF reader crashes the process "
                                f"on very deep trees; set MOBMAN_MAX_LINKS=<n> to raise it)")
    moving = sum(1 for j in joints if j.get("type") != "fixed")
    max_moving = _limit("MOBMAN_MAX_MOVING_JOINTS", MAX_MOVING_JOINTS)
    if moving > max_moving:
        raise URDFError(source, f"it has {moving} moving joints, above the limit of "
                                f"{max_moving} (Pinocchio's data grows as the cube of the "
                                f"degrees of freedom: 300 take 1.7 GB each, and a run builds "
                                f"several; set MOBMAN_MAX_MOVING_JOINTS=<n> to raise it)")


# -- URDF numbers ---------------------------------------------------------------------------------


def _numbers(text: str | None, n: int | None, what: str, source: str) -> list[float] | None:
    if text is None:
        return None
    try:
        vals = [float(x) for x in text.split()]
    except ValueError:
        raise URDFError(source, f"{what} must be numbers, got {text!r}") from None
    if n is not None and len(vals) != n:
        raise URDFError(source, f"{what} must be {n} numbers, got {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise URDFError(source, f"{what} must be finite numbers, got {text!r}")
    return vals


def _check_origin(e: XmlElement | None, what: str, source: str) -> None:
    if e is None:
        return
    o = e.find("origin")
    if o is not None:
        _numbers(o.get("xyz"), 3, f"{what}: <origin xyz>", source)
        _numbers(o.get("rpy"), 3, f"{what}: <origin rpy>", source)


def check_urdf_tree(robot: XmlElement, source: str) -> None:
    """Refuses non-finite or out-of-range numbers and incomplete elements in a URDF tree.

    Joint origins, axes (also of length zero) and limits (lower <= upper, effort and velocity
    >= 0); link masses (finite, >= 0), inertias and inertial, visual and collision origins;
    geometry sizes (finite, > 0). An ``<inertial>`` needs ``<mass value>`` and ``<inertia>``
    with all six entries; a ``<visual>`` or ``<collision>`` needs a ``<geometry>`` of one
    shape (box, cylinder, sphere or mesh) with its attributes. (A URDF reader fills missing
    inertia entries with defaults, or skips the element with a message on the console: refused
    here instead, naming the link.)

    Raises:
        URDFError: naming the joint or link and the attribute.
    """
    for j in robot.findall("joint"):
        name = str(j.get("name"))
        what = f"joint {name!r}"
        _check_origin(j, what, source)
        a = j.find("axis")
        if a is not None and a.get("xyz") is not None:
            ax = _numbers(a.get("xyz"), 3, f"{what}: <axis xyz>", source)
            assert ax is not None
            if j.get("type") != "fixed" and math.sqrt(sum(x * x for x in ax)) < 1e-12:
                raise URDFError(source, f"{what}: <axis xyz={a.get('xyz')!r}> has zero length; "
                                        "give the direction the joint turns or slides about")
        lim = j.find("limit")
        if lim is not None:
            vals = {}
            for key in ("lower", "upper", "effort", "velocity"):
                v = _numbers(lim.get(key), 1, f"{what}: <limit {key}>", source)
                if v is not None:
                    vals[key] = v[0]
            for key in ("effort", "velocity"):
                if vals.get(key, 0.0) < 0:
                    raise URDFError(source, f"{what}: <limit {key}={vals[key]!r}> is negative; "
                                            "limits are magnitudes (>= 0)")
            if "lower" in vals and "upper" in vals and vals["lower"] > vals["upper"] \
                    and j.get("type") in ("revolute", "prismatic"):
                raise URDFError(source, f"{what}: <limit lower={vals['lower']!r}> is above "
                                        f"upper={vals['upper']!r}; swap them")
        for tag in ("dynamics",):
            d = j.find(tag)
            if d is not None:
                for key in ("damping", "friction"):
                    _numbers(d.get(key), 1, f"{what}: <{tag} {key}>", source)
    for lk in robot.findall("link"):
        name = str(lk.get("name"))
        what = f"link {name!r}"
        inertial = lk.find("inertial")
        if inertial is not None:
            _check_origin(inertial, f"{what}: <inertial>", source)
            m = inertial.find("mass")
            if m is None or m.get("value") is None:
                raise URDFError(source, f"{what}: its <inertial> has no <mass value=...>; give "
                                        "the link's mass [kg] (or remove the <inertial>)")
            mv = _numbers(m.get("value"), 1, f"{what}: <mass value>", source)
            if mv is not None and mv[0] < 0:
                raise URDFError(source, f"{what}: <mass value={m.get('value')!r}> is "
                                        "negative; masses are >= 0 [kg]")
            i = inertial.find("inertia")
            missing = [k for k in _INERTIA_KEYS if i is None or i.get(k) is None]
            if missing:
                raise URDFError(source, f"{what}: its <inertial> has no <inertia "
                                        f"{' '.join(missing)}>; give all six entries "
                                        "ixx ixy ixz iyy iyz izz [kg m^2] (0 where zero)")
            for key in _INERTIA_KEYS:
                _numbers(i.get(key), 1, f"{what}: <inertia {key}>", source)
        for kind in ("visual", "collision"):
            for e in lk.findall(kind):
                _check_origin(e, f"{what}: <{kind}>", source)
                g = e.find("geometry")
                shapes = [c for c in (g if g is not None else []) if isinstance(c.tag, str)]
                if len(shapes) != 1 or shapes[0].tag not in _SHAPE_KEYS:
                    got = ", ".join(f"<{c.tag}>" for c in shapes) or "nothing"
                    raise URDFError(source, f"{what}: a <{kind}> needs a <geometry> of one "
                                            f"shape (box, cylinder, sphere or mesh), got {got}")
                for key in _SHAPE_KEYS[shapes[0].tag]:
                    if not shapes[0].get(key):
                        raise URDFError(source, f"{what}: <{kind}> <{shapes[0].tag}> has no "
                                                f"{key}=...")
                for shape in shapes:
                    for key in ("radius", "length", "size", "scale"):
                        if shape.get(key) is not None:
                            sizes = _numbers(shape.get(key), None,
                                             f"{what}: <{kind}> <{shape.tag} {key}>", source)
                            if sizes is not None and key != "scale" and \
                                    any(x <= 0 for x in sizes):
                                raise URDFError(source, f"{what}: <{kind}> <{shape.tag} "
                                                        f"{key}={shape.get(key)!r}> must be > 0")


# -- inertias -------------------------------------------------------------------------------------


def _marked_massless(inertial: XmlElement) -> bool:
    return any(callable(c.tag) and "massless" in (c.text or "").lower() for c in inertial.iter())


def check_inertials(robot: XmlElement, source: str) -> None:
    """Warns (:class:`MobmanWarning`) about inertias that are not physically valid.

    A link's rotational inertia about its centre of mass must have principal moments >= 0 that
    satisfy the triangle inequality (each at most the sum of the other two). A link of zero mass
    with a non-zero inertia (the paper's wheels) warns unless its ``<inertial>`` holds a comment
    with the word "massless" (``<!-- massless on purpose: ... -->``), saying it is deliberate.
    Within :func:`strict` each warning is an error.
    """
    import numpy as np

    for lk in robot.findall("link"):
        inertial = lk.find("inertial")
        if inertial is None:
            continue
        name = str(lk.get("name"))
        i = inertial.find("inertia")
        m = inertial.find("mass")
        mass = float(str(m.get("value"))) if m is not None and m.get("value") is not None else 0.0
        if i is None:
            continue
        g = {k: float(str(i.get(k, "0"))) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        mat = np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]],
                        [g["ixz"], g["iyz"], g["izz"]]])
        lam = np.linalg.eigvalsh(mat)
        scale = max(float(np.abs(lam).max()), 1e-300)
        tol = 1e-6 * scale + 1e-10  # round-off of the URDF's printed digits
        if lam.min() < -tol:
            warn(f"URDF {source!r}: link {name!r} has a negative principal moment of inertia "
                 f"(principal moments {', '.join(f'{x:.3g}' for x in lam)} kg m^2): not physically valid")
        elif lam[2] > lam[0] + lam[1] + tol:
            warn(f"URDF {source!r}: link {name!r}: its inertia breaks the triangle inequality "
                 f"(principal moments {', '.join(f'{x:.3g}' for x in lam)} kg m^2: the largest exceeds "
                 f"the sum of the other two): not physically valid")
        if mass == 0.0 and scale > 1e-300 and not _marked_massless(inertial):
            warn(f"URDF {source!r}: link {name!r} has zero mass but a non-zero inertia; if that "
                 f"is deliberate (the paper's wheels), say so with a comment containing "
                 f"'massless' inside its <inertial>")


# -- meshes ---------------------------------------------------------------------------------------


def _inside(p: Path, roots: Sequence[Path]) -> bool:
    return any(p == r or r in p.parents for r in roots)


def _resolve(path: Path, link: XmlElement, fn: str, source: str) -> Path:
    """``path.resolve()``, with a symbolic-link loop refused by name."""
    try:
        return path.resolve()
    except (RuntimeError, OSError) as e:  # "Symlink loop from ..." (Python 3.11), ELOOP
        raise URDFError(source, f"link {link.get('name')!r}: the mesh {fn!r} cannot be "
                                f"resolved ({e}); a symbolic-link loop? refused") from None


def check_mesh_paths(robot: XmlElement, source: str, urdf_dir: str | os.PathLike[str] | None,
                     package_dirs: Sequence[str | os.PathLike[str]] = ()) -> None:
    """Refuses mesh references that resolve outside the URDF's folder and the package roots.

    ``package://NAME/rest`` resolves under ``<dir>/NAME`` for each package folder; ``file://``
    and plain paths resolve against the URDF's folder. After resolving ``..`` and symbolic
    links, the file must lie inside the URDF's folder or one of the package folders (so that a
    replay embeds only files the robot description legitimately names).

    Raises:
        URDFError: naming the link and the mesh path.
    """
    roots = [Path(d).resolve() for d in package_dirs]
    base = Path(urdf_dir).resolve() if urdf_dir is not None else None
    if base is not None:
        roots.append(base)
    for lk in robot.findall("link"):
        for mesh in lk.iter("mesh"):
            fn = mesh.get("filename")
            if not fn:
                continue
            if fn.startswith("package://"):
                # package:///pkg/rest (TALOS v2): Pinocchio joins the rest to each package
                # folder as text, so a leading slash is no absolute path
                rest = fn[len("package://"):].lstrip("/")
                if ".." in Path(rest).parts:
                    ok = False
                else:
                    cands = [_resolve(Path(d) / rest, lk, fn, source) for d in package_dirs]
                    ok = not cands or any(_inside(c, roots) for c in cands)
            else:
                rel = fn[len("file://"):] if fn.startswith("file://") else fn
                p = Path(rel)
                c = _resolve(p if p.is_absolute() or base is None else base / p, lk, fn, source)
                ok = _inside(c, roots)
            if not ok:
                raise URDFError(source, f"link {lk.get('name')!r}: the mesh {fn!r} resolves "
                                        f"outside the URDF's folder and the package folders "
                                        f"({', '.join(map(str, roots)) or 'none'}); refused")
