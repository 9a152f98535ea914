"""One state object that runs Pinocchio once for (q, v) and caches what every term needs."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["KinematicState", "symmetrized"]

_TRIL: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def symmetrized(M: np.ndarray) -> np.ndarray:
    """A copy of CRBA's upper-triangular result with the lower triangle filled in."""
    n = M.shape[0]
    idx = _TRIL.get(n)
    if idx is None:
        idx = _TRIL[n] = np.tril_indices(n, -1)
    out = M.copy()
    out[idx] = out.T[idx]
    return out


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
        dynamics: True: compute M, C, G too; "kkt": M and the nonlinear effects C v + G
            (``nle``) only, as a forward-dynamics step needs; False: kinematics only.
    """

    __slots__ = ("model", "data", "q", "v", "M", "C", "G", "nle")

    def __init__(self, model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                 dynamics: bool | str = True):
        self.model = model
        self.data = data
        self.q = np.asarray(q, dtype=float)
        self.v = np.asarray(v, dtype=float)
        self.C = self.G = self.nle = self.M = None
        if dynamics:
            self.M = symmetrized(pin.crba(model, data, self.q))  # (nv, nv) [kg, kg m, kg m^2]
            if dynamics == "kkt":  # what a forward-dynamics step needs: C v + G only
                self.nle = pin.nonLinearEffects(model, data, self.q, self.v).copy()
            else:
                self.C = pin.computeCoriolisMatrix(model, data, self.q, self.v).copy()  # (nv, nv)
                self.G = pin.computeGeneralizedGravity(model, data, self.q).copy()  # (nv,)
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
