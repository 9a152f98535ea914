"""The replay's scene as meshcat commands.

The robot's visual geometry, the contact surface, the desired base path, the contact-point
marker and the force arrow (both drawn on top of everything), and the camera framing.

Every object is a meshcat object (:mod:`meshcat.geometry` geometries, materials and objects,
:mod:`meshcat.commands` set_object / set_transform / set_property, :class:`meshcat.path.Path`),
lowered with meshcat's own ``lower()``. Two things are added on top:

* :class:`_JointGroup`: a meshcat object holding every geometry that moves with one Pinocchio
  joint, as one three.js Group, so that the geometry of a joint is one scene-tree node (the node
  the animation moves) and a mesh used twice in it is stored once;
* deterministic uuids (meshcat draws random ones), so the same run gives the same page.

The robot's meshes are read from Pinocchio's geometry model (``pin.buildGeomFromUrdfString``,
meshes resolved through ``package://`` and ``package_dirs``): the BVH models' vertices (with the
URDF mesh ``scale`` applied) and triangles become meshcat ``TriangularMeshGeometry``; the URDF
primitives (box, cylinder, sphere) become meshcat's primitives.
"""

from __future__ import annotations

import re
import uuid
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from mobman_pin.replay import _meshcat  # noqa: F401  (first: meshcat without its import warning)

# isort: split

import meshcat.commands as mc
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.path import Path as ScenePath

__all__ = ["ARROW_PATH", "MARKER_PATH", "ROBOT_PATH", "JointGeometry", "arrow_commands",
           "camera_framing", "geometry_boxes", "marker_commands", "path_commands", "plane_commands",
           "robot_bounds", "robot_commands"]

ROBOT_PATH = ("meshcat", "robot")
"""Scene path of the robot; each joint's geometry is a child node of it."""

_PLANE_THICKNESS = 0.004  # [m]
_PLANE_MARGIN = 0.25  # [m] around the contact points, each side
_PLANE_MIN_SIZE = 0.6  # [m]
_PATH_HEIGHT = 0.002  # [m] above the ground, so the line is not hidden by the grid
_EXT_UINT16 = 0x14  # msgpack extension code of a Uint16Array in meshcat's decoder
_NS = uuid.UUID("6d6f626d-616e-2d70-696e-7265706c6179")  # uuid5 namespace: deterministic HTML

# three.js cylinders are along +y, URDF cylinders along +z.
_CYLINDER_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


def _uid(*key: object) -> str:
    return str(uuid.uuid5(_NS, "/".join(str(k) for k in key)))


def _named(element: Any, *key: object) -> Any:
    """Gives a meshcat scene element a uuid derived from ``key`` instead of a random one."""
    element.uuid = _uid(*key)
    return element


def safe_name(prefix: str, name: str) -> str:
    """A three.js node name: three.js' PropertyBinding reserves ``[ ] . : /``."""
    return prefix + re.sub(r"[^A-Za-z0-9_-]", "_", name)


def _color(rgba: Sequence[float]) -> tuple[int, float]:
    r, g, b, a = (float(np.clip(c, 0.0, 1.0)) for c in rgba)
    return (round(r * 255) << 16) | (round(g * 255) << 8) | round(b * 255), a


def _phong(key: str, rgba: Sequence[float], on_top: bool = False) -> mg.MeshPhongMaterial:
    """A Phong material.

    With ``on_top`` it is drawn over everything: no depth test, in the transparent pass, which
    three.js draws last.
    """
    color, alpha = _color(rgba)
    extra: dict[str, Any] = {"depthWrite": False} if alpha < 1.0 else {}
    if on_top:
        extra = {"depthTest": False, "depthWrite": False}
    return _named(mg.MeshPhongMaterial(color=color, opacity=alpha,
                                       transparent=alpha < 1.0 or on_top, side=2, **extra),
                  "material", key)


class _OnTopMesh(mg.Mesh):
    """A meshcat Mesh drawn after the rest of the scene (three.js ``renderOrder``)."""

    def __init__(self, geometry: mg.Geometry, material: mg.Material, render_order: int = 10):
        super().__init__(geometry, material)
        self.render_order = render_order

    def lower(self) -> dict[str, Any]:
        """The three.js JSON, with ``renderOrder``."""
        data: dict[str, Any] = super().lower()
        data["object"]["renderOrder"] = self.render_order
        return data


