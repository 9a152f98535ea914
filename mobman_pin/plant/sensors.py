"""Sensor models: what the controller measures instead of the plant's exact state.

A scenario's optional ``[sensors]`` section (the model :class:`SensorsSpec`) gives five optional
channels, four of them with a transport delay in control periods. Every control update the
simulator passes the plant's truth (a :class:`~mobman_pin.control.interface.Measurement`) to
:meth:`SensorSuite.measure`, which returns what the controller receives; the truth stays in the
logs (``q``, ``v``, ``I``, ``lambda_h``) beside the measured signals (``q_meas``, ``v_meas``,
``I_meas``, ``lambda_meas``).

The models, sampled at the control instants t_k = k dt_control::

    [sensors.encoders]       q_m = Q(q + n_q),  Q(x) = s round(x / s), on every coordinate but
                             the base's x, y, theta (those come from [sensors.pose])
        counts_per_rev         counts per revolution of the shaft the encoder sits on (0: no
                               quantization); the step on a joint angle [rad] is
                               s = 2 pi / (counts_per_rev |G_r|) for a motor-driven joint with
                               location = "motor" (G_r its motor's gear ratio), else
                               s = 2 pi / counts_per_rev
        location               "motor" (default: on the motor shaft, as a real drive has it) or
                               "joint" (on the joint's output shaft)
        linear_resolution      s [m] on the prismatic joints' lengths (a linear scale on the
                               joint: ``location`` does not apply) (0: none)
        noise_std              std of n_q on joint angles [rad] (a joint-side angle, wherever
                               the encoder sits)
        linear_noise_std       std of n_q on lengths [m]
        delay                  transport delay [control periods] (the base pose too)
    [sensors.pose]           the base's pose x [m], y [m], theta [rad]
        source                 "odometry" (default) or "external"
        noise_std_xy           "external" only: std of the noise on x and y [m]
        noise_std_theta        "external" only: std of the noise on theta [rad]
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

**The base pose.** Without [sensors.encoders] and [sensors.pose] the controller reads the true
x, y, theta (and their velocities). With either, the pose has a source:

* ``source = "odometry"`` (the default): x, y, theta are integrated at the control rate from the
  *measured* wheel angles phi_L, phi_R (the encoder model above: quantized at the wheel motors'
  step, noisy), starting at k = 0 from the true initial pose. The wheel increments give the
  base's displacement in its own frame, (ds_x, ds_y, dtheta) = M (dphi_L, dphi_R), with M the
  (3, 2) map of the rolling-without-slipping constraints (plant.model.wheels, at theta = 0): the
  differential drive's kinematics, ds_forward = r (dphi_L + dphi_R) / 2, ds_lateral = 0,
  dtheta = r (dphi_R - dphi_L) / (2 b), with r the wheel radius and b the half-track (the paper
  robot drives along its y axis: M = [[0, 0], [r/2, r/2], [-r/(2b), r/(2b)]], r = b = 1 m;
  tests/test_realism.py checks M against r and b). The pose advances with the heading at the
  middle of the step: theta_mid = theta + dtheta/2,
  x += cos(theta_mid) ds_x - sin(theta_mid) ds_y, y += sin(theta_mid) ds_x + cos(theta_mid) ds_y,
  theta += dtheta. Its error comes only from the encoders (the plant's wheels do not slip): the
  heading is r/(2b) times a difference of two measured wheel angles, so its error stays of the
  encoder's size, while x and y accumulate the heading error along the path (a random walk for
  white encoder noise; measured in docs/realism.md).
* ``source = "external"``: an external pose sensor (motion capture, a localization system):
  x + n_x, y + n_y, theta + n_theta with its own stds and its own stream (spawn_key 4, three
  normals per control instant in the order x, y, theta).

The measured velocities of x, y, theta follow the source. With ``kind = "differentiated"`` they
are the differentiated measured pose (as for every coordinate). Otherwise, with odometry, they
are the wheels' measured velocities (the velocity channel's, or the truth without it) mapped by
M and rotated by the measured heading: (x', y') = R(theta_m) (M phi')_xy, theta' = (M phi')_theta;
the velocity channel's own noise draws for x, y, theta are then unused. With the external
source they are the velocity channel's (the truth, or v + n_v: the external system's own
velocity estimate).

The first-order low-pass is the exact discretization of y' = 2 pi f_c (u - y) with u held over a
control period: y_k = y_k-1 + beta (u_k - y_k-1), beta = 1 - exp(-2 pi f_c dt_control).
A delay of d periods gives the controller at t_k the sample taken at t_k-d (the first sample
before t = d dt_control). Noise is Gaussian and white at the control rate. Each channel draws
from its own stream, ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(i,)))`` with the
scenario's ``[simulation] seed`` and i = 0 (encoders), 1 (velocity), 2 (force), 3 (current),
4 (pose): a run is reproducible, and switching one channel on or off does not change the
others' noise. A channel that is absent, or present with every value 0, passes the truth
through unchanged, except the odometric pose: with exact encoders it differs from the true pose
by the integration's error (a zero-noise configuration with ``[sensors.pose] source =
"external"`` gives exactly the ideal run).

**The velocity the laws take.** When the measured q or v differ from the truth (encoders, a
velocity channel or a pose sensor), the controller does not take the measured velocity v_m as
it is (it leaves the constraint manifolds): it takes v_hat = H(q_m) L(q_m) zeta_dot_m, with
zeta_dot_m the measured velocity's motion components (the partition's independent coordinates,
ModelTerms.zeta_dot at (q_m, v_m)) and H, L the controller's own model at the measured q
(:meth:`SensorSuite.estimate`, :func:`projected_velocity`; docs/deviations.md). The logs'
``v_meas`` stay the sensor's output v_m. An exact measurement (q_m = q, v_m = v) is handed over
unchanged: the ideal path stays the ideal path.

Both engines implement every model (src/mobman/sensors.hpp mirrors :meth:`SensorSuite.measure`
operation for operation, src/mobman/engine.cpp the estimate; the noise is drawn in Python,
:func:`mobman_pin.sim.compiled._sensor_setup`).
"""

