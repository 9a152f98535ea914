"""The controller interface: what a controller is given and what it returns.

A controller sees what a real one would: the time, a :class:`Measurement` (q, v, motor currents
and the measured contact force), the desired signals (:class:`Reference`) and the *nominal*
model (:class:`NominalModel`), never the plant's true parameters. It returns a
:class:`VoltageCommand`: the motor voltages, given as the law of the drives' inner current loop

    v(I) = v_ff - K_d (I - I_ref) - sum_i mu_i^2 (I - I_ref) / (||I - I_ref|| mu_i + delta)

which the drives evaluate continuously between two updates of the (slower) motion/force loop
(see :mod:`mobman_pin.simulation`). A controller that sets voltages directly returns only v_ff.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from .actuators import MotorParameters
from .projections import ConstrainedModel

__all__ = ["Controller", "Measurement", "NominalModel", "Reference", "VoltageCommand"]


@dataclass
class Measurement:
    """What the sensors give at time t.

    Attributes:
        t: time [s].
        q: joint positions (n,) [m, rad] (base pose from odometry/localization).
        v: joint velocities (n,) [m/s, rad/s].
        I: motor currents (m,) [A].
        lambda_h: measured contact force (k,) [N] (a force sensor).
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    I: np.ndarray
    lambda_h: np.ndarray


@dataclass
class Reference:
    """Desired signals at time t: zeta_d (p - k,) [m, rad], its first two derivatives, and the
    desired contact force lambda_d (k,) [N] with its derivative [N/s]."""

    t: float
    zeta: np.ndarray
    zeta_dot: np.ndarray
    zeta_ddot: np.ndarray
    lambda_d: np.ndarray
    lambda_d_dot: np.ndarray


@dataclass
class NominalModel:
    """The model a controller may use: the constrained model built with the nominal (believed)
    inertial parameters and the nominal motor parameters.

    Attributes:
        model: the :class:`~mobman_pin.projections.ConstrainedModel` with nominal inertias.
        motors: nominal :class:`~mobman_pin.actuators.MotorParameters` (m motors).
    """

    model: ConstrainedModel
    motors: MotorParameters

    @property
    def n_motors(self) -> int:
        """Number of motors m."""
        return self.motors.n_motors

    @property
    def motion_coordinates(self) -> list[str]:
        """Names of the motion coordinates zeta."""
        return self.model.motion


@dataclass
class VoltageCommand:
    """Motor voltage command as the law of the inner current loop (see module docstring).

    Attributes:
        v_ff: feed-forward voltage (m,) [V].
        I_ref: current set-point (m,) [A]; None for pure voltage control.
        K_d: current-loop gain (m,) [V/A].
        mu: robust bounds (r,) [V]; empty for none.
        delta: robust-term smoothing delta [A V] (> 0 when mu is given).
        diagnostics: named values to log (arrays or floats).
    """

    v_ff: np.ndarray
    I_ref: np.ndarray | None = None
    K_d: np.ndarray | float = 0.0
    mu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    delta: float = 1.0
    diagnostics: dict = field(default_factory=dict)

    def voltage(self, I: np.ndarray) -> np.ndarray:
        """v(I) [V] for motor currents I [A]."""
        if self.I_ref is None:
            return self.v_ff
        e = I - self.I_ref
        v = self.v_ff - self.K_d * e
        if self.mu.size:
            s = float(np.sqrt(e.dot(e)))
            v = v - e * float(np.sum(self.mu**2 / (s * self.mu + self.delta)))
        return v


class Controller(ABC):
    """Base class of controllers. Subclasses implement :meth:`update` and may override
    :meth:`reset` (called once before a run with the nominal model)."""

    name = "controller"

    def reset(self, nominal: NominalModel, t0: float = 0.0) -> None:
        """Prepare a run: keep the nominal model, clear integrators and filters."""
        self.nominal = nominal

    @abstractmethod
    def update(self, meas: Measurement, ref: Reference) -> VoltageCommand:
        """One update of the motion/force loop: measurement and reference in, voltages out."""
