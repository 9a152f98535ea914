"""Building a replay: check the inputs, assemble the meshcat scene and animation, write the page.

See :mod:`mobman_pin.replay` for what the page shows and how it stays small.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mobman_pin.replay import _meshcat  # noqa: F401  (first: meshcat without its import warning)

# isort: split

import meshcat.commands as mc
import numpy as np
import pinocchio as pin

from mobman_pin.io import atomic_write_text
from mobman_pin.replay import DEFAULT_FPS, ReplayError, animation, page, scene

__all__ = ["build_replay", "replay_run", "save_replay"]

_ARROW_LENGTH = 0.25  # arrow length at the reference force, times the robot's size
_ARROW_RADIUS = 0.008  # arrow shaft radius, times the robot's size
_MARKER_RADIUS = 0.012  # contact marker radius, times the robot's size
_MIN_SIZE = 0.2  # [m] smallest robot size used for these
_BOUNDS_SAMPLES = 200  # frames sampled for the camera framing (plus the first and last)
START_MODES = ("loop", "paused", "once")
"""How the page starts: "loop" plays and loops, "paused" waits at t = 0 for the play button,
"once" plays once and stops on the last frame."""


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


def reference_force(forces: np.ndarray) -> float:
    """The force [N] that sets the arrow scale.

    It is the 95th percentile of |λ_h| (a start-up peak does not shrink the arrow of the steady
    force), or 1 N when the forces are all zero.
    """
    f = float(np.percentile(np.abs(forces), 95)) if forces.size else 0.0
    if f <= 0:
        f = float(np.max(np.abs(forces))) if forces.size else 0.0
    return f if f > 0 else 1.0


def _log_range(x: np.ndarray) -> list[float]:
    """[lo, hi] of log10 of the positive values of x (a decade each side when constant)."""
    pos = x[x > 0]
    if not pos.size:
        return [-1.0, 0.0]
    lo, hi = float(np.log10(pos.min())), float(np.log10(pos.max()))
    lo = max(lo, hi - 8.0)  # at most 8 decades: round-off below that is not shown
    if hi - lo < 1.0:
        mid = 0.5 * (hi + lo)
        lo, hi = mid - 0.5, mid + 0.5
    return [lo, hi]


def overlay_range(y: np.ndarray, t: np.ndarray, extra: np.ndarray | None = None,
                  t_settle: float = 1.0) -> dict[str, Any]:
    """The y-range of an overlay plot: the values after the start-up transient.

    The range covers y (and ``extra``, e.g. the set-point) over ``t >= min(t_settle, 20 % of
    the run)``, padded by 10 %; values outside it (a start-up peak) are clipped in the plot and
    ``clipped`` says so.

    Returns:
        ``{"lo", "hi"}`` [y's unit] and ``clipped`` (bool).
    """
    t = np.asarray(t, float)
    settle = t >= t[0] + min(t_settle, 0.2 * (t[-1] - t[0]))
    vals = [y[settle]] + ([extra[settle]] if extra is not None else [])
    v = np.concatenate(vals)
    lo, hi = float(v.min()), float(v.max())
    pad = max(0.1 * (hi - lo), 1e-3 * max(1.0, abs(hi), abs(lo)))
    lo, hi = lo - pad, hi + pad
    everything = np.concatenate([y] + ([extra] if extra is not None else []))
    return {"lo": lo, "hi": hi,
            "clipped": bool(everything.min() < lo or everything.max() > hi)}


def build_replay(model: pin.Model, urdf_xml: str, package_dirs: Sequence[str | os.PathLike[str]],
                 t: np.ndarray, q: np.ndarray, *, contact_points: np.ndarray | None = None,
                 forces: np.ndarray | None = None,
                 plane: tuple[np.ndarray, float] | None = None,
                 base_path: np.ndarray | None = None, fps: float = DEFAULT_FPS,
                 title: str = "", force_scale: float | None = None,
                 force_desired: np.ndarray | None = None,
                 tracking_error: np.ndarray | None = None,
                 translucent_joints: Sequence[str] = (), translucent_opacity: float = 0.3,
                 view_direction: Sequence[float] | np.ndarray | None = None,
                 start: str = "loop") -> str:
    """Builds a self-contained meshcat HTML replay of a run (works offline, from disk).

    The robot's joint placements ``oMi(q)`` (Pinocchio forward kinematics) are sampled at
    ``fps`` frames per second: frame k shows the logged sample nearest to ``t[0] + k / fps``.
    The page has its own controls (play/pause, a time slider, the speed, loop, the time), an
    overlay plotting λ_h against λ_d and the tracking error with a cursor at the time shown,
    and a camera framed on the robot and the contact point (it follows the robot when the run
    covers much more ground than the robot's size).

    Args:
        model: The robot's Pinocchio model, with ``nq == nv`` (continuous joints built as
            revolute joints).
        urdf_xml: The URDF the model was built from (its ``<visual>`` elements are drawn).
        package_dirs: Folders that resolve the URDF's ``package://`` mesh paths (for
            example-robot-data: the ``share`` folder that holds ``example-robot-data/``).
        t: Sample times [s], shape (N,), non-decreasing.
        q: Configurations in the model's joint order [m, rad], shape (N, nq).
        contact_points: Contact point in the world frame [m], shape (N, 3); drawn as a marker
            on top of the scene; with ``forces`` it places the force arrow, and it sizes the
            contact surface.
        forces: Contact-force magnitude λ_h along the plane normal [N], shape (N,).
        plane: The contact surface ``(n, c)``: ``n · p = c`` with normal n, shape (3,), and
            offset c [m] (n need not be unit; the pair is normalized).
        base_path: Desired base path, xy points in the world [m], shape (M, 2), M >= 2.
        fps: Frame rate of the animation [frames/s].
        title: Page title.
        force_scale: Arrow length per newton [m/N]; by default the reference force
            (:func:`reference_force`) gives an arrow a quarter of the robot's size (the
            diagonal of its box at t[0]). The arrow points along ``n · sign(λ_h)``; its length
            is ``force_scale · |λ_h|`` at every frame, and the page states the scale.
        force_desired: The force set-point λ_d [N], shape (N,), for the overlay.
        tracking_error: ‖ζ − ζ_d‖ [m, rad], shape (N,), for the overlay.
        translucent_joints: Joints whose geometry is drawn translucent (large wheels that
            would hide the arm).
        translucent_opacity: Their opacity, in (0, 1].
        view_direction: From the target towards the camera, world frame, shape (3,); default
            :data:`~mobman_pin.replay.scene.DEFAULT_VIEW`.
        start: One of :data:`START_MODES`: "loop" (default), "paused" or "once".

    Returns:
        The HTML text (meshcat's viewer inlined, the scene and animation embedded).

    Raises:
        ReplayError: On inputs with a wrong shape, NaN, ``nq != nv``, ``fps <= 0``, forces
            without a plane or contact points, an unknown joint name or start mode, or a URDF
            whose geometry Pinocchio cannot load.
    """
    if model.nq != model.nv:
        raise ReplayError(
            f"the model has nq = {model.nq} != nv = {model.nv}: build continuous joints as "
            "revolute joints (one configuration entry per joint)")
    if not (np.isfinite(fps) and fps > 0):
        raise ReplayError(f"fps must be > 0 frames/s, got {fps}")
    if start not in START_MODES:
        raise ReplayError(f"start must be one of {START_MODES}, got {start!r}")
    if not 0 < translucent_opacity <= 1:
        raise ReplayError(f"translucent_opacity must be in (0, 1], got {translucent_opacity}")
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
    if force_desired is not None:
        force_desired = _array("force_desired", force_desired, (len(t),))
    if tracking_error is not None:
        tracking_error = _array("tracking_error", tracking_error, (len(t),))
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
    translucent = {}
    for name in translucent_joints:
        if not model.existJointName(name):
            raise ReplayError(f"translucent_joints: no joint {name!r} in the model; joints: "
                              f"{list(model.names[1:])}")
        translucent[int(model.getJointId(name))] = float(translucent_opacity)
    try:
        geom_model = pin.buildGeomFromUrdfString(
            model, urdf_xml, pin.GeometryType.VISUAL,
            package_dirs=[str(p) for p in package_dirs])
    except (ValueError, RuntimeError, OSError) as e:
        raise ReplayError(f"Pinocchio cannot load the URDF's visual geometry (package_dirs="
                          f"{[str(p) for p in package_dirs]}): {e}") from e

    idx = animation.frame_indices(t, fps)
    n_frames = len(idx)
    robot = scene.robot_commands(model, geom_model, translucent)
    moving = [j for j in robot.groups if j != 0]
    poses = animation.joint_poses(model, q[idx], moving)
    commands: list[Any] = list(robot.commands)
    for j in moving:  # frame 0 as the groups' poses, so the page is right before the clip runs
        pos, quat = poses[j]
        T = pin.XYZQUATToSE3(np.concatenate([pos[0], quat[0]])).homogeneous
        commands.append(mc.SetTransform(T, robot.path(j)))

    # the camera framing: the robot's box (and the contact point) at sampled frames
    sampled = np.unique(np.linspace(0, n_frames - 1, min(n_frames, _BOUNDS_SAMPLES)).round()
                        .astype(int))
    lo, hi = scene.robot_bounds(model, scene.geometry_boxes(geom_model), q[idx[sampled]])
    size = max(float(np.linalg.norm(hi[0] - lo[0])), _MIN_SIZE)  # [m] the robot at t[0]
    if contact_points is not None:
        cp = contact_points[idx[sampled]]
        lo, hi = np.minimum(lo, cp), np.maximum(hi, cp)
    camera = scene.camera_framing(lo, hi, scene.DEFAULT_VIEW if view_direction is None
                                  else view_direction, sampled)

    clips = {robot.path(j).entries: animation.clip(
        {"position": ("vector3", poses[j][0]), "quaternion": ("quaternion", poses[j][1])}, fps)
        for j in moving}
    if normal is not None and offset is not None:
        commands += scene.plane_commands(normal, offset, contact_points)
    if base_path is not None:
        commands += scene.path_commands(base_path)
    if contact_points is not None:
        commands += scene.marker_commands(contact_points[idx[0]], _MARKER_RADIUS * size)
        clips[scene.MARKER_PATH] = animation.clip(
            {"position": ("vector3", contact_points[idx])}, fps)
    arrow = None
    if forces is not None and normal is not None and contact_points is not None:
        f_ref = reference_force(forces)
        if force_scale is None:
            force_scale = _ARROW_LENGTH * size / f_ref
        if not (np.isfinite(force_scale) and force_scale > 0):
            raise ReplayError(f"force_scale must be > 0 m/N, got {force_scale}")
        radius = _ARROW_RADIUS * size
        length = forces[idx] * force_scale
        length = np.where(np.abs(length) < 1e-6, 1e-6, length)  # no singular matrices
        T0 = np.eye(4)
        T0[:3, :3] = pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), normal).matrix()
        T0[:3, 3] = contact_points[idx[0]]
        commands += scene.arrow_commands(T0 @ np.diag([radius, length[0], radius, 1.0]))
        scale = np.column_stack([np.full(n_frames, radius), length, np.full(n_frames, radius)])
        clips[scene.ARROW_PATH] = animation.clip(
            {"position": ("vector3", contact_points[idx]), "scale": ("vector3", scale)}, fps)
        arrow = {"force_scale": float(force_scale), "reference_force": f_ref,
                 "reference_length": float(f_ref * force_scale)}
    anim = mc.SetAnimation(animation.animation(clips, fps), play=True, repetitions=1)

    frame_t = t[idx]
    overlay: dict[str, Any] = {}
    if forces is not None:
        overlay["lambda_h"] = [round(float(x), 6) for x in forces[idx]]
        overlay["lambda_range"] = overlay_range(
            forces[idx], frame_t, None if force_desired is None else force_desired[idx])
    if force_desired is not None:
        overlay["lambda_d"] = [round(float(x), 6) for x in force_desired[idx]]
    if tracking_error is not None:
        overlay["tracking_error"] = [float(f"{x:.5g}") for x in tracking_error[idx]]
        overlay["tracking_log_range"] = _log_range(tracking_error[idx])
    meta = {"generator": "mobman_pin.replay", "title": title, "fps": float(fps),
            "n_frames": n_frames, "duration": (n_frames - 1) / float(fps),
            "t0": float(t[0]), "sample_indices_first_last": [int(idx[0]), int(idx[-1])],
            "force_scale": force_scale if forces is not None else None, "arrow": arrow,
            "start": start, "camera": camera, "robot_size": size, "overlay": overlay,
            "translucent_joints": list(translucent_joints),
            "animated_groups": [robot.groups[j] for j in moving], **robot.counts}
    encoded = [page.encode(c) for c in commands] + [page.encode(anim, single_precision=True)]
    return page.page(title, meta, encoded)


def save_replay(path: str | os.PathLike[str], html: str) -> Path:
    """Writes the replay HTML atomically (:func:`mobman_pin.io.atomic_write_text`).

    Only a new path or a previous replay (its head carries
    :data:`mobman_pin.results.checks.REPLAY_MARKER`) is written over
    (:func:`mobman_pin.results.checks.check_output`).

    Args:
        path: The output file; its folder is created if missing.
        html: The page from :func:`build_replay`.

    Returns:
        The path written.

    Raises:
        ResultsError: If ``path`` is a folder, or a file that is not a replay (saying so and
            how to choose another path), or cannot be written.
    """
    from mobman_pin.results.checks import check_output

    check_output(path, "replay")
    return atomic_write_text(path, html)


#: Wheels at least this large [m radius] are drawn translucent by ``replay_run(wheels="auto")``.
LARGE_WHEEL_RADIUS = 0.3
WHEEL_MODES = ("auto", "solid", "translucent")


def _wheel_view(robot: Any, q0: np.ndarray) -> np.ndarray | None:
    """A view direction that looks along the robot's heading (wheels edge-on).

    The camera is behind the robot, to its right and above; None if the robot has no two
    wheel joints.
    """
    wheels = getattr(robot, "wheel_joints", None)
    if not wheels or len(wheels) != 2:
        return None
    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, q0)
    try:
        left, right = (data.oMi[model.getJointId(w)].translation for w in wheels)
    except IndexError:  # pragma: no cover - a wheel joint not in the model
        return None
    axle = np.asarray(right - left, float)
    axle[2] = 0.0
    if np.linalg.norm(axle) < 1e-9:
        return None
    axle /= np.linalg.norm(axle)  # from the left wheel to the right one
    forward = np.cross(np.array([0.0, 0.0, 1.0]), axle)  # left = up x forward = -axle
    return -0.8 * forward + 0.45 * axle + np.array([0.0, 0.0, 0.5])


def _read_run(run_dir: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """A run folder's arrays and summary, read defensively.

    They are read by :func:`mobman_pin.results.rundir.read_trajectory` and ``read_summary``:
    a folder written by hand, without a manifest, passes the checks that need none.
    """
    from mobman_pin.exceptions import ResultsError
    from mobman_pin.results.rundir import read_summary, read_trajectory

    if not (run_dir / "trajectory.npz").is_file():
        raise ReplayError(f"cannot read the run folder {run_dir}: trajectory.npz is missing")
    try:
        arrays, _ = read_trajectory(run_dir, require_manifest=False)
        summary = read_summary(run_dir)
    except ResultsError as e:
        raise ReplayError(f"cannot read the run folder: {e}") from None
    missing = [k for k in ("t", "q") if k not in arrays]
    if missing:
        raise ReplayError(f"{run_dir / 'trajectory.npz'} lacks the arrays {missing}")
    return arrays, summary


def _summary_plane(run_dir: Path, summary: dict[str, Any]) -> tuple[np.ndarray, float] | None:
    """The summary's contact plane (normal (3,), offset [m]), or None when it has none."""
    plane = summary.get("plane")
    if plane is None:
        return None
    try:
        normal = np.asarray(plane["normal"], float)
        offset = float(plane["offset"])
        if normal.shape != (3,) or not np.all(np.isfinite(normal)) or not np.isfinite(offset):
            raise ValueError
    except (TypeError, KeyError, ValueError, IndexError):
        raise ReplayError(f"{run_dir / 'summary.json'}: plane must be {{\"normal\": [3 numbers], "
                          f"\"offset\": a number}}, got {plane!r:.80}") from None
    return normal, offset


def replay_run(run_dir: str | os.PathLike[str], out_path: str | os.PathLike[str] | None,
               robot: Any, *, fps: float = DEFAULT_FPS, start: str = "loop",
               wheels: str = "auto") -> Path:
    """Writes the replay of a run folder (``trajectory.npz`` + ``summary.json``).

    Reads ``t`` [s], ``q`` [m, rad], ``lambda_h`` and ``lambda_d`` [N], ``contact_point`` [m],
    ``zeta`` and ``zeta_d`` from ``trajectory.npz``. From ``summary.json`` it uses, when
    present, ``plane``: ``{"normal": [3], "offset": c}`` (the contact surface) and
    ``zeta_names`` (the joint names of ζ in column order): the desired base path is
    ``(x_d, y_d)`` with the desired value for a base coordinate in ζ and the logged one
    otherwise (the paper's ζ = (y, θ, θ₁) has no x). The overlay shows λ_h against λ_d and
    ‖ζ − ζ_d‖.

    Args:
        run_dir: The run folder.
        out_path: The HTML file to write; None gives ``run_dir / "replay.html"``.
        robot: An object with ``.model``, ``.urdf_string()``, ``.package_dirs`` and
            ``.joint_names`` (q order; ``q[:, 0:2]`` are the base x, y [m]); with
            ``.wheel_joints`` and ``.wheel_radius`` the camera looks along the heading and
            large wheels can be drawn translucent.
        fps: Frame rate [frames/s].
        start: How the page starts (:data:`START_MODES`).
        wheels: "translucent", "solid", or "auto" (default): translucent when the wheel
            radius is at least :data:`LARGE_WHEEL_RADIUS`.

    Returns:
        The path written.

    Raises:
        ReplayError: If the run folder cannot be read (a file missing, truncated or corrupt;
            arrays of different lengths or against their manifest; a manifest of a newer
            format version; a summary.json that is not a JSON object, or whose ``plane`` or
            ``zeta_names`` is malformed: the message names the file) or lacks ``t`` or ``q``,
            or ``wheels`` is not one of :data:`WHEEL_MODES`.
        ResultsError: If ``out_path`` is the run folder or one of its files, a folder, or a
            file that is not a replay (:func:`mobman_pin.results.checks.check_replay_out`),
            before the run is read.
    """
    if wheels not in WHEEL_MODES:
        raise ReplayError(f"wheels must be one of {WHEEL_MODES}, got {wheels!r}")
    run_dir = Path(run_dir)
    from mobman_pin.results.checks import check_replay_out

    out_path = out_path if out_path is not None else run_dir / "replay.html"
    check_replay_out(out_path, run_dir)  # before the run is read: never over its files
    arrays, summary = _read_run(run_dir)
    t, q = arrays["t"], arrays["q"]
    plane = _summary_plane(run_dir, summary)
    base_path = None
    names = summary.get("zeta_names")
    if names is not None and not (isinstance(names, list)
                                  and all(isinstance(n, str) for n in names)):
        raise ReplayError(f"{run_dir / 'summary.json'}: zeta_names must be a list of joint "
                          f"names, got {names!r:.60}")
    if "zeta_d" in arrays and names:
        zd = np.asarray(arrays["zeta_d"], float).reshape(len(t), -1)
        base_path = np.array(q[:, :2], dtype=float)
        for col, name in enumerate(names):
            if name in robot.joint_names[:2]:
                base_path[:, list(robot.joint_names).index(name)] = zd[:, col]
    tracking = None
    if "zeta" in arrays and "zeta_d" in arrays:
        from mobman_pin.results.metrics import tracking_error

        tracking = tracking_error(arrays)
    has_force = plane is not None and "lambda_h" in arrays and "contact_point" in arrays
    lam = np.asarray(arrays["lambda_h"], float).reshape(len(t), -1)[:, 0] if has_force else None
    lam_d = None
    if has_force and "lambda_d" in arrays:
        lam_d = np.asarray(arrays["lambda_d"], float).reshape(len(t), -1)[:, 0]
    wheel_joints = tuple(getattr(robot, "wheel_joints", ()) or ())
    radius = float(getattr(robot, "wheel_radius", 0.0) or 0.0)
    translucent = wheel_joints if (
        wheels == "translucent" or (wheels == "auto" and radius >= LARGE_WHEEL_RADIUS)) else ()
    html = build_replay(robot.model, robot.urdf_string(), robot.package_dirs, t, q,
                        contact_points=arrays.get("contact_point"), forces=lam, plane=plane,
                        base_path=base_path, fps=fps, force_desired=lam_d,
                        tracking_error=tracking, translucent_joints=translucent,
                        view_direction=_wheel_view(robot, np.asarray(q[0], float)),
                        start=start,
                        title=f"{getattr(robot, 'name', '')} {run_dir.name}".strip())
    return save_replay(out_path, html)
