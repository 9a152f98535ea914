"""The parsed sections of a scenario file, as frozen dataclasses, and :class:`Scenario`.

Each dataclass is one TOML section (see :mod:`mobman_pin.scenarios` for the schema); the time
signals (trajectory, force, disturbance) are in :mod:`mobman_pin.scenarios.signals`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mobman_pin.defaults import (
    BAUMGARTE,
    DEFAULT_ENGINE,
    DEFAULT_INTEGRATOR,
    DT_CONTROL,
    DT_SIM,
    LOG_EVERY,
    RESIDUAL_BOUND,
)
from mobman_pin.exceptions import ScenarioError
from mobman_pin.plant.motors import PAPER_MOTOR, MotorParameters
from mobman_pin.results.bounds import DEFAULT_BOUNDS, Bound
from mobman_pin.scenarios.signals import Disturbance, ForceProfile, Trajectory
from mobman_pin.tables import Numbers

if TYPE_CHECKING:  # the realism models load only for a scenario that uses them
    from mobman_pin.plant.contact import FrictionSpec
    from mobman_pin.plant.sensors import SensorsSpec

__all__ = [
    "ContactSpec",
    "ControllerSpec",
    "CoordinatesSpec",
    "InitialState",
    "MotorSpec",
    "PlantSpec",
    "RobotSpec",
    "Scenario",
    "SimulationSpec",
]


@dataclass(frozen=True)
class RobotSpec:
    """[robot]: which robot to load.

    Attributes:
        spec: The robot name as written, or the URDF path as written.
        urdf_path: The URDF path resolved against the scenario's folder, or None for a name.
        wheel_radius: Wheel radius [m] overriding the URDF's, or None.
        locked_joints: Joints locked at a value [rad or m] (names of the URDF's joints: they
            are not joints of the loaded robot any more).
        wheel_joints: (left, right) wheel joint names, or () to find them by name.
        locked_prefixes: Every moving joint whose name starts with one of these is locked (at
            0, or at its ``locked_joints`` value): a chain by its prefix ("arm_left_").
        srdf: The SRDF whose disabled collision pairs the start-pose check leaves out
            (resolved against the scenario's folder), or None for the one shipped beside the
            URDF (:func:`~mobman_pin.robot.srdf.find_srdf`).
    """

    spec: str
    urdf_path: Path | None = None
    wheel_radius: float | None = None
    locked_joints: Mapping[str, float] = field(default_factory=dict)
    wheel_joints: tuple[str, ...] = ()
    locked_prefixes: tuple[str, ...] = ()
    srdf: Path | None = None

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
        unilateral: The surface cannot pull: the tool separates when lambda_h would be
            negative and returns with an inelastic impact (mobman_pin/plant/contact.py).
        friction: [contact.friction], Coulomb and viscous friction at the contact point, or
            None.
    """

    frame: str
    normal: tuple[float, float, float]
    offset: float
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    unilateral: bool = False
    friction: FrictionSpec | None = None


@dataclass(frozen=True)
class CoordinatesSpec:
    """[coordinates]: the coordinate partition.

    Attributes:
        independent: The p independent coordinates (joint names) of the wheel partition.
        motion: The motion coordinates ζ, a subset of ``independent``.
        dependent: Coordinates solved from the contact (``independent`` minus ``motion``), or
            empty to let the model choose.
        max_condition: The largest condition number of a partition block (wheel or contact)
            along the run; past it the run stops as a divergence naming the coordinates
            (the motion coordinates became singular there).
    """

    independent: tuple[str, ...]
    motion: tuple[str, ...]
    dependent: tuple[str, ...] = ()
    max_condition: float = 1.0e3



@dataclass(frozen=True)
class InitialState:
    """[initial]: initial joint values, or the task the start pose is solved from.

    Unnamed joints start at 0; the dependent ones are solved from the contact by the model.
    With ``pose = "auto"`` the arm joints are found by inverse kinematics
    (:func:`mobman_pin.robot.startpose.solve_start_pose`) and ``position`` values are held fixed.

    Attributes:
        position: Joint name → value [m or rad].
        velocity: Joint name → value [m/s or rad/s].
        pose: "joints" (the values of ``position``) or "auto" (inverse kinematics).
        base: Base pose [x m, y m, theta rad] for "auto" (default [0, 0, 0]).
        contact_point: Desired world point of the contact [m], projected onto the plane (default:
            the plane point nearest the contact at the robot's home pose).
        approach: Desired world direction of the tool axis (default: -normal, into the surface).
        tool_axis: The contact frame's axis that points along ``approach``: "x", "y", "z"
            (signed, e.g. "-z"), a 3-vector in the frame, or "auto" (default: the axis most
            aligned with the last link, from its joint to the contact point).
        allow_collisions: Link pairs the start-pose check may let touch (on top of the SRDF's
            disabled pairs).
    """

    position: Mapping[str, float] = field(default_factory=dict)
    velocity: Mapping[str, float] = field(default_factory=dict)
    pose: str = "joints"
    base: tuple[float, ...] | None = None
    contact_point: tuple[float, ...] | None = None
    approach: tuple[float, ...] | None = None
    tool_axis: str | tuple[float, ...] = "auto"
    allow_collisions: tuple[tuple[str, str], ...] = ()

    @property
    def auto_pose(self) -> bool:
        """Whether the start pose is solved by inverse kinematics (:mod:`mobman_pin.robot.startpose`).

        That is ``pose = "auto"``: the default when the scenario has no [initial] table, or gives
        a task key (base, contact_point, approach, tool_axis).
        """
        return self.pose == "auto"


@dataclass(frozen=True)
class ControllerSpec:
    """[controller]: which controller, with free-form gains that the controller validates.

    Attributes:
        name: Controller name.
        gains: Gain name → number or tuple of numbers.
        options: Option name → str, bool or number.
        auto_gains: Gains sized from the model (:mod:`mobman_pin.controllers.autogains`): ``("*",)`` for
            ``gains = "auto"`` (every gain not given), or the names given as ``"auto"``.
        auto: [controller.auto] settings of the sizing: ``bandwidth`` [rad/s], ``damping`` [-],
            ``fastest_mode`` [1/s], ``contact_stiffness`` [N/m].
        update_limit_s: The longest wall time one update may take [s] (a longer one stops the
            run as a controller fault), or None for no limit.
        allow_outside: Whether a controller file (``"file.py:Class"``) may lie outside the
            scenario's folder.
    """

    name: str
    gains: Mapping[str, Numbers] = field(default_factory=dict)
    options: Mapping[str, str | bool | float | int] = field(default_factory=dict)
    auto_gains: tuple[str, ...] = ()
    auto: Mapping[str, float] = field(default_factory=dict)
    update_limit_s: float | None = None
    allow_outside: bool = False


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
        J_m: Rotor inertia(s) [kg·m²] on the motor shaft (≥ 0), or None for zero (the
            paper); the joint gets the reflected inertia J_m G_r² (Pinocchio's armature).
        sizing: "auto" (the paper's motor for the paper's robot or when the scenario gives a
            motor value L_a, R_a, K_e, K_N or G_r; else "urdf"), "urdf" (each drive sized
            from the URDF's effort and velocity limits, :mod:`mobman_pin.plant.sizing`; values
            given replace the sized ones) or "paper" (the values above).
        supply: Supply voltage of sized drives [V] (their v_max unless ``v_max`` is given), or
            None for 48 V.
        given: The keys the scenario gave (L_a, ..., v_max, J_m), which "auto" and "urdf" use.
    """

    L_a: Numbers = PAPER_MOTOR["L_a"]
    R_a: Numbers = PAPER_MOTOR["R_a"]
    K_e: Numbers = PAPER_MOTOR["K_e"]
    K_N: Numbers = PAPER_MOTOR["K_N"]
    G_r: Numbers = PAPER_MOTOR["G_r"]
    v_max: Numbers | None = None
    scale: Mapping[str, Numbers] = field(default_factory=dict)
    J_m: Numbers | None = None
    sizing: str = "auto"
    supply: float | None = None
    given: tuple[str, ...] = ()

    def uses_sizing(self, robot: Any) -> bool:
        """Whether the drives of ``robot`` are sized from its URDF (see ``sizing``)."""
        if self.sizing != "auto":
            return self.sizing == "urdf"
        if any(k in self.given for k in ("L_a", "R_a", "K_e", "K_N", "G_r")):
            return False
        return not _is_paper_robot(robot)

    def for_robot(self, robot: Any) -> tuple[MotorParameters, dict | None]:
        """The motors of ``robot``: sized from its URDF or the values, scales applied.

        Args:
            robot: The loaded :class:`~mobman_pin.robot.Robot`.

        Returns:
            (the motor parameters, the sizing report or None for the values as given).
        """
        m = len(robot.actuated_joints)
        if not self.uses_sizing(robot):
            return self.parameters(m), None
        from mobman_pin.plant.sizing import SizingRule, size_drives

        rule = SizingRule(supply_V=self.supply) if self.supply is not None else SizingRule()
        sized = size_drives(robot, rule)
        mp = sized.motors
        over = {k: getattr(self, k) for k in ("L_a", "R_a", "K_e", "K_N", "G_r", "v_max", "J_m")
                if k in self.given}
        if over:
            vals = {k: over.get(k, getattr(mp, k)) for k in ("L_a", "R_a", "K_e", "K_N", "G_r")}
            mp = MotorParameters.from_values(m, **vals, v_max=over.get("v_max", mp.v_max),
                                             J_m=over.get("J_m", mp.J_m))
        if self.scale:
            mp = mp.scaled(**dict(self.scale))
        rep = sized.report()
        rep["given"] = sorted(over)
        return mp, rep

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
            v_max=self.v_max, J_m=self.J_m,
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


@dataclass(frozen=True)
class SimulationSpec:
    """[simulation]: run length, rates and numerical settings.

    Attributes:
        duration: Simulated time [s].
        dt_sim: Integrator step [s].
        dt_control: Period of the motion/force loop [s], a multiple of dt_sim.
        baumgarte_alpha: Baumgarte constraint stabilization rate [1/s].
        residual_bound: Constraint residual (|h(q)| [m], ‖A q̇‖ [m/s]) past which the run is
            declared diverged.
        seed: Seed for random draws [-], recorded in the run's summary: the ``[sensors]``
            noise streams (mobman_pin/plant/sensors.py); a run without sensor noise is
            deterministic and does not depend on it.
        log_every: Keep every n-th integrator step in the logs.
        engine: "auto" (the compiled engine when it is available and implements every part of
            the scenario, else the Python one), "compiled" or "python".
        integrator: "ab2" (second-order Adams-Bashforth on the mechanics, one KKT solve a
            step, its first step a Heun step; the default: on the shipped scenarios its final
            tracking and force errors are within 0.1 % of a 4x finer Heun run,
            benchmarks/bench_engines.py), "heun" (two KKT solves a step) or "euler"
            (semi-implicit Euler, one solve a step; first order). Both engines have all three.
    """

    duration: float
    dt_sim: float = DT_SIM
    dt_control: float = DT_CONTROL
    baumgarte_alpha: float = BAUMGARTE
    residual_bound: float = RESIDUAL_BOUND
    seed: int = 0
    log_every: int = LOG_EVERY
    engine: str = DEFAULT_ENGINE
    integrator: str = DEFAULT_INTEGRATOR

    @property
    def control_every(self) -> int:
        """Integrator steps per motion/force control period."""
        return round(self.dt_control / self.dt_sim)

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
        targets: [targets]: the bounds the run is judged by (:mod:`mobman_pin.results.bounds`), by
            default the paper's.
        source_text: The TOML text as read.
        sensors: [sensors], the measurement models, or None (the controller reads the exact
            state).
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
    targets: tuple[Bound, ...] = DEFAULT_BOUNDS
    sensors: SensorsSpec | None = None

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
        out["targets"] = {"use_defaults": False,
                          **{b.name: {"metric": b.metric, "limit": b.limit, "after": b.after,
                                      "stat": b.stat} for b in self.targets}}
        return out

    def joint_names_used(self) -> dict[str, tuple[str, ...]]:
        """Every joint name the scenario uses, by dotted key."""
        used: dict[str, tuple[str, ...]] = {
            "coordinates.independent": self.coordinates.independent,
            "coordinates.motion": self.coordinates.motion,
            "coordinates.dependent": self.coordinates.dependent,
            "trajectory": self.trajectory.coordinates,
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

    def check_names(self, joint_names: Iterable[str], frame_names: Iterable[str] | None = None,
                    locked: Iterable[str] = ()) -> None:
        """Checks the scenario's joint (and frame) names against a loaded robot.

        Args:
            joint_names: The robot's joint names (the order of q).
            frame_names: The robot's frame names, or None to skip the contact frame check.
            locked: The joints the loaded robot has locked (``Robot.locked``): the names of
                ``robot.locked_joints`` are checked against these (a locked joint is no joint
                of the loaded robot), and any other key naming one is told it is locked.

        Raises:
            ScenarioError: Naming the key of the first unknown name and the valid names.
        """
        valid = list(joint_names)
        vs = set(valid)
        lk = set(locked)
        src = str(self.path) if self.path else None
        for key, names in self.joint_names_used().items():
            for n in names:
                if key == "robot.locked_joints" and n in lk:
                    continue
                if n in lk:
                    raise ScenarioError(
                        key, f"joint {n!r} is locked (robot.locked_joints or the robot's "
                             f"defaults), so it is no coordinate of the loaded robot; its joints "
                             f"are {', '.join(valid)}", src)
                if n not in vs:
                    from mobman_pin.exceptions import near_names

                    near = near_names(n, valid, n=3)
                    hint = f"did you mean {', '.join(map(repr, near))}? " if near else ""
                    raise ScenarioError(
                        key, f"unknown joint {n!r}; {hint}the robot's joints are "
                             f"{', '.join(valid)}", src
                    )
        if frame_names is not None:
            frames = list(frame_names)
            if self.contact.frame not in frames:
                from mobman_pin.exceptions import near_names

                near = near_names(self.contact.frame, frames, n=5)
                hint = f"; did you mean {', '.join(map(repr, near))}?" if near else ""
                raise ScenarioError("contact.frame",
                                    f"unknown frame {self.contact.frame!r}{hint}", src)


def _is_paper_robot(robot: Any) -> bool:
    """Whether ``robot`` is the paper's (the shipped name, or the shipped URDF by path)."""
    if getattr(robot, "name", None) == "paper":
        return True
    src = getattr(robot, "source", None)
    if not src:
        return False
    from mobman_pin.resources import urdf_dir

    try:
        return Path(src).resolve() == (urdf_dir() / "paper_robot.urdf").resolve()
    except OSError:
        return False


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
