"""Building a replay: check the inputs, assemble the meshcat scene and animation, write the page.

See :mod:`mobman_pin.replay` for what the page shows and how it stays small.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import meshcat.commands as mc
import numpy as np
import pinocchio as pin

from mobman_pin.io import atomic_write_text

from . import DEFAULT_FPS, ReplayError, animation, page, scene

__all__ = ["build_replay", "replay_run", "save_replay"]

_ARROW_MAX_LENGTH = 0.3  # [m] length of the arrow at the largest |λ_h| (default scaling)


def _array(name: str, x: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """``x`` as a finite float array of ``shape`` (None: any size); (N, 1) passes for (N,)."""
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


def build_replay(model: pin.Model, urdf_xml: str, package_dirs: Sequence[str | os.PathLike[str]],
                 t: np.ndarray, q: np.ndarray, *, contact_points: np.ndarray | None = None,
                 forces: np.ndarray | None = None,
                 plane: tuple[np.ndarray, float] | None = None,
                 base_path: np.ndarray | None = None, fps: float = DEFAULT_FPS,
                 title: str = "", force_scale: float | None = None) -> str:
    """Builds a self-contained meshcat HTML replay of a run (works offline, from disk).

    The robot's joint placements ``oMi(q)`` (Pinocchio forward kinematics) are sampled at
    ``fps`` frames per second: frame k shows the logged sample nearest to ``t[0] + k / fps``.

    Args:
        model: The robot's Pinocchio model, with ``nq == nv`` (continuous joints built as
            revolute joints).
        urdf_xml: The URDF the model was built from (its ``<visual>`` elements are drawn).
        package_dirs: Folders that resolve the URDF's ``package://`` mesh paths (for
            example-robot-data: the ``share`` folder that holds ``example-robot-data/``).
        t: Sample times [s], shape (N,), non-decreasing.
        q: Configurations in the model's joint order [m, rad], shape (N, nq).
        contact_points: Contact point in the world frame [m], shape (N, 3); with ``forces``
            it places the force arrow, and it sizes the contact surface.
        forces: Contact-force magnitude λ_h along the plane normal [N], shape (N,).
        plane: The contact surface ``(n, c)``: ``n · p = c`` with normal n, shape (3,), and
            offset c [m] (n need not be unit; the pair is normalized).
        base_path: Desired base path, xy points in the world [m], shape (M, 2), M >= 2.
        fps: Frame rate of the animation [frames/s].
        title: Page title.
        force_scale: Arrow length per newton [m/N]; by default the largest |λ_h| gives a
            0.3 m arrow. The arrow points along ``n · sign(λ_h)``.

    Returns:
        The HTML text (meshcat's viewer inlined, the scene and animation embedded).

    Raises:
        ReplayError: On inputs with a wrong shape, NaN, ``nq != nv``, ``fps <= 0``, forces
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

    idx = animation.frame_indices(t, fps)
    n_frames = len(idx)
    robot = scene.robot_commands(model, geom_model)
    moving = [j for j in robot.groups if j != 0]
    poses = animation.joint_poses(model, q[idx], moving)
    commands: list[Any] = list(robot.commands)
    for j in moving:  # frame 0 as the groups' poses, so the page is right before the clip runs
        pos, quat = poses[j]
        T = pin.XYZQUATToSE3(np.concatenate([pos[0], quat[0]])).homogeneous
        commands.append(mc.SetTransform(T, robot.path(j)))
    commands += scene.camera_commands(
        np.concatenate([poses[j][0] for j in moving] or [np.zeros((1, 3))]))
    clips = {robot.path(j).entries: animation.clip(
        {"position": ("vector3", poses[j][0]), "quaternion": ("quaternion", poses[j][1])}, fps)
        for j in moving}
    if normal is not None and offset is not None:
        commands += scene.plane_commands(normal, offset, contact_points)
    if base_path is not None:
        commands += scene.path_commands(base_path)
    if forces is not None and normal is not None and contact_points is not None:
        if force_scale is None:
            peak = float(np.max(np.abs(forces)))
            force_scale = _ARROW_MAX_LENGTH / peak if peak > 0 else 1.0
        length = forces[idx] * force_scale
        length = np.where(np.abs(length) < 1e-6, 1e-6, length)  # no singular matrices
        T0 = np.eye(4)
        T0[:3, :3] = pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), normal).matrix()
        T0[:3, 3] = contact_points[idx[0]]
        commands += scene.arrow_commands(T0 @ np.diag([1.0, length[0], 1.0, 1.0]))
        scale = np.column_stack([np.ones(n_frames), length, np.ones(n_frames)])
        clips[scene.ARROW_PATH] = animation.clip(
            {"position": ("vector3", contact_points[idx]), "scale": ("vector3", scale)}, fps)
    anim = mc.SetAnimation(animation.animation(clips, fps), play=True, repetitions=1)

    meta = {"generator": "mobman_pin.replay", "title": title, "fps": float(fps),
            "n_frames": n_frames, "duration": (n_frames - 1) / float(fps),
            "t0": float(t[0]), "sample_indices_first_last": [int(idx[0]), int(idx[-1])],
            "force_scale": force_scale if forces is not None else None,
            "animated_groups": [robot.groups[j] for j in moving], **robot.counts}
    encoded = [page.encode(c) for c in commands] + [page.encode(anim, single_precision=True)]
    return page.page(title, meta, encoded)


def save_replay(path: str | os.PathLike[str], html: str) -> Path:
    """Writes the replay HTML atomically (:func:`mobman_pin.io.atomic_write_text`).

    Args:
        path: The output file; its folder is created if missing.
        html: The page from :func:`build_replay`.

    Returns:
        The path written.
    """
    return atomic_write_text(path, html)


def replay_run(run_dir: str | os.PathLike[str], out_path: str | os.PathLike[str] | None,
               robot: Any, *, fps: float = DEFAULT_FPS) -> Path:
    """Writes the replay of a run folder (``trajectory.npz`` + ``summary.json``).

    Reads ``t`` [s], ``q`` [m, rad], ``lambda_h`` [N], ``contact_point`` [m] and ``zeta_d``
    from ``trajectory.npz``. From ``summary.json`` it uses, when present, ``plane``:
    ``{"normal": [3], "offset": c}`` (the contact surface) and ``zeta_names`` (the joint names
    of ζ in column order): the desired base path is ``(x_d, y_d)`` with the desired value for a
    base coordinate in ζ and the logged one otherwise (the paper's ζ = (y, θ, θ₁) has no x).

    Args:
        run_dir: The run folder.
        out_path: The HTML file to write; None gives ``run_dir / "replay.html"``.
        robot: An object with ``.model``, ``.urdf_string()``, ``.package_dirs`` and
            ``.joint_names`` (q order; ``q[:, 0:2]`` are the base x, y [m]).
        fps: Frame rate [frames/s].

    Returns:
        The path written.

    Raises:
        ReplayError: If the run folder cannot be read or lacks ``t`` or ``q``.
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
