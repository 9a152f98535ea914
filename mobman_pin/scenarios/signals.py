"""Time signals of a scenario, each evaluated in closed form (vectorized over times).

The desired motion ζ_d(t), the desired force λ_d(t) and the disturbance d(t).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import ConfigDict, Field, PrivateAttr, ValidationInfo

from mobman_pin.exceptions import ScenarioError
from mobman_pin.schema_base import (
    ConfigModel,
    Doc,
    NonNegativeNumber,
    Number,
    String,
    fail,
    file_validator,
    is_number,
)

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


_SIGNAL_KEYS: dict[str, tuple[str, ...]] = {
    "constant": ("kind", "value"),
    "move": ("kind", "by", "duration", "start", "offset"),
    "sine": ("kind", "amplitude", "omega", "phase", "offset", "ramp"),
    "cosine_ramp": ("kind", "amplitude", "omega", "phase", "offset", "ramp"),
}
_SIGNAL_REQUIRED = {"move": ("by", "duration"), "sine": ("amplitude", "omega"),
                    "cosine_ramp": ("amplitude", "omega")}


def _own_keys(cls: Any, data: Mapping[str, Any], kind: str, what: str,
              keys: Sequence[str], required: Sequence[str]) -> None:
    """Refuses a key of another kind in a file's table ``data`` of kind ``kind``.

    A field of ``cls`` not in ``keys`` is another kind's ``what`` key; each of ``required``
    must be given.
    """
    for k in data:
        if k not in keys and k in cls.model_fields:
            fail(f"not a key of a {kind!r} {what}; its keys are {', '.join(keys)}", key=k)
    for k in required:
        if k not in data:
            fail(f"missing required key (kind = {kind!r})", key=k)


def _positive(data: Mapping[str, Any], key: str) -> None:
    """Refuses a number <= 0 at ``key`` of a file's table (other types: the field's error)."""
    v: Any = data.get(key)
    if is_number(v) and v <= 0:
        fail(f"expected a number > 0, got {v!r}", key=key)


class SignalSpec(ConfigModel):
    """[trajectory.<coordinate>]: one desired coordinate signal.

    ``sine``: offset + amplitude e(t) sin(ω t + φ), with the envelope e(t) = 1, or with
    ``ramp`` > 0 the quintic rise :func:`smoothstep5` (t / ramp) (so the signal starts at
    rest); ``cosine_ramp``: offset + amplitude (1 − cos(ω t + φ)); ``constant``: offset;
    ``move``: offset + by s((t − start) / duration), the quintic rest-to-rest (minimum-jerk)
    move by ``by`` over ``duration`` from ``start`` (at rest before and after).

    In a file, each kind takes its own keys (a key of another kind is refused); ``value`` is a
    constant's value (its ``offset``).
    """

    kind: Literal["move", "sine", "cosine_ramp", "constant"] = Field(description=(
        "move: offset + by s((t - start) / duration), s the quintic rest-to-rest profile; sine: "
        "offset + amplitude e(t) sin(omega t + phase); cosine_ramp: offset + amplitude "
        "(1 - cos(omega t + phase)); constant: value"))
    amplitude: Annotated[Number, Doc(default="required (sine, cosine_ramp)")] = Field(
        0.0, description="amplitude [m or rad]")
    omega: Annotated[Number, Doc(default="required (sine, cosine_ramp)")] = Field(
        0.0, description="angular frequency [rad/s]")
    phase: Number = Field(0.0, description="phase [rad]")
    offset: Annotated[Number | None, Doc(default="0 (sine, cosine_ramp); the start value (move)")
                      ] = Field(0.0, description=(
        "offset [m or rad]: 0 (sine, cosine_ramp), the start value (move; None: filled in from "
        "the start pose)"))
    by: Annotated[Number, Doc(default="required (move)")] = Field(
        0.0, description="the displacement of a move [m or rad]")
    duration: Annotated[NonNegativeNumber, Doc(type="number > 0", default="required (move)")] = \
        Field(0.0, description="the duration of a move [s]")
    start: NonNegativeNumber = Field(0.0, description="the start time of a move [s]")
    ramp: NonNegativeNumber | None = Field(None, description=(
        "sine: the amplitude rises over this time [s] (quintic), so the signal starts at rest; "
        "0 keeps the velocity step at t = 0 on purpose (no warning)"))
    value: Annotated[Number | None, Doc(default="the start value")] = Field(None, description=(
        "the value of a constant [m or rad] (default: the start value)"))

    @file_validator
    @classmethod
    def _kind_keys(cls, data: dict, info: ValidationInfo) -> Any:
        """In a file: each kind's own keys, its required ones, ``value`` as the offset."""
        kind = data.get("kind")
        if kind not in _SIGNAL_KEYS:
            return data  # a missing or unknown kind: the field's own error
        _own_keys(cls, data, kind, "signal", _SIGNAL_KEYS[kind], _SIGNAL_REQUIRED.get(kind, ()))
        ramp: Any = data.get("ramp")
        if kind == "cosine_ramp" and is_number(ramp) and ramp > 0:
            fail("a cosine_ramp starts at rest without a ramp (only a sine's amplitude rises "
                 "over it): drop the key (ramp = 0 keeps a phase-shifted start step on purpose)",
                 key="ramp")
        if kind == "move":
            _positive(data, "duration")
        out = dict(data)
        if kind == "constant":
            out["offset"] = data.get("value")
        elif kind == "move":
            out.setdefault("offset", None)
        return out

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


