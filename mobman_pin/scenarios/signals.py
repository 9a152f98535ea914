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
    "smoothstep5",
]

FloatArray = NDArray[np.float64]

SIGNAL_KINDS = ("sine", "cosine_ramp", "constant", "move")


def smoothstep5(u: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The quintic rest-to-rest profile s(u) = 10 u^3 - 15 u^4 + 6 u^5 and its derivatives.

    s(0) = 0, s(1) = 1, with s' and s'' zero at both ends (the minimum-jerk profile); u is
    clipped to [0, 1].

    Args:
        u: Normalized time [-].

    Returns:
        (s, ds/du, d2s/du2), each shaped like u [-].
    """
    x = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    x2 = x * x
    return (x2 * x * (10.0 - 15.0 * x + 6.0 * x2), 30.0 * x2 * (1.0 - x) ** 2,
            60.0 * x * (1.0 - x) * (1.0 - 2.0 * x))


@dataclass(frozen=True)
class SignalSpec:
    """One desired coordinate signal.

    ``sine``: offset + amplitude e(t) sin(ω t + φ), with the envelope e(t) = 1, or with
    ``ramp`` > 0 the quintic rise :func:`smoothstep5` (t / ramp) (so the signal starts at
    rest); ``cosine_ramp``: offset + amplitude (1 − cos(ω t + φ)); ``constant``: offset;
    ``move``: offset + by s((t − start) / duration), the quintic rest-to-rest (minimum-jerk)
    move by ``by`` over ``duration`` from ``start`` (at rest before and after).

    Attributes:
        kind: "sine", "cosine_ramp", "constant" or "move".
        amplitude: Amplitude [m or rad] (0 for constant and move).
        omega: Angular frequency [rad/s].
        phase: Phase φ [rad].
        offset: Offset [m or rad] (the value, for constant; the start value, for move), or None
            for the coordinate's start value (filled in by
            :func:`~mobman_pin.scenarios.auto.resolve_task`).
        by: Displacement of a move [m or rad].
        duration: Duration of a move [s].
        start: Start time of a move [s].
        ramp: Rise time of a sine's envelope [s]; 0 for none, said on purpose (the step of
            the velocity at t = 0 is then not warned about); None when not given (no ramp).
    """

    kind: str
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0
    offset: float | None = 0.0
    by: float = 0.0
    duration: float = 0.0
    start: float = 0.0
    ramp: float | None = None

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The signal and its first two derivatives at the times t [s] (the offset None as 0).

        Args:
            t: Times [s].

        Returns:
            (value [m or rad], rate [/s], acceleration [/s^2]), each shaped like t.
        """
        tt = np.asarray(t, dtype=float)
        off = 0.0 if self.offset is None else self.offset
        if self.kind == "move":
            s, ds, dds = smoothstep5((tt - self.start) / self.duration)
            d = self.duration
            return off + self.by * s, self.by * ds / d, self.by * dds / (d * d)
        if self.kind == "constant":
            return np.full(tt.shape, off), np.zeros(tt.shape), np.zeros(tt.shape)
        arg = self.omega * tt + self.phase
        if self.kind == "cosine_ramp":
            w = self.omega
            return (off + self.amplitude * (1.0 - np.cos(arg)), self.amplitude * w * np.sin(arg),
                    self.amplitude * w * w * np.cos(arg))
        sn, cs, w = np.sin(arg), np.cos(arg), self.omega
        f, df, ddf = sn, w * cs, -w * w * sn
        if not self.ramp or self.ramp <= 0:
            return off + self.amplitude * f, self.amplitude * df, self.amplitude * ddf
        e, de, dde = smoothstep5(tt / self.ramp)
        de, dde = de / self.ramp, dde / self.ramp**2
        a = self.amplitude
        return off + a * e * f, a * (de * f + e * df), a * (dde * f + 2 * de * df + e * ddf)

    @property
    def special(self) -> bool:
        """Whether the signal is not of the form a0 + a_s sin + a_c cos (a move, a ramped sine)."""
        return self.kind == "move" or (self.kind == "sine" and bool(self.ramp) and
                                       float(self.ramp or 0.0) > 0)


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
            off = 0.0 if s.offset is None else s.offset
            if s.special:  # evaluated by the signal itself (evaluate: the columns replaced)
                coef[:, i] = (0.0, 0.0, 0.0, 0.0, 0.0)
            elif s.kind == "sine":
                coef[:, i] = (off, s.amplitude, 0.0, s.omega, s.phase)
            elif s.kind == "cosine_ramp":
                coef[:, i] = (off + s.amplitude, 0.0, -s.amplitude, s.omega, s.phase)
            elif s.kind == "constant":
                coef[:, i] = (off, 0.0, 0.0, 0.0, 0.0)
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
        pos, vel, acc = a0 + osc, w * (a_s * c - a_c * s), -(w * w) * osc
        for i, sig in enumerate(self.signals):
            if sig.special:
                pos[..., i], vel[..., i], acc[..., i] = sig.evaluate(tt)
        return TrajectorySample(pos, vel, acc)

    @property
    def unresolved(self) -> tuple[str, ...]:
        """The coordinates whose signal waits for its start value (offset None)."""
        return tuple(c for c, s in zip(self.coordinates, self.signals, strict=True)
                     if s.offset is None)

    def with_start(self, start: Mapping[str, float], motion: Sequence[str]) -> Trajectory:
        """The trajectory over ``motion``: offsets None filled, missing coordinates held.

        Args:
            start: Coordinate name -> start value [m or rad].
            motion: The motion coordinates, in order; one not in the trajectory holds its
                start value (a ``constant``).

        Returns:
            The completed trajectory (coordinates in the order of ``motion``).
        """
        import dataclasses

        given = dict(zip(self.coordinates, self.signals, strict=True))
        out = []
        for n in motion:
            s = given.get(n)
            if s is None:
                s = SignalSpec(kind="constant", offset=float(start[n]))
            elif s.offset is None:
                s = dataclasses.replace(s, offset=float(start[n]))
            out.append(s)
        return Trajectory(coordinates=tuple(motion), signals=tuple(out))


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
