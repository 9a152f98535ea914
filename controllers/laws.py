"""The pieces a hybrid force/motion controller is composed of, each with one verb.

* a :class:`MotionLaw` gives the reduced generalized force u_a (p - k,) [N, N m] that drives the
  motion coordinates zeta along zeta_d;
* a :class:`ForceLaw` gives u_b (k,) [N], the part of u that sets the contact force;
* a :class:`Drive` turns the motor torques tau into the drives' current loop (desired currents,
  command filter, feed-forward voltage and a :class:`~mobman_pin.control.interface.CurrentLoop`).

:class:`~mobman_pin.controllers.hybrid.HybridController` composes one of each:
u = L^{+T} u_a - J1^T u_b, B1 tau = u, then the drive. Every law declares its gains in
:attr:`Law.GAINS` (name -> (size, default, allow_zero)); sizes are "zeta" (p - k), "contact"
(k), "motor" (m) or an integer, so a scalar given for a vector gain broadcasts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mobman_pin.control import (
    CurrentLoop,
    Measurement,
    NominalModel,
    PICurrentLoop,
    Reference,
    RobustCurrentLoop,
    VoltageOutput,
)
from mobman_pin.controllers.common import check_gain, currents_for
from mobman_pin.exceptions import GainError
from mobman_pin.model.projections import ModelTerms

__all__ = [
    "BoundaryLayerForceLaw",
    "ComputedTorqueMotionLaw",
    "CurrentDrive",
    "DeltaSchedule",
    "Drive",
    "ForceLaw",
    "Law",
    "LawInput",
    "MotionLaw",
    "NominalForceLaw",
    "PDMotionLaw",
    "PassivityMotionLaw",
    "PrintedForceLaw",
    "RobustMotionLaw",
]


def _norm(x: np.ndarray) -> float:
    """Euclidean norm (np.linalg.norm costs ~10x more on small vectors)."""
    return math.sqrt(float(x.dot(x)))


@dataclass
class LawInput:
    """What every law of one controller update reads.

    Attributes:
        t: time [s]; dt: time since the previous update [s] (0 at the first).
        meas: the :class:`Measurement`; ref: the :class:`Reference`.
        terms: the nominal model's :class:`ModelTerms` at the measured (q, v).
        e: motion error zeta - zeta_d (p - k,) [m, rad]; ed: its rate [m/s, rad/s].
        e_lambda: force error lambda_h - lambda_d (k,) [N].
        delta: the robust smoothing delta(t) [-] (None when the controller has no schedule).
        hold: anti-windup: the integrators (int r, int e_l) hold this update, because the
            previous update's command was past a drive's supply (see
            :meth:`HybridController.update <mobman_pin.controllers.hybrid.HybridController.update>`).
    """

    t: float
    dt: float
    meas: Measurement
    ref: Reference
    terms: ModelTerms
    e: np.ndarray
    ed: np.ndarray
    e_lambda: np.ndarray
    delta: float | None
    hold: bool = False


class Law:
    """Base of the laws: declares gains, sizes them at :meth:`reset`, exposes diagnostics.

    Args:
        gains: gain values by name (a number or one value per coordinate/contact/motor);
            names this law does not declare are ignored here (the controller checks them).
        **defaults: replacements for this law's default gains.
    """

    GAINS: dict[str, tuple[str | int, object, bool]] = {}
    #: whether the law reads the robust smoothing delta(t) (then its controller needs a
    #: :class:`DeltaSchedule`)
    needs_delta: bool = False

    def __init__(self, gains: Mapping | None = None, **defaults):
        unknown = sorted(set(defaults) - set(self.GAINS))
        if unknown:
            raise TypeError(f"{type(self).__name__} has no gains {unknown}; its gains: "
                            f"{sorted(self.GAINS)}")
        self.gains = dict(gains or {})
        self.defaults = defaults
        self.diagnostics: dict = {}

    def reset(self, nominal: NominalModel, t0: float = 0.0) -> None:
        """Size and check the gains for ``nominal`` and clear the law's state.

        Sets one attribute per gain of :attr:`GAINS`.

        Args:
            nominal: the controller's nominal model (gives the sizes p - k, k and m).
            t0: the start time of the run [s].
        """
        cm = nominal.model
        sizes = {"zeta": cm.p - cm.k, "contact": cm.k, "motor": nominal.n_motors}
        for name, (size, default, allow_zero) in self.GAINS.items():
            default = self.defaults.get(name, default)
            n = sizes[size] if isinstance(size, str) else size
            val = check_gain(self.gains, name, n, default, allow_zero=allow_zero)
            setattr(self, name, float(val[0]) if size == 1 else val)


class MotionLaw(Law):
    """u_a (p - k,) [N, N m] from the motion error."""

    def __call__(self, x: LawInput) -> np.ndarray:  # pragma: no cover - interface
        """The reduced generalized force u_a (p - k,) [N, N m] for one update's input ``x``."""
        raise NotImplementedError


