"""A simple hybrid controller: PD motion law with nominal gravity compensation, and a force law
with nominal-model compensation and an integral term. Used to test the simulator before (and
beside) the paper's robust law."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mobman_pin.control import Controller, Measurement, NominalModel, Reference, VoltageCommand
from mobman_pin.exceptions import GainError

from .common import check_gain, currents_for, l_plus_t, torques_for

__all__ = ["PDForceController"]


class PDForceController(Controller):
    """u_a = G_L - K_p e - K_v e_dot;  u_b = lambda_d - w_hat - K_fI int(e_lambda);
    u = L^{+T} u_a - J1^T u_b;  I_d = (G_r K_N)^{-1} B1^{-1} u;
    v = R_0 I_d + K_e0 G_r B^T v - K_d (I - I_d) (inner current loop).

    Gains (a number or one value per coordinate/motor): K_p [1/s^2 scale, N/m or N m/rad],
    K_v [N s/m or N m s/rad], K_fI [1/s], K_d [V/A].
    """

    name = "pd"

    def __init__(self, gains: Mapping | None = None, options: Mapping | None = None):
        self.gains = dict(gains or {})
        if options:
            raise GainError("options", f"the pd controller takes no options, got {sorted(options)}")

    def reset(self, nominal: NominalModel, t0: float = 0.0) -> None:
        super().reset(nominal, t0)
        nz = nominal.model.p - nominal.model.k
        m = nominal.n_motors
        g = self.gains
        self.K_p = check_gain(g, "K_p", nz, 50.0)
        self.K_v = check_gain(g, "K_v", nz, 20.0)
        self.K_fI = check_gain(g, "K_fI", nominal.model.k, 20.0, allow_zero=True)
        self.K_d = check_gain(g, "K_d", m, 10.0)
        self._int_e = np.zeros(nominal.model.k)
        self._t_last = t0
        self._idx_motor = nominal.model.robot.joint_indices(nominal.model.robot.actuated_joints)

    def update(self, meas: Measurement, ref: Reference) -> VoltageCommand:
        cm = self.nominal.model
        t = cm.evaluate(meas.q, meas.v)
        e = meas.q[cm.zeta_indices] - ref.zeta
        ed = t.zeta_dot - ref.zeta_dot
        u_a = t.G_L - self.K_p * e - self.K_v * ed
        Lpt = l_plus_t(t.L)
        w_hat = t.Z @ (t.Cbar @ t.zeta_dot + t.G1 - Lpt @ u_a)
        e_lam = meas.lambda_h - ref.lambda_d
        dt = meas.t - self._t_last
        self._t_last = meas.t
        self._int_e += e_lam * dt
        u_b = ref.lambda_d - w_hat - self.K_fI * self._int_e
        u = Lpt @ u_a - t.J1.T @ u_b
        tau = torques_for(t, u)
        mot = self.nominal.motors
        I_d = currents_for(tau, mot)
        v_ff = mot.R_a * I_d + mot.K_e * mot.G_r * meas.v[self._idx_motor]
        return VoltageCommand(v_ff, I_ref=I_d, K_d=self.K_d,
                              diagnostics={"e_zeta": e, "e_lambda": e_lam, "I_d": I_d})
