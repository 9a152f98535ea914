"""Rolling without slipping of two wheels on one axle, from the wheels' contact-point Jacobians."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..exceptions import WheelConfigurationError
from ..kinematics import KinematicState

__all__ = ["WheelRolling"]


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class WheelRolling:
    """Nonholonomic constraints A(q) v = 0 of two wheels rolling without slipping.

    Each wheel touches the ground at the point c = o - r e_z below its joint origin o (the wheel
    centre; r the wheel radius [m]). Rolling without slipping says c, as a point of the wheel,
    has zero horizontal velocity: with Pinocchio's LOCAL_WORLD_ALIGNED joint Jacobian
    ``[J_v; J_w]``,

        v_c = (J_v - [a]x J_w) v,   a = -r e_z.

    The two horizontal components of v_c, expressed in the base's heading frame R_z(theta)^T,
    give four rows (forward and lateral for each wheel); the two lateral rows coincide for wheels
    on one axle, so the rank is 3. The independent rows are chosen once, by pivoted QR at a
    generic state, and the numerical rank is stored in :attr:`rank`.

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
        self._a = np.array([0.0, 0.0, -self.radius])
        self._Sa = _skew(self._a)
        self._itheta = robot.joint_index("base_theta")
        # rank and row selection at a generic state
        rng = np.random.default_rng(12345)
        q = rng.uniform(-1.0, 1.0, robot.nq)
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
        _, _, piv = scipy.linalg.qr(raw.T, pivoting=True)
        self.rows = np.sort(piv[: self.rank])
        self.size = self.rank

    def _rotation_T(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = q[self._itheta]
        c, s = np.cos(th), np.sin(th)
        return np.array([[c, s], [-s, c]]), np.array([[-s, c], [-c, -s]])

    def _contact_terms(self, st: KinematicState):
        Jc, dJc = [], []
        for jid in self.joint_ids:
            J = st.joint_jacobian(jid)
            dJ = st.joint_jacobian_dot(jid)
            Jc.append(J[:2] - self._Sa[:2] @ J[3:])
            dJc.append(dJ[:2] - self._Sa[:2] @ dJ[3:])
        return Jc, dJc

    def _raw(self, st: KinematicState) -> np.ndarray:
        R, _ = self._rotation_T(st.q)
        Jc, _ = self._contact_terms(st)
        return np.vstack([R @ J for J in Jc])

    def matrix_and_dot(self, st: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """A (3, nv) and its time derivative Adot (3, nv) along v [dimensionless, m]."""
        R, dR = self._rotation_T(st.q)
        dR = dR * st.v[self._itheta]
        Jc, dJc = self._contact_terms(st)
        A = np.vstack([R @ J for J in Jc])[self.rows]
        Ad = np.vstack([dR @ J + R @ dJ for J, dJ in zip(Jc, dJc)])[self.rows]
        return A, Ad

    def matrix(self, st: KinematicState) -> np.ndarray:
        """A(q) (3, nv): A v = 0 is rolling without slipping."""
        return self.matrix_and_dot(st)[0]

    def matrix_dot(self, st: KinematicState) -> np.ndarray:
        """Adot(q, v) (3, nv), so that d/dt (A v) = A vdot + Adot v."""
        return self.matrix_and_dot(st)[1]