class PassivityMotionLaw(MotionLaw):
    """The paper's motion law without its robust term (the non-robust comparison).

    u_a = -K_p r - K_i int r, r = e' + k_zeta e.
    """

    GAINS = {"K_p": ("zeta", 1.0, False), "k_zeta": ("zeta", 1.0, False),
             "K_i": ("zeta", 0.0, True)}
    K_p: np.ndarray
    k_zeta: np.ndarray
    K_i: np.ndarray

    def reset(self, nominal, t0=0.0):
        """Size the gains for ``nominal`` and zero the integral of r."""
        super().reset(nominal, t0)
        self._int_r = np.zeros(nominal.model.p - nominal.model.k)

    def sliding(self, x: LawInput) -> np.ndarray:
        """The sliding variable r = e' + k_zeta e [m/s, rad/s], its integral advanced over x.dt.

        The integral holds when ``x.hold`` (anti-windup).
        """
        r = x.ed + self.k_zeta * x.e
        if not x.hold:  # anti-windup: held while the drives saturate
            self._int_r += r * x.dt
        self.diagnostics["r"] = r
        return r

    def __call__(self, x):
        """The law's u_a = -K_p r - K_i int r (p - k,) [N, N m]."""
        r = self.sliding(x)
        return -self.K_p * r - self.K_i * self._int_r


class RobustMotionLaw(PassivityMotionLaw):
    """Theorem 5.1's motion law (5.5)-(5.6), corrected (paper-notes 14).

    zeta_r' = zeta_d' - k_zeta e, Psi = [||zeta_r''||, ||zeta_r'||, ||zeta'|| ||zeta_r'||, 1, 1],
    Phi = c^T Psi, gamma = max(||r||, rho), u_a = -K_p r - K_i int r - W r Phi^2/(Phi gamma + delta).

    W (per coordinate, default 1) weights the robust term (the paper uses one scalar; see
    docs/deviations.md).
    """

    needs_delta = True

    GAINS = {**PassivityMotionLaw.GAINS, "c": (5, 8.0, True), "W": ("zeta", 1.0, False),
             "rho": (1, 0.05, False)}
    c: np.ndarray
    W: np.ndarray
    rho: float

    def __call__(self, x):
        """The law's u_a (p - k,) [N, N m]: the passivity law plus the robust term."""
        r = self.sliding(x)
        u_a = -self.K_p * r - self.K_i * self._int_r
        zr_d = x.ref.zeta_dot - self.k_zeta * x.e
        zr_dd = x.ref.zeta_ddot - self.k_zeta * x.ed
        nzr = _norm(zr_d)
        c = self.c
        Phi = (c[0] * _norm(zr_dd) + c[1] * nzr + c[2] * _norm(x.terms.zeta_dot) * nzr + c[3]
               + c[4])
        gam = max(_norm(r), self.rho)
        return u_a - self.W * r * (Phi**2 / (Phi * gam + x.delta))


class ComputedTorqueMotionLaw(MotionLaw):
    """Computed torque on the nominal model.

    u_a = M_L (zeta_d'' - K_v e' - K_pp e) + C_L zeta' + G_L. Gains K_pp [1/s^2], K_v [1/s].
    """

    GAINS = {"K_pp": ("zeta", 100.0, False), "K_v": ("zeta", 20.0, False)}
    K_pp: np.ndarray
    K_v: np.ndarray

    def __call__(self, x):
        """The computed-torque u_a (p - k,) [N, N m] from the nominal model's terms."""
        tm = x.terms
        a = x.ref.zeta_ddot - self.K_v * x.ed - self.K_pp * x.e
        return tm.M_L @ a + tm.C_L @ tm.zeta_dot + tm.G_L


class PDMotionLaw(MotionLaw):
    """PD with nominal gravity compensation: u_a = G_L - K_p e - K_v e'."""

    GAINS = {"K_p": ("zeta", 50.0, False), "K_v": ("zeta", 20.0, False)}
    K_p: np.ndarray
    K_v: np.ndarray

    def __call__(self, x):
        """The law's u_a = G_L - K_p e - K_v e' (p - k,) [N, N m]."""
        return x.terms.G_L - self.K_p * x.e - self.K_v * x.ed


