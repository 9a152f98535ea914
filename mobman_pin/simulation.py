"""Closed-loop simulation of the constrained robot with DC-motor electrical dynamics.

The plant
---------
State (q, v, I). Motor torques tau = G_r K_N I act through B; both constraint sets are enforced by
the KKT system with Baumgarte stabilization (gain a [1/s]: -a A v on the wheels, -2a J v - a^2 h
on the contact), whose multiplier lambda_h is the true contact force; the armatures follow
L_a I' = v - R_a I - K_e G_r B^T v.

Integration and rates (documented choice)
-----------------------------------------
* The motion/force loop of the controller runs every ``dt_control`` (default 1 ms), with a
  zero-order hold on its output.
* The drives' inner current loop, v(I) = v_ff - K_d e_I - sum mu_i^2 e_I / (||e_I|| mu_i + delta),
  is treated as continuous (analog, or digital at tens of kHz): with K_d = 10 V/A its pole is
  (R_a + K_d)/L_a = 2500 1/s, and the robust terms act as a gain of up to mu^2/delta, which
  reaches 1e5 V/A as delta(t) -> 1e-3. Sampled with a zero-order hold at 1 ms, or even 0.1 ms,
  that loop is unstable; so the electrical state is integrated *implicitly* (backward Euler)
  with the current law inside it. The implicit equation has a unique solution (the law is the
  gradient of a convex function of e_I); it reduces to one scalar equation in ||e_I||, solved by
  a safeguarded Newton iteration. Voltage limits, when set, clip v(I) and the step is then
  taken with the clipped voltage held (exact exponential step).
* Every step, v is first projected onto {A v = 0, J v = 0} (M-weighted, with the step's KKT
  matrix), so the velocity residuals stay at round-off; h(q) is held by the Baumgarte terms.
* The armatures then advance over the step in ``electrical_substeps`` (2) backward-Euler
  substeps with v held, and the mechanics take a Heun (explicit trapezoidal, second-order)
  step with the step's mean current: a1 = qdd(q, v, I_mean), a predictor (q + h v, v + h a1),
  a2 = qdd(predictor, I_mean), then q+ = q + h (v + v_p)/2, v+ = v + h (a1 + a2)/2. The KKT
  system is linear in the torques, so qdd for the mean current reuses the step's factorization.

The paper scenario uses dt_sim = dt_control = 0.5 ms (at 1 ms with a zero-order hold the robust
motion term, a gain of about Phi/rho, destabilizes the loop). Halving the integration step with
the controller's rate unchanged changes the final errors by 0.03 % (tracking) and < 0.001 %
(force); with the first-order semi-implicit Euler step (``integrator="euler"``) it was 3.7 %.
Each step computes qdd and lambda_h at (q, v, I), then projects v (a change of ~1e-7); the
controller measures the projected v.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dgetrs as _getrs

from .actuators import MotorParameters
from .control import Controller, Measurement, NominalModel, Reference, VoltageCommand
from .exceptions import SimulationDivergedError, UnreachableContactError
from .kinematics import KinematicState
from .projections import ConstrainedModel


def lu_solve_factored(lu: np.ndarray, piv: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve with an LU factorization from LAPACK gesv (getrs)."""
    x, info = _getrs(lu, piv, b)
    if info != 0:  # pragma: no cover - getrs fails only on bad arguments
        raise np.linalg.LinAlgError(f"getrs failed (info {info})")
    return x

__all__ = [
    "Plant",
    "SimulationResult",
    "consistent_initial_state",
    "simulate",
]


