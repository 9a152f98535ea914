"""Scenario files: TOML descriptions of one simulation run, parsed into frozen dataclasses.

A scenario names the robot, the contact surface, the coordinate partition, the desired motion
and force, the initial state, the controller and its gains, the true and nominal plant, the
disturbance and the simulation rates. Every key is checked: an unknown key or a value of the
wrong type raises :class:`~mobman_pin.exceptions.ScenarioError` naming the full dotted key and the
file. Joint and frame names are checked against the robot later (:meth:`Scenario.check_names`),
when the robot is loaded.

Schema (units in brackets; "?" marks an optional key, with its default)::

    name = "paper"                    # ? str, default: the file's stem
    description = "..."               # ? str, default ""

    [robot]
    spec = "paper"                    # str: a shipped or known name ("paper", "ur5", "panda",
                                      #   "tiago", ...) or a path ending in .urdf, relative to
                                      #   the scenario file
    wheel_radius = 0.1                # ? float [m], default: the URDF's
    locked_joints = {joint = 0.0}     # ? table joint name -> value [rad or m], default {}

    [contact]
    frame = "tip"                     # str: the frame that touches the surface
    normal = [0.0, 0.0, 1.0]          # 3 floats: plane normal n in the world frame (need not
                                      #   be unit: n and offset are divided by ||n||)
    offset = 0.7                      # float [m]: the plane is n . p = offset
    point = [0.0, 0.0, 0.0]           # ? 3 floats [m]: contact point in the frame

    [coordinates]
    independent = ["base_y", ...]     # joint names: the p independent coordinates of q
    motion = ["base_y", ...]          # joint names: the motion coordinates zeta (a subset of
                                      #   independent)
    dependent = ["arm_joint2"]        # ? joint names solved from the contact (independent
                                      #   minus motion), default [] = chosen automatically

    [trajectory.<motion joint>]       # one table per motion coordinate, in any order
    kind = "sine"                     # offset + amplitude sin(omega t + phase)
    # kind = "cosine_ramp"            # offset + amplitude (1 - cos(omega t + phase))
    # kind = "constant"               # value
    amplitude = 1.5                   # [m or rad]
    omega = 1.0                       # [rad/s]
    phase = 0.0                       # ? [rad], default 0
    offset = 0.0                      # ? [m or rad], default 0
    # value = 0.0                     # constant only [m or rad]

    [force]                           # desired contact force lambda_d [N]
    kind = "constant"                 # ? "constant" (default), "step" or "ramp"
    setpoint = 10.0                   # [N]: the value (constant) or the final value
    # initial = 0.0                   # step/ramp: value before [N]
    # time = 1.0                      # step: switching time [s]
    # start = 0.0                     # ramp: start time [s]
    # duration = 1.0                  # ramp: rise time [s]

    [initial]
    position = {base_y = 2.0, ...}    # ? joint name -> value [m or rad]; others 0, the
                                      #   dependent ones solved from the contact
    velocity = {}                     # ? joint name -> value [m/s or rad/s], default 0

    [controller]
    name = "robust"                   # str: the controller to use
    gains = {K_p = [1.0, 1.0, 1.0]}   # table str -> number or list of numbers; checked by
                                      #   the controller, not here
    options = {force_law = "..."}     # ? table str -> str, bool or number, default {}

    [plant.true]                      # ? the simulated robot
    mass_scale = 1.0                  # ? link masses x this [-]
    inertia_scale = 1.0               # ? link rotational inertias x this [-]
    link_mass_scale = {arm_joint1 = 1.2}   # ? joint name -> factor on the mass of the body
                                      #   that joint moves, after mass_scale [-], default {}
    link_inertia_scale = {}           # ? the same for rotational inertias [-], default {}
    [plant.true.motors]               # ? default: the paper's motors
    L_a = 0.005                       # ? [H], one number or one per motor
    R_a = 2.5                         # ? [Ohm]
    K_e = 0.02                        # ? [V s/rad]
    K_N = 0.1                         # ? [N m/A]
    G_r = 100.0                       # ? [-]
    v_max = 120.0                     # ? [V], default: no limit
    scale = 1.0                       # ? factor on L_a, R_a, K_e, K_N, or a table of
                                      #   per-field factors {L_a = 0.8, ..., G_r = 1.0}

    [plant.nominal]                   # ? the controller's model, same keys as plant.true;
                                      #   every motor value not given is the true one (before
                                      #   the true scale), then the nominal scale applies

    [disturbance]                     # ? default: none
    forces = [{joint = "base_x", amplitude = 0.1, omega = 1.0, phase = 0.0, kind = "sin"}]
                                      # generalized force amplitude [N or N m] sin/cos(omega t
                                      #   + phase) on a joint; omega [rad/s], phase [rad]

    [simulation]
    duration = 20.0                   # [s]
    dt_sim = 1e-4                     # ? integrator step [s], default 1e-4
    dt_control = 1e-3                 # ? motion/force loop period [s] (multiple of dt_sim)
    dt_current = 1e-4                 # ? current loop period [s] (multiple of dt_sim,
                                      #   at most dt_control)
    baumgarte_alpha = 20.0            # ? constraint stabilization [1/s], default 20
    residual_bound = 1e-3             # ? |h(q)| [m] or ||A q'|| past which the run has
                                      #   diverged, default 1e-3
    seed = 0                          # ? int, default 0
    log_every = 10                    # ? keep every n-th integrator step, default 10
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple, NoReturn, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobman_pin.actuators import PAPER_MOTOR, MotorParameters
from mobman_pin.exceptions import ScenarioError

__all__ = [
    "ContactSpec",
    "ControllerSpec",
    "CoordinatesSpec",
    "Disturbance",
    "DisturbanceTerm",
    "ForceProfile",
    "InitialState",
    "MotorSpec",
    "PlantSpec",
    "RobotSpec",
    "Scenario",
    "SignalSpec",
    "SimulationSpec",
    "Trajectory",
    "TrajectorySample",
    "load_scenario",
    "parse_scenario",
]

FloatArray = NDArray[np.float64]
Number = float
Numbers = float | tuple[float, ...]

_MOTOR_FIELDS = ("L_a", "R_a", "K_e", "K_N", "G_r")


# ====================================================================== reading helpers


class _Table:
    """A TOML table being read: typed getters, and a check that no key was left unread."""

    def __init__(self, data: Any, key: str, source: str | None):
        self.key = key
        self.source = source
        if not isinstance(data, dict):
            self.error(None, f"expected a table, got {_show(data)}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def path(self, name: str | None) -> str:
        if name is None:
            return self.key or "<top level>"
        return f"{self.key}.{name}" if self.key else name

    def error(self, name: str | None, message: str) -> NoReturn:
        raise ScenarioError(self.path(name), message, self.source)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = ..., required: bool = True) -> Any:
        self.used.add(name)
        if name in self.data:
            return self.data[name]
        if default is ... and required:
            self.error(name, "missing required key")
        return default

    def table(self, name: str, required: bool = False) -> _Table:
        value = self.raw(name, {} if not required else ..., required)
        return _Table(value, self.path(name), self.source)

    def number(self, name: str, default: Any = ..., *, positive: bool = False,
               nonnegative: bool = False) -> float:
        value = self.raw(name, default)
        if value is None:
            return value  # type: ignore[no-any-return]
        if not _is_number(value):
            self.error(name, f"expected a number, got {_show(value)}")
        x = float(value)
        if not math.isfinite(x):
            self.error(name, f"expected a finite number, got {value!r}")
        if positive and x <= 0.0:
            self.error(name, f"expected a number > 0, got {value!r}")
        if nonnegative and x < 0.0:
            self.error(name, f"expected a number >= 0, got {value!r}")
        return x

    def integer(self, name: str, default: Any = ..., *, minimum: int | None = None) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.error(name, f"expected an integer, got {_show(value)}")
        if minimum is not None and value < minimum:
            self.error(name, f"expected an integer >= {minimum}, got {value!r}")
        return int(value)

    def string(self, name: str, default: Any = ..., *, choices: Sequence[str] | None = None) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            self.error(name, f"expected a string, got {_show(value)}")
        if choices is not None and value not in choices:
            self.error(name, f"expected one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def vector(self, name: str, n: int, default: Any = ...) -> tuple[float, ...]:
        value = self.raw(name, default)
        if (not isinstance(value, list) or len(value) != n
                or not all(_is_number(x) and math.isfinite(x) for x in value)):
            self.error(name, f"expected a list of {n} numbers, got {_show(value)}")
        return tuple(float(x) for x in value)

    def numbers(self, name: str, default: Any = ..., *, positive: bool = False) -> Numbers | None:
        """One number or a non-empty list of numbers."""
        value = self.raw(name, default)
        if value is None:
            return None
        if isinstance(value, tuple):  # an inherited default
            value = list(value)
        ok = _is_number(value) or (
            isinstance(value, list) and len(value) > 0 and all(_is_number(x) for x in value)
        )
        if not ok:
            self.error(name, f"expected a number or a list of numbers, got {_show(value)}")
        vals = [value] if _is_number(value) else value
        if not all(math.isfinite(x) and (x > 0 or not positive) for x in vals):
            cond = "finite and > 0" if positive else "finite"
            self.error(name, f"every value must be {cond}, got {value!r}")
        return float(value) if _is_number(value) else tuple(float(x) for x in value)

    def names(self, name: str, default: Any = ..., *, nonempty: bool = False) -> tuple[str, ...]:
        value = self.raw(name, default)
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            self.error(name, f"expected a list of joint names (strings), got {_show(value)}")
        if nonempty and not value:
            self.error(name, "expected at least one name")
        dup = sorted({x for x in value if value.count(x) > 1})
        if dup:
            self.error(name, f"names listed twice: {', '.join(dup)}")
        return tuple(value)

    def number_map(self, name: str) -> dict[str, float]:
        """A table of name -> number (for joint values)."""
        sub = self.table(name)
        out = {k: sub.number(k) for k in list(sub.data)}
        return out

    def finish(self) -> None:
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            known = sorted(self.used)
            hint = f"; known keys: {', '.join(known)}" if known else ""
            self.error(unknown[0], f"unknown key{hint}")


def _frozen(d: dict[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(d))


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# ====================================================================== sections


@dataclass(frozen=True)
class RobotSpec:
    """[robot]: which robot to load.

    Attributes:
        spec: The robot name as written, or the URDF path as written.
        urdf_path: The URDF path resolved against the scenario's folder, or None for a name.
        wheel_radius: Wheel radius [m] overriding the URDF's, or None.
        locked_joints: Joints locked at a value [rad or m].
    """

    spec: str
    urdf_path: Path | None = None
    wheel_radius: float | None = None
    locked_joints: Mapping[str, float] = field(default_factory=dict)

    @property
    def load_spec(self) -> str:
        """What to pass to ``load_robot``: the resolved URDF path, or the name."""
        return str(self.urdf_path) if self.urdf_path is not None else self.spec


@dataclass(frozen=True)
class ContactSpec:
    """[contact]: a point of a frame on the plane n · p = offset.

    Attributes:
        frame: Name of the frame that touches the surface.
        normal: Unit plane normal in the world frame, shape (3,).
        offset: Plane offset [m] along the unit normal.
        point: Contact point in the frame [m], shape (3,).
    """

    frame: str
    normal: tuple[float, float, float]
    offset: float
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class CoordinatesSpec:
    """[coordinates]: the coordinate partition.

    Attributes:
        independent: The p independent coordinates (joint names) of the wheel partition.
        motion: The motion coordinates ζ, a subset of ``independent``.
        dependent: Coordinates solved from the contact (``independent`` minus ``motion``), or
            empty to let the model choose.
    """

    independent: tuple[str, ...]
    motion: tuple[str, ...]
    dependent: tuple[str, ...] = ()


_SIGNAL_KINDS = ("sine", "cosine_ramp", "constant")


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
        arg = np.asarray(t, dtype=float)[..., None] * w + ph
        s = np.sin(arg)
        c = np.cos(arg)
        osc = a_s * s + a_c * c
        return TrajectorySample(a0 + osc, w * (a_s * c - a_c * s), -(w * w) * osc)


_FORCE_KINDS = ("constant", "step", "ramp")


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


@dataclass(frozen=True)
class InitialState:
    """[initial]: initial joint values; unnamed joints start at 0 (the dependent ones are
    solved from the contact by the model).

    Attributes:
        position: Joint name → value [m or rad].
        velocity: Joint name → value [m/s or rad/s].
    """

    position: Mapping[str, float] = field(default_factory=dict)
    velocity: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ControllerSpec:
    """[controller]: which controller, with free-form gains that the controller validates.

    Attributes:
        name: Controller name.
        gains: Gain name → number or tuple of numbers.
        options: Option name → str, bool or number.
    """

    name: str
    gains: Mapping[str, Numbers] = field(default_factory=dict)
    options: Mapping[str, str | bool | float | int] = field(default_factory=dict)


@dataclass(frozen=True)
class MotorSpec:
    """Motor values of a plant (one number for all motors or one per motor), plus scales.

    The motor count depends on the robot, so the vectors are built by :meth:`parameters`.

    Attributes:
        L_a: Inductance(s) [H].
        R_a: Resistance(s) [Ω].
        K_e: Back-EMF constant(s) [V·s/rad].
        K_N: Torque constant(s) [N·m/A].
        G_r: Gear ratio(s) [-].
        v_max: Supply limit(s) [V], or None.
        scale: Field → factor [-] applied after the values (L_a, R_a, K_e, K_N, G_r).
    """

    L_a: Numbers = PAPER_MOTOR["L_a"]
    R_a: Numbers = PAPER_MOTOR["R_a"]
    K_e: Numbers = PAPER_MOTOR["K_e"]
    K_N: Numbers = PAPER_MOTOR["K_N"]
    G_r: Numbers = PAPER_MOTOR["G_r"]
    v_max: Numbers | None = None
    scale: Mapping[str, Numbers] = field(default_factory=dict)

    def parameters(self, m: int) -> MotorParameters:
        """The m motors' parameters, scales applied.

        Args:
            m: Number of motors of the robot.

        Returns:
            The motor parameters.

        Raises:
            MotorParameterError: If a list does not have m entries.
        """
        base = MotorParameters.from_values(
            m, L_a=self.L_a, R_a=self.R_a, K_e=self.K_e, K_N=self.K_N, G_r=self.G_r,
            v_max=self.v_max,
        )
        if not self.scale:
            return base
        return base.scaled(**dict(self.scale))


@dataclass(frozen=True)
class PlantSpec:
    """One plant ([plant.true] or [plant.nominal]).

    Attributes:
        mass_scale: Factor on every link mass [-].
        inertia_scale: Factor on every link rotational inertia [-].
        motors: The motors.
        link_mass_scale: Joint name -> factor on the mass of the body it moves, applied after
            ``mass_scale`` [-].
        link_inertia_scale: Joint name -> factor on that body's rotational inertia [-].
    """

    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    motors: MotorSpec = field(default_factory=MotorSpec)
    link_mass_scale: Mapping[str, float] = field(default_factory=dict)
    link_inertia_scale: Mapping[str, float] = field(default_factory=dict)


_DISTURBANCE_KINDS = ("sin", "cos")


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


@dataclass(frozen=True)
class SimulationSpec:
    """[simulation]: run length, rates and numerical settings.

    Attributes:
        duration: Simulated time [s].
        dt_sim: Integrator step [s].
        dt_control: Period of the motion/force loop [s], a multiple of dt_sim.
        dt_current: Period of the current (voltage) loop [s], a multiple of dt_sim, ≤
            dt_control.
        baumgarte_alpha: Baumgarte constraint stabilization rate [1/s].
        residual_bound: Constraint residual (|h(q)| [m], ‖A q̇‖ [m/s]) past which the run is
            declared diverged.
        seed: Seed of the random generator.
        log_every: Keep every n-th integrator step in the logs.
    """

    duration: float
    dt_sim: float = 1e-4
    dt_control: float = 1e-3
    dt_current: float = 1e-4
    baumgarte_alpha: float = 20.0
    residual_bound: float = 1e-3
    seed: int = 0
    log_every: int = 10

    @property
    def control_every(self) -> int:
        """Integrator steps per motion/force control period."""
        return round(self.dt_control / self.dt_sim)

    @property
    def current_every(self) -> int:
        """Integrator steps per current-loop period."""
        return round(self.dt_current / self.dt_sim)

    @property
    def n_steps(self) -> int:
        """Number of integrator steps."""
        return math.ceil(self.duration / self.dt_sim - 1e-9)


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario file. See the module docstring for the schema.

    Attributes:
        name: Scenario name.
        description: Free text.
        robot: [robot].
        contact: [contact].
        coordinates: [coordinates].
        trajectory: [trajectory].
        force: [force].
        initial: [initial].
        controller: [controller].
        plant_true: [plant.true].
        plant_nominal: [plant.nominal].
        disturbance: [disturbance].
        simulation: [simulation].
        path: The file read, or None.
        source_text: The TOML text as read.
    """

    name: str
    description: str
    robot: RobotSpec
    contact: ContactSpec
    coordinates: CoordinatesSpec
    trajectory: Trajectory
    force: ForceProfile
    initial: InitialState
    controller: ControllerSpec
    plant_true: PlantSpec
    plant_nominal: PlantSpec
    disturbance: Disturbance
    simulation: SimulationSpec
    path: Path | None = None
    source_text: str = field(default="", repr=False)

    def to_dict(self) -> dict[str, Any]:
        """The parsed scenario (defaults filled in) as plain JSON-ready data.

        The layout follows the TOML file: ``plant`` holds ``true`` and ``nominal``, and
        ``trajectory`` maps each motion coordinate to its signal.
        """
        out: dict[str, Any] = _plain(self)
        out.pop("source_text", None)
        out["plant"] = {"true": out.pop("plant_true"), "nominal": out.pop("plant_nominal")}
        out["trajectory"] = dict(zip(self.trajectory.coordinates, out["trajectory"]["signals"],
                                     strict=True))
        return out

    def joint_names_used(self) -> dict[str, tuple[str, ...]]:
        """Every joint name the scenario uses, by dotted key."""
        used: dict[str, tuple[str, ...]] = {
            "coordinates.independent": self.coordinates.independent,
            "coordinates.motion": self.coordinates.motion,
            "coordinates.dependent": self.coordinates.dependent,
            "robot.locked_joints": tuple(self.robot.locked_joints),
            "initial.position": tuple(self.initial.position),
            "initial.velocity": tuple(self.initial.velocity),
            "disturbance.forces": self.disturbance.joints,
            "plant.true.link_mass_scale": tuple(self.plant_true.link_mass_scale),
            "plant.true.link_inertia_scale": tuple(self.plant_true.link_inertia_scale),
            "plant.nominal.link_mass_scale": tuple(self.plant_nominal.link_mass_scale),
            "plant.nominal.link_inertia_scale": tuple(self.plant_nominal.link_inertia_scale),
        }
        return used

    def check_names(self, joint_names: Iterable[str], frame_names: Iterable[str] | None = None
                    ) -> None:
        """Checks the scenario's joint (and frame) names against a loaded robot.

        Args:
            joint_names: The robot's joint names (the order of q).
            frame_names: The robot's frame names, or None to skip the contact frame check.

        Raises:
            ScenarioError: Naming the key of the first unknown name and the valid names.
        """
        valid = list(joint_names)
        vs = set(valid)
        src = str(self.path) if self.path else None
        for key, names in self.joint_names_used().items():
            for n in names:
                if n not in vs:
                    raise ScenarioError(
                        key, f"unknown joint {n!r}; the robot's joints are {', '.join(valid)}", src
                    )
        if frame_names is not None:
            frames = list(frame_names)
            if self.contact.frame not in frames:
                near = [f for f in frames if self.contact.frame.lower() in f.lower()][:10]
                hint = f" (similar: {', '.join(near)})" if near else ""
                raise ScenarioError("contact.frame",
                                    f"unknown frame {self.contact.frame!r}{hint}", src)


