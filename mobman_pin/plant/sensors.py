"""Sensor models: what the controller measures instead of the plant's exact state.

A scenario's optional ``[sensors]`` section (parsed by :func:`parse_sensors` into a
:class:`SensorsSpec`) gives four optional channels, each with a transport delay in control
periods. Every control update the simulator passes the plant's truth (a
:class:`~mobman_pin.control.interface.Measurement`) to :meth:`SensorSuite.measure`, which returns what the
controller receives; the truth stays in the logs (``q``, ``v``, ``I``, ``lambda_h``) beside the
measured signals (``q_meas``, ``v_meas``, ``I_meas``, ``lambda_meas``).

The models, sampled at the control instants t_k = k dt_control::

    [sensors.encoders]       q_m = Q(q + n_q),  Q(x) = s round(x / s)
        counts_per_rev         s = 2 pi / counts_per_rev on angles [rad] (0: no quantization)
        linear_resolution      s [m] on lengths (base x, y, prismatic joints) (0: none)
        noise_std              std of n_q on angles [rad]
        linear_noise_std       std of n_q on lengths [m]
        delay                  transport delay [control periods]
    [sensors.velocity]       kind = "measured": v_m = v + n_v (a gyro-like measurement), or
        kind = "differentiated": v_m = F((q_m,k - q_m,k-1) / dt_control) of the *measured*
        encoders (0 at k = 0), F a first-order low-pass of cut-off ``cutoff_hz`` (0: none)
        noise_std              std of n_v [rad/s, m/s] ("measured")
        cutoff_hz              [Hz] ("differentiated")
        delay                  [control periods]
    [sensors.force]          lambda_m = clip(F(lambda_h) + bias + n_f, -saturation, saturation)
        noise_std [N], bias [N], bandwidth_hz [Hz] (first-order low-pass F, 0: none; its state
        starts at the first sample), saturation [N] (0: none), delay [control periods]
    [sensors.current]        I_m = Q(I + n_I), s = resolution [A] (0: none)
        noise_std [A], resolution [A], delay [control periods]

The first-order low-pass is the exact discretization of y' = 2 pi f_c (u - y) with u held over a
control period: y_k = y_k-1 + beta (u_k - y_k-1), beta = 1 - exp(-2 pi f_c dt_control).
A delay of d periods gives the controller at t_k the sample taken at t_k-d (the first sample
before t = d dt_control). Noise is Gaussian and white at the control rate. Each channel draws
from its own stream, ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(i,)))`` with the
scenario's ``[simulation] seed`` and i = 0 (encoders), 1 (velocity), 2 (force), 3 (current): a
run is reproducible, and switching one channel on or off does not change the others' noise.
A channel that is absent, or present with every value 0, passes the truth through unchanged
(a zero-noise configuration gives exactly the ideal run).

Only the Python engine implements the sensors: :func:`mobman_pin.sim.compiled.unsupported_reason`
names them, so "auto" runs such a scenario on the Python engine.
"""

from __future__ import annotations

import math
import sys
from collections import deque
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # imported on use: a scenario file's parser needs no Pinocchio
    from mobman_pin.control import Measurement

__all__ = ["MAX_COUNTS_PER_REV", "MAX_DELAY_PERIODS", "CurrentSensorSpec", "EncoderSpec",
           "ForceSensorSpec", "SensorSuite", "SensorsSpec", "VelocitySensorSpec",
           "first_order_beta", "linear_coordinates", "parse_sensors", "quantize"]

VELOCITY_KINDS = ("measured", "differentiated")


@dataclass(frozen=True)
class EncoderSpec:
    """[sensors.encoders]: joint position measurement (see the module docstring).

    Attributes:
        counts_per_rev: Encoder counts per revolution on angles [-], a whole number (0: no
            quantization).
        linear_resolution: Quantization step on lengths [m] (0: none).
        noise_std: Noise std on angles [rad].
        linear_noise_std: Noise std on lengths [m].
        delay: Transport delay [control periods].
    """

    counts_per_rev: int = 0
    linear_resolution: float = 0.0
    noise_std: float = 0.0
    linear_noise_std: float = 0.0
    delay: int = 0


