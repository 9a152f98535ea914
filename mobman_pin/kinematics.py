"""One state object that runs Pinocchio once for (q, v) and caches what every term needs."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["KinematicState"]


class KinematicState:
    """Pinocchio results for one (q, v): dynamics terms, joint Jacobians and their derivatives.

    Construction calls, once each: ``crba`` (M), ``computeCoriolisMatrix`` (C),
    ``computeGeneralizedGravity`` (G), ``computeJointJacobiansTimeVariation`` (kinematics,
    joint Jacobians and their time derivatives) and ``updateFramePlacements``. Frame Jacobians are
    then read from the cache.

    Args:
        model: the Pinocchio model (nq == nv).
        data: a Pinocchio data of the model, overwritten.
        q: configuration (nq,) [m, rad].
        v: velocity (nv,) [m/s, rad/s].
        dynamics: compute M, C, G too (False for pure kinematics, e.g. Newton solves).
    """

    __slots__ = ("model", "data", "q", "v", "M", "C", "G")

    def __init__(self, model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                 dynamics: bool = True):
        self.model = model
        self.data = data
        self.q = np.asarray(q, dtype=float)
        self.v = np.asarray(v, dtype=float)
        if dynamics:
            M = pin.crba(model, data, self.q)
            self.M = np.triu(M) + np.triu(M, 1).T  # (nv, nv) [kg, kg m, kg m^2]
            self.C = pin.computeCoriolisMatrix(model, data, self.q, self.v).copy()  # (nv, nv)
            self.G = pin.computeGeneralizedGravity(model, data, self.q).copy()  # (nv,)
        else:
            self.M = self.C = self.G = None
        pin.computeJointJacobiansTimeVariation(model, data, self.q, self.v)
        pin.updateFramePlacements(model, data)

    def joint_jacobian(self, joint_id: int) -> np.ndarray:
        """6 x nv Jacobian of a joint frame, LOCAL_WORLD_ALIGNED (linear part first)."""
        return pin.getJointJacobian(self.model, self.data, joint_id, pin.LOCAL_WORLD_ALIGNED)

    def joint_jacobian_dot(self, joint_id: int) -> np.ndarray:
        """Time derivative of :meth:`joint_jacobian` along v."""
        return pin.getJointJacobianTimeVariation(self.model, self.data, joint_id,
                                                 pin.LOCAL_WORLD_ALIGNED)

    def frame_jacobian(self, frame_id: int) -> np.ndarray:
        """6 x nv Jacobian of a frame, LOCAL_WORLD_ALIGNED (linear part first)."""
        return pin.getFrameJacobian(self.model, self.data, frame_id, pin.LOCAL_WORLD_ALIGNED)

    def frame_jacobian_dot(self, frame_id: int) -> np.ndarray:
        """Time derivative of :meth:`frame_jacobian` along v."""
        return pin.getFrameJacobianTimeVariation(self.model, self.data, frame_id,
                                                 pin.LOCAL_WORLD_ALIGNED)

    def frame_placement(self, frame_id: int) -> pin.SE3:
        """World placement of a frame."""
        return self.data.oMf[frame_id]

    def joint_placement(self, joint_id: int) -> pin.SE3:
        """World placement of a joint frame."""
        return self.data.oMi[joint_id]
