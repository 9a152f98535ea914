"""Browser replay of a run: one self-contained meshcat HTML file, no server, no network.

The scene is built from the robot's URDF *visual* geometry through Pinocchio's geometry model
(``pin.buildGeomFromUrdfString``): meshes (.stl/.dae/.obj, resolved through ``package://`` and
``package_dirs``) as triangle meshes read from Pinocchio's loaded BVH models, and the URDF
primitives (box, cylinder, sphere) as three.js primitives. Extras: the contact surface (a thin
translucent box on the plane ``n · p = c``), the desired base path (a line in the ground plane),
and an arrow for the contact force ``λ_h`` [N] drawn at the contact point along the normal.

How the file stays small:

- The robot is one ``set_object`` whose three.js JSON holds each unique mesh (by file and scale)
  and each unique material once; every geometry object is one ``Mesh`` that references them, and
  the meshes of one Pinocchio joint hang under one group named after the joint.
- Vertices are float32 and triangle indices uint16/uint32 (msgpack typed-array extensions), not
  the mesh files' text (a UR5's COLLADA files are 6.7 MB of text, 1.2 MB as arrays).
- Only the joint groups are animated (position + quaternion tracks), with the frame times and
  values as float32 arrays, at ``fps`` frames per second (the logged samples are thinned).

The HTML follows ``meshcat.Visualizer.static_html()`` (meshcat's ``main.min.js`` inlined, the
scene as msgpack commands for ``viewer.handle_command_bytearray``) but needs no zmq server: the
commands are built here, base64-encoded into a JSON block, and decoded synchronously in order
(meshcat's own page uses ``fetch`` on data URLs, which gives no ordering guarantee).
"""

from __future__ import annotations

import base64
import html as _html
import importlib.util
import json
import os
import re
import uuid
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import umsgpack

from .exceptions import MobmanError
from .io import atomic_write_text

__all__ = [
    "DEFAULT_FPS",
    "ReplayError",
    "build_replay",
    "frame_indices",
    "replay_run",
    "save_replay",
]

DEFAULT_FPS = 25.0
"""Default frame rate of the replay animation [frames/s]."""

_PLANE_THICKNESS = 0.004  # [m]
_PLANE_MARGIN = 0.25  # [m] around the contact points, each side
_PLANE_MIN_SIZE = 0.6  # [m]
_ARROW_MAX_LENGTH = 0.3  # [m] length of the arrow at the largest |λ_h| (default scaling)
_PATH_HEIGHT = 0.002  # [m] above the ground, so the line is not hidden by the grid
_NS = uuid.UUID("6d6f626d-616e-2d70-696e-7265706c6179")  # uuid5 namespace: deterministic HTML

# msgpack extension codes of meshcat's decoder (msgpack-lite's typed arrays).
_EXT_UINT16 = 0x14
_EXT_UINT32 = 0x16
_EXT_FLOAT32 = 0x17


class ReplayError(MobmanError, ValueError):
    """Replay inputs with a wrong shape or value, or a geometry that cannot be shown."""


# -- low-level encoding ---------------------------------------------------------------------------


def _uid(*key: object) -> str:
    return str(uuid.uuid5(_NS, "/".join(str(k) for k in key)))


def _f32(x: np.ndarray) -> umsgpack.Ext:
    return umsgpack.Ext(_EXT_FLOAT32, np.ascontiguousarray(x, dtype="<f4").tobytes())


def _index(faces: np.ndarray, n_vertices: int) -> dict[str, Any]:
    if n_vertices < 2**16:
        data, code, name = faces.astype("<u2"), _EXT_UINT16, "Uint16Array"
    else:
        data, code, name = faces.astype("<u4"), _EXT_UINT32, "Uint32Array"
    return {"itemSize": 1, "type": name, "normalized": False,
            "array": umsgpack.Ext(code, np.ascontiguousarray(data).tobytes())}


def _matrix(T: np.ndarray) -> list[float]:
    """A 4x4 homogeneous matrix in three.js (column-major) order."""
    return [float(v) for v in np.asarray(T, dtype=float).T.ravel()]


