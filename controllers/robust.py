"""The paper's robust hybrid force/motion controller (Theorem 5.1, corrected), the non-robust
comparison law, and a computed-torque baseline.

Per control step (paper-notes, "A corrected formulation"):

* motion: e = zeta - zeta_d, zeta_r' = zeta_d' - k_zeta e, r = zeta' - zeta_r',
  Psi = [||zeta_r''||, ||zeta_r'||, ||zeta'|| ||zeta_r'||, 1, 1], Phi = c^T Psi,
  gamma = max(||r||, rho), u_a = -K_p r - K_i int r - W r Phi^2 / (Phi gamma + delta)   (5.5)-(5.6)
  (W = I in the paper; a diagonal weight for robots whose coordinates differ widely in inertia);
* force, e_l = lambda_h - lambda_d, one of
  "printed"  u_b = chi^2/(chi + delta) + lambda_d - K_f e_l, chi = c1 ||Z|| ||L^{+T}|| ||zeta_d''||
             (5.7)-(5.8) as printed: biased, kept to show it;
  "nominal"  u_b = lambda_d - w_hat - K_f e_l - K_fI int e_l, w_hat = Z(Cbar zeta' + G1 - L^{+T} u_a)
             on the nominal model;
  "robust"   u_b = lambda_d - K_f e_l - K_fI int e_l - e_l chi^2/(chi |e_l| + delta_f), model-free,
             with the bound chi = ||Z|| (chi_0 + chi_1 ||zeta'|| + chi_2 ||zeta'||^2) + ||Z L^{+T} u_a||
             and a boundary layer delta_f = max(delta, chi^2/kappa_f): lambda_h answers u_b at once,
             so a sampled loop with gain chi^2/delta > 1 chatters (kappa_f = 0.5 by default);
* u = L^{+T} u_a - J1^T u_b (so L^T u = u_a and lambda_h = u_b + w), B1 tau = u,
  I_d = (G_r K_N0)^{-1} tau through a first-order command filter (tau_filter) giving I_d';
* voltage (5.11)-(5.12): v = L_0 I_d' + R_0 I_d + K_e0 G_r B^T q' - sum_i e_I mu_i^2/(||e_I|| mu_i
  + delta) - K_d e_I, mu_1 = a_1 ||I_d'||, mu_2 = a_2 ||I_d||, mu_3 = a_3 ||G_r B1^T L zeta_d'||.

delta(t) = delta_a exp(-delta_b t) + delta_c.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from mobman_pin.control import Controller, Measurement, NominalModel, Reference, VoltageCommand
from mobman_pin.exceptions import GainError

from .common import check_gain, currents_for, l_plus_t, torques_for

__all__ = ["ComputedTorqueController", "ModelFreeForceController", "NonRobustController",
           "PrintedForceLawController", "RobustController"]

FORCE_LAWS = ("printed", "nominal", "robust")


def _norm(x: np.ndarray) -> float:
    """Euclidean norm (np.linalg.norm costs ~10x more on small vectors)."""
    return math.sqrt(float(x.dot(x)))


class RobustController(Controller):
    """Theorem 5.1 with the corrections of the paper notes (see the module docstring).

    Args:
        gains: K_p, k_zeta, K_i (per motion coordinate), K_f, K_fI (per contact), c (5 values),
            W (per motion coordinate, default 1: a diagonal weight on the robust motion term,
            which the paper applies with one scalar gain to coordinates of very different
            inertia; a deviation, see docs/deviations.md),
            K_d [V/A] (per motor), alpha (3 values: [H], [Ohm], [V s/rad] bounds), rho,
            delta_a, delta_b [1/s], delta_c, tau_filter [s], chi (3 values, law "robust").
        options: force_law ("nominal", "robust" or "printed"), robust_motion (bool),
            robust_voltage (bool).
    """

    name = "robust"
    robust_motion = True
    robust_voltage = True
    default_force_law = "nominal"

    def __init__(self, gains: Mapping | None = None, options: Mapping | None = None):
        self.gains = dict(gains or {})
        opts = dict(options or {})
        self.force_law = str(opts.pop("force_law", self.default_force_law))
        if self.force_law not in FORCE_LAWS:
            raise GainError("force_law", f"must be one of {FORCE_LAWS}, got {self.force_law!r}")
        self.robust_motion = bool(opts.pop("robust_motion", self.robust_motion))
        self.robust_voltage = bool(opts.pop("robust_voltage", self.robust_voltage))
        if opts:
            raise GainError("options", f"unknown options {sorted(opts)}")

    # -- set-up ------------------------------------------------------------------------------------

    def reset(self, nominal: NominalModel, t0: float = 0.0) -> None:
        super().reset(nominal, t0)
        cm = nominal.model
        nz, k, m = cm.p - cm.k, cm.k, nominal.n_motors
        g = self.gains
        self.K_p = check_gain(g, "K_p", nz, 1.0)
        self.k_zeta = check_gain(g, "k_zeta", nz, 1.0)
        self.K_i = check_gain(g, "K_i", nz, 0.0, allow_zero=True)
        self.K_f = check_gain(g, "K_f", k, 0.995, allow_zero=True)
        self.K_fI = check_gain(g, "K_fI", k, 0.0, allow_zero=True)
        self.c = check_gain(g, "c", 5, 8.0, allow_zero=True)
        self.W = check_gain(g, "W", nz, 1.0)
        self.kappa_f = float(check_gain(g, "kappa_f", 1, 0.5)[0])
        self.K_d = check_gain(g, "K_d", m, 10.0)
        self.alpha = check_gain(g, "alpha", 3, [0.008, 4.0, 0.03], allow_zero=True)
        self.chi = check_gain(g, "chi", 3, [20.0, 5.0, 5.0], allow_zero=True)
        self.rho = float(check_gain(g, "rho", 1, 0.05)[0])
        self.delta_a = float(check_gain(g, "delta_a", 1, 0.1, allow_zero=True)[0])
        self.delta_b = float(check_gain(g, "delta_b", 1, 0.5, allow_zero=True)[0])
        self.delta_c = float(check_gain(g, "delta_c", 1, 1e-3)[0])
        self.tau_f = float(check_gain(g, "tau_filter", 1, 1e-3)[0])
        self._int_r = np.zeros(nz)
        self._int_el = np.zeros(k)
        self._t_last = t0
        self._I_f: np.ndarray | None = None
        self._idx_motor = cm.robot.joint_indices(cm.robot.actuated_joints)

    def delta(self, t: float) -> float:
        """delta(t) = delta_a exp(-delta_b t) + delta_c (> 0, integrable)."""
        return self.delta_a * math.exp(-self.delta_b * t) + self.delta_c

    # -- laws ----------------------------------------------------------------------------------

    def motion_law(self, tm, e, ed, r, ref, dl) -> np.ndarray:
        """u_a (p - k,) [N, N m] of (5.5)-(5.6), at the nominal model terms ``tm``."""
        zeta_dot = tm.zeta_dot
        zr_d = ref.zeta_dot - self.k_zeta * e
        zr_dd = ref.zeta_ddot - self.k_zeta * ed
        u_a = -self.K_p * r - self.K_i * self._int_r
        if self.robust_motion:
            nzr = _norm(zr_d)
            c = self.c
            Phi = (c[0] * _norm(zr_dd) + c[1] * nzr + c[2] * _norm(zeta_dot) * nzr + c[3] + c[4])
            gam = max(_norm(r), self.rho)
            u_a = u_a - self.W * r * (Phi**2 / (Phi * gam + dl))
        return u_a

    def force_law_value(self, tm, Lpt_ua, Lpt, e_l, ref, dl) -> np.ndarray:
        """u_b (k,) [N] of the chosen force law."""
        if self.force_law == "printed":
            chi = self.c[0] * np.linalg.norm(tm.Z, 2) * np.linalg.norm(Lpt, 2) * \
                np.linalg.norm(ref.zeta_ddot)
            return chi**2 / (chi + dl) + ref.lambda_d - self.K_f * e_l
        if self.force_law == "nominal":
            w_hat = tm.Z @ (tm.Cbar @ tm.zeta_dot + tm.G1 - Lpt_ua)
            return ref.lambda_d - w_hat - self.K_f * e_l - self.K_fI * self._int_el
        nzd = _norm(tm.zeta_dot)
        chi = np.linalg.norm(tm.Z, 2) * (self.chi[0] + self.chi[1] * nzd + self.chi[2] * nzd**2) \
            + _norm(tm.Z @ Lpt_ua)
        # boundary layer: lambda_h answers the command algebraically, so the sampled force loop
        # diverges for a gain above 1; the robust term's gain chi^2/delta is capped at kappa_f
        dlf = max(dl, chi * chi / self.kappa_f)
        return (ref.lambda_d - self.K_f * e_l - self.K_fI * self._int_el
                - e_l * chi**2 / (chi * np.abs(e_l) + dlf))

    def update(self, meas: Measurement, ref: Reference) -> VoltageCommand:
        cm = self.nominal.model
        mot = self.nominal.motors
        tm = cm.evaluate(meas.q, meas.v)
        dt = meas.t - self._t_last
        self._t_last = meas.t
        dl = self.delta(meas.t)
        e = meas.q[cm.zeta_indices] - ref.zeta
        ed = tm.zeta_dot - ref.zeta_dot
        r = ed + self.k_zeta * e
        self._int_r += r * dt
        u_a = self.motion_law(tm, e, ed, r, ref, dl)
        Lpt = l_plus_t(tm.L)
        e_l = meas.lambda_h - ref.lambda_d
        self._int_el += e_l * dt
        Lpt_ua = Lpt @ u_a
        u_b = self.force_law_value(tm, Lpt_ua, Lpt, e_l, ref, dl)
        u = Lpt_ua - tm.J1.T @ u_b
        tau = torques_for(tm, u)
        I_raw = currents_for(tau, mot)
        # first-order command filter: I_d' = (I_raw - I_d)/tau_f, exact over the hold period
        if self._I_f is None:  # the filter starts from the measured currents
            self._I_f = np.array(meas.I, dtype=float)
        else:
            self._I_f = I_raw + (self._I_f - I_raw) * math.exp(-max(dt, 0.0) / self.tau_f)
        I_d = self._I_f
        I_d_dot = (I_raw - I_d) / self.tau_f
        omega = mot.G_r * meas.v[self._idx_motor]
        v_ff = mot.L_a * I_d_dot + mot.R_a * I_d + mot.K_e * omega
        if self.robust_voltage:
            omega_d = mot.G_r * (tm.B1.T @ (tm.L @ ref.zeta_dot))
            mu = self.alpha * np.array([_norm(I_d_dot), _norm(I_d), _norm(omega_d)])
        else:
            mu = np.zeros(0)
        diag = {"e_zeta": e, "r": r, "e_lambda": e_l, "u_a": u_a, "u_b": u_b, "I_d": I_d,
                "delta": dl}
        return VoltageCommand(v_ff, I_ref=I_d.copy(), K_d=self.K_d, mu=mu, delta=dl,
                              diagnostics=diag)


class NonRobustController(RobustController):
    """The same structure without the robust terms: u_a = -K_p r - K_i int r, the nominal force
    law, and v = L_0 I_d' + R_0 I_d + K_e0 omega - K_d e_I (the comparison the paper promises)."""

    name = "nonrobust"
    robust_motion = False
    robust_voltage = False