class Trajectory(ConfigModel):
    """[trajectory]: the desired motion coordinates ζ_d(t), one signal per motion coordinate.

    In a file, a table of coordinate name -> signal (:class:`SignalSpec`). Every signal is
    a0 + a_s sin(ω t + φ) + a_c cos(ω t + φ) (or a special one, evaluated by itself), so the
    evaluation is vectorized over coordinates (and times).

    Attributes:
        coordinates: Motion coordinate names, in the order of ``coordinates.motion``.
        signals: One signal per coordinate.
    """

    model_config = ConfigDict(extra="allow")
    __pydantic_extra__: dict[str, SignalSpec] = Field(init=False)
    _coef: FloatArray = PrivateAttr()

    @classmethod
    def of(cls, coordinates: Sequence[str], signals: Sequence[SignalSpec]) -> Trajectory:
        """The trajectory of these coordinates with these signals (in order).

        Args:
            coordinates: The coordinate names.
            signals: One signal per coordinate.

        Returns:
            The trajectory.
        """
        return cls(**dict(zip(coordinates, signals, strict=True)))

    @property
    def coordinates(self) -> tuple[str, ...]:
        """The coordinates, in order."""
        return tuple(self.__pydantic_extra__ or {})

    @property
    def signals(self) -> tuple[SignalSpec, ...]:
        """One signal per coordinate."""
        return tuple((self.__pydantic_extra__ or {}).values())

    def model_post_init(self, context: Any, /) -> None:
        """Precomputes the coefficient table of the plain signals."""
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
        self._coef = coef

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
        given = dict(zip(self.coordinates, self.signals, strict=True))
        out = []
        for n in motion:
            s = given.get(n)
            if s is None:
                s = SignalSpec(kind="constant", offset=float(start[n]))
            elif s.offset is None:
                s = s.model_copy(update={"offset": float(start[n])})
            out.append(s)
        return Trajectory.of(tuple(motion), tuple(out))


FORCE_KINDS = ("constant", "step", "ramp")


_FORCE_KEYS = {"constant": ("kind", "setpoint"), "step": ("kind", "setpoint", "initial", "time"),
               "ramp": ("kind", "setpoint", "initial", "start", "duration")}


class ForceProfile(ConfigModel):
    """[force]: the desired contact force λ_d(t) [N]."""

    kind: Literal["constant", "step", "ramp"] = Field(
        "constant", description="the desired force's shape")
    setpoint: Number = Field(description="the value, or the final value [N] (>= 0)")
    initial: Number = Field(0.0, description="step, ramp: the value before [N] (>= 0)")
    time: Annotated[NonNegativeNumber, Doc(default="required (step)")] = Field(
        0.0, description="step: the switching time [s]")
    start: NonNegativeNumber = Field(0.0, description="ramp: the start time [s]")
    duration: Annotated[NonNegativeNumber, Doc(type="number > 0", default="required (ramp)")] = \
        Field(0.0, description="ramp: the rise time [s]")

    @file_validator
    @classmethod
    def _kind_keys(cls, data: dict, info: ValidationInfo) -> Any:
        """In a file: each kind's keys and required keys; no pulling force."""
        sp = data.get("setpoint")
        if isinstance(sp, (int, float)) and not isinstance(sp, bool) and sp < 0:
            fail(f"the desired force {sp:g} N is negative: the surface cannot pull the end "
                 "effector; give a pressing force >= 0 N", key="setpoint")
        kind = data.get("kind", "constant")
        ini = data.get("initial")
        if kind != "constant" and isinstance(ini, (int, float)) and not isinstance(ini, bool) \
                and ini < 0:
            fail(f"the initial desired force {ini:g} N is negative: the surface cannot pull the "
                 "end effector; give a force >= 0 N", key="initial")
        if kind not in _FORCE_KEYS:
            return data
        req = {"step": ("time",), "ramp": ("duration",)}.get(kind, ())
        _own_keys(cls, data, kind, "force", _FORCE_KEYS[kind], req if "setpoint" in data else ())
        if kind == "ramp":
            _positive(data, "duration")
        return data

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


class DisturbanceTerm(ConfigModel):
    """[[disturbance.forces]]: amplitude · sin(ω t + φ) (or cos) as a generalized force on a joint."""

    joint: String = Field(description="the joint it acts on")
    amplitude: Number = Field(description="amplitude [N or N m]")
    omega: Number = Field(1.0, description="angular frequency [rad/s]")
    phase: Number = Field(0.0, description="phase [rad]")
    kind: Literal["sin", "cos"] = Field("sin", description="amplitude sin (or cos) (omega t + phase)")


class Disturbance(ConfigModel):
    """[disturbance]: generalized disturbance forces d(t) on named joints (terms add up)."""

    forces: tuple[DisturbanceTerm, ...] = Field((), description="generalized forces on joints")
    _coef: FloatArray = PrivateAttr()

    def model_post_init(self, context: Any, /) -> None:
        """Precomputes the (amplitude, omega, phase) table."""
        coef = np.array(
            [(d.amplitude, d.omega, d.phase + (math.pi / 2 if d.kind == "cos" else 0.0))
             for d in self.forces], dtype=float,
        ).reshape(-1, 3).T
        coef.setflags(write=False)
        self._coef = coef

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
