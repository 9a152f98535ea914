"""Browser replay of a run: one self-contained meshcat HTML file, no server, no network.

The scene is built from the robot's URDF *visual* geometry through Pinocchio's geometry model
(``pin.buildGeomFromUrdfString``): meshes (.stl/.dae/.obj, resolved through ``package://`` and
``package_dirs``) as triangle meshes read from Pinocchio's loaded BVH models, and the URDF
primitives (box, cylinder, sphere) as meshcat primitives. Extras: the contact surface (a thin
translucent box on the plane ``n · p = c``), the desired base path (a line in the ground plane),
a marker on the contact point and an arrow for the contact force ``λ_h`` [N] along the normal
(both drawn over everything, sized from the robot's size; the arrow's length is proportional
to λ_h, the scale written on the page). Joints can be drawn translucent (the paper robot's 1 m
wheels, which hide the arm).

The page has its own player (meshcat's animator, seeked to the page's clock): play/pause, a
time slider, the speed, loop and a time readout at the bottom (space plays, the arrow keys
step a frame), starting in a loop, paused or playing once; an overlay plotting λ_h against λ_d
and ‖ζ − ζ_d‖ over the run with a cursor at the time shown and their values; and a camera
placed along a view direction (from behind the robot, wheels edge-on) at the distance where
every corner of the robot's and the contact's boxes at sampled frames is in view above the
control bar, or following the robot when the run covers much more ground than its size.

The package has four parts: :mod:`~mobman_pin.replay.scene` (the scene as meshcat objects and
commands), :mod:`~mobman_pin.replay.animation` (the frames shown and the keyframes, as a meshcat
``Animation``), :mod:`~mobman_pin.replay.page` (the self-contained HTML page) and
:mod:`~mobman_pin.replay.build` (:func:`build_replay`, :func:`replay_run`, :func:`save_replay`).
meshcat is imported only when a replay is built.

How the file stays small:

- The geometry of each Pinocchio joint is one ``set_object`` (a three.js Group) that stores each
  of its meshes (by file and scale) and materials once; the scene has one node per joint.
- Vertices are float32 and triangle indices uint16 (uint32 past 65535 vertices) as msgpack
  typed-array extensions, not the mesh files' text (a UR5's COLLADA files are 6.7 MB of text,
  1.2 MB as arrays).
- Only the joint nodes are animated (position + quaternion tracks), with the keyframe values
  packed as float32, at ``fps`` frames per second (the logged samples are thinned).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mobman_pin._lazy import lazy_exports
from mobman_pin.exceptions import ReplayError

__all__ = ["DEFAULT_FPS", "ReplayError", "build_replay", "frame_indices", "replay_run",
           "save_replay"]

DEFAULT_FPS = 25.0
"""Default frame rate of the replay animation [frames/s]."""


if TYPE_CHECKING:
    from mobman_pin.replay.animation import frame_indices
    from mobman_pin.replay.build import build_replay, replay_run, save_replay
else:
    __getattr__, __dir__ = lazy_exports(__name__, {
        "build_replay": "mobman_pin.replay.build", "replay_run": "mobman_pin.replay.build",
        "save_replay": "mobman_pin.replay.build",
        "frame_indices": "mobman_pin.replay.animation",
    })