class ComputedTorqueController(RobustController):
    """Model-based baseline: computed torque on the nominal model,
    u_a = M_L (zeta_d'' - K_v e' - K_pp e) + C_L zeta' + G_L, with the nominal force law plus a PI
    term, and the non-robust voltage law. Gains K_pp [1/s^2] and K_v [1/s]."""

    name = "computed_torque"
    robust_motion = False
    robust_voltage = False

    def reset(self, nominal: NominalModel, t0: float = 0.0) -> None:
        g = dict(self.gains)
        g.setdefault("K_fI", 20.0)
        self.gains = g
        super().reset(nominal, t0)
        nz = nominal.model.p - nominal.model.k
        self.K_pp = check_gain(g, "K_pp", nz, 100.0)
        self.K_v = check_gain(g, "K_v", nz, 20.0)

    def motion_law(self, tm, e, ed, r, ref, dl) -> np.ndarray:
        a = ref.zeta_ddot - self.K_v * ed - self.K_pp * e
        return tm.M_L @ a + tm.C_L @ tm.zeta_dot + tm.G_L


class PrintedForceLawController(RobustController):
    """The robust law with the force law (5.7) exactly as printed (biased; for comparison).
    Its ``force_law`` option is fixed."""

    name = "robust_printed"
    default_force_law = "printed"

    def __init__(self, gains: Mapping | None = None, options: Mapping | None = None):
        opts = {k: v for k, v in dict(options or {}).items() if k != "force_law"}
        super().__init__(gains, opts)


class ModelFreeForceController(RobustController):
    """The robust law with the model-free robust force law (b). Its ``force_law`` option is
    fixed."""

    name = "robust_modelfree"
    default_force_law = "robust"

    def __init__(self, gains: Mapping | None = None, options: Mapping | None = None):
        opts = {k: v for k, v in dict(options or {}).items() if k != "force_law"}
        super().__init__(gains, opts)