# -- robot ----------------------------------------------------------------------------------------


@dataclass
class _Child:
    name: str
    geometry: mg.Geometry
    material: mg.Material
    matrix: np.ndarray  # 4x4 pose in the joint frame, with the geometry's intrinsic transform


class _JointGroup(mg.Object):
    """The geometries that move with one joint, as one three.js Group (a meshcat Object)."""

    _type = "Group"

    def __init__(self, name: str, children: list[_Child]):
        mg.SceneElement.__init__(self)
        self.uuid = _uid("group", name)
        self.name = name
        self.children = children

    def lower(self) -> dict[str, Any]:
        """The three.js JSON of the group; each geometry and material is stored once."""
        data: dict[str, Any] = {"metadata": {"version": 4.5, "type": "Object"},
                                "geometries": [], "materials": []}
        stored: set[str] = set()
        children = []
        for c in self.children:
            for element in (c.geometry, c.material):
                if element.uuid not in stored:
                    element.lower_in_object(data)
                    stored.add(element.uuid)
            children.append({"uuid": _uid("object", self.name, c.name), "type": "Mesh",
                             "name": c.name, "geometry": c.geometry.uuid,
                             "material": c.material.uuid,
                             "matrix": [float(x) for x in c.matrix.T.ravel()]})
        data["object"] = {"uuid": self.uuid, "type": self._type, "name": self.name,
                          "matrix": [float(x) for x in np.eye(4).ravel()], "children": children}
        return data


def _primitive(go: pin.GeometryObject) -> tuple[str, mg.Geometry, np.ndarray] | None:
    """(key, meshcat geometry, intrinsic 4x4) of a URDF primitive, or None."""
    import coal

    g = go.geometry
    if isinstance(g, coal.Box):
        size = [float(2.0 * h) for h in g.halfSide]
        key = "box:" + ",".join(f"{s:.9g}" for s in size)
        return key, _named(mg.Box(size), "geometry", key), np.eye(4)
    if isinstance(g, coal.Cylinder):
        r, h = float(g.radius), float(2.0 * g.halfLength)
        key = f"cylinder:{r:.9g},{h:.9g}"
        return key, _named(mg.Cylinder(h, r), "geometry", key), _CYLINDER_TO_Z
    if isinstance(g, coal.Sphere):
        key = f"sphere:{float(g.radius):.9g}"
        return key, _named(mg.Sphere(float(g.radius)), "geometry", key), np.eye(4)
    return None


class _TriangleMesh(mg.TriangularMeshGeometry):
    """A meshcat triangle mesh with uint16 triangle indices below 65536 vertices.

    meshcat always writes uint32 indices; uint16 halves the index data of most meshes.
    """

    def lower(self, object_data: Any) -> dict[str, Any]:
        """The three.js BufferGeometry JSON."""
        data: dict[str, Any] = super().lower(object_data)
        if len(self.vertices) < 2**16:
            data["data"]["index"] = {"itemSize": 1, "type": "Uint16Array", "normalized": False,
                                     "array": umsgpack.Ext(_EXT_UINT16,
                                                           self.faces.astype("<u2").tobytes())}
        return data


def _triangle_mesh(go: pin.GeometryObject, key: str) -> _TriangleMesh | None:
    """A meshcat triangle mesh from Pinocchio's BVH model (URDF mesh scale included), or None.

    The page computes the normals once (meshes are stored without them).
    """
    g = go.geometry
    if not hasattr(g, "num_tris") or g.num_tris == 0:
        return None
    vertices = np.asarray(g.vertices(), dtype=float)
    faces = np.array([[t[0], t[1], t[2]] for t in (g.tri_indices(i) for i in range(g.num_tris))],
                     dtype=np.int64)
    return _named(_TriangleMesh(vertices, faces), "geometry", key)


@dataclass
class JointGeometry:
    """The robot's geometry, grouped by the Pinocchio joint it moves with.

    Attributes:
        groups: Joint id -> scene node name of that joint's geometry (joint 0, the world, too).
        commands: The meshcat set_object commands, one per joint group.
        counts: Numbers of geometry objects, unique geometries and materials drawn.
    """

    groups: dict[int, str]
    commands: list[Any] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def path(self, joint_id: int) -> ScenePath:
        """The scene path of a joint's geometry node."""
        return ScenePath((*ROBOT_PATH, self.groups[joint_id]))