class ForceLaw(Law):
    """u_b (k,) [N] from the force error, given L^{+T} (p, p - k) and L^{+T} u_a (p,)."""

    def reset(self, nominal, t0=0.0):
        """Size the gains for ``nominal`` and zero the force error's integral."""
        super().reset(nominal, t0)
        self._int_el = np.zeros(nominal.model.k)

    def integrate(self, x: LawInput) -> np.ndarray:
        """The force error's integral advanced over x.dt [N s] (held when ``x.hold``)."""
        if not x.hold:  # anti-windup: held while the drives saturate
            self._int_el += x.e_lambda * x.dt
        return self._int_el

    def __call__(self, x: LawInput, Lpt: np.ndarray, Lpt_ua: np.ndarray
                 ) -> np.ndarray:  # pragma: no cover - interface
        """The force part u_b (k,) [N] of one update.

        Args:
            x: the update's :class:`LawInput`.
            Lpt: L^{+T} (p, p - k) at the measured configuration.
            Lpt_ua: L^{+T} u_a (p,) [N, N m], the motion law's part of u.
        """
        raise NotImplementedError


class NominalForceLaw(ForceLaw):
    """Law (a) of the notes: the nominal-model force law with an integral term.

    u_b = lambda_d - w_hat - K_f e_l - K_fI int e_l, with the nominal-model compensation
    w_hat = Z (Cbar zeta' + G1 - L^{+T} u_a).
    """

    GAINS = {"K_f": ("contact", 0.995, True), "K_fI": ("contact", 0.0, True)}
    K_f: np.ndarray
    K_fI: np.ndarray

    def __call__(self, x, Lpt, Lpt_ua):
        """Law (a)'s u_b (k,) [N] (see the class docstring)."""
        tm = x.terms
        z = self.integrate(x)
        w_hat = tm.Z @ (tm.Cbar @ tm.zeta_dot + tm.G1 - Lpt_ua)
        return x.ref.lambda_d - w_hat - self.K_f * x.e_lambda - self.K_fI * z


class PrintedForceLaw(ForceLaw):
    """(5.7)-(5.8) exactly as printed (biased; kept to show it).

    u_b = chi^2/(chi + delta) + lambda_d - K_f e_l, chi = c1 ||Z|| ||L^{+T}|| ||zeta_d''||.
    """

    needs_delta = True

    GAINS = {"K_f": ("contact", 0.995, True), "c": (5, 8.0, True)}
    K_f: np.ndarray
    c: np.ndarray

    def __call__(self, x, Lpt, Lpt_ua):
        """The printed law's u_b (k,) [N] (the force error's integral is advanced, not used)."""
        self.integrate(x)
        chi = self.c[0] * np.linalg.norm(x.terms.Z, 2) * np.linalg.norm(Lpt, 2) * \
            np.linalg.norm(x.ref.zeta_ddot)
        return chi**2 / (chi + x.delta) + x.ref.lambda_d - self.K_f * x.e_lambda


class BoundaryLayerForceLaw(ForceLaw):
    """The notes' model-free "robust" force law (b) with a boundary layer; in effect a PI law.

    u_b = lambda_d - K_f e_l - K_fI int e_l - e_l chi^2 / (chi |e_l| + delta_f),
    chi = ||Z|| (chi_0 + chi_1 ||zeta'|| + chi_2 ||zeta'||^2) + ||Z L^{+T} u_a||,
    delta_f = max(delta, chi^2 / kappa_f).

    lambda_h answers u_b algebraically, so a sampled loop whose robust gain chi^2/delta exceeds
    1 chatters; the boundary layer caps that gain at kappa_f. Then the robust term is
    kappa_f e_l / (1 + kappa_f |e_l| / chi): for small errors a proportional gain kappa_f, so the
    law is a PI law with proportional gain K_f + kappa_f whose extra part saturates at chi [N]
    for large errors. It uses no model, which is its point; it is not robust in the sense of
    the motion law (controller "boundary_layer", option ``force_law = "boundary_layer"``).
    """

    GAINS = {"K_f": ("contact", 0.995, True), "K_fI": ("contact", 0.0, True),
             "chi": (3, [20.0, 5.0, 5.0], True), "kappa_f": (1, 0.5, False)}
    K_f: np.ndarray
    K_fI: np.ndarray
    chi: np.ndarray
    kappa_f: float

    def __call__(self, x, Lpt, Lpt_ua):
        """The boundary-layer law's u_b (k,) [N] (see the class docstring)."""
        tm = x.terms
        z = self.integrate(x)
        nzd = _norm(tm.zeta_dot)
        chi = np.linalg.norm(tm.Z, 2) * (self.chi[0] + self.chi[1] * nzd + self.chi[2] * nzd**2) \
            + _norm(tm.Z @ Lpt_ua)
        dlf = max(x.delta if x.delta is not None else 0.0, chi * chi / self.kappa_f)
        e_l = x.e_lambda
        return (x.ref.lambda_d - self.K_f * e_l - self.K_fI * z
                - e_l * chi**2 / (chi * np.abs(e_l) + dlf))