@dataclass(frozen=True)
class VelocitySensorSpec:
    """[sensors.velocity]: joint velocity measurement.

    Attributes:
        kind: "measured" (truth plus noise) or "differentiated" (the measured encoders
            differentiated over a control period, then low-pass filtered).
        noise_std: Noise std [rad/s, m/s] ("measured").
        cutoff_hz: First-order filter cut-off [Hz] ("differentiated"; 0: no filter).
        delay: Transport delay [control periods].
    """

    kind: str = "measured"
    noise_std: float = 0.0
    cutoff_hz: float = 0.0
    delay: int = 0


@dataclass(frozen=True)
class ForceSensorSpec:
    """[sensors.force]: the contact force sensor.

    Attributes:
        noise_std: Noise std [N].
        bias: Constant offset [N].
        bandwidth_hz: First-order low-pass cut-off [Hz] (0: none).
        saturation: Output range +-saturation [N] (0: none).
        delay: Transport delay [control periods].
    """

    noise_std: float = 0.0
    bias: float = 0.0
    bandwidth_hz: float = 0.0
    saturation: float = 0.0
    delay: int = 0


@dataclass(frozen=True)
class CurrentSensorSpec:
    """[sensors.current]: the motor current sensors.

    Attributes:
        noise_std: Noise std [A].
        resolution: Quantization step [A] (0: none).
        delay: Transport delay [control periods].
    """

    noise_std: float = 0.0
    resolution: float = 0.0
    delay: int = 0


@dataclass(frozen=True)
class SensorsSpec:
    """[sensors]: the four optional channels (None: the truth, undelayed)."""

    encoders: EncoderSpec | None = None
    velocity: VelocitySensorSpec | None = None
    force: ForceSensorSpec | None = None
    current: CurrentSensorSpec | None = None

    def channels(self) -> list[str]:
        """The names of the channels present."""
        return [f.name for f in fields(self) if getattr(self, f.name) is not None]


_CHANNEL_SPECS: dict[str, type] = {"encoders": EncoderSpec, "velocity": VelocitySensorSpec,
                                   "force": ForceSensorSpec, "current": CurrentSensorSpec}


MAX_DELAY_PERIODS = 100_000
"""Longest transport delay [control periods] (the delay line keeps every sample in memory:
100000 periods are 50 s at a 2 kHz loop)."""

MAX_COUNTS_PER_REV = 2**40
"""Most encoder counts per revolution [-] (a finer step is below the double precision of an
angle of a few thousand radians)."""

_RESOLUTIONS = ("linear_resolution", "resolution")


def parse_sensors(t: Any, simulation: Any = None) -> SensorsSpec | None:
    """Parse the ``[sensors]`` table (a :class:`~mobman_pin.tables.Table`).

    Args:
        t: The table.
        simulation: The scenario's :class:`~mobman_pin.scenarios.specs.SimulationSpec`
            (``duration`` [s], ``dt_control`` [s]), to refuse a delay as long as the run; None:
            only :data:`MAX_DELAY_PERIODS` applies.

    Returns:
        The spec, or None when the section is absent or empty.

    Raises:
        ScenarioError: an unknown channel or key, a negative value, a delay that is not an
            integer, above :data:`MAX_DELAY_PERIODS` or as long as the run, encoder counts
            that are not a whole number (or above :data:`MAX_COUNTS_PER_REV`), a resolution
            that is subnormal (below 2.2e-308), or an unknown velocity kind (naming the key).
    """
    if not t.data:
        t.finish()
        return None
    out: dict[str, Any] = {}
    for name, cls in _CHANNEL_SPECS.items():
        if not t.has(name):
            continue
        c = t.table(name)
        vals: dict[str, Any] = {}
        for f in fields(cls):
            if f.name == "kind":
                vals["kind"] = c.string("kind", "measured", choices=VELOCITY_KINDS)
            elif f.name == "delay":
                vals["delay"] = _delay(c, simulation)
            elif f.name == "counts_per_rev":
                vals[f.name] = _counts(c)
            else:
                vals[f.name] = c.number(f.name, 0.0, nonnegative=True)
                if f.name in _RESOLUTIONS and 0.0 < vals[f.name] < sys.float_info.min:
                    c.error(f.name, f"a resolution of {vals[f.name]:.3g} is subnormal (below "
                                    f"{sys.float_info.min:.3g}): quantizing by it gives inf or "
                                    f"NaN; give 0 (no quantization) or a normal step")
        c.finish()
        out[name] = cls(**vals)
    t.finish()
    return SensorsSpec(**out)