@dataclass
class Plant:
    """The true robot: constrained model with true inertias, true motors, disturbance.

    Args:
        model: the :class:`ConstrainedModel` with the true inertial parameters.
        motors: true :class:`MotorParameters` (m motors, in ``robot.actuated_joints`` order).
        disturbance: d(t) -> generalized force (n,) [N, N m] (left-hand side), or None.
        baumgarte: Baumgarte gain a [1/s].
    """

    model: ConstrainedModel
    motors: MotorParameters
    disturbance: Callable[[float], np.ndarray] | None = None
    baumgarte: float = 20.0
    electrical_substeps: int = 2

    def __post_init__(self):
        self.Bt_idx = np.array([self.model.robot.joint_index(j)
                                for j in self.model.robot.actuated_joints])
        m = self.motors
        self._s_prev: float | None = None  # last ||e_I|| of the implicit current solve [A]
        self._GrKN = m.G_r * m.K_N
        self._KeGr = m.K_e * m.G_r

    def motor_speed(self, v: np.ndarray) -> np.ndarray:
        """omega = G_r B^T v [rad/s]."""
        return self.motors.G_r * v[self.Bt_idx]

    def electrical_step(self, I: np.ndarray, cmd: VoltageCommand, v: np.ndarray,
                        h: float, want_voltage: bool = True
                        ) -> tuple[np.ndarray, np.ndarray | None, bool]:
        """Backward-Euler step of the armatures with the current law inside.

        Returns the new currents [A], the applied voltages [V] (None when ``want_voltage`` is
        False and no supply limit needs them) and whether any saturated.
        """
        m = self.motors
        back = self._KeGr * v[self.Bt_idx]  # K_e omega [V]
        La_h = m.L_a / h
        if cmd.I_ref is None:
            volt = cmd.v_ff
            D = La_h + m.R_a
            I_new = (volt - back + La_h * I) / D
        else:
            Ir = cmd.I_ref
            D = La_h + m.R_a + cmd.K_d
            b = cmd.v_ff - m.R_a * Ir - back + La_h * (I - Ir)
            mu = cmd.mu
            if mu.size:
                e = _implicit_robust_error(b, D, mu, cmd.delta, self._s_prev)
                self._s_prev = math.sqrt(float(e.dot(e)))
            else:
                e = b / D
            I_new = Ir + e
            volt = cmd.voltage(I_new) if (want_voltage or m.v_max is not None) else None
        sat = False
        if m.v_max is not None:
            vc = np.clip(volt, -m.v_max, m.v_max)
            if np.any(vc != volt):
                sat = True
                volt = vc
                I_new = m.step_current(I, volt, v[self.Bt_idx] * m.G_r, h)
        return I_new, volt, sat

    def applied_voltage(self, cmd: VoltageCommand, I: np.ndarray) -> np.ndarray:
        """The voltages the drives apply at currents I [A]: the law clipped to +-v_max [V]."""
        volt = cmd.voltage(I)
        vm = self.motors.v_max
        return volt if vm is None else np.clip(volt, -vm, vm)

    def electrical_advance(self, I: np.ndarray, cmd: VoltageCommand, v: np.ndarray,
                           h: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """Advance the armatures over a mechanical step h in :attr:`electrical_substeps`
        backward-Euler substeps (v held). Returns the new currents [A], their mean over the
        step (trapezoid rule over the substeps) [A], and whether a voltage saturated."""
        n = self.electrical_substeps
        hs = h / n
        acc = 0.5 * I
        sat_any = False
        for i in range(n):
            I, _, sat = self.electrical_step(I, cmd, v, hs, want_voltage=False)
            sat_any |= sat
            acc = acc + (I if i < n - 1 else 0.5 * I)
        return I, acc / n, sat_any

    def acceleration_change(self, dI: np.ndarray) -> np.ndarray:
        """Change of qdd [m/s^2, rad/s^2] when the currents change by dI [A] at the state of
        the last :meth:`accelerations` call (the KKT system is linear in the torques)."""
        n = self.model.n
        rhs = np.zeros(self._lu.shape[0])
        rhs[self.Bt_idx] = self._GrKN * dI
        return lu_solve_factored(self._lu, self._piv, rhs)[:n]

    def accelerations(self, q, v, I, t):
        """Forward dynamics at (q, v, I, t): the KKT result (qdd, lambda_n, lambda_h)."""
        tau = self._GrKN * I
        d = self.disturbance(t) if self.disturbance is not None else None
        st = KinematicState(self.model.model, self.model.data, q, v, dynamics="kkt")
        fd, (A, h, J, lu, piv) = self.model._kkt(st, tau, d, self.baumgarte)
        self._lu, self._piv = lu, piv
        return fd, A, h, J

    def project_velocity(self, v: np.ndarray, A: np.ndarray, J: np.ndarray) -> np.ndarray:
        """The M-weighted projection of v onto {A v = 0, J v = 0} at the last state.

        Solves [[M, -Abar^T], [Abar, 0]] [dv; mu] = [0; -Abar v] with the KKT matrix already
        factorized by :meth:`accelerations` (an impulse that removes the velocity residual the
        time discretization leaves; it keeps A v and J v at round-off).
        """
        n = v.size
        rhs = np.zeros(self._lu.shape[0])
        rhs[n:n + A.shape[0]] = -A.dot(v)
        rhs[n + A.shape[0]:] = -J.dot(v)
        dv = lu_solve_factored(self._lu, self._piv, rhs)[:n]
        return v + dv


def _implicit_robust_error(b: np.ndarray, D: np.ndarray, mu: np.ndarray,
                           delta: float, s_guess: float | None = None) -> np.ndarray:
    """Solve (D + phi(||e||)) e = b, phi(s) = sum mu_i^2 / (s mu_i + delta), for e.

    e is parallel to b / (D + phi), so only s = ||e|| is unknown: the root of
    F(s) = ||b / (D + phi(s))|| - s, unique because the law is the gradient of a convex
    function of e. With equal D (the usual case, identical drives) this is the scalar equation
    s (D + phi(s)) = ||b||, solved by Newton in plain floats; otherwise a vector Newton step.
    """
    mus = [float(x) for x in mu]
    dl = float(delta)
    nb = math.sqrt(float(b.dot(b)))
    if nb == 0.0:
        return np.zeros_like(b)
    d0 = float(D[0])
    if float(D.max() - D.min()) <= 1e-12 * d0:
        # g(s) = s (d0 + phi(s)) - nb, increasing in s (convexity), g(0) = -nb < 0
        if s_guess is not None and 0.0 < s_guess < nb / d0:
            s = s_guess  # warm start: the previous step's root
        else:
            s = nb / (d0 + sum(m * m / dl for m in mus))  # the root of the s -> 0 linearization
        for _ in range(60):
            phi = 0.0
            dphi = 0.0
            for m in mus:
                den = s * m + dl
                phi += m * m / den
                dphi -= m * m * m / (den * den)
            g = s * (d0 + phi) - nb
            dg = d0 + phi + s * dphi
            step = g / dg
            s_new = s - step
            s = s_new if s_new > 0.0 else 0.5 * s
            if abs(step) <= 1e-14 * (s + 1e-300):
                break
        phi = sum(m * m / (s * m + dl) for m in mus)
        return b / (d0 + phi)
    b2 = b * b
    s = 0.0
    for _ in range(60):
        phi = sum(m * m / (s * m + dl) for m in mus)
        dphi = -sum(m**3 / (s * m + dl) ** 2 for m in mus)
        den = D + phi
        g = math.sqrt(float(np.sum(b2 / (den * den))))
        F = g - s
        if abs(F) <= 1e-13 * (1.0 + g):
            break
        dg = -float(np.sum(b2 / (den * den * den))) * dphi / g if g > 0 else 0.0
        s_new = s - F / (dg - 1.0)
        s = s_new if s_new >= 0.0 else 0.5 * s
    phi = sum(m * m / (s * m + dl) for m in mus)
    return b / (D + phi)


def consistent_initial_state(model: ConstrainedModel, q_guess: np.ndarray,
                             zeta_dot: np.ndarray | None = None, tol: float = 1e-12,
                             max_iter: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Solve the dependent coordinates so that h(q0) = 0 (Newton), and v0 on both manifolds.

    Args:
        model: the constrained model.
        q_guess: configuration (n,) [m, rad] with the independent coordinates set and a guess
            of the dependent ones.
        zeta_dot: initial motion-coordinate velocities (p - k,); default zero.
        tol: tolerance on |h| [m].
        max_iter: Newton iterations.

    Returns:
        (q0, v0) with h(q0) ~ 0, A v0 = 0, J v0 = 0.

    Raises:
        UnreachableContactError: Newton does not converge (the contact cannot be reached from
            these independent coordinates), with the residual left.
    """
    q = np.array(q_guess, dtype=float)
    n = model.n
    if model.k:
        dep_q = model.robot.joint_indices(model.dependent)
        for _ in range(max_iter):
            st = model.state(q, np.zeros(n), dynamics=False)
            h, J, _ = model.holonomic_terms(st)
            if np.abs(h).max() < tol:
                break
            JD = J[:, dep_q]
            if np.linalg.svd(JD, compute_uv=False).min() < 1e-9:
                raise UnreachableContactError(
                    f"the contact {model.contacts[0].name} cannot be reached by moving "
                    f"{model.dependent}: their Jacobian is singular at q = {np.round(q, 4)} "
                    f"(residual h = {h})")
            step = np.linalg.lstsq(JD, h, rcond=None)[0]
            # damped step: at most 0.5 rad/m per iteration
            sc = min(1.0, 0.5 / max(1e-12, np.abs(step).max()))
            q[dep_q] -= sc * step
        st = model.state(q, np.zeros(n), dynamics=False)
        h, _, _ = model.holonomic_terms(st)
        if not np.abs(h).max() < 1e3 * tol:
            raise UnreachableContactError(
                f"the contact {model.contacts[0].name} is not reachable from the given "
                f"independent coordinates by moving {model.dependent}: after {max_iter} Newton "
                f"steps the residual is h = {h} m. Move the surface within the arm's reach or "
                "change the initial configuration.")
    t = model.evaluate(q, np.zeros(n))
    zd = np.zeros(model.p - model.k) if zeta_dot is None else np.asarray(zeta_dot, float)
    v = t.H @ (t.L @ zd)
    return q, v


@dataclass
class SimulationResult:
    """Logged signals of a run (arrays over the logged samples) and run information."""

    signals: dict[str, tuple[np.ndarray, str]]
    info: dict = field(default_factory=dict)
    error: SimulationDivergedError | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name][0]


def simulate(plant: Plant, controller: Controller, nominal: NominalModel,
             reference: Callable[[float], Reference], q0: np.ndarray, v0: np.ndarray,
             duration: float, *, dt_sim: float = 1e-3, dt_control: float = 1e-3,
             log_every: int = 1, residual_bound: float = 1e-3, I0: np.ndarray | None = None,
             progress: bool = True, project: bool = True,
             integrator: str = "heun") -> SimulationResult:
    """Run the closed loop for ``duration`` [s].

    Args:
        plant: the true plant.
        controller: the controller (reset here with ``nominal``).
        nominal: what the controller knows.
        reference: t -> :class:`Reference`.
        q0, v0: initial state, on both constraint manifolds [m, rad, m/s, rad/s].
        duration: run length [s].
        dt_sim: mechanical integration step [s].
        dt_control: motion/force loop period [s], a multiple of dt_sim.
        log_every: log one sample every this many integration steps.
        residual_bound: a constraint residual (|h| [m], |A v|, |J v| [m/s]) past this stops the
            run with :class:`SimulationDivergedError`.
        I0: initial currents (m,) [A]; default zero.
        progress: show a progress bar on runs longer than about a second.
        project: project v onto the constraint manifolds every step (keeps A v, J v at
            round-off; the projection uses the step's already-factorized KKT matrix).
        integrator: "heun" (second order, two KKT solves a step; default) or "euler"
            (semi-implicit Euler, one solve a step, first order).

    Returns:
        The :class:`SimulationResult`. On divergence its ``error`` is set and the signals hold
        the data up to then (the caller saves them and raises).
    """
    from .progress import progress as _progress

    if integrator not in ("heun", "euler"):
        raise ValueError(f"integrator must be 'heun' or 'euler', got {integrator!r}")
    heun = integrator == "heun"
    ce = int(round(dt_control / dt_sim))
    if ce < 1 or abs(ce * dt_sim - dt_control) > 1e-9 * dt_control:
        raise ValueError(f"dt_control ({dt_control} s) must be a multiple of dt_sim ({dt_sim} s)")
    n_steps = int(round(duration / dt_sim))
    model = plant.model
    m = plant.motors.n_motors
    q, v = np.array(q0, float), np.array(v0, float)
    I = np.zeros(m) if I0 is None else np.array(I0, float)
    controller.reset(nominal, 0.0)
    n_log = n_steps // log_every + 1
    k_h = model.k
    zi = model.zeta_indices
    logs = {
        "t": np.empty(n_log), "q": np.empty((n_log, model.n)), "v": np.empty((n_log, model.n)),
        "I": np.empty((n_log, m)), "voltage": np.empty((n_log, m)),
        "I_ref": np.empty((n_log, m)), "tau": np.empty((n_log, m)),
        "lambda_h": np.empty((n_log, k_h)), "lambda_d": np.empty((n_log, k_h)),
        "zeta": np.empty((n_log, zi.size)), "zeta_d": np.empty((n_log, zi.size)),
        "zeta_dot_d": np.empty((n_log, zi.size)),
        "h": np.empty((n_log, k_h)), "Av": np.empty((n_log, model.l)), "Jv": np.empty((n_log, k_h)),
        "contact_point": np.empty((n_log, 3)),
        "saturated": np.zeros(n_log, dtype=bool),
    }
    diag_logs: dict[str, np.ndarray] = {}
    cmd: VoltageCommand | None = None
    ref = reference(0.0)
    sat_count = 0
    error = None
    li = 0
    k = 0
    wall0 = time.perf_counter()
    contact = model.contacts[0] if model.contacts else None
    bar = _progress(duration, enabled=progress)
    try:
        for k in range(n_steps + 1):
            t = k * dt_sim
            # the plant at step k: forces, constraint terms and the contact force lambda_h(t)
            fd, A, h, J = plant.accelerations(q, v, I, t)
            lam = fd.lambda_h
            if project:
                v = plant.project_velocity(v, A, J)
            if k % ce == 0:
                ref = reference(t)
                cmd = controller.update(Measurement(t, q.copy(), v.copy(), I.copy(), lam.copy()),
                                        ref)
            Av, Jv = A.dot(v), J.dot(v)
            bad = None
            if not math.isfinite(float(fd.qdd.sum() + q.sum() + v.sum() + I.sum())):
                bad = next(nm for nm, x in (("q", q), ("v", v), ("I", I), ("qdd", fd.qdd))
                           if not np.all(np.isfinite(x)))
                bad = (bad, float("nan"), None)
            else:
                for name, val in (("h", h), ("A v", Av), ("J v", Jv)):
                    worst = float(np.abs(val).max()) if val.size else 0.0
                    if worst > residual_bound:
                        bad = (f"constraint residual {name}", worst, residual_bound)
                        break
            if (k % log_every == 0 or bad is not None) and li < n_log:
                logs["t"][li] = t
                logs["q"][li] = q
                logs["v"][li] = v
                logs["I"][li] = I
                logs["voltage"][li] = plant.applied_voltage(cmd, I)
                logs["I_ref"][li] = cmd.I_ref if cmd.I_ref is not None else np.nan
                logs["tau"][li] = plant._GrKN * I
                logs["lambda_h"][li] = lam
                logs["lambda_d"][li] = ref.lambda_d
                logs["zeta"][li] = q[zi]
                logs["zeta_d"][li] = ref.zeta
                logs["zeta_dot_d"][li] = ref.zeta_dot
                logs["h"][li] = h
                logs["Av"][li] = Av
                logs["Jv"][li] = Jv
                if contact is not None:
                    pl = model.data.oMf[contact.frame_id]
                    logs["contact_point"][li] = pl.translation + pl.rotation @ contact.point
                for name, val in cmd.diagnostics.items():
                    arr = diag_logs.get(name)
                    val = np.atleast_1d(np.asarray(val, float))
                    if arr is None:
                        arr = diag_logs[name] = np.full((n_log, val.size), np.nan)
                    arr[li] = val
                li += 1
            # faults: the failing sample is logged above, then the run stops
            if bad is not None:
                raise SimulationDivergedError(t, *bad)
            if k == n_steps:
                break
            # step: electrics (backward-Euler substeps, current law inside), then mechanics
            # (Heun, or semi-implicit Euler) with the step's mean current
            I_new, I_mean, sat = plant.electrical_advance(I, cmd, v, dt_sim)
            if sat:
                sat_count += 1
                if li > 0:
                    logs["saturated"][li - 1] = True
            a1 = fd.qdd + plant.acceleration_change(I_mean - I)
            if heun:
                # Heun (explicit trapezoid): second order in the mechanics
                q_p = q + dt_sim * v
                v_p = v + dt_sim * a1
                a2 = plant.accelerations(q_p, v_p, I_mean, t + dt_sim)[0].qdd
                q = q + (0.5 * dt_sim) * (v + v_p)
                v = v + (0.5 * dt_sim) * (a1 + a2)
            else:
                v = v + dt_sim * a1
                q = q + dt_sim * v
            I = I_new
            bar.update(t)
    except SimulationDivergedError as e:
        error = e
    finally:
        bar.close()
    wall = time.perf_counter() - wall0
    units = {"t": "s", "q": "m|rad", "v": "m/s|rad/s", "I": "A", "voltage": "V", "I_ref": "A",
             "tau": "N m|N", "lambda_h": "N", "lambda_d": "N", "zeta": "m|rad",
             "zeta_d": "m|rad", "zeta_dot_d": "m/s|rad/s", "h": "m", "Av": "m/s", "Jv": "m/s",
             "contact_point": "m", "saturated": "bool"}
    signals = {k_: (arr[:li], units[k_]) for k_, arr in logs.items()}
    for name, arr in diag_logs.items():
        signals[f"diag_{name}"] = (arr[:li], "")
    info = {"wall_time_s": wall, "steps": k, "saturated_steps": sat_count,
            "dt_sim": dt_sim, "dt_control": dt_control, "log_every": log_every,
            "joint_names": list(model.robot.joint_names),
            "motor_joints": list(model.robot.actuated_joints),
            "motion_coordinates": list(model.motion)}
    return SimulationResult(signals, info, error)
