"""One state object that runs Pinocchio once for (q, v) and caches what every term needs."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from mobman_pin.exceptions import StaleStateError

__all__ = ["KinematicState", "symmetrized"]

#: evaluation count of each pin.Data in use, by id (a state holds its data, so an id is not
#: reused while a state refers to it)
_GENERATION: dict[int, int] = {}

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

    The state reads its Pinocchio ``data`` lazily (Jacobians, placements), so a later state built
    on the same data invalidates it: reading an invalidated state raises
    :class:`~mobman_pin.exceptions.StaleStateError` instead of silently returning the later
    state's values. Arrays already taken from a state (M, C, G, Jacobians, and every
    :class:`~mobman_pin.model.projections.ModelTerms`) are copies the state owns and stay valid.

    Args:
        model: the Pinocchio model (nq == nv).
        data: a Pinocchio data of the model, overwritten.
        q: configuration (nq,) [m, rad].
        v: velocity (nv,) [m/s, rad/s].
        dynamics: True: compute M, C, G too; "kkt": M and the nonlinear effects C v + G
            (``nle``) only, as a forward-dynamics step needs; "mass": M only; "nle": the
            nonlinear effects only; False: kinematics only.
    """

    __slots__ = ("model", "data", "q", "v", "M", "C", "G", "nle", "_gen")

    def __init__(self, model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                 dynamics: bool | str = True):
        self.model = model
        self.data = data
        self.q = np.array(q, dtype=float)  # owned copies: a caller's later edit cannot change
        self.v = np.array(v, dtype=float)  # the state
        self.M: np.ndarray = None  # type: ignore[assignment]  # set unless dynamics is False
        self.C: np.ndarray = None  # type: ignore[assignment]
        self.G: np.ndarray = None  # type: ignore[assignment]
        self.nle: np.ndarray = None  # type: ignore[assignment]
        self._gen = _GENERATION[id(data)] = _GENERATION.get(id(data), 0) + 1
        if dynamics:
            if dynamics != "nle":
                self.M = symmetrized(pin.crba(model, data, self.q))  # (nv, nv) [kg, kg m^2]
            if dynamics in ("kkt", "nle"):  # what a forward-dynamics step needs: C v + G only
                self.nle = pin.nonLinearEffects(model, data, self.q, self.v).copy()
            elif dynamics != "mass":
                self.C = pin.computeCoriolisMatrix(model, data, self.q, self.v).copy()  # (nv, nv)
                self.G = pin.computeGeneralizedGravity(model, data, self.q).copy()  # (nv,)
        pin.computeJointJacobiansTimeVariation(model, data, self.q, self.v)
        pin.updateFramePlacements(model, data)

    def _check(self) -> None:
        if _GENERATION.get(id(self.data)) != self._gen:
            raise StaleStateError(
                "this KinematicState's Pinocchio data was reused by a later evaluation; read "
                "what you need before evaluating again, or build states on separate datas "
                "(model.createData())")

    @property
    def valid(self) -> bool:
        """Whether the state's Pinocchio data still holds this state's results."""
        return _GENERATION.get(id(self.data)) == self._gen

    def joint_jacobian(self, joint_id: int) -> np.ndarray:
        """6 x nv Jacobian of a joint frame, LOCAL_WORLD_ALIGNED (linear part first)."""
        self._check()
        return pin.getJointJacobian(self.model, self.data, joint_id, pin.LOCAL_WORLD_ALIGNED)

    def joint_jacobian_dot(self, joint_id: int) -> np.ndarray:
        """Time derivative of :meth:`joint_jacobian` along v."""
        self._check()
        return pin.getJointJacobianTimeVariation(self.model, self.data, joint_id,
                                                 pin.LOCAL_WORLD_ALIGNED)

    def frame_jacobian(self, frame_id: int) -> np.ndarray:
        """6 x nv Jacobian of a frame, LOCAL_WORLD_ALIGNED (linear part first)."""
        self._check()
        return pin.getFrameJacobian(self.model, self.data, frame_id, pin.LOCAL_WORLD_ALIGNED)

    def frame_jacobian_dot(self, frame_id: int) -> np.ndarray:
        """Time derivative of :meth:`frame_jacobian` along v."""
        self._check()
        return pin.getFrameJacobianTimeVariation(self.model, self.data, frame_id,
                                                 pin.LOCAL_WORLD_ALIGNED)

    def frame_placement(self, frame_id: int) -> pin.SE3:
        """World placement of a frame (a copy)."""
        self._check()
        return pin.SE3(self.data.oMf[frame_id])