def robot_commands(model: pin.Model, geom_model: pin.GeometryModel,
                   opacity: Mapping[int, float] | None = None) -> JointGeometry:
    """The robot's visual geometry as one meshcat set_object per joint.

    Args:
        model: The Pinocchio model.
        geom_model: Its visual geometry model.
        opacity: Joint id -> opacity in (0, 1] for the geometry that joint moves (e.g. large
            wheels drawn translucent so the arm behind them shows); the URDF colour's own
            alpha elsewhere.

    Returns:
        The joint groups and their set_object commands (placed at the identity; the caller
        sets each group's pose).
    """
    geometries: dict[str, mg.Geometry] = {}
    intrinsics: dict[str, np.ndarray] = {}
    materials: dict[str, mg.Material] = {}
    children: dict[int, list[_Child]] = {}
    n_objects = 0
    for k, go in enumerate(geom_model.geometryObjects):
        prim = _primitive(go)
        if prim is not None:
            key, geom, intrinsic = prim
        else:
            key = f"mesh:{go.meshPath}:" + ",".join(f"{s:.9g}" for s in go.meshScale)
            geom, intrinsic = geometries.get(key) or _triangle_mesh(go, key), np.eye(4)
            if geom is None:
                warnings.warn(f"replay: geometry {go.name!r} ({type(go.geometry).__name__}) is "
                              "not a box, cylinder, sphere or triangle mesh; not shown",
                              stacklevel=3)
                continue
        geometries.setdefault(key, geom)
        intrinsics.setdefault(key, intrinsic)
        rgba = [float(c) for c in go.meshColor]
        if opacity and int(go.parentJoint) in opacity:
            rgba[3] = min(rgba[3], float(opacity[int(go.parentJoint)]))
        mkey = ",".join(f"{c:.4g}" for c in rgba)
        material = materials.setdefault(mkey, _phong(mkey, rgba))
        children.setdefault(int(go.parentJoint), []).append(_Child(
            safe_name(f"g{k}_", go.name), geometries[key], material,
            go.placement.homogeneous @ intrinsics[key]))
        n_objects += 1
    groups = {j: safe_name(f"j{j}_", model.names[j]) for j in sorted(children)}
    out = JointGeometry(groups)
    out.commands = [mc.SetObject(_JointGroup(groups[j], children[j]), path=out.path(j))
                    for j in groups]
    out.counts = {"n_geometry_objects": n_objects, "n_unique_geometries": len(geometries),
                  "n_materials": len(materials)}
    return out


# -- extras ---------------------------------------------------------------------------------------


def plane_commands(normal: np.ndarray, offset: float, contact_points: np.ndarray | None
                   ) -> list[Any]:
    """The contact surface ``n · p = c`` (unit normal n, offset c [m]).

    A thin translucent box whose face lies on the plane, on the side opposite to n, covering
    the contact points [m], shape (N, 3) (or 1 m square without them).
    """
    R = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), normal).matrix()
    if contact_points is not None:
        local = (contact_points - offset * normal) @ R  # plane coordinates [m]
        lo, hi = local[:, :2].min(axis=0), local[:, :2].max(axis=0)
        size = np.maximum(hi - lo + 2.0 * _PLANE_MARGIN, _PLANE_MIN_SIZE)
        center = offset * normal + R[:, :2] @ (0.5 * (lo + hi))
    else:
        size = np.array([1.0, 1.0])
        center = offset * normal
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = center - 0.5 * _PLANE_THICKNESS * normal
    box = _named(mg.Box([float(size[0]), float(size[1]), _PLANE_THICKNESS]), "geometry", "plane")
    path = ScenePath(("meshcat", "contact_surface"))
    obj = _named(mg.Mesh(box, _phong("plane", (0.35, 0.55, 0.9, 0.35))), "object", "plane")
    return [mc.SetObject(obj, path=path), mc.SetTransform(T, path)]


