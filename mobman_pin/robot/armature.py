"""Rotor inertia of geared motors as Pinocchio's ``model.armature``.

A motor of rotor inertia J_m [kg·m²] behind a gear of ratio G_r adds the reflected inertia
J_m G_r² to its joint's diagonal entry of the joint-space inertia M(q). Pinocchio carries it in
``model.armature`` (one entry per velocity): ``crba`` adds it to the diagonal of M, ``aba`` uses
it, and ``Model.saveToString`` serializes it, so the compiled engine (which receives the
serialized model) sees the same M(q) as the Python one.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from mobman_pin.robot.robot import Robot

__all__ = ["armature_vector", "with_armature"]


def armature_vector(robot: Robot, armature: ArrayLike, joints: Sequence[str] | None = None
                    ) -> np.ndarray:
    """The (nv,) armature vector [kg·m², kg] of ``robot``, 0 off the given joints.

    ``armature`` has one value per joint of ``joints`` (default the motors,
    ``robot.actuated_joints``).
    """
    names = list(robot.actuated_joints if joints is None else joints)
    a = np.asarray(armature, float).reshape(-1)
    if a.shape != (len(names),):
        raise ValueError(f"expected {len(names)} armature values (one per joint of {names}), "
                         f"got {a.shape[0]}")
    out = np.zeros(robot.nv)
    out[robot.joint_indices(names)] = a
    return out


def with_armature(robot: Robot, armature: ArrayLike, joints: Sequence[str] | None = None
                  ) -> Robot:
    """A copy of ``robot`` whose Pinocchio model has ``armature`` [kg·m², kg] on ``joints``.

    ``joints`` defaults to the motors, in the order of ``robot.actuated_joints`` (e.g.
    ``MotorParameters.armature``); the values are added to the armature the model already has.

    ``robot`` itself is returned when every value is zero (the paper's motors). The copy has its
    own ``pinocchio.Model`` and ``Data``; its URDF text is the robot's (a URDF has no armature).

    Raises:
        ValueError: the number of values is not the number of joints, or a value is < 0.
    """
    a = armature_vector(robot, armature, joints)
    if np.any(a < 0) or not np.all(np.isfinite(a)):
        raise ValueError(f"armature values must be finite and >= 0, got {a.tolist()}")
    if not np.any(a):
        return robot
    out = copy.copy(robot)
    model = pin.Model(robot.model)
    model.armature = np.asarray(robot.model.armature, float) + a
    out.model = model
    out.data = model.createData()
    return out
