"""Constraint projections of the paper, built numerically: H, L, Z and the reduced matrices.

With n generalized coordinates q, l = 3 wheel constraints A(q) v = 0 and k holonomic
constraints h(q) = 0 (Jacobian J), the equations of motion are

    M(q) qdd + C(q, v) v + G(q) + d = B tau + A^T lambda_n + J^T lambda_h.

* H (n, p), p = n - l, spans the null space of A: v = H eta_dot. With the *partition* option the
  p independent coordinates are true coordinates: v_D = -A_D^{-1} A_I v_I.
* J1 = J H (k, p); L (p, p - k) spans its null space: eta_dot = L zeta_dot, with k dependent
  coordinates among the independent ones: eta_dot_D = -J2^{-1} J_zeta zeta_dot.
* M1 = H^T M H, C1 = H^T (M Hdot + C H), G1 = H^T G, B1 = H^T B, Cbar = M1 Ldot + C1 L
  (the paper's C^1), M_L = L^T M1 L, C_L = L^T Cbar, G_L = L^T G1,
  Z = (J1 M1^{-1} J1^T)^{-1} J1 M1^{-1}.

Reduced dynamics (on both constraint manifolds, u = B1 tau, d1 = H^T d):

    M_L zeta_dd + C_L zeta_dot + G_L + L^T d1 = L^T u,
    lambda_h = Z (Cbar zeta_dot + G1 + d1 - u).

``ConstrainedModel.forward_dynamics`` solves the full KKT system instead; the two agree (tested).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mobman_pin.exceptions import ConstraintError, JointNotFoundError, SingularPartitionError
from mobman_pin.model._lapack import lapack
from mobman_pin.model.constraints import HolonomicConstraint, WheelRolling
from mobman_pin.model.state import KinematicState

__all__ = ["ConstrainedModel", "ForwardDynamics", "KKTStep", "ModelTerms", "check_state",
           "frozen_array"]


def frozen_array(x: object) -> np.ndarray:
    """``x`` as a read-only float64 array that nothing else writes into.

    An array that is already read-only float64 (and whose base, if any, is read-only too) is
    returned as it is; anything else is copied first. What the engines hand a controller
    (:class:`~mobman_pin.control.Measurement`, :class:`~mobman_pin.control.Reference`,
    :class:`ModelTerms`)
    is made of such arrays: a controller may keep them (the next step never overwrites them),
    and writing into one raises ``ValueError: assignment destination is read-only`` instead of
    changing the run (take a ``.copy()`` to work on one).

    Args:
        x: An array or anything ``numpy.array`` takes (a list, a number).

    Returns:
        The read-only array.
    """
    if (type(x) is np.ndarray and x.dtype == np.float64 and not x.flags.writeable
            and (x.base is None or not getattr(x.base, "flags", x.flags).writeable)):
        return x
    a = np.array(x, dtype=float)
    a.flags.writeable = False
    return a



@dataclass
class ModelTerms:
    """Everything the controllers and the simulator read at one state (q, v).

    Shapes: n = nv, l = 3, k = number of holonomic constraints, p = n - l, m motors. Units follow
    q: [m] and [rad]; forces [N] and torques [N m].

    The terms that :meth:`ConstrainedModel.evaluate` returns are the caller's own on either
    engine: every array is read-only (writing into one raises ``ValueError``; take a
    ``.copy()``) and no later evaluation overwrites it, so terms kept from an earlier step
    keep their values.
    """

    q: np.ndarray  # (n,)
    v: np.ndarray  # (n,)
    M: np.ndarray  # (n, n)
    C: np.ndarray  # (n, n)
    G: np.ndarray  # (n,)
    A: np.ndarray  # (l, n)
    Adot: np.ndarray  # (l, n)
    h: np.ndarray  # (k,)
    J: np.ndarray  # (k, n)
    Jdot: np.ndarray  # (k, n)
    H: np.ndarray  # (n, p)
    Hdot: np.ndarray  # (n, p)
    J1: np.ndarray  # (k, p)
    J1dot: np.ndarray  # (k, p)
    L: np.ndarray  # (p, p - k)
    Ldot: np.ndarray  # (p, p - k)
    M1: np.ndarray  # (p, p)
    C1: np.ndarray  # (p, p)
    G1: np.ndarray  # (p,)
    B1: np.ndarray  # (p, m)
    Cbar: np.ndarray  # (p, p - k): the paper's C^1 = M1 Ldot + C1 L
    Z: np.ndarray  # (k, p)
    eta_dot: np.ndarray  # (p,)
    zeta_dot: np.ndarray  # (p - k,)

    # M_L, C_L, G_L are computed on first use: not every controller reads them (the robust
    # law does not), and the controller evaluates the terms at every control step.
    @functools.cached_property
    def M_L(self) -> np.ndarray:
        """L^T M1 L (p - k, p - k)."""
        return _readonly(self.L.T.dot(self.M1.dot(self.L)))

    @functools.cached_property
    def C_L(self) -> np.ndarray:
        """L^T Cbar (p - k, p - k)."""
        return _readonly(self.L.T.dot(self.Cbar))

    @functools.cached_property
    def G_L(self) -> np.ndarray:
        """L^T G1 (p - k,)."""
        return _readonly(self.L.T.dot(self.G1))

    @property
    def Adot_v(self) -> np.ndarray:
        """Adot v (l,) [m/s^2 scale]."""
        return _readonly(self.Adot @ self.v)

    @property
    def Jdot_v(self) -> np.ndarray:
        """Jdot v (k,) [m/s^2 for a plane contact]."""
        return _readonly(self.Jdot @ self.v)


def check_state(q: object, v: object, n: int, names: Sequence[str] = ()) -> None:
    """The check of :meth:`ConstrainedModel.evaluate`'s arguments (both engines, one message).

    Each of q [m, rad] and v [m/s, rad/s] must be a numpy array of n finite real values.

    Args:
        q: The configuration given.
        v: The velocity given.
        n: The number of joints nv.
        names: The joint names (to name a non-finite entry).

    Raises:
        TypeError: an argument that is not a numpy array of real numbers (a list, a tuple...).
        ValueError: a wrong shape, or a non-finite entry (named with its joint).
    """
    for name, x, unit in (("q", q, "[m, rad]"), ("v", v, "[m/s, rad/s]")):
        if type(x) is not np.ndarray or x.dtype.kind not in "fiu":
            got = (f"an array of dtype {x.dtype}" if isinstance(x, np.ndarray) else
                   f"a {type(x).__name__}")
            raise TypeError(f"evaluate(q, v): {name} must be a numpy array of {n} real values "
                            f"{unit}, one per joint; got {got} (np.asarray({name}, float) "
                            "makes one)")
        if x.shape != (n,):
            raise ValueError(f"evaluate(q, v): {name} must hold {n} values {unit}, one per "
                             f"joint; got shape {x.shape}")
        if not np.isfinite(x).all():
            bad = np.flatnonzero(~np.isfinite(x))[:4].tolist()
            what = ", ".join(f"{name}[{i}]" + (f" ({names[i]})" if i < len(names) else "")
                             + f" = {x[i]}" for i in bad)
            raise ValueError(f"evaluate(q, v): {name} must be finite; got {what}")


def _readonly(a: np.ndarray) -> np.ndarray:
    """A fresh array ``a`` (nothing else holds it), made read-only in place."""
    a.flags.writeable = False
    return a



@dataclass
class ForwardDynamics:
    """Result of the constrained forward dynamics.

    Attributes:
        qdd: generalized accelerations (n,) [m/s^2, rad/s^2].
        lambda_n: wheel constraint multipliers (3,) [N].
        lambda_h: holonomic constraint multipliers (k,) [N]: the contact force along the normal.
    """

    qdd: np.ndarray
    lambda_n: np.ndarray
    lambda_h: np.ndarray


def _solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^{-1} B through LAPACK's gesv (numpy.linalg.solve costs ~5x more on small matrices)."""
    _, _, x, info = lapack.dgesv(A, B)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (LAPACK info {info})")
    return x


