"""Time signals of a scenario, each evaluated in closed form (vectorized over times).

The desired motion ζ_d(t), the desired force λ_d(t) and the disturbance d(t).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobman_pin.exceptions import ScenarioError

__all__ = [
    "DISTURBANCE_KINDS",
    "FORCE_KINDS",
    "SIGNAL_KINDS",
    "Disturbance",
    "DisturbanceTerm",
    "ForceProfile",
    "SignalSpec",
    "Trajectory",
    "TrajectorySample",
]

FloatArray = NDArray[np.float64]

SIGNAL_KINDS = ("sine", "cosine_ramp", "constant")


@dataclass(frozen=True)
class SignalSpec:
    """One desired coordinate signal.

    ``sine``: offset + amplitude sin(ω t + φ); ``cosine_ramp``: offset + amplitude
    (1 − cos(ω t + φ)); ``constant``: offset.

    Attributes:
        kind: "sine", "cosine_ramp" or "constant".
        amplitude: Amplitude [m or rad] (0 for constant).
        omega: Angular frequency [rad/s].
        phase: Phase φ [rad].
        offset: Offset [m or rad] (the value, for constant).
    """

    kind: str
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0
    offset: float = 0.0


class TrajectorySample(NamedTuple):
    """Desired motion coordinates and their exact derivatives at some time(s)."""

    position: FloatArray
    """ζ_d [m or rad], shape (k,) for a scalar time, (N, k) for N times."""
    velocity: FloatArray
    """ζ̇_d [m/s or rad/s], same shape."""
    acceleration: FloatArray
    """ζ̈_d [m/s² or rad/s²], same shape."""


@dataclass(frozen=True)
class Trajectory:
    """[trajectory]: the desired motion coordinates ζ_d(t), one signal per motion coordinate.

    Every signal is a0 + a_s sin(ω t + φ) + a_c cos(ω t + φ), so the evaluation is vectorized
    over coordinates (and times).

    Attributes:
        coordinates: Motion coordinate names, in the order of ``coordinates.motion``.
        signals: One signal per coordinate.
    """

    coordinates: tuple[str, ...]
    signals: tuple[SignalSpec, ...]
    _coef: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        coef = np.zeros((5, len(self.signals)))  # rows: a0, a_s, a_c, omega, phase
        for i, s in enumerate(self.signals):
            if s.kind == "sine":
                coef[:, i] = (s.offset, s.amplitude, 0.0, s.omega, s.phase)
            elif s.kind == "cosine_ramp":
                coef[:, i] = (s.offset + s.amplitude, 0.0, -s.amplitude, s.omega, s.phase)
            elif s.kind == "constant":
                coef[:, i] = (s.offset, 0.0, 0.0, 0.0, 0.0)
            else:
                raise ScenarioError(f"trajectory.{self.coordinates[i]}.kind",
                                    f"unknown kind {s.kind!r}")
        coef.setflags(write=False)
        object.__setattr__(self, "_coef", coef)

    def evaluate(self, t: ArrayLike) -> TrajectorySample:
        """ζ_d, ζ̇_d, ζ̈_d at time t.

        Args:
            t: Time [s], a scalar or an array of N times.

        Returns:
            The sample; arrays of shape (k,) for a scalar t, (N, k) for N times.
        """
        a0, a_s, a_c, w, ph = self._coef
        tt = np.asarray(t, dtype=float)
        if tt.ndim == 0 or w.size < 2:
            arg = tt[..., None] * w + ph
            s = np.sin(arg)
            c = np.cos(arg)
        else:  # a table: each distinct (omega, phase) once (the same values, fewer sin/cos)
            uniq, inv = np.unique(np.stack([w, ph]), axis=1, return_inverse=True)
            arg = tt[..., None] * uniq[0] + uniq[1]
            inv = inv.reshape(-1)
            s = np.sin(arg)[..., inv]
            c = np.cos(arg)[..., inv]
        osc = a_s * s + a_c * c
        return TrajectorySample(a0 + osc, w * (a_s * c - a_c * s), -(w * w) * osc)


FORCE_KINDS = ("constant", "step", "ramp")


@dataclass(frozen=True)
class ForceProfile:
    """[force]: the desired contact force λ_d(t).

    Attributes:
        kind: "constant", "step" or "ramp".
        setpoint: Final (or constant) value [N].
        initial: Value before the step or ramp [N].
        time: Step time [s] (step).
        start: Ramp start [s] (ramp).
        duration: Ramp rise time [s] (ramp).
    """

    kind: str
    setpoint: float
    initial: float = 0.0
    time: float = 0.0
    start: float = 0.0
    duration: float = 0.0

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """λ_d and λ̇_d at time t (the step's derivative is taken as 0).

        Args:
            t: Time [s], scalar or array.

        Returns:
            λ_d [N] and λ̇_d [N/s], each shaped like t.
        """
        t = np.asarray(t, dtype=float)
        if self.kind == "constant":
            return np.full(t.shape, self.setpoint), np.zeros(t.shape)
        if self.kind == "step":
            return np.where(t < self.time, self.initial, self.setpoint), np.zeros(t.shape)
        u = np.clip((t - self.start) / self.duration, 0.0, 1.0)
        rate = (self.setpoint - self.initial) / self.duration
        inside = (t >= self.start) & (t < self.start + self.duration)
        return self.initial + (self.setpoint - self.initial) * u, np.where(inside, rate, 0.0)



DISTURBANCE_KINDS = ("sin", "cos")


@dataclass(frozen=True)
class DisturbanceTerm:
    """amplitude · sin(ω t + φ) (or cos) as a generalized force on one joint.

    Attributes:
        joint: Joint name.
        amplitude: Amplitude [N or N·m].
        omega: Angular frequency [rad/s].
        phase: Phase [rad].
        kind: "sin" or "cos".
    """

    joint: str
    amplitude: float
    omega: float = 1.0
    phase: float = 0.0
    kind: str = "sin"


@dataclass(frozen=True)
class Disturbance:
    """[disturbance]: generalized disturbance forces d(t) on named joints.

    Attributes:
        forces: The terms; several terms on one joint add up.
    """

    forces: tuple[DisturbanceTerm, ...] = ()
    _coef: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        coef = np.array(
            [(d.amplitude, d.omega, d.phase + (math.pi / 2 if d.kind == "cos" else 0.0))
             for d in self.forces], dtype=float,
        ).reshape(-1, 3).T
        coef.setflags(write=False)
        object.__setattr__(self, "_coef", coef)

    @property
    def joints(self) -> tuple[str, ...]:
        """Joint of each term."""
        return tuple(d.joint for d in self.forces)

    def evaluate(self, t: float) -> FloatArray:
        """Value of each term at time t.

        Args:
            t: Time [s].

        Returns:
            Term values [N or N·m], shape (number of terms,).
        """
        a, w, ph = self._coef
        return a * np.sin(w * t + ph)

    def table(self, t: FloatArray) -> FloatArray:
        """Value of each term at many times, vectorized.

        The arithmetic is the same as :meth:`evaluate`'s, to the bit.

        Args:
            t: Times [s], shape (N,).

        Returns:
            Term values [N or N·m], shape (N, number of terms).
        """
        a, w, ph = self._coef
        return a * np.sin(np.asarray(t, float)[:, None] * w + ph)

    def generalized_force(
        self, t: float, v_index: Mapping[str, int] | Sequence[int], nv: int
    ) -> FloatArray:
        """d(t) as a generalized force vector.

        Args:
            t: Time [s].
            v_index: Velocity index of each term's joint: a mapping joint name → index, or a
                sequence with one index per term (precomputed, for the inner loop).
            nv: Number of generalized velocities.

        Returns:
            d(t) [N or N·m], shape (nv,).
        """
        idx = [v_index[j] for j in self.joints] if isinstance(v_index, Mapping) else v_index
        out = np.zeros(nv)
        if len(set(idx)) == len(idx):
            out[list(idx)] = self.evaluate(t)
        else:  # several terms on one joint add up
            np.add.at(out, np.asarray(idx, dtype=np.intp), self.evaluate(t))
        return out