def _plain(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj) if f.init}
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (tuple, list)):
        return [_plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


# ====================================================================== parsing


def load_scenario(path: str | Path) -> Scenario:
    """Reads and checks a scenario file.

    Args:
        path: The TOML file.

    Returns:
        The scenario.

    Raises:
        ScenarioError: If the file is missing, is not TOML, or has an unknown key, a value of
            the wrong type or inconsistent values.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError("<file>", f"cannot read the scenario: {e.strerror}", str(path)) from e
    return parse_scenario(text, path=path)


def parse_scenario(text: str, *, path: str | Path | None = None) -> Scenario:
    """Parses scenario TOML text.

    Args:
        text: The TOML text.
        path: The file it came from (names the file in errors, resolves relative URDF paths;
            without it they resolve against the working directory).

    Returns:
        The scenario.

    Raises:
        ScenarioError: As :func:`load_scenario`.
    """
    p = Path(path) if path is not None else None
    src = str(p) if p is not None else None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError("<file>", f"not valid TOML: {e}", src) from e
    top = _Table(data, "", src)
    base_dir = p.parent if p is not None else Path.cwd()

    name = top.string("name", p.stem if p is not None else "scenario")
    description = top.string("description", "")
    robot = _robot(top.table("robot", required=True), base_dir)
    contact = _contact(top.table("contact", required=True))
    coords = _coordinates(top.table("coordinates", required=True))
    trajectory = _trajectory(top.table("trajectory", required=True), coords)
    force = _force(top.table("force", required=True))
    initial = _initial(top.table("initial"))
    controller = _controller(top.table("controller", required=True))
    plant = top.table("plant")
    true_tbl = plant.table("true")
    plant_true = _plant(true_tbl, None)
    plant_nominal = _plant(plant.table("nominal"), plant_true.motors)
    plant.finish()
    disturbance = _disturbance(top.table("disturbance"))
    simulation = _simulation(top.table("simulation", required=True))
    top.finish()
    return Scenario(
        name=name, description=description, robot=robot, contact=contact, coordinates=coords,
        trajectory=trajectory, force=force, initial=initial, controller=controller,
        plant_true=plant_true, plant_nominal=plant_nominal, disturbance=disturbance,
        simulation=simulation, path=p, source_text=text,
    )


def _robot(t: _Table, base_dir: Path) -> RobotSpec:
    spec = t.string("spec")
    urdf = None
    if spec.lower().endswith(".urdf"):
        urdf = (base_dir / spec).resolve()
        if not urdf.is_file():
            t.error("spec", f"URDF file not found: {urdf}")
    wheel_radius = t.number("wheel_radius", None, positive=True)
    locked = t.number_map("locked_joints")
    t.finish()
    return RobotSpec(spec=spec, urdf_path=urdf, wheel_radius=wheel_radius,
                     locked_joints=_frozen(locked))


def _contact(t: _Table) -> ContactSpec:
    frame = t.string("frame")
    normal = np.array(t.vector("normal", 3))
    offset = t.number("offset")
    point = t.vector("point", 3, [0.0, 0.0, 0.0])
    norm = float(np.linalg.norm(normal))
    if norm < 1e-12:
        t.error("normal", "the plane normal must not be zero")
    t.finish()
    n = normal / norm
    return ContactSpec(frame=frame, normal=(float(n[0]), float(n[1]), float(n[2])),
                       offset=offset / norm, point=point)  # type: ignore[arg-type]


def _coordinates(t: _Table) -> CoordinatesSpec:
    independent = t.names("independent", nonempty=True)
    motion = t.names("motion", nonempty=True)
    dependent = t.names("dependent", [])
    outside = [n for n in motion if n not in independent]
    if outside:
        t.error("motion", f"{', '.join(outside)} not in coordinates.independent")
    outside = [n for n in dependent if n not in independent]
    if outside:
        t.error("dependent", f"{', '.join(outside)} not in coordinates.independent")
    both = [n for n in dependent if n in motion]
    if both:
        t.error("dependent", f"{', '.join(both)} also listed in coordinates.motion")
    if dependent and len(motion) + len(dependent) != len(independent):
        rest = [n for n in independent if n not in motion and n not in dependent]
        t.error("dependent", f"motion and dependent must together list every independent "
                             f"coordinate; missing {', '.join(rest)}")
    t.finish()
    return CoordinatesSpec(independent=independent, motion=motion, dependent=dependent)


def _trajectory(t: _Table, coords: CoordinatesSpec) -> Trajectory:
    extra = [k for k in t.data if k not in coords.motion]
    if extra:
        t.error(extra[0], "not a motion coordinate (coordinates.motion: "
                          f"{', '.join(coords.motion)})")
    missing = [k for k in coords.motion if k not in t.data]
    if missing:
        t.error(missing[0], "missing: every motion coordinate needs a desired signal")
    signals = []
    for joint in coords.motion:
        s = t.table(joint, required=True)
        kind = s.string("kind", choices=_SIGNAL_KINDS)
        if kind == "constant":
            sig = SignalSpec(kind=kind, offset=s.number("value"))
        else:
            sig = SignalSpec(
                kind=kind, amplitude=s.number("amplitude"), omega=s.number("omega"),
                phase=s.number("phase", 0.0), offset=s.number("offset", 0.0),
            )
        s.finish()
        signals.append(sig)
    t.finish()
    return Trajectory(coordinates=coords.motion, signals=tuple(signals))


def _force(t: _Table) -> ForceProfile:
    kind = t.string("kind", "constant", choices=_FORCE_KINDS)
    setpoint = t.number("setpoint")
    if kind == "constant":
        prof = ForceProfile(kind=kind, setpoint=setpoint)
    elif kind == "step":
        prof = ForceProfile(kind=kind, setpoint=setpoint, initial=t.number("initial", 0.0),
                            time=t.number("time", nonnegative=True))
    else:
        prof = ForceProfile(kind=kind, setpoint=setpoint, initial=t.number("initial", 0.0),
                            start=t.number("start", 0.0, nonnegative=True),
                            duration=t.number("duration", positive=True))
    t.finish()
    return prof


def _initial(t: _Table) -> InitialState:
    st = InitialState(position=_frozen(t.number_map("position")),
                      velocity=_frozen(t.number_map("velocity")))
    t.finish()
    return st


def _controller(t: _Table) -> ControllerSpec:
    name = t.string("name")
    g = t.table("gains")
    gains: dict[str, Numbers] = {}
    for k in list(g.data):
        gains[k] = cast(Numbers, g.numbers(k))
    g.finish()
    o = t.table("options")
    options: dict[str, str | bool | float | int] = {}
    for k, v in o.data.items():
        o.used.add(k)
        if not isinstance(v, (str, bool, int, float)):
            o.error(k, f"expected a string, boolean or number, got {_show(v)}")
        options[k] = v
    t.finish()
    return ControllerSpec(name=name, gains=_frozen(gains), options=_frozen(options))


def _plant(t: _Table, inherit: MotorSpec | None) -> PlantSpec:
    mass = t.number("mass_scale", 1.0, positive=True)
    inertia = t.number("inertia_scale", 1.0, positive=True)
    links: dict[str, Mapping[str, float]] = {}
    for key in ("link_mass_scale", "link_inertia_scale"):
        sub = t.table(key)
        links[key] = _frozen({j: sub.number(j, positive=True) for j in list(sub.data)})
    m = t.table("motors")
    base = inherit if inherit is not None else MotorSpec()
    values: dict[str, Any] = {}
    for k in _MOTOR_FIELDS:
        values[k] = m.numbers(k, getattr(base, k), positive=True)
    values["v_max"] = m.numbers("v_max", base.v_max, positive=True)
    scale: dict[str, Numbers] = {}
    if m.has("scale") and isinstance(m.data["scale"], dict):
        s = m.table("scale")
        for k in _MOTOR_FIELDS:
            if s.has(k):
                scale[k] = cast(Numbers, s.numbers(k, positive=True))
        s.finish()
    else:
        f = m.numbers("scale", None, positive=True)
        if f is not None:
            scale = {k: f for k in ("L_a", "R_a", "K_e", "K_N")}
    m.finish()
    t.finish()
    motors = MotorSpec(scale=_frozen(scale), **values)
    return PlantSpec(mass_scale=mass, inertia_scale=inertia, motors=motors, **links)


def _disturbance(t: _Table) -> Disturbance:
    raw = t.raw("forces", [])
    if not isinstance(raw, list):
        t.error("forces", f"expected a list of tables, got {_show(raw)}")
    terms = []
    for i, item in enumerate(raw):
        d = _Table(item, f"{t.path('forces')}[{i}]", t.source)
        terms.append(DisturbanceTerm(
            joint=d.string("joint"), amplitude=d.number("amplitude"),
            omega=d.number("omega", 1.0), phase=d.number("phase", 0.0),
            kind=d.string("kind", "sin", choices=_DISTURBANCE_KINDS),
        ))
        d.finish()
    t.finish()
    return Disturbance(forces=tuple(terms))


def _simulation(t: _Table) -> SimulationSpec:
    spec = SimulationSpec(
        duration=t.number("duration", positive=True),
        dt_sim=t.number("dt_sim", 1e-4, positive=True),
        dt_control=t.number("dt_control", 1e-3, positive=True),
        dt_current=t.number("dt_current", 1e-4, positive=True),
        baumgarte_alpha=t.number("baumgarte_alpha", 20.0, nonnegative=True),
        residual_bound=t.number("residual_bound", 1e-3, positive=True),
        seed=t.integer("seed", 0, minimum=0),
        log_every=t.integer("log_every", 10, minimum=1),
    )
    for key in ("dt_control", "dt_current"):
        ratio = getattr(spec, key) / spec.dt_sim
        if abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio) or round(ratio) < 1:
            t.error(key, f"must be a whole multiple of dt_sim = {spec.dt_sim:g} s, "
                         f"got {getattr(spec, key):g} s")
    if spec.dt_current > spec.dt_control * (1 + 1e-9):
        t.error("dt_current", f"the current loop must run at least as often as the control "
                              f"loop (dt_control = {spec.dt_control:g} s)")
    t.finish()
    return spec