def _material(key: str, rgba: Sequence[float], kind: str = "MeshPhongMaterial",
              **extra: Any) -> dict[str, Any]:
    r, g, b, a = (float(np.clip(c, 0.0, 1.0)) for c in rgba)
    color = (round(r * 255) << 16) | (round(g * 255) << 8) | round(b * 255)
    mat = {"uuid": _uid("material", key), "type": kind, "color": color, "opacity": a,
           "transparent": a < 1.0, "side": 2, "vertexColors": 0}
    if a < 1.0:
        mat["depthWrite"] = False
    mat.update(extra)
    return mat


def _mesh_object(name: str, geometry: dict[str, Any], material: dict[str, Any],
                 T: np.ndarray, kind: str = "Mesh") -> dict[str, Any]:
    return {"uuid": _uid("object", name), "type": kind, "name": name,
            "geometry": geometry["uuid"], "material": material["uuid"], "matrix": _matrix(T)}


def _scene_json(root: dict[str, Any], geometries: list[dict[str, Any]],
                materials: list[dict[str, Any]]) -> dict[str, Any]:
    return {"metadata": {"version": 4.5, "type": "Object"}, "geometries": geometries,
            "materials": materials, "object": root}


def _set_object(path: str, obj: dict[str, Any]) -> dict[str, Any]:
    return {"type": "set_object", "path": path, "object": obj}


def _set_transform(path: str, T: np.ndarray) -> dict[str, Any]:
    return {"type": "set_transform", "path": path, "matrix": _matrix(T)}


def _track(name: str, kind: str, n_frames: int, values: np.ndarray) -> dict[str, Any]:
    # Times are frame numbers; three.js AnimationClip.parse scales them by 1 / clip.fps.
    return {"name": name, "type": kind, "times": _f32(np.arange(n_frames)),
            "values": _f32(values.reshape(n_frames, -1))}


def _rot_from_y(direction: np.ndarray) -> np.ndarray:
    """A rotation that maps +y (the axis of three.js cylinders) onto ``direction``."""
    return pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), direction).matrix()


def _safe_name(prefix: str, name: str) -> str:
    # three.js PropertyBinding reserves [ ] . : / in node names.
    return prefix + re.sub(r"[^A-Za-z0-9_-]", "_", name)


# -- robot geometry -------------------------------------------------------------------------------


_CYLINDER_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


def _primitive(go: pin.GeometryObject) -> tuple[str, dict[str, Any], np.ndarray] | None:
    """(key, three.js geometry JSON, intrinsic 4x4) of a URDF primitive, or None."""
    import coal

    g = go.geometry
    if isinstance(g, coal.Box):
        size = [float(2.0 * h) for h in g.halfSide]
        key = "box:" + ",".join(f"{s:.9g}" for s in size)
        return key, {"uuid": _uid("geometry", key), "type": "BoxGeometry", "width": size[0],
                     "height": size[1], "depth": size[2]}, np.eye(4)
    if isinstance(g, coal.Cylinder):
        r, h = float(g.radius), float(2.0 * g.halfLength)
        key = f"cylinder:{r:.9g},{h:.9g}"
        return key, {"uuid": _uid("geometry", key), "type": "CylinderGeometry", "radiusTop": r,
                     "radiusBottom": r, "height": h, "radialSegments": 32}, _CYLINDER_TO_Z
    if isinstance(g, coal.Sphere):
        r = float(g.radius)
        key = f"sphere:{r:.9g}"
        return key, {"uuid": _uid("geometry", key), "type": "SphereGeometry", "radius": r,
                     "widthSegments": 24, "heightSegments": 16}, np.eye(4)
    return None


def _mesh_key(go: pin.GeometryObject) -> str:
    return f"mesh:{go.meshPath}:" + ",".join(f"{s:.9g}" for s in go.meshScale)


