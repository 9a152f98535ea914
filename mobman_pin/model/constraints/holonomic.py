"""Holonomic constraints h(q) = 0: an end-effector point on a plane, and a generic h(q)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from mobman_pin.exceptions import ConstraintError
from mobman_pin.model.state import KinematicState

__all__ = ["FunctionConstraint", "HolonomicConstraint", "PlaneContact"]


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class HolonomicConstraint:
    """Base class of holonomic constraints h(q) = 0 of size :attr:`size` (k).

    Subclasses implement :meth:`terms`, returning (h, J, Jdot) with h (k,), J = dh/dq (k, nv)
    and Jdot (k, nv) its time derivative along v. The multiplier lambda_h of the constraint is the
    generalized force J^T lambda_h that the constraint applies to the robot.
    """

    size: int = 1
    name: str = "holonomic"

    def terms(self, st: KinematicState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The residual h (k,), its Jacobian J (k, nv) and Jdot (k, nv) at the state."""
        raise NotImplementedError

    def residual(self, st: KinematicState) -> np.ndarray:
        """h(q) (k,) [m for a plane contact]."""
        return self.terms(st)[0]

    def jacobian(self, st: KinematicState) -> np.ndarray:
        """J(q) = dh/dq (k, nv)."""
        return self.terms(st)[1]

    def jacobian_dot(self, st: KinematicState) -> np.ndarray:
        """Jdot(q, v) (k, nv), so that d/dt (J v) = J vdot + Jdot v."""
        return self.terms(st)[2]


class PlaneContact(HolonomicConstraint):
    """A point of an end-effector frame on a plane: h(q) = n . p(q) - c = 0.

    p is the world position [m] of ``point`` (given in the frame's own axes [m]); n is the
    plane's unit normal, pointing from the surface towards the robot, and c the plane offset [m].
    A positive multiplier lambda_h [N] is the surface pushing the point along +n, so a commanded
    pressing force is a positive lambda_d.

    Args:
        robot: the :class:`~mobman_pin.robot.Robot`.
        frame: the contact frame's name (raises FrameNotFoundError listing near names).
        normal: plane normal (3,), normalized here.
        offset: plane offset c [m].
        point: the contact point in the frame's axes (3,) [m].
    """

    size = 1

    def __init__(self, robot, frame: str, normal: Sequence[float] = (0.0, 0.0, 1.0),
                 offset: float = 0.0, point: Sequence[float] = (0.0, 0.0, 0.0)):
        self.robot = robot
        self.frame = frame
        self.frame_id = robot.frame_id(frame)
        n = np.asarray(normal, dtype=float)
        # scaled by its largest component before the norm: 1e200 neither overflows nor
        # normalizes to (0, 0, 0)
        big = float(np.max(np.abs(n))) if n.shape == (3,) and np.all(np.isfinite(n)) else 0.0
        if not big > 0 or not big * np.linalg.norm(n / big) > 1e-12:
            raise ConstraintError(f"plane normal must be a finite, non-zero 3-vector, got "
                                  f"{normal!r}")
        self.normal = (n / big) / np.linalg.norm(n / big)
        self.offset = float(offset)
        self.point = np.asarray(point, dtype=float)
        if self.point.shape != (3,):
            raise ConstraintError(f"contact point must be a 3-vector [m], got {point!r}")
        self._has_point = bool(np.any(self.point))
        self.name = f"{frame} on plane n={np.round(self.normal, 4).tolist()}, c={self.offset:g} m"

    def position(self, st: KinematicState) -> np.ndarray:
        """World position of the contact point (3,) [m]."""
        M = st.frame_placement(self.frame_id)
        return M.translation + M.rotation @ self.point

    def terms(self, st: KinematicState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The exact h = n . p - c (1,) [m], J (1, nv) and Jdot (1, nv) at the state."""
        M = st.frame_placement(self.frame_id)
        J6 = st.frame_jacobian(self.frame_id)
        dJ6 = st.frame_jacobian_dot(self.frame_id)
        n = self.normal
        if self._has_point:
            rp = M.rotation @ self.point
            w = J6[3:] @ st.v
            nJ = n @ J6[:3] - n @ _skew(rp) @ J6[3:]
            ndJ = n @ dJ6[:3] - n @ _skew(rp) @ dJ6[3:] - n @ _skew(np.cross(w, rp)) @ J6[3:]
            p = M.translation + rp
        else:
            nJ = n.dot(J6[:3])
            ndJ = n.dot(dJ6[:3])
            p = M.translation
        h = np.array([n.dot(p) - self.offset])
        return h, nJ.reshape(1, -1), ndJ.reshape(1, -1)


class FunctionConstraint(HolonomicConstraint):
    """A generic holonomic constraint from a function h(q) -> (k,).

    The Jacobian is ``jacobian(q)`` when given, else central finite differences of h (step
    ``eps``); Jdot is a central difference of J along v. Use it for constraints that are not a
    point on a plane; for a plane, :class:`PlaneContact` is exact and faster.

    Args:
        h: the constraint function, q (nq,) -> (k,).
        size: k.
        jacobian: optional analytic J(q) (k, nv).
        eps: finite-difference step [rad or m].
        name: a label for messages.
    """

    def __init__(self, h: Callable[[np.ndarray], np.ndarray], size: int,
                 jacobian: Callable[[np.ndarray], np.ndarray] | None = None,
                 eps: float = 1e-6, name: str = "h(q)"):
        if size < 1:
            raise ConstraintError(f"constraint size must be >= 1, got {size}")
        self.h = h
        self.size = int(size)
        self._jac = jacobian
        self.eps = float(eps)
        self.name = name

    def _J(self, q: np.ndarray) -> np.ndarray:
        if self._jac is not None:
            return np.array(self._jac(q), dtype=float, ndmin=2)  # a copy: the terms own it
        n = q.size
        J = np.empty((self.size, n))
        for i in range(n):
            dq = np.zeros(n)
            dq[i] = self.eps
            J[:, i] = (np.asarray(self.h(q + dq)) - np.asarray(self.h(q - dq))) / (2 * self.eps)
        return J

    def terms(self, st: KinematicState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h(q) (k,), J (k, nv) and Jdot (k, nv), the last a central difference of J along v.

        Raises:
            ConstraintError: h(q) does not have the shape (size,).
        """
        q, v = st.q, st.v
        hv = np.array(self.h(q), dtype=float, ndmin=1)  # a copy: the terms own it
        if hv.shape != (self.size,):
            raise ConstraintError(f"{self.name}: h(q) has shape {hv.shape}, expected ({self.size},)")
        J = self._J(q)
        e = self.eps
        Jd = (self._J(q + e * v) - self._J(q - e * v)) / (2 * e)
        return hv, J, Jd
