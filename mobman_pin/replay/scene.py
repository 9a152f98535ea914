"""The replay's scene as meshcat commands.

The robot's visual geometry, the contact surface, the desired base path, the force arrow and
the camera.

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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import meshcat.commands as mc
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.path import Path as ScenePath

__all__ = [
    "ROBOT_PATH",
    "JointGeometry",
    "arrow_commands",
    "camera_commands",
    "path_commands",
    "plane_commands",
    "robot_commands",
]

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


def _phong(key: str, rgba: Sequence[float]) -> mg.MeshPhongMaterial:
    color, alpha = _color(rgba)
    extra = {"depthWrite": False} if alpha < 1.0 else {}
    return _named(mg.MeshPhongMaterial(color=color, opacity=alpha, transparent=alpha < 1.0,
                                       side=2, **extra), "material", key)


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


def robot_commands(model: pin.Model, geom_model: pin.GeometryModel) -> JointGeometry:
    """The robot's visual geometry as one meshcat set_object per joint.

    Args:
        model: The Pinocchio model.
        geom_model: Its visual geometry model.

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
"""Scene path of the force arrow (a unit arrow along +y, scaled along y by the animation)."""


def arrow_commands(T0: np.ndarray) -> list[Any]:
    """The force arrow at pose ``T0`` (4x4, its y axis scaled by the length [m]).

    A unit arrow along +y: shaft 0.8 and head 0.2, each a meshcat cylinder under the arrow's
    node (the node the animation moves and scales).
    """
    material = _phong("arrow", (0.9, 0.15, 0.1, 1.0))
    parts = {"shaft": (mg.Cylinder(0.8, 0.008), 0.4),
             "head": (mg.Cylinder(0.2, radiusTop=0.0, radiusBottom=0.022), 0.9)}
    out: list[Any] = [mc.SetTransform(T0, ScenePath(ARROW_PATH))]
    for name, (geom, y) in parts.items():
        geom.radialSegments = 16
        path = ScenePath((*ARROW_PATH, name))
        T = np.eye(4)
        T[1, 3] = y
        out += [mc.SetObject(_named(mg.Mesh(_named(geom, "geometry", f"arrow_{name}"), material),
                                    "object", f"arrow_{name}"), path=path),
                mc.SetTransform(T, path)]
    return out


def camera_commands(points: np.ndarray) -> list[Any]:
    """Orbit the camera about the centre of ``points`` [m], far enough to see them all."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    d = float(np.clip(0.9 * np.linalg.norm(hi - lo), 1.2, 10.0))  # camera distance [m]
    T = np.eye(4)
    T[:3, 3] = 0.5 * (lo + hi)
    # The camera position is given in meshcat's "rotated" (y-up) frame: world (x, -z, y).
    position = [float(v) for v in d * np.array([0.8, 0.5, 0.6]) / 1.118]
    return [mc.SetTransform(T, ScenePath(("Cameras", "default"))),
            mc.SetProperty("position", position,
                           ScenePath(("Cameras", "default", "rotated", "<object>")))]