def _triangle_mesh(go: pin.GeometryObject, key: str) -> dict[str, Any] | None:
    """The three.js BufferGeometry JSON of a mesh from Pinocchio's BVH model, or None.

    The BVH vertices already include the URDF mesh ``scale``; normals are computed in the page.
    """
    g = go.geometry
    if not hasattr(g, "num_tris") or g.num_tris == 0:
        return None
    vertices = np.asarray(g.vertices(), dtype=float)
    faces = np.array([[t[0], t[1], t[2]] for t in (g.tri_indices(i) for i in range(g.num_tris))],
                     dtype=np.int64)
    return {"uuid": _uid("geometry", key), "type": "BufferGeometry", "data": {
        "attributes": {"position": {"itemSize": 3, "type": "Float32Array", "normalized": False,
                                    "array": _f32(vertices)}},
        "index": _index(faces, len(vertices))}}


def _robot_scene(model: pin.Model, geom_model: pin.GeometryModel
                 ) -> tuple[dict[str, Any], dict[int, str], dict[str, int]]:
    """The robot as one three.js scene JSON.

    Returns:
        (scene JSON, {joint id: group name} of the animated joint groups, counts).
    """
    geometries: dict[str, dict[str, Any]] = {}
    materials: dict[str, dict[str, Any]] = {}
    groups: dict[int, dict[str, Any]] = {}
    names: dict[int, str] = {}
    n_objects = 0
    for k, go in enumerate(geom_model.geometryObjects):
        prim = _primitive(go)
        if prim is not None:
            key, geom, intrinsic = prim
            geometries.setdefault(key, geom)
        else:
            key, intrinsic = _mesh_key(go), np.eye(4)
            if key not in geometries:  # each mesh file (and scale) is embedded once
                mesh = _triangle_mesh(go, key)
                if mesh is None:
                    warnings.warn(f"replay: geometry {go.name!r} ({type(go.geometry).__name__}) "
                                  "is not a box, cylinder, sphere or triangle mesh; not shown",
                                  stacklevel=3)
                    continue
                geometries[key] = mesh
        rgba = [float(c) for c in go.meshColor]
        mkey = ",".join(f"{c:.4g}" for c in rgba)
        mat = materials.setdefault(mkey, _material(mkey, rgba))
        jid = int(go.parentJoint)
        if jid not in groups:
            names[jid] = _safe_name(f"j{jid}_", model.names[jid])
            groups[jid] = {"uuid": _uid("group", names[jid]), "type": "Group", "name": names[jid],
                           "matrix": _matrix(np.eye(4)), "children": []}
        T = go.placement.homogeneous @ intrinsic
        groups[jid]["children"].append(
            _mesh_object(_safe_name(f"g{k}_", go.name), geometries[key], mat, T))
        n_objects += 1
    root = {"uuid": _uid("group", "robot_model"), "type": "Group", "name": "robot_model",
            "matrix": _matrix(np.eye(4)), "children": list(groups.values())}
    counts = {"n_geometry_objects": n_objects, "n_unique_geometries": len(geometries),
              "n_materials": len(materials)}
    animated = {j: n for j, n in names.items() if j != 0}
    return _scene_json(root, list(geometries.values()), list(materials.values())), animated, counts


# -- extras ---------------------------------------------------------------------------------------


def _plane_scene(normal: np.ndarray, offset: float, contact_points: np.ndarray | None
                 ) -> dict[str, Any]:
    """A thin translucent box whose face lies on ``n · p = c``, on the side opposite to n."""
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
    geom = {"uuid": _uid("geometry", "plane"), "type": "BoxGeometry", "width": float(size[0]),
            "height": float(size[1]), "depth": _PLANE_THICKNESS}
    mat = _material("plane", (0.35, 0.55, 0.9, 0.35))
    return _scene_json(_mesh_object("contact_surface", geom, mat, T), [geom], [mat])


def _path_scene(base_path: np.ndarray) -> dict[str, Any]:
    pts = np.column_stack([base_path, np.full(len(base_path), _PATH_HEIGHT)])
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    geom = {"uuid": _uid("geometry", "base_path"), "type": "BufferGeometry", "data": {
        "attributes": {
            "position": {"itemSize": 3, "type": "Float32Array", "normalized": False,
                         "array": _f32(pts)},
            "normal": {"itemSize": 3, "type": "Float32Array", "normalized": False,
                       "array": _f32(normals)}}}}
    mat = _material("base_path", (0.1, 0.7, 0.2, 1.0), kind="LineBasicMaterial", linewidth=2.0)
    return _scene_json(_mesh_object("desired_base_path", geom, mat, np.eye(4), kind="Line"),
                       [geom], [mat])


