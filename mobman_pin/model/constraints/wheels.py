"""Rolling without slipping of two wheels on one axle, from the wheels' contact-point Jacobians."""

from __future__ import annotations

import math

import numpy as np

from mobman_pin.exceptions import WheelConfigurationError
from mobman_pin.model.state import KinematicState

__all__ = ["WheelRolling", "pivoted_order"]


def pivoted_order(X: np.ndarray, rtol: float = 1e-12) -> np.ndarray:
    """The order in which QR with column pivoting on X^T takes the rows of X (r, n).

    LAPACK's dgeqp3 (``scipy.linalg.qr(X.T, pivoting=True)``): at each step the remaining row
    with the largest norm orthogonal to the rows taken, a tie (within ``rtol``) going to the
    earliest position after the swaps made so far. Written in numpy so that building a
    :class:`WheelRolling` does not import scipy (tests/test_engines.py checks that it picks
    LAPACK's rows on every shipped robot).
    """
    R = np.array(X, dtype=float).T.copy()
    c = R.shape[1]
    perm = list(range(c))
    for i in range(c):
        norms = np.sqrt(np.einsum("ij,ij->j", R[:, i:], R[:, i:]))
        top = float(norms.max())
        p = i + int(np.flatnonzero(norms >= top * (1.0 - rtol))[0])
        R[:, [i, p]] = R[:, [p, i]]
        perm[i], perm[p] = perm[p], perm[i]
        if top > 0:
            u = R[:, i] / norms[p - i]
            R[:, i + 1:] -= np.outer(u, u @ R[:, i + 1:])
    return np.array(perm)


class WheelRolling:
    """Nonholonomic constraints A(q) v = 0 of two wheels rolling without slipping.

    Each wheel touches the ground at the point c = o - r e_z below its joint origin o (the wheel
    centre; r the wheel radius [m]). Rolling without slipping says c, as a point of the wheel,
    has zero horizontal velocity: with Pinocchio's LOCAL_WORLD_ALIGNED joint Jacobian
    ``[J_v; J_w]``,

        v_c = (J_v - [a]x J_w) v,   a = -r e_z.

    The two horizontal components of v_c, expressed in the base's heading frame R_z(theta)^T
    (along the base's x and y axes; which is forward depends on the URDF), give four rows;
    the two lateral rows coincide for wheels
    on one axle, so the rank is 3. The independent rows are chosen once, by pivoted QR at a
    generic state (:func:`pivoted_order`), and the numerical rank is stored in :attr:`rank`.

    Args:
        robot: the :class:`~mobman_pin.robot.Robot`.
        wheel_radius: radius [m]; default the robot's (read from the URDF's wheel geometry).
    """

    def __init__(self, robot, wheel_radius: float | None = None):
        self.robot = robot
        self.radius = float(robot.wheel_radius if wheel_radius is None else wheel_radius)
        if not self.radius > 0:
            raise WheelConfigurationError(f"wheel radius must be > 0 m, got {self.radius}")
        self.joint_ids = [robot.model.getJointId(w) for w in robot.wheel_joints]
        self._itheta = robot.joint_index("base_theta")
        # v_c = (J_v - [a]x J_w) v with a = -r e_z: x row J_vx - r J_wy, y row J_vy + r J_wx,
        # applied to the stacked 6-row LOCAL_WORLD_ALIGNED joint Jacobians of the two wheels
        r = self.radius
        P = np.zeros((4, 12))
        for w in range(2):
            P[2 * w, 6 * w + 0], P[2 * w, 6 * w + 4] = 1.0, -r
            P[2 * w + 1, 6 * w + 1], P[2 * w + 1, 6 * w + 3] = 1.0, r
        self._P = P
        # rank and row selection at a generic state
        # a generic configuration, deterministic (no numpy.random import on the simulate path):
        # 0.9 sin(1 + 2.4 i), the golden angle apart, so no two coordinates are related
        q = 0.9 * np.sin(1.0 + 2.399963 * np.arange(robot.nq))
        st = KinematicState(robot.model, robot.model.createData(), q, np.zeros(robot.nv),
                            dynamics=False)
        raw = self._raw(st)
        s = np.linalg.svd(raw, compute_uv=False)
        self.singular_values = s
        self.rank = int(np.sum(s > 1e-9 * max(1.0, s[0])))
        if self.rank != 3:
            raise WheelConfigurationError(
                f"the wheel rolling constraints have rank {self.rank}, expected 3 for two wheels "
                f"on one axle (singular values {np.round(s, 6)})")
        piv = pivoted_order(raw)
        self.rows = np.sort(piv[: self.rank])
        self.size = self.rank
        # the kept rows of R_z(theta)^T P as c K_c + s K_s (see matrix_and_dot)
        Rc = np.kron(np.eye(2), np.eye(2))  # cos part of [[c, s], [-s, c]] per wheel
        Rs = np.kron(np.eye(2), np.array([[0.0, 1.0], [-1.0, 0.0]]))
        self._K = np.vstack([(Rc @ P)[self.rows], (Rs @ P)[self.rows]])

    def _stacked(self, st: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """Contact-point xy velocity rows of both wheels in world axes (4, nv), and d/dt."""
        n = st.v.size
        Js = np.empty((12, n))
        dJs = np.empty((12, n))
        for w, jid in enumerate(self.joint_ids):
            Js[6 * w: 6 * w + 6] = st.joint_jacobian(jid)
            dJs[6 * w: 6 * w + 6] = st.joint_jacobian_dot(jid)
        return self._P.dot(Js), self._P.dot(dJs)

    def _raw(self, st: KinematicState) -> np.ndarray:
        """All four rows (forward/lateral of each wheel's contact point), (4, nv)."""
        T, _ = self._stacked(st)
        th = st.q[self._itheta]
        c, s = np.cos(th), np.sin(th)
        R = np.array([[c, s, 0, 0], [-s, c, 0, 0], [0, 0, c, s], [0, 0, -s, c]])
        return R.dot(T)

    def matrix_and_dot(self, st: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """A (3, nv) and its time derivative Adot (3, nv) along v [dimensionless, m].

        With c = cos(theta), s = sin(theta), the kept rows of R_z(theta)^T P are
        c K_c + s K_s (constant K_c, K_s), so A = c T_c + s T_s with [T_c; T_s] = K J_stacked,
        and Adot = c dT_c + s dT_s + theta' (c T_s - s T_c).
        """
        n = st.v.size
        Js = np.empty((12, n))
        dJs = np.empty((12, n))
        j0, j1 = self.joint_ids
        Js[:6] = st.joint_jacobian(j0)
        Js[6:] = st.joint_jacobian(j1)
        dJs[:6] = st.joint_jacobian_dot(j0)
        dJs[6:] = st.joint_jacobian_dot(j1)
        T = self._K.dot(Js)
        dT = self._K.dot(dJs)
        th = float(st.q[self._itheta])
        wd = float(st.v[self._itheta])
        c, s = math.cos(th), math.sin(th)
        A = c * T[:3] + s * T[3:]
        Ad = c * dT[:3] + s * dT[3:] + (wd * c) * T[3:] - (wd * s) * T[:3]
        return A, Ad

    def matrix(self, st: KinematicState) -> np.ndarray:
        """A(q) (3, nv): A v = 0 is rolling without slipping."""
        return self.matrix_and_dot(st)[0]

    def matrix_dot(self, st: KinematicState) -> np.ndarray:
        """Adot(q, v) (3, nv), so that d/dt (A v) = A vdot + Adot v."""
        return self.matrix_and_dot(st)[1]