class Drive(Law):
    """Desired motor torques tau (m,) [N m, N] -> the drives' :class:`CurrentLoop`."""

    def __call__(self, x: LawInput, tau: np.ndarray) -> CurrentLoop:  # pragma: no cover
        """The drives' current loop for the desired motor torques ``tau`` (m,) [N m, N]."""
        raise NotImplementedError


class CurrentDrive(Drive):
    """Current control of the motors (paper-notes 9, 12, 16).

    I_raw = (G_r K_N0)^{-1} tau, through a first-order command filter of time constant
    ``tau_filter`` [s] (exact over the hold period, started from the measured currents; 0: no
    filter) giving I_d and I_d'; feed-forward v_ff = L_0 I_d' + R_0 I_d + K_e0 G_r B^T q'; and
    the loop:

    * ``loop="robust"``: :class:`RobustCurrentLoop` with K_d [V/A] and
      mu = alpha * [||I_d'||, ||I_d||, ||G_r B1^T L zeta_d'||] ((5.11)-(5.12));
    * ``loop="p"``: :class:`PICurrentLoop` with K_p = K_d and K_i = 0 (the non-robust law);
    * ``loop="pi"``: :class:`PICurrentLoop` with K_p = K_d and K_i [V/(A s)], its integral
      kept across updates;
    * ``loop="voltage"``: :class:`VoltageOutput` of v_ff (open-loop currents).
    """

    LOOPS = ("robust", "p", "pi", "voltage")
    #: the positions in q (and v) of the actuated joints, one per motor (set by :meth:`reset`)
    motor_index: np.ndarray
    GAINS = {"K_d": ("motor", 10.0, False), "tau_filter": (1, 1e-3, True),
             "alpha": (3, [0.008, 4.0, 0.03], True), "K_iI": ("motor", 0.0, True)}
    K_d: np.ndarray
    tau_filter: float
    alpha: np.ndarray
    K_iI: np.ndarray

    def __init__(self, gains=None, loop: str = "robust", **defaults):
        super().__init__(gains, **defaults)
        if loop not in self.LOOPS:
            raise GainError("current_loop", f"must be one of {self.LOOPS}, got {loop!r}")
        self.loop = loop
        self.needs_delta = loop == "robust"  # the robust current loop (5.11)-(5.12)

    def reset(self, nominal, t0=0.0):
        """Size the gains, take the nominal motors, clear the command filter and PI integral."""
        super().reset(nominal, t0)
        cm = nominal.model
        self.motors = nominal.motors
        self.motor_index = cm.robot.joint_indices(cm.robot.actuated_joints)
        self._I_f: np.ndarray | None = None
        self._pi: PICurrentLoop | None = None

    def __call__(self, x, tau):
        """The current loop for motor torques ``tau`` (m,) [N m, N] (see the class docstring)."""
        mot = self.motors
        I_raw = currents_for(tau, mot)  # (G_r K_N0)^{-1} tau (paper-notes 12)
        if self.tau_filter > 0:
            if self._I_f is None:  # the filter starts from the measured currents
                self._I_f = np.array(x.meas.I, dtype=float)
            else:
                self._I_f = I_raw + (self._I_f - I_raw) * math.exp(-max(x.dt, 0.0)
                                                                    / self.tau_filter)
            I_d = self._I_f
            I_d_dot = (I_raw - I_d) / self.tau_filter
        else:
            I_d = I_raw
            I_d_dot = np.zeros_like(I_raw)
        omega = mot.G_r * x.meas.v[self.motor_index]
        v_ff = mot.L_a * I_d_dot + mot.R_a * I_d + mot.K_e * omega
        self.diagnostics["I_d"] = I_d
        if self.loop == "robust":
            tm = x.terms
            omega_d = mot.G_r * (tm.B1.T @ (tm.L @ x.ref.zeta_dot))
            mu = self.alpha * np.array([_norm(I_d_dot), _norm(I_d), _norm(omega_d)])
            return RobustCurrentLoop(v_ff, I_d.copy(), self.K_d, mu, x.delta)
        if self.loop == "voltage":
            return VoltageOutput(v_ff)
        if self.loop == "pi":
            z0 = self._pi.z if self._pi is not None else None  # the integral carries over
            self._pi = PICurrentLoop(v_ff, I_d.copy(), self.K_d, self.K_iI, z0)
            return self._pi
        return PICurrentLoop(v_ff, I_d.copy(), self.K_d)


class DeltaSchedule(Law):
    """delta(t) = delta_a exp(-delta_b t) + delta_c (> 0, integrable; paper-notes 18)."""

    GAINS = {"delta_a": (1, 0.1, True), "delta_b": (1, 0.5, True), "delta_c": (1, 1e-3, False)}
    delta_a: float
    delta_b: float
    delta_c: float

    def __call__(self, t: float) -> float:
        """The robust smoothing delta(t) [-] at time ``t`` [s]."""
        return self.delta_a * math.exp(-self.delta_b * t) + self.delta_c