def _delay(c: Any, simulation: Any) -> int:
    """A channel's delay [control periods]: an integer >= 0, within the limit and the run."""
    d = c.integer("delay", 0, minimum=0)
    if d > MAX_DELAY_PERIODS:
        c.error("delay", f"a delay of {d:.4g} control periods is above the limit of "
                         f"{MAX_DELAY_PERIODS} (the delay line holds every sample in memory)")
    if simulation is not None and d > 0:
        dtc, duration = float(simulation.dt_control), float(simulation.duration)
        periods = math.floor(duration / dtc + 1e-9)
        if d >= periods:
            c.error("delay", f"a delay of {d} control periods ({d * dtc:g} s at dt_control = "
                             f"{dtc:g} s) is as long as the run or longer (duration {duration:g}"
                             f" s = {periods} periods): the controller would only ever see the "
                             f"first sample; the limit is {max(periods - 1, 0)} periods")
    return d


def _counts(c: Any) -> int:
    """Encoder counts per revolution: 0 (no quantization) or a whole number >= 1."""
    x = c.number("counts_per_rev", 0, nonnegative=True)
    if x != math.floor(x):
        c.error("counts_per_rev", f"encoder counts per revolution are a whole number, got "
                                  f"{x!r}: give 0 (no quantization) or an integer >= 1")
    if x > MAX_COUNTS_PER_REV:
        c.error("counts_per_rev", f"{x:.4g} counts per revolution is above the limit of "
                                  f"2^40 = {MAX_COUNTS_PER_REV:.4g}: a finer step is below the "
                                  f"precision of the angles")
    return int(x)


def quantize(x: np.ndarray, step: np.ndarray | float) -> np.ndarray:
    """Round x to the nearest multiple of ``step`` (entries with step 0 are left as they are).

    Args:
        x: values [any unit].
        step: quantization step [same unit], scalar or like x.
    """
    s = np.broadcast_to(np.asarray(step, float), np.shape(x))
    out = np.array(x, dtype=float, copy=True)
    on = s > 0
    if on.any():
        with np.errstate(over="ignore", invalid="ignore"):
            r = out[on] / s[on]
            # a step below the spacing of x's doubles (x / s overflows) quantizes nothing
            out[on] = np.where(np.isfinite(r), s[on] * np.round(r), out[on])
    return out


def first_order_beta(cutoff_hz: float, dt: float) -> float:
    """The gain beta = 1 - exp(-2 pi f_c dt) of a sampled first-order low-pass.

    The filter is y_k = y_k-1 + beta (u_k - y_k-1); beta is 1 for f_c = 0 (no filter).

    Args:
        cutoff_hz: the cut-off f_c [Hz].
        dt: the sampling period [s].
    """
    if cutoff_hz <= 0:
        return 1.0
    return -math.expm1(-2.0 * math.pi * cutoff_hz * dt)


def linear_coordinates(robot) -> np.ndarray:
    """Mask (nv,) of the coordinates that are lengths [m].

    Those are the prismatic joints and the base's x and y; the rest are angles [rad].
    """
    mask = np.zeros(robot.nv, dtype=bool)
    model = robot.model
    for j in range(1, model.njoints):
        jm = model.joints[j]
        short = jm.shortname()
        if "Prismatic" in short or short.startswith("JointModelP"):
            mask[jm.idx_v:jm.idx_v + jm.nv] = True
    return mask


class _Delay:
    """A transport delay of d samples (the first sample repeats until the line fills)."""

    def __init__(self, d: int):
        self.d = int(d)
        self.buf: deque[np.ndarray] = deque()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.d == 0:
            return x
        # the line holds the samples seen so far (at most d + 1), not d copies up front
        self.buf.append(x)
        if len(self.buf) > self.d:
            return self.buf.popleft()
        return self.buf[0]