from __future__ import annotations

import math
import sys
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Field, WithJsonSchema, model_validator

from mobman_pin.schema_base import ConfigModel, Doc, NonNegativeNumber, fail, show

if TYPE_CHECKING:  # imported on use: a scenario file's parser needs no Pinocchio
    from mobman_pin.control import Measurement

__all__ = ["ENCODER_LOCATIONS", "MAX_COUNTS_PER_REV", "MAX_DELAY_PERIODS", "POSE_SOURCES",
           "CurrentSensorSpec", "EncoderSpec", "ForceSensorSpec", "PoseSensorSpec",
           "SensorLayout", "SensorSuite", "SensorsSpec", "VelocitySensorSpec",
           "encoder_noise_and_steps", "first_order_beta", "linear_coordinates", "odometry_step",
           "quantize", "sensor_layout"]

VELOCITY_KINDS = ("measured", "differentiated")
ENCODER_LOCATIONS = ("motor", "joint")
"""Where an encoder sits: on the motor shaft (its counts per motor revolution) or the joint."""
POSE_SOURCES = ("odometry", "external")
"""Where the base pose comes from: the wheel encoders' odometry, or an external pose sensor."""


MAX_DELAY_PERIODS = 100_000
"""Longest transport delay [control periods] (the delay line keeps every sample in memory:
100000 periods are 50 s at a 2 kHz loop)."""

MAX_COUNTS_PER_REV = 2**40
"""Most encoder counts per revolution [-] (a finer step is below the double precision of an
angle of a few thousand radians)."""


def _delay(d: Any) -> int:
    """A channel's delay [control periods]: an integer >= 0, within the limit."""
    if isinstance(d, bool) or not isinstance(d, int):
        fail(f"expected an integer, got {show(d)}")
    if d < 0:
        fail(f"expected an integer >= 0, got {d!r}")
    if d > MAX_DELAY_PERIODS:
        fail(f"a delay of {d:.4g} control periods is above the limit of {MAX_DELAY_PERIODS} "
             f"(the delay line holds every sample in memory)")
    return d