def path_commands(base_path: np.ndarray) -> list[Any]:
    """The desired base path: a line through the xy points [m], just above the ground."""
    pts = np.column_stack([base_path, np.full(len(base_path), _PATH_HEIGHT)])
    line = mg.Line(_named(mg.PointsGeometry(pts.T.astype(np.float32)), "geometry", "base_path"),
                   _named(mg.LineBasicMaterial(color=0x1AB233, linewidth=2.0), "material",
                          "base_path"))
    return [mc.SetObject(_named(line, "object", "base_path"),
                         path=ScenePath(("meshcat", "desired_base_path")))]


ARROW_PATH = ("meshcat", "contact_force")
"""Scene path of the force arrow: a unit arrow along +y with a unit shaft radius, scaled by the
animation to (shaft radius, length, shaft radius) [m]."""

MARKER_PATH = ("meshcat", "contact_point")
"""Scene path of the contact-point marker (a sphere, moved by the animation)."""

_ARROW_COLOR = (0.9, 0.1, 0.05, 1.0)
_MARKER_COLOR = (1.0, 0.8, 0.0, 1.0)


def arrow_commands(T0: np.ndarray) -> list[Any]:
    """The force arrow at pose ``T0``.

    ``T0`` is 4x4, its y axis scaled by the length [m], its x and z axes by the shaft radius [m].

    A unit arrow along +y: a shaft of length 0.8 and radius 1, a head of length 0.2 and base
    radius 2.5, each a meshcat cylinder under the arrow's node (the node the animation moves
    and scales), drawn on top of the scene so that the robot never hides it.
    """
    material = _phong("arrow", _ARROW_COLOR, on_top=True)
    parts = {"shaft": (mg.Cylinder(0.8, 1.0), 0.4),
             "head": (mg.Cylinder(0.2, radiusTop=0.0, radiusBottom=2.5), 0.9)}
    out: list[Any] = [mc.SetTransform(T0, ScenePath(ARROW_PATH))]
    for name, (geom, y) in parts.items():
        geom.radialSegments = 16
        path = ScenePath((*ARROW_PATH, name))
        T = np.eye(4)
        T[1, 3] = y
        out += [mc.SetObject(_named(_OnTopMesh(_named(geom, "geometry", f"arrow_{name}"),
                                               material, render_order=11),
                                    "object", f"arrow_{name}"), path=path),
                mc.SetTransform(T, path)]
    return out


def marker_commands(position: np.ndarray, radius: float) -> list[Any]:
    """The contact-point marker, drawn on top of the scene.

    It is a sphere of ``radius`` [m] at ``position`` [m], shape (3,).
    """
    sphere = _named(mg.Sphere(float(radius)), "geometry", "contact_marker")
    obj = _named(_OnTopMesh(sphere, _phong("contact_marker", _MARKER_COLOR, on_top=True),
                            render_order=12), "object", "contact_marker")
    T = np.eye(4)
    T[:3, 3] = position
    return [mc.SetObject(obj, path=ScenePath(MARKER_PATH)), mc.SetTransform(T, ScenePath(MARKER_PATH))]


# -- bounds and camera ----------------------------------------------------------------------------


@dataclass
class GeometryBox:
    """A geometry object's box in its parent joint's frame.

    Attributes:
        joint: The parent joint id.
        corners: The 8 corners of its axis-aligned box in the geometry frame, placed in the
            joint frame [m], shape (8, 3).
    """

    joint: int
    corners: np.ndarray


def _local_box(go: pin.GeometryObject) -> tuple[np.ndarray, np.ndarray] | None:
    """(lo, hi) [m] of a geometry in its own frame, or None (an unknown geometry type)."""
    import coal

    g = go.geometry
    if isinstance(g, coal.Box):
        half = np.asarray(g.halfSide, float)
        return -half, half
    if isinstance(g, coal.Cylinder):
        r, h = float(g.radius), float(g.halfLength)
        return np.array([-r, -r, -h]), np.array([r, r, h])
    if isinstance(g, coal.Sphere):
        r = float(g.radius)
        return np.full(3, -r), np.full(3, r)
    if hasattr(g, "num_tris") and getattr(g, "num_vertices", 1) > 0:
        v = np.asarray(g.vertices(), dtype=float)
        if v.size:
            return v.min(axis=0), v.max(axis=0)
    return None


