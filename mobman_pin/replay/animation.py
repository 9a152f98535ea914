"""The replay's animation: the samples shown and the keyframes, as a meshcat ``Animation``.

One :class:`meshcat.animation.AnimationClip` per animated scene node.

Frame k shows the logged sample nearest to ``t[0] + k / fps``. Each joint's geometry node gets
position and quaternion tracks from Pinocchio's joint placements ``oMi(q)``; the force arrow gets
position and scale tracks.
"""

from __future__ import annotations

from collections.abc import Mapping

from mobman_pin.replay import _meshcat  # noqa: F401  (first: meshcat without its import warning)

# isort: split

import numpy as np
import pinocchio as pin
from meshcat.animation import Animation, AnimationClip, AnimationTrack
from meshcat.path import Path as ScenePath

from mobman_pin.replay import DEFAULT_FPS

__all__ = ["animation", "clip", "frame_indices", "joint_poses"]


def frame_indices(t: np.ndarray, fps: float = DEFAULT_FPS) -> np.ndarray:
    """Indices of the logged samples shown at ``fps``: the nearest sample to each frame time.

    Frame k is at ``t[0] + k / fps`` [s], for ``k = 0 … floor((t[-1] - t[0]) · fps)``.

    Args:
        t: Sample times [s], shape (N,), non-decreasing.
        fps: Frame rate [frames/s].

    Returns:
        Integer indices into t, shape (n_frames,).
    """
    t = np.asarray(t, dtype=float)
    n_frames = int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    if len(t) == 1:
        return np.zeros(n_frames, dtype=int)
    times = t[0] + np.arange(n_frames) / fps
    right = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
    left = right - 1
    return np.asarray(np.where(np.abs(t[left] - times) <= np.abs(t[right] - times), left, right))


def joint_poses(model: pin.Model, q: np.ndarray, joints: list[int]
                ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Joint placements in the world at each configuration.

    Args:
        model: The Pinocchio model.
        q: Configurations [m, rad], shape (n_frames, nq).
        joints: Joint ids.

    Returns:
        Joint id -> (positions [m], shape (n_frames, 3); quaternions [x, y, z, w], shape
        (n_frames, 4)), consecutive quaternions in one hemisphere (smooth interpolation).
    """
    data = model.createData()
    pos = {j: np.empty((len(q), 3)) for j in joints}
    quat = {j: np.empty((len(q), 4)) for j in joints}
    for k, qk in enumerate(q):
        pin.forwardKinematics(model, data, qk)
        for j in joints:
            M = data.oMi[j]
            pos[j][k] = M.translation
            quat[j][k] = pin.Quaternion(M.rotation).coeffs()  # [x, y, z, w], three.js order
    for qs in quat.values():
        flip = np.cumprod(np.where(np.sum(qs[1:] * qs[:-1], axis=1) < 0, -1.0, 1.0))
        qs[1:] *= flip[:, None]
    return {j: (pos[j], quat[j]) for j in joints}


def clip(tracks: Mapping[str, tuple[str, np.ndarray]], fps: float) -> AnimationClip:
    """A meshcat clip with one key per frame on each track.

    Args:
        tracks: Property ("position", "quaternion", "scale") -> (three.js type "vector3" or
            "quaternion", values of shape (n_frames, 3 or 4)).
        fps: Frame rate [frames/s]; key k is at frame k.

    Returns:
        The clip.
    """
    out = AnimationClip(fps=float(fps))
    for prop, (kind, values) in tracks.items():
        frames = list(range(len(values)))
        out.tracks[prop] = AnimationTrack(prop, kind, frames, np.asarray(values).tolist())
    return out


def animation(clips: Mapping[tuple[str, ...], AnimationClip], fps: float) -> Animation:
    """A meshcat animation from clips keyed by scene path."""
    return Animation({ScenePath(path): c for path, c in clips.items()},
                     default_framerate=float(fps))
