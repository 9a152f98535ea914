"""The plant: the true constrained robot, its motors' electrics and its disturbance.

State (q, v, I). Motor torques tau = G_r K_N I act through B; both constraint sets are enforced by
the KKT system with Baumgarte stabilization (gain a [1/s]: -a A v on the wheels, -2a J v - a^2 h
on the contact), whose multiplier lambda_h is the true contact force; the armatures follow
L_a I' = v - R_a I - K_e G_r B^T v.

* :meth:`Plant.step` factorizes the KKT matrix at q, projects v onto {A v = 0, J v = 0}
  (M-weighted, with that factorization), and computes qdd and lambda_h at the projected v. It
  returns a :class:`PlantStep` that offers ``project(v)`` and ``acceleration_change(dI)``.
* :meth:`Plant.electrical_advance` advances the armatures over a step in
  ``electrical_substeps`` substeps with v held: at each, the drives' current loop gives its
  voltage at the backward-Euler solution
  (:meth:`~mobman_pin.control.current_loops.CurrentLoop.implicit_step`: the loop inside, for
  stability), clipped to the supply limits when set, and the current then advances exactly over
  the substep with that voltage and the back-EMF held
  (:meth:`~mobman_pin.plant.motors.MotorParameters.step_exact`), whose closed-form integrals
  give the substep's energies (input, resistive loss, magnetic energy, back-EMF work: a
  ledger that closes to round-off) and the exact mean current. Why the loop is integrated
  implicitly, and how the mechanics are stepped, is in :mod:`mobman_pin.sim.loop`, which
  drives the plant.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mobman_pin.defaults import BAUMGARTE, ELECTRICAL_SUBSTEPS
from mobman_pin.exceptions import SimulationSetupError
from mobman_pin.model.projections import ConstrainedModel, KKTStep
from mobman_pin.plant.motors import MotorBank, MotorParameters

if TYPE_CHECKING:
    from mobman_pin.control import CurrentLoop
    from mobman_pin.plant.contact import ContactModel
    from mobman_pin.plant.sensors import SensorsSpec

__all__ = ["ElectricalStep", "Plant", "PlantStep"]


class PlantStep:
    """The plant at one instant: the KKT solution at (q, v, I, t) and its factorization.

    Attributes:
        t: time [s].
        q: the configuration [m, rad].
        v: the velocity used (projected when the step projected) [m/s, rad/s].
        I: currents [A].
        qdd: accelerations [m/s^2, rad/s^2]; likewise ``lambda_n`` [N], ``lambda_h`` [N] (the
            contact force), ``h`` [m], ``Av``, ``Jv`` [m/s] (residuals) and
            ``contact_points`` (c, 3) [m]: see :class:`KKTStep`.
    """

    __slots__ = ("kkt", "t", "I", "_GrKN")

    def __init__(self, kkt: KKTStep, t: float, I: np.ndarray, GrKN: np.ndarray):
        self.kkt, self.t, self.I, self._GrKN = kkt, t, I, GrKN

    q = property(lambda self: self.kkt.q)
    v = property(lambda self: self.kkt.v)
    qdd = property(lambda self: self.kkt.qdd)
    lambda_n = property(lambda self: self.kkt.lambda_n)
    lambda_h = property(lambda self: self.kkt.lambda_h)
    h = property(lambda self: self.kkt.h)
    Av = property(lambda self: self.kkt.Av)
    Jv = property(lambda self: self.kkt.Jv)
    contact_points = property(lambda self: self.kkt.contact_points)

    def project(self, v: np.ndarray) -> np.ndarray:
        """M-weighted projection of v onto the constraint manifolds at q.

        See :meth:`KKTStep.project`.
        """
        return self.kkt.project(v)

    def acceleration_change(self, dI: np.ndarray) -> np.ndarray:
        """Change of qdd [m/s^2, rad/s^2] when the currents change by dI (m,) [A] at this state.

        The KKT system is linear in the torques G_r K_N I.
        """
        return self.kkt.acceleration_change(self._GrKN * dI)


@dataclass
class ElectricalStep:
    """The armatures over one mechanical step (from :meth:`Plant.electrical_advance`).

    Attributes:
        I: currents at the end of the step (m,) [A].
        I_mean: exact mean current over the step (the substeps' exponentials) (m,) [A].
        voltage: mean applied voltage over the step (m,) [V].
        saturated: whether a voltage hit its supply limit in the step.
        v_peak: largest |applied voltage| over the step's substeps (m,) [V].
        I_peak: largest |current| at the ends of the step's substeps (m,) [A].
        energy: the step's armature energies (4, m) [J], rows input ∫ v I dt, resistive loss
            ∫ R_a I² dt, magnetic energy change ½ L_a (I_end² − I_start²), back-EMF work
            ∫ K_e ω I dt (exact for the held voltages and back-EMF: input = the sum of the
            other three to round-off).
    """

    I: np.ndarray
    I_mean: np.ndarray
    voltage: np.ndarray
    saturated: bool
    v_peak: np.ndarray
    I_peak: np.ndarray
    energy: np.ndarray


@dataclass
class Plant:
    """The true robot: constrained model with true inertias, true motors, disturbance.

    Args:
        model: the :class:`ConstrainedModel` with the true inertial parameters.
        motors: true :class:`MotorParameters` (m motors, in ``robot.actuated_joints`` order).
        disturbance: d(t) -> generalized force (n,) [N, N m] (left-hand side), or None.
        baumgarte: Baumgarte gain a [1/s].
        electrical_substeps: armature substeps per mechanical step (see
            :meth:`electrical_advance`).
        contact: a :class:`~mobman_pin.plant.contact.ContactModel` (unilateral contact, friction),
            or None for the ideal bilateral frictionless contact.
        sensors: a :class:`~mobman_pin.plant.sensors.SensorsSpec`: what the controller measures
            (None: the exact state).
        seed: the sensors' random seed [-].
    """

    model: ConstrainedModel
    motors: MotorParameters
    disturbance: Callable[[float], np.ndarray] | None = None
    baumgarte: float = BAUMGARTE
    electrical_substeps: int = ELECTRICAL_SUBSTEPS
    contact: ContactModel | None = None
    sensors: SensorsSpec | None = None
    seed: int = 0

    def __post_init__(self):
        robot = self.model.robot
        self.drives = MotorBank(self.motors, robot.joint_indices(robot.actuated_joints),
                                self.model.n)
        self.torque_per_current = self.motors.G_r * self.motors.K_N  # G_r K_N [N m/A]
        if int(self.electrical_substeps) != self.electrical_substeps or self.electrical_substeps < 1:
            raise SimulationSetupError(f"electrical_substeps must be a positive integer, got "
                             f"{self.electrical_substeps}")

    def motor_speed(self, v: np.ndarray) -> np.ndarray:
        """The motor speeds omega = G_r B^T v [rad/s] at the joint velocities v."""
        return self.drives.motor_speed(v)

    def step(self, q: np.ndarray, v: np.ndarray, I: np.ndarray, t: float,
             project: bool = True) -> PlantStep:
        """The plant at (q, v, I, t): project v (when ``project``), then the KKT solution.

        Args:
            q: configuration (n,) [m, rad].
            v: velocity (n,) [m/s, rad/s].
            I: motor currents (m,) [A].
            t: time [s] (for the disturbance).
            project: project v first.
        """
        d = self.disturbance(t) if self.disturbance is not None else None
        kkt = self.model.kkt_step(q, v, self.torque_per_current * I, d, self.baumgarte,
                                  project=project)
        return PlantStep(kkt, t, I, self.torque_per_current)

    def electrical_advance(self, I: np.ndarray, loop: CurrentLoop, v: np.ndarray,
                           h: float) -> ElectricalStep:
        """Advance the armatures over a mechanical step h [s] with v held.

        :attr:`electrical_substeps` substeps: the loop's voltage at the backward-Euler
        solution with the loop inside (:meth:`CurrentLoop.implicit_step`), clipped to the
        supply limit, held over the substep with the back-EMF, and the current advanced
        exactly (:meth:`MotorParameters.step_exact`); the step's energies are the substeps'
        closed-form integrals (see :class:`ElectricalStep`).
        """
        m = self.motors
        n = self.electrical_substeps
        hs = h / n
        omega = self.drives.motor_speed(v)
        emf = m.K_e * omega
        int_I = np.zeros_like(I)
        E_in = np.zeros_like(I)
        E_R = np.zeros_like(I)
        vsum = np.zeros_like(I)
        v_peak = np.zeros_like(I)
        I_peak = np.zeros_like(I)
        I_start = I
        cached = self.__dict__.get("_exact_coef")
        if cached is None or cached[0] is not m or cached[1] != hs:
            cached = self.__dict__["_exact_coef"] = (m, hs, m.exact_coefficients(hs))
        coef = cached[2]
        sat_any = False
        for _ in range(n):
            volt = loop.voltage(loop.implicit_step(I, emf, m, hs))
            if m.v_max is not None:
                vc, clipped = m.saturate(volt)
                if clipped.any():
                    sat_any = True
                    volt = vc
            ex = m.step_exact(I, volt, omega, hs, coef)
            int_I = int_I + ex.int_I
            E_in = E_in + volt * ex.int_I
            E_R = E_R + m.R_a * ex.int_I2
            vsum += volt
            np.maximum(v_peak, np.abs(volt), out=v_peak)
            np.maximum(I_peak, np.abs(ex.I), out=I_peak)
            I = ex.I
        E_L = 0.5 * m.L_a * (I * I - I_start * I_start)
        energy = np.stack([E_in, E_R, E_L, emf * int_I])
        return ElectricalStep(I, int_I / h, vsum / n, sat_any, v_peak, I_peak, energy)