def _solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^{-1} B for a symmetric positive definite A (Cholesky, LAPACK posv)."""
    _, x, info = lapack.dposv(A, B)
    if info != 0:
        raise np.linalg.LinAlgError(f"matrix not positive definite (LAPACK info {info})")
    return x


def _solve_checked(Mat: np.ndarray, rhs: np.ndarray, full: np.ndarray, what: str,
                   names: Sequence[str], max_condition: float, hint: str) -> np.ndarray:
    """Solve Mat X = rhs, raising SingularPartitionError when the partition is ill-conditioned.

    The condition of the partition is ||full||_2 ||Mat^{-1}||_2, where ``full`` is the whole
    constraint matrix whose columns ``Mat`` was taken from: it is large when the dependent
    columns are small compared with the rest, not only when they are collinear. A cheap test
    screens it (|det Mat| from the LU factors against the product of the rows' norms of
    ``full``, Hadamard's bound); the norms are computed only near a singularity.
    """
    if Mat.shape[0] == 1:
        a = Mat[0, 0]
        scale = math.sqrt(full[0].dot(full[0]))
        if not abs(a) * max_condition > scale:
            raise SingularPartitionError(what, names, np.inf if a == 0 else scale / abs(a), hint)
        return rhs / a
    lu, _, x, info = lapack.dgesv(Mat, rhs)
    det = abs(float(np.prod(lu.diagonal())))
    bound = float(np.prod(np.sqrt(np.einsum("ij,ij->i", full, full))))
    if info != 0 or not det * max_condition > bound:
        sv = np.linalg.svd(Mat, compute_uv=False)
        cond = np.linalg.norm(full, 2) / sv[-1] if sv[-1] > 0 else np.inf
        if not cond < max_condition:
            raise SingularPartitionError(what, names, cond, hint)
    return x


class KKTStep:
    """One factorized KKT system at a configuration q, and its solution.

    Built by :meth:`ConstrainedModel.kkt_step`. The matrix [[M, -Abar^T], [Abar, 0]] depends on
    q only; its LU factorization serves the velocity projection (:meth:`project`) and the
    change of the accelerations with the motor torques (:meth:`acceleration_change`), which
    the simulator needs after the step's electrics are known.

    Attributes:
        q, v: the configuration [m, rad] and the velocity the dynamics used [m/s, rad/s]
            (the projected one when the step projected).
        qdd: generalized accelerations (n,) [m/s^2, rad/s^2].
        lambda_n: wheel constraint multipliers (l,) [N].
        lambda_h: holonomic multipliers (k,) [N]: the contact force along the normal.
        A, J: constraint matrices (l, n), (k, n); h: holonomic residual (k,) [m];
        Av, Jv: velocity residuals at v (l,), (k,) [m/s].
        contact_points: world positions of the plane contacts' points (c, 3) [m].
    """

    __slots__ = ("model", "_lu", "_piv", "A", "J", "q", "v", "qdd", "lambda_n", "lambda_h",
                 "h", "Av", "Jv", "contact_points")

    def __init__(self, model: ConstrainedModel, M: np.ndarray, A: np.ndarray, J: np.ndarray):
        n, l, k = model.n, model.l, J.shape[0]  # J: the contact rows in the system (k or none)
        N = n + l + k
        K = np.zeros((N, N))
        K[:n, :n] = M
        K[n:n + l, :n] = A
        K[n + l:, :n] = J
        K[:n, n:] = -K[n:, :n].T
        lu, piv, info = lapack.dgetrf(K)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular KKT matrix (LAPACK info {info}): the "
                                        "constraints are dependent or M is singular")
        self.model = model
        self._lu, self._piv = lu, piv
        self.A, self.J = A, J

    @property
    def size(self) -> int:
        """The size n + l + k of the system (k: the contact rows in it)."""
        return int(self._lu.shape[0])

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve the KKT system for a right-hand side (n + l + k,)."""
        x, info = lapack.dgetrs(self._lu, self._piv, rhs)
        if info != 0:  # pragma: no cover - getrs fails only on bad arguments
            raise np.linalg.LinAlgError(f"getrs failed (info {info})")
        return x

    def finish(self, st: KinematicState, v: np.ndarray, sol: np.ndarray, h: np.ndarray,
               Av: np.ndarray, Jv: np.ndarray) -> None:
        """Store the solution of the step (called by :meth:`ConstrainedModel.kkt_step`)."""
        n, l = self.model.n, self.model.l
        self.q, self.v = st.q, v
        self.qdd, self.lambda_n, self.lambda_h = sol[:n], sol[n:n + l], sol[n + l:]
        self.h, self.Av, self.Jv = h, Av, Jv
        pts = [c.position(st) for c in self.model.contacts if hasattr(c, "position")]
        self.contact_points = np.array(pts).reshape(-1, 3)

    def project(self, v: np.ndarray) -> np.ndarray:
        """The M-weighted projection of v [m/s, rad/s] onto {A v = 0, J v = 0} at q.

        Solves ``[[M, -Abar^T], [Abar, 0]] [dv; mu] = [0; -Abar v]``: an impulse that removes the
        velocity residual the time discretization leaves (A v and J v end at round-off).
        """
        n, l = self.model.n, self.model.l
        rhs = np.zeros(self._lu.shape[0])
        rhs[n:n + l] = -self.A.dot(v)
        rhs[n + l:] = -self.J.dot(v)
        return v + self.solve(rhs)[:n]

    def acceleration_change(self, dtau: np.ndarray) -> np.ndarray:
        """Change of qdd (n,) [m/s^2, rad/s^2] when the motor torques change by dtau.

        The KKT system is linear in the torques, so the change does not depend on the torques.

        Args:
            dtau: the change of the motor torques (m,) [N m, N].
        """
        rhs = np.zeros(self._lu.shape[0])
        rhs[: self.model.n] = self.model.B.dot(dtau)
        return self.solve(rhs)[: self.model.n]


class ConstrainedModel:
    """A robot with its wheel constraints and holonomic contacts, and the paper's projections.

    Args:
        robot: the :class:`~mobman_pin.robot.Robot`.
        contacts: holonomic constraints (e.g. one :class:`PlaneContact`); may be empty.
        independent: names of the p independent coordinates of the wheel partition. Default: all
            but the two wheels and one base translation, the one (base_x or base_y) whose
            partition is best conditioned at ``q_ref``.
        dependent: names of the k coordinates (among the independent ones) solved from the
            contacts. Default: the arm joints that condition J2 best at ``q_ref``.
        null_space: "partition" (true coordinates, default) or "orthonormal" (H^T H = I,
            eta_dot are quasi-velocities).
        q_ref: the configuration used for the default choices [m, rad]; default the robot's
            home configuration.
        max_condition: a partition block with a larger condition number raises
            :class:`SingularPartitionError`.
        wheels: the wheel constraint (default :class:`WheelRolling` of the robot).
    """

    def __init__(self, robot, contacts: Sequence[HolonomicConstraint] | HolonomicConstraint = (),
                 *, independent: Sequence[str] | None = None,
                 dependent: Sequence[str] | None = None, null_space: str = "partition",
                 q_ref: np.ndarray | None = None, max_condition: float = 1e6,
                 wheels: WheelRolling | None = None):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.n = robot.nv
        if isinstance(contacts, HolonomicConstraint):
            contacts = [contacts]
        self.contacts = list(contacts)
        self.wheels = wheels or WheelRolling(robot)
        self.l = self.wheels.size
        self.k = sum(c.size for c in self.contacts)
        self.p = self.n - self.l
        if null_space not in ("partition", "orthonormal"):
            raise ConstraintError(f"null_space must be 'partition' or 'orthonormal', got {null_space!r}")
        self.null_space = null_space
        self.max_condition = float(max_condition)
        self.B = robot.B
        q_ref = robot.q_home.copy() if q_ref is None else np.asarray(q_ref, float)
        names = robot.joint_names

        # wheel partition
        if independent is None:
            best: tuple[float, list[str]] | None = None
            for cand in ("base_x", "base_y"):
                dep = [cand, *robot.wheel_joints]
                ind = [nm for nm in names if nm not in dep]
                cond = self._partition_condition(q_ref, robot.joint_indices(dep))
                if best is None or cond < best[0]:
                    best = (cond, ind)
            assert best is not None
            independent = best[1]
        independent = list(independent)
        for nm in independent:
            robot.joint_index(nm)
        if len(independent) != self.p or len(set(independent)) != self.p:
            raise ConstraintError(
                f"expected {self.p} distinct independent coordinates (n - l = {self.n} - {self.l}),"
                f" got {len(independent)}: {independent}")
        self.independent = independent
        self.wheel_dependent = [nm for nm in names if nm not in independent]
        self.ind = robot.joint_indices(independent)
        self.dep = robot.joint_indices(self.wheel_dependent)
        self._E = np.zeros((self.n, self.p))
        self._E[self.ind, np.arange(self.p)] = 1.0

        # contact partition (indices into eta)
        if self.k:
            if dependent is None:
                dependent = self._choose_dependent(q_ref)
            dependent = list(dependent)
            for nm in dependent:
                if nm not in independent:
                    if nm not in names:
                        raise JointNotFoundError(nm, names)
                    raise ConstraintError(
                        f"dependent coordinate {nm!r} must be one of the independent coordinates "
                        f"{independent} (the wheel-dependent ones are {self.wheel_dependent})")
            if len(dependent) != self.k:
                raise ConstraintError(f"expected {self.k} dependent coordinates, got {dependent}")
        else:
            dependent = []
        self.dependent = dependent
        self.di = np.array([independent.index(nm) for nm in dependent], dtype=int)
        self.zi = np.array([i for i in range(self.p) if i not in set(self.di)], dtype=int)
        self.motion = [independent[i] for i in self.zi]
        self._L0 = np.zeros((self.p, self.p - self.k))  # L's identity rows (partition)
        self._L0[self.zi, np.arange(self.p - self.k)] = 1.0
        self.zeta_indices = robot.joint_indices(self.motion)  # indices in q (partition mode)

    # -- the model's parameters (a controller's nominal model may change them) -----------------

    #: how many changes :meth:`set_body_inertia` and :meth:`set_armature` made (the compiled
    #: engine's mirror of a controller's model follows it)
    revision = 0

    def _joint_id(self, joint: str) -> int:
        if joint not in self.robot.joint_names:
            raise JointNotFoundError(joint, self.robot.joint_names)
        return int(self.model.getJointId(joint))

    def body_inertia(self, joint: str) -> tuple[float, np.ndarray, np.ndarray]:
        """The inertia of the body a joint moves (its child link and the links fixed to it).

        Args:
            joint: A joint of ``robot.joint_names`` (the names ``[plant.*] link_mass_scale``
                takes: ``base_theta`` for the paper's base).

        Returns:
            (mass [kg], centre of mass (3,) [m] in the joint's frame, rotational inertia (3, 3)
            about the centre of mass [kg m^2]), copies.
        """
        inertia = self.model.inertias[self._joint_id(joint)]
        return float(inertia.mass), np.array(inertia.lever), np.array(inertia.inertia)

    def set_body_inertia(self, joint: str, *, mass: float | None = None,
                         com: np.ndarray | None = None,
                         inertia: np.ndarray | None = None) -> None:
        """Change the inertia of the body a joint moves; what is not given is kept.

        The next :meth:`evaluate` (and every term: M, C, G and the projections' products)
        uses it, on both engines. Change a model through this method (or :meth:`set_armature`):
        the compiled engine's mirror of a controller's model follows these methods, not a write
        into the Pinocchio model itself.

        Args:
            joint: A joint of ``robot.joint_names`` (see :meth:`body_inertia`).
            mass: The mass [kg], > 0.
            com: The centre of mass (3,) [m] in the joint's frame.
            inertia: The rotational inertia (3, 3) about the centre of mass [kg m^2],
                symmetric positive semi-definite.

        Raises:
            JointNotFoundError: an unknown joint.
            ValueError: a mass <= 0, a non-finite value, a wrong shape, an inertia that is not
                symmetric positive semi-definite.
        """
        import pinocchio as pin

        jid = self._joint_id(joint)
        old = self.model.inertias[jid]
        m = float(old.mass if mass is None else mass)
        c = np.array(old.lever if com is None else com, dtype=float)
        rot = np.array(old.inertia if inertia is None else inertia, dtype=float)
        if not (math.isfinite(m) and m > 0):
            raise ValueError(f"set_body_inertia({joint!r}): mass must be a finite number > 0 kg, "
                             f"got {mass}")
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"set_body_inertia({joint!r}): com must be 3 finite values [m], got "
                             f"{np.asarray(com).tolist()}")
        if (rot.shape != (3, 3) or not np.all(np.isfinite(rot))
                or not np.allclose(rot, rot.T, rtol=1e-12, atol=1e-15)
                or np.linalg.eigvalsh(0.5 * (rot + rot.T)).min() < -1e-12 * max(1.0, abs(rot).max())):
            raise ValueError(f"set_body_inertia({joint!r}): inertia must be a symmetric positive "
                             f"semi-definite (3, 3) matrix [kg m^2], got {rot.tolist()}")
        self.model.inertias[jid] = pin.Inertia(m, c, 0.5 * (rot + rot.T))
        self.revision += 1

    def set_armature(self, armature: Sequence[float] | np.ndarray,
                     joints: Sequence[str] | None = None) -> None:
        """Set the armature (reflected rotor inertia) of joints [kg m^2, or kg if prismatic].

        It is added to M(q)'s diagonal; the next :meth:`evaluate` uses it, on both engines.

        Args:
            armature: One value >= 0 per joint of ``joints``.
            joints: Joint names (default the motors, ``robot.actuated_joints``).

        Raises:
            JointNotFoundError: an unknown joint.
            ValueError: a wrong number of values, a negative or non-finite one.
        """
        names = list(self.robot.actuated_joints if joints is None else joints)
        a = np.asarray(armature, dtype=float).reshape(-1)
        if a.shape != (len(names),) or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"set_armature: expected {len(names)} finite values >= 0 (one per "
                             f"joint of {names}), got {np.asarray(armature).tolist()}")
        arm = np.array(self.model.armature, dtype=float)
        for name, val in zip(names, a.tolist(), strict=True):
            arm[self.model.joints[self._joint_id(name)].idx_v] = val
        self.model.armature = arm
        self.revision += 1

    def detached(self) -> ConstrainedModel:
        """A copy that shares no mutable object with this model.

        Its own Robot, Pinocchio model and data, constraints and arrays: what a controller's
        nominal model must be (a change to it never reaches the plant). The copy starts at
        revision 0.
        """
        import copy

        import pinocchio as pin

        robot = copy.copy(self.robot)
        robot.model = pin.Model(self.robot.model)
        robot.data = robot.model.createData()
        for name, val in vars(robot).items():
            if isinstance(val, (np.ndarray, dict, list)):
                setattr(robot, name, copy.copy(val))
        out = copy.copy(self)
        for name, val in vars(self).items():
            if isinstance(val, (np.ndarray, list, dict)):
                setattr(out, name, copy.copy(val))
        out.robot, out.model = robot, robot.model
        out.data = robot.model.createData()

        def rebound(c):
            c = copy.copy(c)
            if getattr(c, "robot", None) is self.robot:
                c.robot = robot
            for name, val in vars(c).items():
                if isinstance(val, np.ndarray):
                    setattr(c, name, val.copy())
            return c

        out.contacts = [rebound(c) for c in self.contacts]
        out.wheels = rebound(self.wheels)
        out.__dict__.pop("revision", None)
        return out

    def shares_with(self, other: ConstrainedModel) -> bool:
        """Whether this model and ``other`` share a Robot, a Pinocchio model or data."""
        mine = {id(self), id(self.robot), id(self.model), id(self.data), id(self.robot.data)}
        theirs = {id(other), id(other.robot), id(other.model), id(other.data),
                  id(other.robot.data)}
        mine |= {id(getattr(c, "robot", None)) for c in (*self.contacts, self.wheels)}
        theirs |= {id(getattr(c, "robot", None)) for c in (*other.contacts, other.wheels)}
        return bool((mine & theirs) - {id(None)})

    # -- construction helpers ---------------------------------------------------------------------

    def _partition_condition(self, q: np.ndarray, dep: np.ndarray) -> float:
        st = KinematicState(self.model, self.data, q, np.zeros(self.n), dynamics=False)
        A = self.wheels.matrix(st)
        return float(np.linalg.cond(A[:, dep]))

    def _choose_dependent(self, q: np.ndarray) -> list[str]:
        """Greedy choice of k arm joints that make J2 best conditioned at q."""
        st = KinematicState(self.model, self.data, q, np.zeros(self.n), dynamics=False)
        A, _ = self.wheels.matrix_and_dot(st)
        H, _ = self._H(A, np.zeros_like(A), q)
        J = np.vstack([c.jacobian(st) for c in self.contacts])
        J1 = J @ H
        arm = [i for i, nm in enumerate(self.independent) if nm in self.robot.arm_joints]
        if len(arm) < self.k:
            raise ConstraintError(f"the arm has {len(arm)} joints, fewer than the {self.k} contacts")
        import scipy.linalg

        _, _, piv = scipy.linalg.qr(J1[:, arm], pivoting=True)
        chosen = [self.independent[arm[i]] for i in piv[: self.k]]
        col = np.linalg.norm(J1[:, [self.independent.index(c) for c in chosen]], axis=0)
        if np.any(col < 1e-6):
            raise SingularPartitionError(
                "contact partition", chosen, np.inf,
                "No arm joint moves the contact point along the surface normal at this "
                "configuration; move the arm away from the singularity or name the dependent "
                "joints yourself.")
        return chosen

    # -- the terms ----------------------------------------------------------------------------

    def _H(self, A: np.ndarray, Adot: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, p = self.n, self.p
        if self.null_space == "partition":
            AD = A[:, self.dep]
            AI = A[:, self.ind]
            H = self._E.copy()
            hint = ("Choose other independent coordinates (for a base heading near +-90 deg, "
                    "make base_x independent and base_y dependent, or the reverse).")
            H[self.dep] = -_solve_checked(AD, AI, A, "wheel partition", self.wheel_dependent,
                                          self.max_condition, hint)
            Hdot = np.zeros((n, p))
            # Hdot_D = -A_D^{-1} Adot H (A H = 0 differentiated, Hdot_I = 0)
            Hdot[self.dep] = -_solve(AD, Adot.dot(H))
            return H, Hdot
        # orthonormal: H = P E S, P = I - A^+ A, S = (E^T P E)^{-1/2} (symmetric orthonormalization)
        AAT = A @ A.T
        Ap = np.linalg.solve(AAT, A).T  # A^+ = A^T (A A^T)^{-1}, (n, l)
        P = np.eye(n) - Ap @ A
        X = Ap @ Adot @ P
        Pd = -X - X.T
        E = self._E
        K = E.T @ P @ E
        w, V = np.linalg.eigh(K)
        if w.min() < 1.0 / self.max_condition:
            raise SingularPartitionError("orthonormal null space", self.independent,
                                         w.max() / max(w.min(), 1e-300))
        S = (V / np.sqrt(w)) @ V.T
        Xh = (V * np.sqrt(w)) @ V.T  # K^{1/2}
        Kd = E.T @ Pd @ E
        import scipy.linalg

        Xd = scipy.linalg.solve_sylvester(Xh, Xh, Kd)  # d/dt K^{1/2}
        Sd = -S @ Xd @ S
        H = P @ E @ S
        Hdot = Pd @ E @ S + P @ E @ Sd
        return H, Hdot

    def holonomic_terms(self, st: KinematicState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stacked h (k,), J (k, n), Jdot (k, n) of all contacts."""
        if not self.contacts:
            z = np.zeros((0, self.n))
            return np.zeros(0), z, z
        if len(self.contacts) == 1:
            return self.contacts[0].terms(st)
        hs, Js, Jds = zip(*(c.terms(st) for c in self.contacts), strict=True)
        return np.concatenate(hs), np.vstack(Js), np.vstack(Jds)

    def state(self, q: np.ndarray, v: np.ndarray, dynamics: bool | str = True) -> KinematicState:
        """Run Pinocchio for (q, v) and return the cached :class:`KinematicState`."""
        return KinematicState(self.model, self.data, q, v, dynamics=dynamics)

    def evaluate(self, q: np.ndarray, v: np.ndarray) -> ModelTerms:
        """All dynamics, constraint and projection terms at (q [m, rad], v [m/s, rad/s]).

        Raises:
            TypeError, ValueError: q or v is not a numpy array of n finite real values
                (:func:`check_state`, the same message on both engines).
            SingularPartitionError: a partition block is singular at q.
        """
        check_state(q, v, self.n, self.robot.joint_names)
        st = self.state(q, v)
        A, Ad = self.wheels.matrix_and_dot(st)
        h, J, Jd = self.holonomic_terms(st)
        H, Hd = self._H(A, Ad, st.q)
        M, C, G = st.M, st.C, st.G
        HT = H.T
        M1 = HT.dot(M.dot(H))
        C1 = HT.dot(M.dot(Hd) + C.dot(H))
        G1 = HT.dot(G)
        B1 = HT.dot(self.B)
        eta_dot = st.v[self.ind] if self.null_space == "partition" else HT.dot(st.v)
        k, p = self.k, self.p
        if k:
            J1 = J.dot(H)
            J1d = Jd.dot(H) + J.dot(Hd)
            J2 = J1[:, self.di]
            Jz = J1[:, self.zi]
            L = self._L0.copy()
            hint = ("The dependent joint barely moves the contact along the normal here; name "
                    "another arm joint as dependent, or move the arm away from this pose.")
            L[self.di] = -_solve_checked(J2, Jz, J1, "contact partition", self.dependent,
                                         self.max_condition, hint)
            Ld = np.zeros((p, p - k))
            Ld[self.di] = -_solve(J2, J1d.dot(L))
            M1inv_J1T = _solve_spd(M1, J1.T)  # (p, k)
            Z = _solve_spd(J1.dot(M1inv_J1T), M1inv_J1T.T)
        else:
            J1 = np.zeros((0, p))
            J1d = J1
            L = np.eye(p)
            Ld = np.zeros((p, p))
            Z = np.zeros((0, p))
        Cbar = M1.dot(Ld) + C1.dot(L)
        zeta_dot = eta_dot[self.zi]
        arrays = (st.q, st.v, M, C, G, A, Ad, h, J, Jd, H, Hd, J1, J1d, L, Ld, M1, C1, G1, B1,
                  Cbar, Z, eta_dot, zeta_dot)
        for a in arrays:  # the caller's own (fresh arrays), read-only: see ModelTerms
            a.flags.writeable = False
        return ModelTerms(*arrays)

    # -- dynamics -----------------------------------------------------------------------------

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                         disturbance: np.ndarray | None = None,
                         baumgarte: float = 0.0) -> ForwardDynamics:
        """Constrained forward dynamics from the KKT system (see :meth:`kkt_step`).

        Args:
            q: configuration (n,) [m, rad].
            v: velocity (n,) [m/s, rad/s].
            tau: motor joint torques (m,) [N m or N], in the order of ``robot.actuated_joints``.
            disturbance: generalized disturbance force d (n,) [N, N m], on the left-hand side.
            baumgarte: stabilization gain [1/s].
        """
        s = self.kkt_step(q, v, tau, disturbance, baumgarte)
        return ForwardDynamics(s.qdd, s.lambda_n, s.lambda_h)

    def kkt_step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                 disturbance: np.ndarray | None = None, baumgarte: float = 0.0, *,
                 project: bool = False, contact: bool = True) -> KKTStep:
        """Factorize the KKT system at q and solve it; optionally project v first.

        With Abar = [A; J] the system is

            [[M, -Abar^T], [Abar, 0]] [qdd; lambda] =
                [B tau - C v - G - d; -Adot v - a A v; -Jdot v - 2 a J v - a^2 h]

        where a = ``baumgarte`` [1/s] stabilizes the constraints (0: none). The matrix depends on
        q only, so with ``project`` the velocity is first projected, M-weighted, onto
        {A v = 0, J v = 0} with the same factorization (:meth:`KKTStep.project`), and qdd and
        the multipliers are then computed at the projected velocity.

        Args:
            q: configuration (n,) [m, rad].
            v: velocity (n,) [m/s, rad/s].
            tau: motor joint torques (m,) [N m or N].
            disturbance: generalized disturbance d (n,) [N, N m] (left-hand side), or None.
            baumgarte: stabilization gain a [1/s].
            project: project v before computing qdd and the multipliers.
            contact: False leaves the holonomic rows out of the system (a unilateral contact
                in free flight, :mod:`mobman_pin.plant.contact`): the wheels only, lambda_h empty;
                the step still reports h and J v.

        Returns:
            The :class:`KKTStep` (qdd, multipliers, the velocity used, the factorization).
        """
        n, l = self.n, self.l
        k = self.k if contact else 0
        if project:
            st0 = self.state(q, np.zeros(n), dynamics="mass")
            A = self.wheels.matrix(st0)
            J0 = self.holonomic_terms(st0)[1] if contact else np.zeros((0, n))
            step = KKTStep(self, st0.M, A, J0)
            v = step.project(np.asarray(v, float))
            st = self.state(q, v, dynamics="nle")
        else:
            st = self.state(q, v, dynamics="kkt")
            step = None
        A, Ad = self.wheels.matrix_and_dot(st)
        h, J, Jd = self.holonomic_terms(st)
        if step is None:
            step = KKTStep(self, st.M, A, J if contact else J[:0])
        v = st.v
        rhs = np.empty(n + l + k)
        rhs[:n] = self.B.dot(tau) - st.nle
        if disturbance is not None:
            rhs[:n] -= disturbance
        a = baumgarte
        Av, Jv = A.dot(v), J.dot(v)
        rhs[n:n + l] = -Ad.dot(v) - a * Av
        if contact:
            rhs[n + l:] = -Jd.dot(v) - 2 * a * Jv - a * a * h
        sol = step.solve(rhs)
        step.finish(st, v, sol, h, Av, Jv)
        return step

    def reduced_forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                                 disturbance: np.ndarray | None = None) -> ForwardDynamics:
        """Forward dynamics from the reduced form (valid on both constraint manifolds).

        zeta_dd = M_L^{-1} (L^T (u - d1) - C_L zeta_dot - G_L), lambda_h = Z (Cbar zeta_dot + G1
        + d1 - u), qdd = H (L zeta_dd + Ldot zeta_dot) + Hdot eta_dot. lambda_n is not part of the
        reduced form and is returned empty.
        """
        t = self.evaluate(q, v)
        u = t.B1 @ np.asarray(tau, float)
        d1 = t.H.T @ disturbance if disturbance is not None else np.zeros(self.p)
        zdd = np.linalg.solve(t.M_L, t.L.T @ (u - d1) - t.C_L @ t.zeta_dot - t.G_L)
        lam = t.Z @ (t.Cbar @ t.zeta_dot + t.G1 + d1 - u) if self.k else np.zeros(0)
        eta_dd = t.L @ zdd + t.Ldot @ t.zeta_dot
        qdd = t.H @ eta_dd + t.Hdot @ t.eta_dot
        return ForwardDynamics(qdd, np.zeros(0), lam)

    def velocity_from_zeta(self, t_or_q, zeta_dot: np.ndarray) -> np.ndarray:
        """Generalized velocity v = H L zeta_dot (n,) on both manifolds, given terms or q."""
        t = t_or_q if isinstance(t_or_q, ModelTerms) else self.evaluate(t_or_q, np.zeros(self.n))
        return t.H @ (t.L @ np.asarray(zeta_dot, float))