def _camera(points: np.ndarray) -> list[dict[str, Any]]:
    """Orbit the camera about the centre of ``points`` [m], far enough to see them all."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    d = float(np.clip(0.9 * np.linalg.norm(hi - lo), 1.2, 10.0))  # camera distance [m]
    T = np.eye(4)
    T[:3, 3] = 0.5 * (lo + hi)
    # The camera position is given in meshcat's "rotated" (y-up) frame: world (x, -z, y).
    return [_set_transform("/Cameras/default", T),
            {"type": "set_property", "path": "/Cameras/default/rotated/<object>",
             "property": "position",
             "value": [float(v) for v in d * np.array([0.8, 0.5, 0.6]) / 1.118]}]


def _arrow_scene() -> dict[str, Any]:
    """A unit arrow along +y from the origin: shaft 0.8, head 0.2 (scaled per frame)."""
    shaft = {"uuid": _uid("geometry", "arrow_shaft"), "type": "CylinderGeometry",
             "radiusTop": 0.008, "radiusBottom": 0.008, "height": 0.8, "radialSegments": 16}
    head = {"uuid": _uid("geometry", "arrow_head"), "type": "CylinderGeometry",
            "radiusTop": 0.0, "radiusBottom": 0.022, "height": 0.2, "radialSegments": 16}
    mat = _material("arrow", (0.9, 0.15, 0.1, 1.0))
    Ts, Th = np.eye(4), np.eye(4)
    Ts[1, 3], Th[1, 3] = 0.4, 0.9
    root = {"uuid": _uid("group", "arrow"), "type": "Group", "name": "arrow",
            "matrix": _matrix(np.eye(4)),
            "children": [_mesh_object("arrow_shaft", shaft, mat, Ts),
                         _mesh_object("arrow_head", head, mat, Th)]}
    return _scene_json(root, [shaft, head], [mat])


# -- validation and thinning ----------------------------------------------------------------------


def _array(name: str, x: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == len(shape) + 1 and a.shape[-1] == 1 and len(shape) == 1:
        a = a[..., 0]
    if a.ndim != len(shape) or any(
            s is not None and s != d for s, d in zip(shape, a.shape, strict=True)):
        want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise ReplayError(f"{name} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ReplayError(f"{name} holds NaN or inf values")
    return a


def frame_indices(t: np.ndarray, fps: float = DEFAULT_FPS) -> np.ndarray:
    """Indices of the logged samples shown at ``fps``: the nearest sample to each frame time.

    Frame k is at ``t[0] + k / fps`` [s], for ``k = 0 … floor((t[-1] - t[0]) · fps)``.

    Args:
        t: sample times [s], shape (N,), non-decreasing.
        fps: frame rate [frames/s].

    Returns:
        Integer indices into t, shape (n_frames,).
    """
    t = np.asarray(t, dtype=float)
    n_frames = int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    times = t[0] + np.arange(n_frames) / fps
    right = np.clip(np.searchsorted(t, times), 1, len(t) - 1) if len(t) > 1 else np.zeros(
        n_frames, dtype=int)
    if len(t) == 1:
        return right
    left = right - 1
    return np.where(np.abs(t[left] - times) <= np.abs(t[right] - times), left, right)


# -- public API ---------------------------------------------------------------------------------


def build_replay(model: pin.Model, urdf_xml: str, package_dirs: Sequence[str | os.PathLike],
                 t: np.ndarray, q: np.ndarray, *, contact_points: np.ndarray | None = None,
                 forces: np.ndarray | None = None,
                 plane: tuple[np.ndarray, float] | None = None,
                 base_path: np.ndarray | None = None, fps: float = DEFAULT_FPS,
                 title: str = "", force_scale: float | None = None) -> str:
    """Build a self-contained meshcat HTML replay of a run (works offline, from disk).

    The robot's joint placements ``oMi(q)`` (Pinocchio forward kinematics) are sampled at
    ``fps`` frames per second: frame k shows the logged sample nearest to ``t[0] + k / fps``.

    Args:
        model: the robot's Pinocchio model, with ``nq == nv`` (continuous joints built as
            revolute joints).
        urdf_xml: the URDF the model was built from (its ``<visual>`` elements are drawn).
        package_dirs: folders that resolve the URDF's ``package://`` mesh paths (for
            example-robot-data: the ``share`` folder that holds ``example-robot-data/``).
        t: sample times [s], shape (N,), non-decreasing.
        q: configurations in the model's joint order [m, rad], shape (N, nq).
        contact_points: contact point in the world frame [m], shape (N, 3); with ``forces``
            it places the force arrow, and it sizes the contact surface.
        forces: contact-force magnitude λ_h along the plane normal [N], shape (N,).
        plane: the contact surface ``(n, c)``: ``n · p = c`` with normal n, shape (3,), and
            offset c [m] (n need not be unit; the pair is normalized).
        base_path: desired base path, xy points in the world [m], shape (M, 2), M >= 2.
        fps: frame rate of the animation [frames/s].
        title: page title.
        force_scale: arrow length per newton [m/N]; by default the largest |λ_h| gives a
            0.3 m arrow. The arrow points along ``n · sign(λ_h)``.

    Returns:
        The HTML text (meshcat's viewer inlined, the scene and animation embedded).

    Raises:
        ReplayError: on inputs with a wrong shape, NaN, ``nq != nv``, ``fps <= 0``, forces
            without a plane or contact points, or a URDF whose geometry Pinocchio cannot load.
    """
    if model.nq != model.nv:
        raise ReplayError(
            f"the model has nq = {model.nq} != nv = {model.nv}: build continuous joints as "
            "revolute joints (one configuration entry per joint)")
    if not (np.isfinite(fps) and fps > 0):
        raise ReplayError(f"fps must be > 0 frames/s, got {fps}")
    t = _array("t", t, (None,))
    if len(t) == 0:
        raise ReplayError("t is empty: nothing to replay")
    if np.any(np.diff(t) < 0):
        raise ReplayError("t must be non-decreasing [s]")
    q = _array("q", q, (len(t), model.nq))
    if contact_points is not None:
        contact_points = _array("contact_points", contact_points, (len(t), 3))
    if forces is not None:
        forces = _array("forces", forces, (len(t),))
        if plane is None or contact_points is None:
            raise ReplayError("forces need plane=(normal, offset) and contact_points to draw "
                              "the force arrow")
    normal = offset = None
    if plane is not None:
        n = _array("plane normal", plane[0], (3,))
        norm = float(np.linalg.norm(n))
        if norm < 1e-12:
            raise ReplayError("the plane normal must be a nonzero 3-vector")
        normal, offset = n / norm, float(plane[1]) / norm
    if base_path is not None:
        base_path = _array("base_path", base_path, (None, 2))
        if len(base_path) < 2:
            raise ReplayError("base_path needs at least 2 points")

    try:
        geom_model = pin.buildGeomFromUrdfString(
            model, urdf_xml, pin.GeometryType.VISUAL,
            package_dirs=[str(p) for p in package_dirs])
    except (ValueError, RuntimeError, OSError) as e:
        raise ReplayError(f"Pinocchio cannot load the URDF's visual geometry (package_dirs="
                          f"{[str(p) for p in package_dirs]}): {e}") from e

    idx = frame_indices(t, fps)
    n_frames = len(idx)
    scene, animated, counts = _robot_scene(model, geom_model)
    data = model.createData()
    pos = {j: np.empty((n_frames, 3)) for j in animated}
    quat = {j: np.empty((n_frames, 4)) for j in animated}
    for k, i in enumerate(idx):
        pin.forwardKinematics(model, data, q[i])
        for j in animated:
            M = data.oMi[j]
            pos[j][k] = M.translation
            quat[j][k] = pin.Quaternion(M.rotation).coeffs()  # [x, y, z, w], three.js order
    for j in animated:  # keep consecutive quaternions in one hemisphere (smooth interpolation)
        qs = quat[j]
        flip = np.cumprod(np.where(np.sum(qs[1:] * qs[:-1], axis=1) < 0, -1.0, 1.0))
        qs[1:] *= flip[:, None]
    # Frame 0 in the groups' own matrices, so the page is right before the clip runs.
    pin.forwardKinematics(model, data, q[idx[0]])
    by_name = {n: j for j, n in animated.items()}
    for group in scene["object"]["children"]:
        if group["name"] in by_name:
            group["matrix"] = _matrix(data.oMi[by_name[group["name"]]].homogeneous)

    commands: list[dict[str, Any]] = [_set_object("/meshcat/robot", scene)]
    commands += _camera(np.concatenate([p for p in pos.values()] or [np.zeros((1, 3))]))
    tracks = []
    for j, name in animated.items():
        tracks.append(_track(f"{name}.position", "vector3", n_frames, pos[j]))
        tracks.append(_track(f"{name}.quaternion", "quaternion", n_frames, quat[j]))
    animations = [{"path": "/meshcat/robot",
                   "clip": {"fps": float(fps), "name": "default", "tracks": tracks}}]
    if normal is not None:
        commands.append(_set_object("/meshcat/contact_surface",
                                    _plane_scene(normal, offset, contact_points)))
    if base_path is not None:
        commands.append(_set_object("/meshcat/desired_base_path", _path_scene(base_path)))
    if forces is not None and normal is not None and contact_points is not None:
        lam = forces[idx]
        if force_scale is None:
            peak = float(np.max(np.abs(forces)))
            force_scale = _ARROW_MAX_LENGTH / peak if peak > 0 else 1.0
        length = lam * force_scale
        length = np.where(np.abs(length) < 1e-6, 1e-6, length)  # no singular matrices
        scale = np.column_stack([np.ones(n_frames), length, np.ones(n_frames)])
        T0 = np.eye(4)
        T0[:3, :3] = _rot_from_y(normal)
        T0[:3, 3] = contact_points[idx[0]]
        commands.append(_set_object("/meshcat/contact_force", _arrow_scene()))
        commands.append(_set_transform("/meshcat/contact_force", T0 @ np.diag(
            [1.0, length[0], 1.0, 1.0])))
        animations.append({"path": "/meshcat/contact_force", "clip": {
            "fps": float(fps), "name": "default", "tracks": [
                _track(".position", "vector3", n_frames, contact_points[idx]),
                _track(".scale", "vector3", n_frames, scale)]}})
    commands.append({"type": "set_animation", "path": "", "animations": animations,
                     "options": {"play": True, "repetitions": 1}})

    meta = {"generator": "mobman_pin.replay", "title": title, "fps": float(fps),
            "n_frames": n_frames, "duration": (n_frames - 1) / float(fps),
            "t0": float(t[0]), "sample_indices_first_last": [int(idx[0]), int(idx[-1])],
            "force_scale": force_scale if forces is not None else None,
            "animated_groups": list(animated.values()), **counts}
    encoded = [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in commands]
    return _page(title, meta, encoded)


def _viewer_js() -> str:
    """meshcat's bundled viewer script (found without importing meshcat, which loads zmq)."""
    spec = importlib.util.find_spec("meshcat")
    if spec is None or spec.origin is None:  # pragma: no cover - a dependency of the package
        raise ReplayError("meshcat is not installed: pip install 'meshcat>=0.3.2,<0.4'")
    path = Path(spec.origin).parent / "viewer" / "dist" / "main.min.js"
    if not path.is_file():  # pragma: no cover - broken meshcat install
        raise ReplayError(f"meshcat's viewer script is missing ({path}); reinstall meshcat")
    return path.read_text(encoding="utf-8")


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#mobman-title {{ position: absolute; left: 10px; top: 8px; font: 14px sans-serif;
  color: #222; pointer-events: none; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="mobman-title">{title}</div>
<script type="application/json" id="mobman-replay-meta">{meta}</script>
<script type="application/json" id="mobman-replay-commands">{commands}</script>
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  function bytes(b64) {{
    var s = atob(b64), a = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
    return a;
  }}
  var cmds = JSON.parse(document.getElementById("mobman-replay-commands").textContent);
  for (var i = 0; i < cmds.length; i++) {{
    viewer.handle_command_bytearray(bytes(cmds[i]));
    if (i === 0) {{  // meshes are shipped without normals: compute them once, here
      viewer.scene.traverse(function (o) {{
        if (o.isMesh && o.geometry && o.geometry.isBufferGeometry &&
            !o.geometry.attributes.normal) o.geometry.computeVertexNormals();
      }});
    }}
  }}
  viewer.set_dirty();
  window.mobmanReplayReady = true;
}})();
</script>
</body>
</html>
"""


def _page(title: str, meta: dict[str, Any], encoded: list[str]) -> str:
    meta_json = json.dumps(meta).replace("</", "<\\/")
    return _PAGE.format(title=_html.escape(title or "mobman-pin replay"), meta=meta_json,
                        commands=json.dumps(encoded), viewer_js=_viewer_js())


def save_replay(path: str | os.PathLike, html: str) -> Path:
    """Write the replay HTML atomically (:func:`mobman_pin.io.atomic_write_text`).

    Args:
        path: the output file; its folder is created if missing.
        html: the page from :func:`build_replay`.

    Returns:
        The path written.
    """
    return atomic_write_text(path, html)


def replay_run(run_dir: str | os.PathLike, out_path: str | os.PathLike | None, robot: Any, *,
               fps: float = DEFAULT_FPS) -> Path:
    """Write the replay of a run folder (``trajectory.npz`` + ``summary.json``).

    Reads ``t`` [s], ``q`` [m, rad], ``lambda_h`` [N], ``contact_point`` [m] and ``zeta_d``
    from ``trajectory.npz``. From ``summary.json`` it uses, when present, ``plane``:
    ``{"normal": [3], "offset": c}`` (the contact surface) and ``zeta_names`` (the joint names
    of ζ in column order): the desired base path is ``(x_d, y_d)`` with the desired value for a
    base coordinate in ζ and the logged one otherwise (the paper's ζ = (y, θ, θ₁) has no x).

    Args:
        run_dir: the run folder.
        out_path: the HTML file to write; None gives ``run_dir / "replay.html"``.
        robot: an object with ``.model``, ``.urdf_string()``, ``.package_dirs`` and
            ``.joint_names`` (q order; ``q[:, 0:2]`` are the base x, y [m]).
        fps: frame rate [frames/s].

    Returns:
        The path written.
    """
    run_dir = Path(run_dir)
    try:
        with np.load(run_dir / "trajectory.npz") as z:
            arrays = {k: np.asarray(z[k]) for k in z.files}
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ReplayError(f"cannot read the run folder {run_dir}: {e}") from e
    missing = [k for k in ("t", "q") if k not in arrays]
    if missing:
        raise ReplayError(f"{run_dir / 'trajectory.npz'} lacks the arrays {missing}")
    t, q = arrays["t"], arrays["q"]
    plane = None
    if isinstance(summary.get("plane"), dict):
        plane = (np.asarray(summary["plane"]["normal"], float), float(summary["plane"]["offset"]))
    base_path = None
    names = summary.get("zeta_names")
    if "zeta_d" in arrays and names:
        zd = np.asarray(arrays["zeta_d"], float).reshape(len(t), -1)
        base_path = np.array(q[:, :2], dtype=float)
        for col, name in enumerate(names):
            if name in robot.joint_names[:2]:
                base_path[:, list(robot.joint_names).index(name)] = zd[:, col]
    has_force = plane is not None and "lambda_h" in arrays and "contact_point" in arrays
    html = build_replay(robot.model, robot.urdf_string(), robot.package_dirs, t, q,
                        contact_points=arrays.get("contact_point"),
                        forces=arrays["lambda_h"] if has_force else None, plane=plane,
                        base_path=base_path, fps=fps,
                        title=f"{getattr(robot, 'name', '')} {run_dir.name}".strip())
    return save_replay(out_path if out_path is not None else run_dir / "replay.html", html)