def geometry_boxes(geom_model: pin.GeometryModel) -> list[GeometryBox]:
    """The box of every box, cylinder, sphere and mesh geometry, in its joint's frame."""
    signs = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=float)
    out = []
    for go in geom_model.geometryObjects:
        box = _local_box(go)
        if box is None:
            continue
        lo, hi = box
        local = lo + signs * (hi - lo)
        M = go.placement
        out.append(GeometryBox(int(go.parentJoint), local @ M.rotation.T + M.translation))
    return out


def robot_bounds(model: pin.Model, boxes: Sequence[GeometryBox], q: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The world axis-aligned box of the robot's geometry at each configuration.

    Args:
        model: The Pinocchio model.
        boxes: From :func:`geometry_boxes`.
        q: Configurations [m, rad], shape (K, nq).

    Returns:
        (lo, hi) [m], each of shape (K, 3); the joint origins where there is no geometry.
    """
    data = model.createData()
    lo, hi = np.empty((len(q), 3)), np.empty((len(q), 3))
    for k, qk in enumerate(q):
        pin.forwardKinematics(model, data, qk)
        pts = [data.oMi[j].translation[None, :] for j in range(1, model.njoints)]
        pts += [b.corners @ data.oMi[b.joint].rotation.T + data.oMi[b.joint].translation
                for b in boxes]
        allp = np.concatenate(pts)
        lo[k], hi[k] = allp.min(axis=0), allp.max(axis=0)
    return lo, hi


#: The default view: from behind the robot's right, 30 degrees above its horizon (world frame).
DEFAULT_VIEW = (0.55, -0.72, 0.42)
_FOLLOW_RATIO = 1.8  # follow the robot when the run's extent is this many times its own size


def camera_framing(lo: np.ndarray, hi: np.ndarray, view_direction: Sequence[float] | np.ndarray,
                   frame_of: np.ndarray | None = None) -> dict[str, Any]:
    """Where the page's camera looks, so that the robot and the contact stay in view.

    The page moves its camera along ``view_direction`` until every corner of the sampled
    boxes is inside its field of view (for the window's aspect ratio), about either the whole
    run's centre (the camera stays put) or, when the run's extent is more than 1.8 times the
    robot's own, each frame's box centre (the camera follows the robot).

    Args:
        lo: The lower corner [m] of the box of the robot and the contact point at sampled
            frames, shape (K, 3).
        hi: The upper corner [m] of the same boxes, shape (K, 3).
        view_direction: From the target towards the camera (world frame, any length).
        frame_of: The animation frame of each sample, shape (K,) (for the track; default
            0 … K-1).

    Returns:
        JSON-able: ``center`` and ``radius`` [m] of the whole run's bounding sphere,
        ``direction`` (unit), ``follow`` (bool), ``track_frames``, ``track`` (each sample's
        box centre [m], for following), ``track_radius`` [m] (the largest sample's sphere)
        and ``boxes`` (each sample's ``[lo, hi]`` [m]: the page places the camera so that
        every corner of every box is in view).
    """
    d = np.asarray(view_direction, dtype=float)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-12:
        from mobman_pin.replay import ReplayError

        raise ReplayError(f"view_direction must be a nonzero 3-vector, got {view_direction}")
    glo, ghi = lo.min(axis=0), hi.max(axis=0)
    radius = max(0.5 * float(np.linalg.norm(ghi - glo)), 0.05)
    track = 0.5 * (lo + hi)
    track_radius = max(0.5 * float(np.max(np.linalg.norm(hi - lo, axis=1))), 0.05)
    frames = np.arange(len(lo)) if frame_of is None else np.asarray(frame_of, int)
    return {"center": [float(x) for x in 0.5 * (glo + ghi)], "radius": radius,
            "direction": [float(x) for x in d / np.linalg.norm(d)],
            "follow": bool(radius > _FOLLOW_RATIO * track_radius),
            "track_frames": [int(f) for f in frames],
            "track": [[round(float(x), 5) for x in c] for c in track],
            "track_radius": track_radius,
            "boxes": [[round(float(x), 4) for x in (*a, *b)] for a, b in zip(lo, hi, strict=True)]}