def _counts(x: Any) -> int:
    """Encoder counts per revolution: 0 (no quantization) or a whole number >= 1."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        fail(f"expected a number, got {show(x)}")
    if not math.isfinite(x):
        fail(f"expected a finite number, got {x!r}")
    if x < 0:
        fail(f"expected a number >= 0, got {x!r}")
    if x != math.floor(x):
        fail(f"encoder counts per revolution are a whole number, got {x!r}: give 0 (no "
             f"quantization) or an integer >= 1")
    if x > MAX_COUNTS_PER_REV:
        fail(f"{x:.4g} counts per revolution is above the limit of 2^40 = "
             f"{MAX_COUNTS_PER_REV:.4g}: a finer step is below the precision of the angles")
    return int(x)


def _resolution(x: float) -> float:
    if 0.0 < x < sys.float_info.min:
        fail(f"a resolution of {x:.3g} is subnormal (below {sys.float_info.min:.3g}): quantizing "
             f"by it gives inf or NaN; give 0 (no quantization) or a normal step")
    return x


Delay = Annotated[int, BeforeValidator(_delay), Field(
    description="transport delay [control periods], shorter than the run",
    json_schema_extra={"minimum": 0, "maximum": MAX_DELAY_PERIODS})]
Resolution = Annotated[NonNegativeNumber, AfterValidator(_resolution)]


class EncoderSpec(ConfigModel):
    """[sensors.encoders]: joint position measurement (see the module docstring)."""

    counts_per_rev: Annotated[int, BeforeValidator(_counts), WithJsonSchema(
        {"type": "number", "minimum": 0, "maximum": MAX_COUNTS_PER_REV}),
        Doc(type="whole number >= 0 [-]")] = Field(
        0, description="angles' quantization 2 pi / counts per revolution of the shaft it sits "
                       "on (0: none)")
    linear_resolution: Resolution = Field(
        0.0, description="prismatic joints' quantization step [m] (0: none)")
    noise_std: NonNegativeNumber = Field(0.0, description="noise std on joint angles [rad]")
    linear_noise_std: NonNegativeNumber = Field(0.0, description="noise std on lengths [m]")
    delay: Delay = 0
    location: Literal["motor", "joint"] = Field("motor", description=(
        "motor: counts per motor revolution (step 2 pi / (counts |G_r|) on a motor joint); "
        "joint: per joint revolution"))

    @model_validator(mode="before")
    @classmethod
    def _location(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("location") in ("motor", "joint") \
                and not data.get("counts_per_rev"):
            fail("where the encoder sits sets only its quantization step, and there is none "
                 "without counts_per_rev: give counts_per_rev, or drop the key", key="location")
        return data


class VelocitySensorSpec(ConfigModel):
    """[sensors.velocity]: joint velocity measurement."""

    kind: Literal["measured", "differentiated"] = Field("measured", description=(
        "measured: v + noise; differentiated: the measured encoders differentiated over a "
        "control period, then low-pass filtered"))
    noise_std: NonNegativeNumber = Field(0.0, description="noise std [rad/s, m/s] (measured)")
    cutoff_hz: NonNegativeNumber = Field(0.0, description=(
        "first-order filter cut-off [Hz] (differentiated; 0: none)"))
    delay: Delay = 0

    @model_validator(mode="before")
    @classmethod
    def _kind_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            kind = data.get("kind", "measured")
            other = {"measured": ("cutoff_hz", "differentiated"),
                     "differentiated": ("noise_std", "measured")}.get(kind)
            if other is not None and other[0] in data:
                fail(f"a key of kind = {other[1]!r} velocities; these are {kind!r}: drop the "
                     f"key, or give kind = {other[1]!r}", key=other[0])
        return data


class ForceSensorSpec(ConfigModel):
    """[sensors.force]: the contact force sensor, clip(lowpass(lambda_h) + bias + noise)."""

    noise_std: NonNegativeNumber = Field(0.0, description="noise std [N]")
    bias: NonNegativeNumber = Field(0.0, description="constant offset [N]")
    bandwidth_hz: NonNegativeNumber = Field(0.0, description="first-order low-pass cut-off [Hz] "
                                                             "(0: none)")
    saturation: NonNegativeNumber = Field(0.0, description="output range +-saturation [N] "
                                                           "(0: none)")
    delay: Delay = 0


class CurrentSensorSpec(ConfigModel):
    """[sensors.current]: the motor current sensors, quantize(I + noise)."""

    noise_std: NonNegativeNumber = Field(0.0, description="noise std [A]")
    resolution: Resolution = Field(0.0, description="quantization step [A] (0: none)")
    delay: Delay = 0


class PoseSensorSpec(ConfigModel):
    """[sensors.pose]: where the base's pose x, y, theta comes from (see the module docstring)."""

    source: Literal["odometry", "external"] = Field("odometry", description=(
        "odometry: integrated from the measured wheel angles; external: the true pose plus its "
        "own noise"))
    noise_std_xy: NonNegativeNumber = Field(0.0, description="external: noise std on x, y [m]")
    noise_std_theta: NonNegativeNumber = Field(0.0, description="external: noise std on theta "
                                                                "[rad]")

    @model_validator(mode="before")
    @classmethod
    def _odometry(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("source", "odometry") == "odometry":
            for key in ("noise_std_xy", "noise_std_theta"):
                if key in data:
                    fail("an odometric pose has no noise of its own (its error comes from the "
                         "wheel encoders: [sensors.encoders] counts_per_rev, noise_std); give "
                         'source = "external" for an external pose sensor with this noise, or '
                         "drop the key", key=key)
        return data


def draws_noise(table: Any) -> bool:
    """Whether a ``[sensors]`` table (a dict, as in the file) draws random noise.

    Args:
        table: The ``[sensors]`` table: channel -> its keys, or None.

    Returns:
        True when a channel has a ``noise*`` key (``noise_std``, ``linear_noise_std``,
        ``noise_std_xy``, ``noise_std_theta``) above 0: the run then draws from the
        ``[simulation] seed``'s streams.
    """
    if not isinstance(table, Mapping):
        return False
    return any(isinstance(ch, Mapping) and any(
        k.startswith(("noise", "linear_noise")) and isinstance(v, (int, float)) and v > 0
        for k, v in ch.items()) for ch in table.values())


class SensorsSpec(ConfigModel):
    """[sensors]: the five optional channels (None: the truth, undelayed)."""

    encoders: EncoderSpec | None = Field(None, description="q: quantize(q + noise)")
    velocity: VelocitySensorSpec | None = Field(None, description="the joint velocities")
    force: ForceSensorSpec | None = Field(None, description="the contact force")
    current: CurrentSensorSpec | None = Field(None, description="the motor currents")
    pose: PoseSensorSpec | None = Field(None, description="the base pose x, y, theta")

    def channels(self) -> list[str]:
        """The names of the channels present."""
        return [n for n in type(self).model_fields if getattr(self, n) is not None]

    def draws_noise(self) -> bool:
        """Whether a channel draws random noise (the only use of ``[simulation] seed``)."""
        return draws_noise(self.model_dump())

    def pose_source(self) -> str:
        """Where the base pose comes from: "truth", "odometry" or "external".

        "truth" when neither [sensors.encoders] nor [sensors.pose] is given, else the pose's
        ``source`` ("odometry" by default).
        """
        if self.pose is not None:
            return self.pose.source
        return "odometry" if self.encoders is not None else "truth"

    def check_run(self, simulation: Any) -> None:
        """Refuses a delay as long as the run (the controller would only see the first sample).

        Args:
            simulation: The scenario's [simulation] (``duration`` [s], ``dt_control`` [s]).

        Raises:
            PydanticCustomError: (by :func:`~mobman_pin.schema_base.fail`) on
                ``sensors.<channel>.delay``.
        """
        dtc, duration = float(simulation.dt_control), float(simulation.duration)
        periods = math.floor(duration / dtc + 1e-9)
        for name in _DELAYED:
            ch = getattr(self, name)
            d = getattr(ch, "delay", 0) if ch is not None else 0
            if d > 0 and d >= periods:
                fail(f"a delay of {d} control periods ({d * dtc:g} s at dt_control = {dtc:g} s) "
                     f"is as long as the run or longer (duration {duration:g} s = {periods} "
                     f"periods): the controller would only ever see the first sample; the limit "
                     f"is {max(periods - 1, 0)} periods", key=f"sensors.{name}.delay")


_DELAYED = ("encoders", "velocity", "force", "current")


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


@dataclass(frozen=True)
class SensorLayout:
    """What the sensor models need to know of the robot and its motors (:func:`sensor_layout`).

    Attributes:
        linear: mask (n,) of the length coordinates (:func:`linear_coordinates`).
        gear: (n,) |G_r| [-] of the motor that drives each coordinate (0: no motor).
        base: the indices in q of the base's x, y, theta, or None (no planar base).
        wheels: the indices in q of the left and right wheel, or None.
        odometry: (3, 2) M: the base's displacement in its own frame (ds_x [m], ds_y [m],
            dtheta [rad]) per wheel angle increment (dphi_L, dphi_R) [rad], or None.
    """

    linear: np.ndarray
    gear: np.ndarray
    base: tuple[int, int, int] | None = None
    wheels: tuple[int, int] | None = None
    odometry: np.ndarray | None = None


def sensor_layout(plant) -> SensorLayout:
    """The :class:`SensorLayout` of a plant (its robot, its motors' gear ratios, its wheels).

    The odometry map M is solved from the plant's rolling constraints A(q) v = 0
    (``plant.model.wheels``) at the neutral configuration (theta = 0, where the world frame is
    the base's): A_base (v_x, v_y, omega) + A_wheels (phi_L', phi_R') = 0, so
    M = -A_base^-1 A_wheels.

    Args:
        plant: the :class:`~mobman_pin.plant.Plant`.
    """
    from mobman_pin.model.state import KinematicState

    model = plant.model
    robot = model.robot
    n = int(model.n)
    linear = linear_coordinates(robot)
    gear = np.zeros(n)
    gear[np.asarray(plant.drives.actuated_v_indices)] = np.abs(
        np.broadcast_to(np.asarray(plant.motors.G_r, float), (plant.motors.n_motors,)))
    names = list(robot.joint_names)
    base = wheels = M = None
    if all(b in names for b in ("base_x", "base_y", "base_theta")) and all(
            w in names for w in robot.wheel_joints):
        base = (names.index("base_x"), names.index("base_y"), names.index("base_theta"))
        wheels = (names.index(robot.wheel_joints[0]), names.index(robot.wheel_joints[1]))
        st = KinematicState(robot.model, robot.model.createData(), np.zeros(robot.nq),
                            np.zeros(n), dynamics=False)
        A = np.asarray(model.wheels.matrix(st), float)
        M = -np.linalg.solve(A[:, list(base)], A[:, list(wheels)])
        M.setflags(write=False)
    return SensorLayout(linear=linear, gear=gear, base=base, wheels=wheels, odometry=M)


def unmeasured_length_keys(e: EncoderSpec, layout: SensorLayout) -> list[str]:
    """The ``[sensors.encoders]`` length keys set on a robot whose encoders measure no length.

    The encoders measure the prismatic joints; the base's x and y come from the pose sensor
    (odometry or external), so ``linear_resolution`` and ``linear_noise_std`` act only on the
    other length coordinates.

    Args:
        e: the [sensors.encoders] spec.
        layout: the plant's :class:`SensorLayout`.

    Returns:
        The keys (``linear_resolution``, ``linear_noise_std``) set above 0 that can take no
        effect; empty when the encoders measure a length.
    """
    lin = layout.linear.copy()
    if layout.base is not None:
        lin[list(layout.base[:2])] = False
    if lin.any():
        return []
    return [k for k in ("linear_resolution", "linear_noise_std") if getattr(e, k) > 0]


def encoder_noise_and_steps(e: EncoderSpec, layout: SensorLayout) -> tuple[np.ndarray, np.ndarray]:
    """The encoders' noise std and quantization step per coordinate, (n,) each [rad or m].

    Angles: s = 2 pi / (counts_per_rev |G_r|) on a motor-driven joint with
    ``location = "motor"``, else 2 pi / counts_per_rev (0 counts: 0, no quantization); lengths:
    ``linear_resolution``. Noise: ``noise_std`` on angles, ``linear_noise_std`` on lengths.

    Args:
        e: the [sensors.encoders] spec.
        layout: the plant's :class:`SensorLayout`.
    """
    lin = layout.linear
    std = np.where(lin, e.linear_noise_std, e.noise_std).astype(float)
    step = np.zeros(lin.size)
    if e.counts_per_rev > 0:
        cpr = float(e.counts_per_rev)
        for i in range(lin.size):
            g = float(layout.gear[i])
            step[i] = (2.0 * math.pi / (cpr * g) if e.location == "motor" and g > 0
                       else 2.0 * math.pi / cpr)
    step = np.where(lin, e.linear_resolution, step).astype(float)
    return std, step


def projected_velocity(model, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The velocity on the model's constraints that a measured (q, v) gives [m/s, rad/s].

    v_hat = H(q) L(q) zeta_dot (n,), zeta_dot the motion components of v (the partition's
    independent coordinates: ``ModelTerms.zeta_dot`` at (q [m, rad], v [m/s, rad/s])), H and L
    the wheel and contact partitions of ``model`` (a
    :class:`~mobman_pin.model.projections.ConstrainedModel` or one with its ``evaluate``) at q.
    A v on both manifolds at q is returned unchanged (to rounding).
    """
    t = model.evaluate(q, v)
    return t.H @ (t.L @ t.zeta_dot)


def odometry_step(pose: np.ndarray, dphi_l: float, dphi_r: float, M: np.ndarray) -> None:
    """Advance the odometric pose (x [m], y [m], theta [rad]) in place by one control period.

    (ds_x, ds_y, dtheta) = M (dphi_l, dphi_r) in the base's frame, applied at the heading of
    the middle of the period (the same operations, in the same order, as sensors.hpp).

    Args:
        pose: (3,) the pose, updated.
        dphi_l: the left wheel's angle increment [rad].
        dphi_r: the right wheel's angle increment [rad].
        M: the (3, 2) odometry map (:attr:`SensorLayout.odometry`).
    """
    dsx = M[0, 0] * dphi_l + M[0, 1] * dphi_r
    dsy = M[1, 0] * dphi_l + M[1, 1] * dphi_r
    dth = M[2, 0] * dphi_l + M[2, 1] * dphi_r
    th = pose[2] + 0.5 * dth
    c, s = math.cos(th), math.sin(th)
    pose[0] = pose[0] + (c * dsx - s * dsy)
    pose[1] = pose[1] + (s * dsx + c * dsy)
    pose[2] = pose[2] + dth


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
    """The sensors of one run (the state of their filters, delays, odometry and random streams).

    Build it with :meth:`for_plant`.

    Args:
        spec: the scenario's :class:`SensorsSpec`.
        layout: the plant's :class:`SensorLayout` (:func:`sensor_layout`).
        dt_control: the sampling period [s] (the motion/force loop's).
        seed: the random seed (the scenario's ``[simulation] seed``).
    """

    spec: SensorsSpec
    layout: SensorLayout
    dt_control: float
    seed: int = 0
    last: dict[str, np.ndarray] = field(default_factory=dict, init=False)

    @classmethod
    def for_plant(cls, plant, dt_control: float) -> SensorSuite:
        """The suite of ``plant.sensors`` for a run of ``plant`` sampled every dt_control [s]."""
        return cls(plant.sensors, sensor_layout(plant), dt_control, plant.seed)

    def __post_init__(self):
        sp, lay = self.spec, self.layout
        self.linear = lay.linear
        self.pose_source = sp.pose_source()
        if self.pose_source == "odometry" and lay.odometry is None:
            raise ValueError("sensors: an odometric pose needs a planar base with two wheels "
                             "(base_x, base_y, base_theta and the wheel joints)")
        if self.pose_source == "external" and lay.base is None:
            raise ValueError("sensors: [sensors.pose] needs a planar base (base_x, base_y, "
                             "base_theta)")
        self._enc_std: np.ndarray | None = None
        self._enc_step: np.ndarray | None = None
        if sp.encoders is not None:
            self._enc_std, self._enc_step = encoder_noise_and_steps(sp.encoders, lay)
        self.reset()

    def reset(self) -> None:
        """Start a run: fresh random streams, empty filters, delay lines and odometry."""
        sp = self.spec
        self._rng = [np.random.default_rng(np.random.SeedSequence(int(self.seed), spawn_key=(i,)))
                     for i in range(5)]
        self._delay = {name: _Delay(getattr(sp, name).delay if getattr(sp, name) else 0)
                       for name in _DELAYED}
        self._q_prev: np.ndarray | None = None
        self._v_filt: np.ndarray | None = None
        self._f_filt: np.ndarray | None = None
        self._odo: np.ndarray | None = None  # the odometric pose (x, y, theta)
        self._phi_prev: tuple[float, float] = (0.0, 0.0)
        self.last = {}

    def describe(self) -> str:
        """One line naming the channels present, e.g. "sensors (encoders, force)"."""
        return f"sensors ({', '.join(self.spec.channels())})"

    def _encoders(self, q: np.ndarray) -> np.ndarray:
        e = self.spec.encoders
        if e is None:
            return q
        std, step = self._enc_std, self._enc_step
        assert std is not None and step is not None
        x = q
        if np.any(std > 0):
            x = q + std * self._rng[0].standard_normal(q.size)
        return quantize(x, step) if np.any(step > 0) else x

    def _pose(self, q: np.ndarray, q_m: np.ndarray) -> np.ndarray:
        """q_m with the base's x, y, theta from the pose source (q: the truth)."""
        src = self.pose_source
        if src == "truth":
            return q_m
        lay = self.layout
        assert lay.base is not None
        ix, iy, ith = lay.base
        out = np.array(q_m, dtype=float, copy=True)
        if src == "external":
            p = self.spec.pose
            assert p is not None
            if p.noise_std_xy > 0 or p.noise_std_theta > 0:
                r = self._rng[4].standard_normal(3)
                out[ix] = q[ix] + p.noise_std_xy * r[0]
                out[iy] = q[iy] + p.noise_std_xy * r[1]
                out[ith] = q[ith] + p.noise_std_theta * r[2]
            else:
                out[ix], out[iy], out[ith] = q[ix], q[iy], q[ith]
            return out
        assert lay.wheels is not None and lay.odometry is not None
        il, ir = lay.wheels
        phi_l, phi_r = float(out[il]), float(out[ir])
        if self._odo is None:  # the first instant: the true initial pose
            self._odo = np.array([q[ix], q[iy], q[ith]], dtype=float)
        else:
            odometry_step(self._odo, phi_l - self._phi_prev[0], phi_r - self._phi_prev[1],
                          lay.odometry)
        self._phi_prev = (phi_l, phi_r)
        out[ix], out[iy], out[ith] = self._odo
        return out

    def _base_velocity(self, v_m: np.ndarray, q_m: np.ndarray) -> np.ndarray:
        """With odometry and no differentiation: the base's velocities from the wheels'."""
        if self.pose_source != "odometry" or (self.spec.velocity is not None and
                                              self.spec.velocity.kind == "differentiated"):
            return v_m
        lay = self.layout
        assert lay.base is not None and lay.wheels is not None and lay.odometry is not None
        ix, iy, ith = lay.base
        il, ir = lay.wheels
        M = lay.odometry
        wl, wr = float(v_m[il]), float(v_m[ir])
        bx = M[0, 0] * wl + M[0, 1] * wr
        by = M[1, 0] * wl + M[1, 1] * wr
        w = M[2, 0] * wl + M[2, 1] * wr
        c, s = math.cos(q_m[ith]), math.sin(q_m[ith])
        out = np.array(v_m, dtype=float, copy=True)
        out[ix] = c * bx - s * by
        out[iy] = s * bx + c * by
        out[ith] = w
        return out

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

    def moves_state(self) -> bool:
        """Whether a channel can make the measured q or v differ from the truth.

        True with encoders, a velocity channel or a pose other than the truth.
        """
        sp = self.spec
        return sp.encoders is not None or sp.velocity is not None or self.pose_source != "truth"

    def estimate(self, measured: Measurement, truth: Measurement, model) -> Measurement:
        """The measurement the laws take (see the module's "The velocity the laws take").

        ``measured`` with v replaced by :func:`projected_velocity` on ``model`` (the
        controller's) at the measured q, when the measured q or v [m, rad; m/s, rad/s] differ
        from the truth; else ``measured`` itself.
        """
        if not self.moves_state() or (np.array_equal(measured.q, truth.q)
                                      and np.array_equal(measured.v, truth.v)):
            return measured
        v_hat = projected_velocity(model, measured.q, measured.v)
        v_hat.flags.writeable = False
        return replace(measured, v=v_hat)

    def measure(self, truth: Measurement) -> Measurement:
        """What the controller receives at this control instant, from the plant's truth.

        Call it once per control update, in time order. The values it returns are also kept
        in :attr:`last` (``q_meas``, ``v_meas``, ``I_meas``, ``lambda_meas``) for the logs.
        """
        q_m = self._pose(truth.q, self._encoders(truth.q))
        v_m = self._base_velocity(self._velocity(truth.v, q_m), q_m)
        lam_m = self._force(truth.lambda_h)
        I_m = self._current(truth.I)
        d = self._delay
        out = replace(truth, q=d["encoders"](q_m), v=d["velocity"](v_m), I=d["current"](I_m),
                      lambda_h=d["force"](lam_m))
        self.last = {"q_meas": out.q, "v_meas": out.v, "I_meas": out.I, "lambda_meas": out.lambda_h}
        return out

    #: units of the logged measured signals
    UNITS = {"q_meas": "m|rad", "v_meas": "m/s|rad/s", "I_meas": "A", "lambda_meas": "N"}