@dataclass
class SensorSuite:
    """The sensors of one run (the state of their filters, delays and random streams).

    Args:
        spec: the scenario's :class:`SensorsSpec`.
        linear: mask (n,) of the length coordinates (:func:`linear_coordinates`).
        dt_control: the sampling period [s] (the motion/force loop's).
        seed: the random seed (the scenario's ``[simulation] seed``).
    """

    spec: SensorsSpec
    linear: np.ndarray
    dt_control: float
    seed: int = 0
    last: dict[str, np.ndarray] = field(default_factory=dict, init=False)

    def __post_init__(self):
        self.reset()

    def reset(self) -> None:
        """Start a run: fresh random streams, empty filters and delay lines."""
        sp = self.spec
        self._rng = [np.random.default_rng(np.random.SeedSequence(int(self.seed), spawn_key=(i,)))
                     for i in range(4)]
        self._delay = {name: _Delay(getattr(sp, name).delay if getattr(sp, name) else 0)
                       for name in _CHANNEL_SPECS}
        self._q_prev: np.ndarray | None = None
        self._v_filt: np.ndarray | None = None
        self._f_filt: np.ndarray | None = None
        self.last = {}

    def describe(self) -> str:
        """One line naming the channels present, e.g. "sensors (encoders, force)"."""
        return f"sensors ({', '.join(self.spec.channels())})"

    def _encoders(self, q: np.ndarray) -> np.ndarray:
        e = self.spec.encoders
        if e is None:
            return q
        lin = self.linear
        std = np.where(lin, e.linear_noise_std, e.noise_std)
        x = q
        if np.any(std > 0):
            x = q + std * self._rng[0].standard_normal(q.size)
        step = np.where(lin, e.linear_resolution,
                        2.0 * math.pi / e.counts_per_rev if e.counts_per_rev > 0 else 0.0)
        return quantize(x, step) if np.any(step > 0) else x

    def _velocity(self, v: np.ndarray, q_m: np.ndarray) -> np.ndarray:
        s = self.spec.velocity
        if s is None:
            return v
        if s.kind == "measured":
            if s.noise_std > 0:
                return v + s.noise_std * self._rng[1].standard_normal(v.size)
            return v
        raw = np.zeros_like(v) if self._q_prev is None else (q_m - self._q_prev) / self.dt_control
        self._q_prev = q_m.copy()
        beta = first_order_beta(s.cutoff_hz, self.dt_control)
        if self._v_filt is None or beta == 1.0:
            self._v_filt = raw
        else:
            self._v_filt = self._v_filt + beta * (raw - self._v_filt)
        return self._v_filt

    def _force(self, lam: np.ndarray) -> np.ndarray:
        f = self.spec.force
        if f is None:
            return lam
        beta = first_order_beta(f.bandwidth_hz, self.dt_control)
        if self._f_filt is None or beta == 1.0:
            self._f_filt = lam.copy()
        else:
            self._f_filt = self._f_filt + beta * (lam - self._f_filt)
        y = self._f_filt
        if f.bias != 0.0:
            y = y + f.bias
        if f.noise_std > 0:
            y = y + f.noise_std * self._rng[2].standard_normal(lam.size)
        if f.saturation > 0:
            y = np.clip(y, -f.saturation, f.saturation)
        return y

    def _current(self, I: np.ndarray) -> np.ndarray:
        c = self.spec.current
        if c is None:
            return I
        x = I
        if c.noise_std > 0:
            x = I + c.noise_std * self._rng[3].standard_normal(I.size)
        return quantize(x, c.resolution) if c.resolution > 0 else x

    def measure(self, truth: Measurement) -> Measurement:
        """What the controller receives at this control instant, from the plant's truth.

        Call it once per control update, in time order. The values it returns are also kept
        in :attr:`last` (``q_meas``, ``v_meas``, ``I_meas``, ``lambda_meas``) for the logs.
        """
        q_m = self._encoders(truth.q)
        v_m = self._velocity(truth.v, q_m)
        lam_m = self._force(truth.lambda_h)
        I_m = self._current(truth.I)
        d = self._delay
        out = replace(truth, q=d["encoders"](q_m), v=d["velocity"](v_m), I=d["current"](I_m),
                      lambda_h=d["force"](lam_m))
        self.last = {"q_meas": out.q, "v_meas": out.v, "I_meas": out.I, "lambda_meas": out.lambda_h}
        return out

    #: units of the logged measured signals
    UNITS = {"q_meas": "m|rad", "v_meas": "m/s|rad/s", "I_meas": "A", "lambda_meas": "N"}
