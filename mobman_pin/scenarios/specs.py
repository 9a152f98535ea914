"""The scenario file's declarative model: each section a frozen pydantic model, and :class:`Scenario`.

Each class is one TOML section; its fields are the section's keys (with their types, ranges,
defaults and descriptions, units in brackets), its validators the rules between them. The same
classes are the frozen specs the runner reads, so this module is the one description of the file:
:mod:`mobman_pin.scenarios.parse` validates a file against :class:`Scenario`
(:func:`mobman_pin.schema_base.validate`), and :mod:`mobman_pin.scenarios.schema` writes
docs/scenarios.md, the JSON Schema and the key list from it. The time signals (trajectory,
force, disturbance) are in :mod:`mobman_pin.scenarios.signals`, the sensors in
:mod:`mobman_pin.plant.sensors`, the targets in :mod:`mobman_pin.results.bounds_model`.

Paths (a robot spec that is a file, ``srdf``) are resolved against the scenario file's folder
(the validation context's ``base_dir``; the working directory without a file); an absolute path
is taken as given.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BeforeValidator, Field, ValidationInfo, WithJsonSchema, field_validator, model_validator

from mobman_pin.defaults import (
    BAUMGARTE,
    DEFAULT_ENGINE,
    DEFAULT_INTEGRATOR,
    DT_CONTROL,
    DT_SIM,
    LOG_EVERY,
    RESIDUAL_BOUND,
)
from mobman_pin.exceptions import ScenarioError, near_names
from mobman_pin.plant.contact import FrictionSpec
from mobman_pin.plant.motors import PAPER_MOTOR, MotorParameters
from mobman_pin.plant.sensors import SensorsSpec
from mobman_pin.results.bounds import DEFAULT_BOUNDS, Bound
from mobman_pin.results.bounds_model import TargetsTable
from mobman_pin.scenarios.signals import Disturbance, ForceProfile, Trajectory
from mobman_pin.schema_base import (
    Bool,
    ConfigModel,
    Doc,
    Integer,
    Names,
    NonNegativeNumber,
    Number,
    Numbers,
    PositiveNumber,
    PositiveNumbers,
    String,
    Vector3,
    fail,
    file_validator,
    inline_schema,
    internal,
    numbers_value,
    set_internal,
    show,
    validate_nested,
    vector3_value,
)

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

ENGINES_T = Literal["auto", "compiled", "python"]
INTEGRATORS_T = Literal["ab2", "heun", "euler"]
_FILE_SUFFIXES = (".urdf", ".xml")


def _base_dir(info: ValidationInfo) -> Path:
    """The folder a file's relative paths resolve against (the working directory without one)."""
    ctx = info.context or {}
    base = ctx.get("base_dir")
    return Path(base) if base is not None else Path.cwd()


def resolve_path(value: str | Path, base_dir: Path) -> Path:
    """A path of a scenario: relative to ``base_dir`` (the file's folder), absolute as given.

    Args:
        value: The path as written (``~`` is expanded).
        base_dir: The scenario file's folder.

    Returns:
        The absolute, resolved path.
    """
    p = Path(value).expanduser()
    return (p if p.is_absolute() else base_dir / p).resolve()


class RobotSpec(ConfigModel):
    """[robot]: which robot to load."""

    spec: String = Field(description=(
        'a known robot ("paper", "ur5", "panda", "tiago"; `mobman robots`), a URDF (or MJCF .xml) '
        "file path (relative to the scenario file), or \"example-robot-data:<path>\" (a URDF "
        "under example-robot-data's robots/ folder). An arm without wheels is mounted on the "
        "shipped base"))
    urdf_path: Path | None = internal(None, "the robot file resolved against the scenario's "
                                            "folder, or None for a name")
    wheel_radius: Annotated[PositiveNumber | None, Doc(default="the URDF's")] = Field(
        None, description="the wheel radius [m], when the wheel links have no cylinder or sphere")
    locked_joints: Mapping[str, Number] = Field(
        default_factory=dict, description="joints of the URDF made fixed at these values "
                                          "[rad or m]")
    wheel_joints: Annotated[Names, Doc(type="two joint names [left, right]",
                                       default="found by name")] = Field(
        (), description='the drive wheels, when their names lack "wheel"')
    locked_prefixes: Names = Field((), description=(
        "every moving joint whose name starts with one of these is locked (at 0, or at its "
        'locked_joints value): a chain by its prefix, "arm_left_"'))
    srdf: Annotated[Path | None, Doc(type="string (path)", default="the SRDF beside the URDF")] = \
        Field(None, description="an SRDF whose disabled collision pairs the start-pose check "
                                "leaves out (relative to the scenario file)")

    @field_validator("srdf", mode="before")
    @classmethod
    def _srdf(cls, v: Any, info: ValidationInfo) -> Any:
        if v is None or isinstance(v, Path):
            return v
        if not isinstance(v, str):
            fail(f"expected a string, got {show(v)}")
        p = resolve_path(v, _base_dir(info))
        if not p.is_file():
            fail(f"SRDF file not found: {p}")
        return p

    @field_validator("wheel_joints")
    @classmethod
    def _wheels(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if v and len(v) != 2:
            fail(f"expected two joint names [left, right], got {list(v)}")
        return v

    @field_validator("locked_prefixes")
    @classmethod
    def _prefixes(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if any(not x.strip() for x in v):
            fail('an empty prefix would lock every joint; give name prefixes such as "arm_left_"')
        return v

    @model_validator(mode="after")
    def _resolve(self, info: ValidationInfo) -> RobotSpec:
        """The robot file: an example-robot-data spec, else a path beside the scenario."""
        if self.urdf_path is not None:
            return self
        from mobman_pin.exceptions import URDFError
        from mobman_pin.robot.registry import resolve_erd

        spec = self.spec
        try:
            erd = resolve_erd(spec) if spec.lower().endswith(_FILE_SUFFIXES) else None
        except URDFError as e:
            fail(str(e), key="spec")
        if erd is not None:
            if not erd.is_file():
                fail(f"URDF file not found in example-robot-data: {erd}", key="spec")
            path = erd
        elif spec.lower().endswith(_FILE_SUFFIXES):
            path = resolve_path(spec, _base_dir(info))
            if not path.is_file():
                fail(f"robot file not found: {path} (a relative path is relative to the "
                     f"scenario file's folder)", key="spec")
        else:
            return self
        object.__setattr__(self, "urdf_path", path)
        return self


class ContactSpec(ConfigModel):
    """[contact]: a point of a frame on the plane n · p = offset.

    The normal is stored as a unit vector and the offset divided by the normal's length.
    """

    frame: String = Field(description="the frame that touches the surface")
    normal: Vector3 = Field(description="the plane normal n in the world (need not be unit)")
    offset: Number = Field(description="the plane is n . p = offset [m] (divided by |n|)")
    point: Vector3 = Field((0.0, 0.0, 0.0), description="the contact point in the frame [m]")
    unilateral: Bool = Field(False, description="the surface cannot pull: the tool may separate")
    friction: FrictionSpec | None = Field(
        None, description="Coulomb and viscous friction at the contact point")

    @model_validator(mode="after")
    def _unit(self) -> ContactSpec:
        normal = np.array(self.normal, dtype=float)
        big = float(np.max(np.abs(normal)))
        if big == 0.0:
            fail("the plane normal must not be zero", key="normal")
        scaled = normal / big
        norm = big * float(np.linalg.norm(scaled))
        if norm < 1e-12:
            fail(f"the plane normal {normal.tolist()} is zero (length {norm:.3g}, below 1e-12): "
                 f"give a nonzero direction", key="normal")
        if abs(norm - 1.0) < 1e-15:
            return self
        n = scaled / np.linalg.norm(scaled)
        c = self.offset / norm
        if not np.isfinite(c):
            fail(f"offset / |normal| = {self.offset:g} / {norm:g} is not a finite number: give "
                 f"the normal with components near 1", key="offset")
        object.__setattr__(self, "normal", (float(n[0]), float(n[1]), float(n[2])))
        object.__setattr__(self, "offset", float(c))
        return self


class CoordinatesSpec(ConfigModel):
    """[coordinates]: the coordinate partition (without it: the model's choice at the start pose)."""

    independent: Annotated[Names, Doc(default="chosen at the start pose")] = Field(
        (), description="the p independent coordinates (all but one base translation and the "
                        "wheels)")
    motion: Annotated[Names, Doc(default="required with independent")] = Field(
        (), description="the motion coordinates zeta: independent less dependent, in order")
    dependent: Annotated[Names, Doc(default="chosen at the start pose")] = Field(
        (), description="solved from the contact (the arm joint moving the contact most along "
                        "the normal)")
    max_condition: Annotated[Number, Doc(type="number >= 10")] = Field(
        1.0e3, description="a partition block's largest condition number along the run; past it "
                           "the run stops as a divergence naming the coordinates")

    @file_validator
    @classmethod
    def _given(cls, data: dict[str, Any], info: ValidationInfo) -> Any:
        for k in ("independent", "motion") if data else ():
            if k not in data:
                fail("missing required key", key=k)
            if isinstance(data[k], list) and not data[k]:
                fail("expected at least one name", key=k)
        return data

    @model_validator(mode="after")
    def _partition(self) -> CoordinatesSpec:
        ind, mot, dep = self.independent, self.motion, self.dependent
        if not ind:
            return self
        outside = [n for n in mot if n not in ind]
        if outside:
            fail(f"{', '.join(outside)} not in coordinates.independent", key="motion")
        outside = [n for n in dep if n not in ind]
        if outside:
            fail(f"{', '.join(outside)} not in coordinates.independent", key="dependent")
        both = [n for n in dep if n in mot]
        if both:
            fail(f"{', '.join(both)} also listed in coordinates.motion", key="dependent")
        if dep and len(mot) + len(dep) != len(ind):
            rest = [n for n in ind if n not in mot and n not in dep]
            fail(f"motion and dependent must together list every independent coordinate; "
                 f"missing {', '.join(rest)}", key="dependent")
        if self.max_condition < 10:
            fail(f"expected a condition number >= 10, got {self.max_condition:g}",
                 key="max_condition")
        return self


_TASK_KEYS = ("base", "contact_point", "approach", "tool_axis", "allow_collisions")


def _tool_axis(v: Any) -> Any:
    if isinstance(v, str):
        if v.strip().lower().lstrip("+-") not in ("x", "y", "z", "auto"):
            fail(f'expected "auto", "x", "y", "z" (optionally signed) or a 3-vector, got {v!r}')
        return v
    if isinstance(v, tuple) and len(v) == 3:
        return v
    return vector3_value(v)


def _pairs(v: Any) -> Any:
    if isinstance(v, tuple):
        return v
    if not isinstance(v, list) or not all(
            isinstance(x, (list, tuple)) and len(x) == 2 and all(isinstance(y, str) for y in x)
            for x in v):
        fail(f'expected a list of link-name pairs such as [["link_a", "link_b"]], got {show(v)}')
    return tuple((str(a), str(b)) for a, b in v)


class InitialState(ConfigModel):
    """[initial]: initial joint values, or the task the start pose is solved from.

    Unnamed joints start at 0; the dependent ones are solved from the contact by the model.
    With ``pose = "auto"`` the arm joints are found by inverse kinematics
    (:func:`mobman_pin.robot.startpose.solve_start_pose`) and ``position`` values are held fixed.
    """

    position: Mapping[str, Number] = Field(
        default_factory=dict, description="joint values [m or rad] (held by the inverse "
                                          "kinematics with pose = auto)")
    velocity: Mapping[str, Number] = Field(
        default_factory=dict, description="initial rates of motion coordinates [m/s or rad/s]")
    pose: Annotated[Literal["joints", "auto"], Doc(
        default='"auto" without [initial] or with a task key (base, contact_point, approach, '
                'tool_axis, allow_collisions), else "joints"')] = Field(
        "joints", description="auto: the arm joints by inverse kinematics "
                              "(mobman_pin/robot/startpose.py)")
    base: Annotated[Vector3 | None, Doc(type="3 numbers [m, m, rad]", default="[0, 0, 0]")] = \
        Field(None, description="auto: the base pose")
    contact_point: Annotated[Vector3 | None, Doc(type="3 numbers [m]",
                                                 default="ahead of the arm")] = Field(
        None, description="auto: the desired world contact point (projected on the plane)")
    approach: Annotated[Vector3 | None, Doc(type="3 numbers",
                                            default="-normal (6 free joints or more)")] = Field(
        None, description="auto: the world direction of the tool axis")
    tool_axis: Annotated[str | tuple[float, float, float], BeforeValidator(_tool_axis),
                         Doc(type='"auto" | "x" | "y" | "z" (signed) | 3 numbers')] = Field(
        "auto", description="auto: the frame axis that points along approach")
    allow_collisions: Annotated[tuple[tuple[str, str], ...], BeforeValidator(_pairs),
                                Doc(type="list of [link, link] pairs")] = Field(
        (), description="auto: link pairs that may touch, on top of the SRDF's disabled pairs")

    @file_validator
    @classmethod
    def _pose(cls, data: Any, info: ValidationInfo) -> Any:
        """In a file: pose = "auto" by default with a task key; a task key needs "auto"."""
        task = [k for k in _TASK_KEYS if k in data]
        out = dict(data)
        if "pose" not in data:
            out["pose"] = "auto" if task or (info.context or {}).get("initial_absent") else "joints"
        elif task and data["pose"] == "joints":
            fail('is a key of the automatic start pose, which pose = "joints" turns off: set '
                 'pose = "auto" (or drop the key)', key=task[0])
        return out

    @field_validator("approach")
    @classmethod
    def _approach(cls, v: Any) -> Any:
        if v is not None and float(np.linalg.norm(v)) < 1e-12:
            fail("the approach direction must not be zero")
        return v

    @property
    def auto_pose(self) -> bool:
        """Whether the start pose is solved by inverse kinematics (``pose = "auto"``)."""
        return self.pose == "auto"


_AUTO_GAINS_DOC = ("bandwidth [rad/s], damping [-], fastest_mode [1/s], contact_stiffness [N/m]")


class AutoGains(ConfigModel):
    """[controller.auto]: the settings of the automatic gains (mobman_pin.controllers.autogains)."""

    bandwidth: Annotated[PositiveNumber | None, Doc(
        default="the fastest mode at a quarter of its limit")] = Field(
        None, description="the motion loops' natural frequency [rad/s]")
    damping: Annotated[PositiveNumber | None, Doc(default="1")] = Field(
        None, description="the motion loops' damping ratio [-]")
    fastest_mode: Annotated[PositiveNumber | None, Doc(default="0.5 / dt_control")] = Field(
        None, description="the limit on max eig(M_L^-1 K) [1/s]")
    contact_stiffness: Annotated[PositiveNumber | None, Doc(default="rigid")] = Field(
        None, description="a compliant contact's stiffness [N/m]")

    def given(self) -> dict[str, float]:
        """The settings given, name -> value."""
        return {k: v for k, v in self.__dict__.items() if v is not None}


def _gains(v: Any) -> Any:
    if isinstance(v, str):
        if v != "auto":
            fail(f'expected a table of gains or "auto", got {v!r}')
        return v
    if isinstance(v, Mapping):
        out: dict[str, Any] = {}
        for k, x in v.items():
            if x == "auto":
                out[k] = x
                continue
            try:
                out[k] = numbers_value(x)
            except Exception as e:  # the key of the gain in the message
                ctx = getattr(e, "context", None) or {}
                fail(str(ctx.get("message", e)), key=k)
        return out
    fail(f'expected a table of gains or "auto", got {show(v)}')


def _options(v: Any) -> Any:
    if not isinstance(v, Mapping):
        fail(f"expected a table, got {show(v)}")
    for k, x in v.items():
        if not isinstance(x, (str, bool, int, float)):
            fail(f"expected a string, boolean or number, got {show(x)}", key=k)
    return dict(v)


_GAINS_SCHEMA = WithJsonSchema({"anyOf": [{"const": "auto"}, {"type": "object", "additionalProperties": {
    "anyOf": [{"type": "number"}, {"type": "array", "items": {"type": "number"}}, {"const": "auto"}]}}]})
_OPTIONS_SCHEMA = WithJsonSchema({"type": "object", "additionalProperties": {
    "type": ["string", "boolean", "number"]}})


class ControllerSpec(ConfigModel):
    """[controller]: which controller, with free-form gains that the controller validates.

    ``gains`` holds the numbers given; ``auto_gains`` the gains sized from the model
    (:mod:`mobman_pin.controllers.autogains`): ``("*",)`` for ``gains = "auto"`` (every gain not
    given), or the names given as ``"auto"``.
    """

    name: String = Field("robust", description=(
        'a shipped controller, "package.module:Class", "file.py:Class" (relative to the scenario '
        "file) or an entry point"))
    gains: Annotated[Mapping[str, Any], BeforeValidator(_gains), _GAINS_SCHEMA,
                     Doc(type='table or "auto"', default='"auto" without [controller]')] = Field(
        default_factory=dict, description='gain -> number, list or "auto" (sized from the '
                                          "model); checked by the controller")
    options: Annotated[Mapping[str, Any], BeforeValidator(_options), _OPTIONS_SCHEMA,
                       Doc(type="table string -> string, bool or number")] = Field(
        default_factory=dict, description="controller options")
    auto: Annotated[Mapping[str, float], WithJsonSchema(inline_schema(AutoGains)),
                    Doc(type="table")] = Field(
        default_factory=dict, description="the settings of the automatic gains: "
                                          + _AUTO_GAINS_DOC)
    auto_gains: tuple[str, ...] = internal((), "the gains sized from the model")
    update_limit_s: PositiveNumber | None = Field(
        None, description="the longest wall time of one update [s]")
    allow_outside: Bool = Field(False, description="a controller file may lie outside the "
                                                   "scenario's folder")

    @model_validator(mode="after")
    def _outside(self) -> ControllerSpec:
        """allow_outside only with a controller file (it is the file's folder policy)."""
        where = self.name.rpartition(":")[0] if ":" in self.name else ""
        if self.allow_outside and not where.endswith(".py"):
            fail(f"allow_outside = true has no effect: it lets a controller FILE "
                 f"(\"file.py:Class\") lie outside the scenario's folder, and the controller "
                 f"{self.name!r} is not one; remove it", key="allow_outside")
        return self

    @file_validator
    @classmethod
    def _auto(cls, data: Any, info: ValidationInfo) -> Any:
        """In a file: "auto" gains split off, [controller.auto] checked."""
        out = dict(data)
        auto_gains: list[str] = []
        g = data.get("gains")
        if "gains" not in data and (info.context or {}).get("controller_absent"):
            auto_gains = ["*"]
        elif g == "auto":
            auto_gains = ["*"]
            out["gains"] = {}
        elif isinstance(g, Mapping):
            auto_gains = [k for k, x in g.items() if x == "auto"]
            out["gains"] = {k: x for k, x in g.items() if x != "auto"}
        if "auto" in data:
            auto = validate_nested(AutoGains, data["auto"], "auto", info).given()
            if auto and not auto_gains:
                fail('sizes the gains: give gains = "auto" or some gains as "auto"',
                     key=f"auto.{next(iter(auto))}")
            out["auto"] = auto
        return set_internal(cls, out, auto_gains=tuple(auto_gains))


class MotorScale(ConfigModel):
    """[plant.<plant>.motors.scale]: per-field factors [-]."""

    L_a: PositiveNumbers | None = Field(None, description="factor on L_a [-]")
    R_a: PositiveNumbers | None = Field(None, description="factor on R_a [-]")
    K_e: PositiveNumbers | None = Field(None, description="factor on K_e [-]")
    K_N: PositiveNumbers | None = Field(None, description="factor on K_N [-]")
    G_r: PositiveNumbers | None = Field(None, description="factor on G_r [-]")


_MOTOR_FIELDS = ("L_a", "R_a", "K_e", "K_N", "G_r")
_GIVEN_FIELDS = (*_MOTOR_FIELDS, "v_max", "J_m")


def _scale(v: Any, info: ValidationInfo) -> Any:
    if isinstance(v, Mapping) and not (info.context or {}).get("toml"):
        return dict(v)
    if isinstance(v, Mapping):
        m = validate_nested(MotorScale, v, "", info)
        return {k: x for k, x in m.__dict__.items() if x is not None}
    f = numbers_value(v, positive=True)
    return {k: f for k in ("L_a", "R_a", "K_e", "K_N")}


_SCALE_SCHEMA = WithJsonSchema({"anyOf": [{"type": "number", "exclusiveMinimum": 0},
                                          inline_schema(MotorScale)]})


class MotorSpec(ConfigModel):
    """[plant.<plant>.motors]: motor values (one number for all motors or one per motor), scales.

    The motor count depends on the robot, so the vectors are built by :meth:`parameters`.
    """

    sizing: Literal["auto", "urdf", "paper"] = Field("auto", description=(
        "urdf: each drive sized from the URDF's effort and velocity limits (docs/new-robot.md, "
        "mobman_pin/plant/sizing.py), values given replace the sized ones; paper: the paper's "
        "motor and the values given; auto: paper for the paper's robot or when a value L_a, R_a, "
        "K_e, K_N or G_r is given, else urdf"))
    supply: Annotated[PositiveNumber | None, Doc(default="48")] = Field(
        None, description="the sized drives' supply voltage [V] (their v_max); sized drives only")
    L_a: Annotated[PositiveNumbers, Doc(default="sized, or 0.005 (paper)")] = Field(
        PAPER_MOTOR["L_a"], description="armature inductance [H]")
    R_a: Annotated[PositiveNumbers, Doc(default="sized, or 2.5 (paper)")] = Field(
        PAPER_MOTOR["R_a"], description="armature resistance [Ohm]")
    K_e: Annotated[PositiveNumbers, Doc(default="sized, or 0.02 (paper)")] = Field(
        PAPER_MOTOR["K_e"], description="back-EMF constant [V s/rad]")
    K_N: Annotated[PositiveNumbers, Doc(default="sized, or 0.01 (paper)")] = Field(
        PAPER_MOTOR["K_N"], description="torque constant [N m/A]")
    G_r: Annotated[PositiveNumbers, Doc(default="sized, or 100 (paper)")] = Field(
        PAPER_MOTOR["G_r"], description="gear ratio [-]")
    v_max: Annotated[PositiveNumbers | None, Doc(default="the supply (sized), none (paper)")] = \
        Field(None, description="supply limit [V]")
    J_m: Annotated[Numbers | None, Doc(type="number or list >= 0",
                                      default="sized, or none (paper)")] = Field(
        None, description="rotor inertia on the motor shaft [kg m^2]: adds J_m G_r^2 to the joint")
    scale: Annotated[Mapping[str, Any], BeforeValidator(_scale), _SCALE_SCHEMA,
                     Doc(type="number, or table of per-field factors", default="none")] = Field(
        default_factory=dict, description="a factor on L_a, R_a, K_e, K_N (or "
                                          "{L_a = .., G_r = ..})")
    given: tuple[str, ...] = internal((), "the keys the scenario gave (L_a, ..., v_max, J_m)")

    @file_validator
    @classmethod
    def _given(cls, data: Any, info: ValidationInfo) -> Any:
        out = {k: v for k, v in data.items() if k not in ("\0inherited", "\0explicit")}
        given = tuple(sorted({*data.get("\0inherited", ()), *(
            k for k in _GIVEN_FIELDS if k in data)}))
        explicit = data.get("\0explicit", data)
        if "supply" in explicit:
            paper = [k for k in _MOTOR_FIELDS if k in out]
            sizing = out.get("sizing", "auto")
            if sizing == "paper" or (sizing == "auto" and paper):
                why = ('sizing = "paper"' if sizing == "paper" else
                       f"the paper's motor values given ({', '.join(paper)})")
                fail(f"supply applies to sized drives only (the drives are sized from the URDF "
                     f"with sizing = \"urdf\", or \"auto\" without motor values), but here "
                     f"{why} keep the paper's motors: give v_max for their supply limit, or "
                     f"drop supply", key="supply")
        return set_internal(cls, out, given=given)

    @field_validator("J_m")
    @classmethod
    def _jm(cls, v: Any) -> Any:
        if v is not None and min(np.atleast_1d(v)) < 0:
            fail(f"rotor inertias must be >= 0 kg m^2, got {v!r}")
        return v

    def uses_sizing(self, robot: Any) -> bool:
        """Whether the drives of ``robot`` are sized from its URDF (see ``sizing``)."""
        if self.sizing != "auto":
            return self.sizing == "urdf"
        if any(k in self.given for k in _MOTOR_FIELDS):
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
        over = {k: getattr(self, k) for k in _GIVEN_FIELDS if k in self.given}
        if over:
            vals = {k: over.get(k, getattr(mp, k)) for k in _MOTOR_FIELDS}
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
        base = MotorParameters.from_values(m, **{k: getattr(self, k) for k in _GIVEN_FIELDS})
        return base.scaled(**dict(self.scale)) if self.scale else base


class PlantSpec(ConfigModel):
    """[plant.<plant>]: one plant, [plant.true] or [plant.nominal].

    [plant.true] is the simulated robot, [plant.nominal] the controller's model: every motor
    value not given there is the true one, before the true scale; then the nominal scale applies.
    """

    mass_scale: PositiveNumber = Field(1.0, description="every link mass x this [-]")
    inertia_scale: PositiveNumber = Field(1.0, description="every link rotational inertia x this "
                                                            "[-]")
    motors: Annotated[MotorSpec, Doc(default="sized from the URDF (the paper's motor for the "
                                             "paper's robot)")] = Field(
        default_factory=MotorSpec, description="the drives")
    link_mass_scale: Mapping[str, PositiveNumber] = Field(
        default_factory=dict, description="the mass of the body a joint moves x this [-]")
    link_inertia_scale: Mapping[str, PositiveNumber] = Field(
        default_factory=dict, description="that body's rotational inertia x this [-]")


class Plants(ConfigModel):
    """[plant]: the true plant and the controller's nominal model."""

    true: PlantSpec = Field(default_factory=PlantSpec, description="the simulated robot")
    nominal: PlantSpec = Field(default_factory=PlantSpec, description=(
        "the controller's model, same keys as plant.true; every motor value not given is the "
        "true one (before the true scale), then the nominal scale applies"))

    @file_validator
    @classmethod
    def _inherit(cls, data: Any, info: ValidationInfo) -> Any:
        """The nominal motors inherit every value the true ones give (not the scale)."""
        t = data.get("true", {})
        n = data.get("nominal", {})
        tm = t.get("motors", {}) if isinstance(t, dict) else {}
        if not isinstance(n, dict) or not isinstance(tm, dict):
            return data
        nm = n.get("motors", {})
        if not isinstance(nm, dict):
            return data
        if "v_max" in nm:
            fail("the controller's model has no supply limit (the drives are clipped at "
                 "[plant.true.motors] v_max): set it there, or drop the key",
                 key="nominal.motors.v_max")
        merged = {k: v for k, v in tm.items() if k != "scale"}
        merged.update(nm)
        merged["\0inherited"] = tuple(k for k in _GIVEN_FIELDS if k in tm)
        merged["\0explicit"] = nm
        return {**data, "nominal": {**n, "motors": merged}}


class SimulationSpec(ConfigModel):
    """[simulation]: run length, rates and numerical settings (without it: 10 s)."""

    duration: Annotated[PositiveNumber, Doc(default="10 without [simulation]; required in it")] = \
        Field(description="the simulated time [s]")
    dt_sim: PositiveNumber = Field(DT_SIM, description="the integrator step [s]")
    dt_control: PositiveNumber = Field(DT_CONTROL, description=(
        "the motion/force loop period [s] (a multiple of dt_sim)"))
    baumgarte_alpha: NonNegativeNumber = Field(BAUMGARTE, description="constraint stabilization rate [1/s]")
    residual_bound: PositiveNumber = Field(RESIDUAL_BOUND, description=(
        "the constraint residual [m, m/s] past which the run has diverged"))
    seed: Annotated[Integer, Doc(type="integer >= 0")] = Field(
        0, ge=0, description="seeds the [sensors] noise")
    log_every: Annotated[Integer, Doc(type="integer >= 1")] = Field(
        LOG_EVERY, ge=1, description="keep every n-th integrator step")
    engine: ENGINES_T = Field(DEFAULT_ENGINE, description="the simulation engine")  # type: ignore[arg-type]
    integrator: INTEGRATORS_T = Field(DEFAULT_INTEGRATOR, description="the integrator")  # type: ignore[arg-type]
    feasibility: Literal["refuse", "warn", "off"] = Field("refuse", description=(
        "the check before the run that the task fits the drives (supply voltage, rated current, "
        "the URDF's speed and effort limits) and the joints' position limits along the reference "
        "and at the start pose (mobman_pin/scenarios/feasibility.py): refuse a task that does "
        "not, warn and run it, or skip the check"))

    @model_validator(mode="before")
    @classmethod
    def _removed(cls, data: Any) -> Any:
        if isinstance(data, dict) and "dt_current" in data:
            fail("this key was removed: the drives' current loop is continuous: the armature "
                 "electrics are integrated implicitly with the mechanics (see docs/deviations.md),"
                 " so there is no current-loop period to set; delete this key", key="dt_current")
        return data

    @model_validator(mode="after")
    def _rates(self, info: ValidationInfo) -> SimulationSpec:
        if info.context and info.context.get("toml"):
            from mobman_pin.results.checks import check_run_size

            try:
                check_run_size(self.duration, self.dt_sim, self.log_every, _ROW_VALUES,
                               "simulation", None)
            except ScenarioError as e:
                fail(str(e).split(": ", 1)[1], key=e.key.removeprefix("simulation").lstrip(".")
                     or None)
        ratio = self.dt_control / self.dt_sim
        if abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio) or round(ratio) < 1:
            fail(f"must be a whole multiple of dt_sim = {self.dt_sim:g} s, got "
                 f"{self.dt_control:g} s", key="dt_control")
        return self

    @property
    def control_every(self) -> int:
        """Integrator steps per motion/force control period."""
        return round(self.dt_control / self.dt_sim)

    @property
    def n_steps(self) -> int:
        """Number of integrator steps."""
        return math.ceil(self.duration / self.dt_sim - 1e-9)


#: floats in one logged row, for the memory estimate before the robot is known (the paper
#: robot logs ~70; the runner checks again with the robot's own count)
_ROW_VALUES = 64


def _targets(v: Any, info: ValidationInfo) -> Any:
    if isinstance(v, tuple):
        return v
    return validate_nested(TargetsTable, v, "", info).bounds()


class Scenario(ConfigModel):
    """A scenario file (``mobman simulate FILE``).

    Only ``[robot] spec``, ``[contact]`` (frame, normal, offset) and ``[force] setpoint`` are
    required. ``plant_true`` and ``plant_nominal`` are the file's [plant.true] and
    [plant.nominal]; ``targets`` the bounds the run is judged by (by default the acceptance
    bounds); ``path`` and ``source_text`` the file read.
    """

    name: Annotated[String, Doc(default="the file's stem")] = Field(
        "scenario", description="the scenario's name")
    description: String = Field("", description="free text")
    robot: RobotSpec = Field(description="which robot to load")
    contact: ContactSpec = Field(description="the contact: a point of a frame on a plane")
    coordinates: CoordinatesSpec = Field(
        default_factory=CoordinatesSpec, description="the coordinate partition")
    trajectory: Annotated[Trajectory, Doc(default="hold the start pose")] = Field(
        default_factory=Trajectory, description=(
            "coordinate -> its desired signal. Without [coordinates] any coordinate may be named "
            "(the partition is then chosen with it moving); a motion coordinate left out holds "
            "its start value"))
    force: ForceProfile = Field(description="the desired contact force lambda_d [N]")
    initial: Annotated[InitialState, Doc(default='pose = "auto"')] = Field(
        default_factory=InitialState, description="the start state, or the task the start pose "
                                                  "is solved from")
    controller: Annotated[ControllerSpec, Doc(default='"robust" with gains = "auto"')] = Field(
        default_factory=ControllerSpec, description="the controller")
    plant: Plants = Field(default_factory=Plants, description="the true plant and the "
                                                              "controller's model")
    disturbance: Disturbance = Field(default_factory=Disturbance,
                                     description="generalized disturbance forces")
    simulation: Annotated[SimulationSpec, Doc(default="10 s at the defaults")] = Field(
        default_factory=lambda: SimulationSpec(duration=10.0),
        description="run length, rates and numerical settings")
    targets: Annotated[tuple[Bound, ...], BeforeValidator(_targets),
                       WithJsonSchema(inline_schema(TargetsTable)),
                       Doc(type="table", default="the default bounds")] = Field(
        DEFAULT_BOUNDS, description="the bounds the run is judged by "
                                                  "(mobman simulate prints its numbers beside "
                                                  "them)")
    sensors: SensorsSpec | None = Field(
        None, description="what the controller measures (default: the exact state)")
    path: Path | None = internal(None, "the file read, or None")
    source_text: str = internal("", "the TOML text as read")

    @file_validator
    @classmethod
    def _file(cls, data: Any, info: ValidationInfo) -> Any:
        """In a file: the name from the file's stem, the context of absent sections."""
        out = dict(data)
        ctx = info.context or {}
        out.setdefault("name", ctx.get("stem") or "scenario")
        ctx["initial_absent"] = "initial" not in data
        ctx["controller_absent"] = not data.get("controller")
        out.setdefault("initial", {})
        out.setdefault("controller", {})
        if "sensors" in out and isinstance(out["sensors"], dict) and not out["sensors"]:
            out["sensors"] = None
        return out

    @model_validator(mode="after")
    def _across(self, info: ValidationInfo) -> Scenario:
        """The rules between sections."""
        ctx = info.context or {}
        if not ctx.get("toml"):
            return self
        motion = self.coordinates.motion
        if motion:
            extra = [k for k in self.trajectory.coordinates if k not in motion]
            if extra:
                dep = [k for k in extra if k in self.coordinates.dependent]
                why = (f"{', '.join(dep)} is dependent (coordinates.dependent): it is solved from "
                       f"the contact and takes no signal; " if dep else "")
                fail(f"not a motion coordinate: {why}the motion coordinates are "
                     f"{', '.join(motion)} (or leave [coordinates] out: the partition is then "
                     f"chosen with the named coordinates moving)", key=f"trajectory.{extra[0]}")
        if self.sensors is not None:
            self.sensors.check_run(self.simulation)
        if self.robot.spec == "paper":
            for which, p in (("true", self.plant.true), ("nominal", self.plant.nominal)):
                m = p.motors
                if m.supply is not None and m.sizing == "auto":
                    fail("supply applies to sized drives only: the paper's robot has the paper's "
                         'motors (sizing = "auto"); give sizing = "urdf" to size its drives, or '
                         "v_max for a supply limit", key=f"plant.{which}.motors.supply")
        return self

    @property
    def plant_true(self) -> PlantSpec:
        """[plant.true]: the simulated robot."""
        return self.plant.true

    @property
    def plant_nominal(self) -> PlantSpec:
        """[plant.nominal]: the controller's model."""
        return self.plant.nominal

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some sections replaced (``plant_true=``, ``plant_nominal=`` too).

        Args:
            **changes: Field name -> new value (not validated again: give specs).

        Returns:
            The new scenario.
        """
        plants = {k: v for k in ("true", "nominal") if (v := changes.pop(f"plant_{k}", None)) is not None}
        if plants:
            changes["plant"] = self.plant.model_copy(update=plants)
        return self.model_copy(update=changes)

    def to_dict(self) -> dict[str, Any]:
        """The parsed scenario (defaults filled in) as plain JSON-ready data.

        The layout follows the TOML file: ``plant`` holds ``true`` and ``nominal``, and
        ``trajectory`` maps each motion coordinate to its signal.
        """
        out: dict[str, Any] = _plain(self)
        out.pop("source_text", None)
        out["targets"] = {"use_defaults": False,
                          **{b.name: {"metric": b.metric, "limit": b.limit, "after": b.after,
                                      "stat": b.stat} for b in self.targets}}
        return out

    def joint_names_used(self) -> dict[str, tuple[str, ...]]:
        """Every joint name the scenario uses, by dotted key."""
        return {
            "coordinates.independent": self.coordinates.independent,
            "coordinates.motion": self.coordinates.motion,
            "coordinates.dependent": self.coordinates.dependent,
            "trajectory": self.trajectory.coordinates,
            "robot.locked_joints": tuple(self.robot.locked_joints),
            "initial.position": tuple(self.initial.position),
            "initial.velocity": tuple(self.initial.velocity),
            "disturbance.forces": self.disturbance.joints,
            **{f"plant.{w}.{k}": tuple(getattr(getattr(self.plant, w), k))
               for w in ("true", "nominal") for k in ("link_mass_scale", "link_inertia_scale")},
        }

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
                    near = near_names(n, valid, n=3)
                    hint = f"did you mean {', '.join(map(repr, near))}? " if near else ""
                    raise ScenarioError(
                        key, f"unknown joint {n!r}; {hint}the robot's joints are "
                             f"{', '.join(valid)}", src
                    )
        if frame_names is not None:
            frames = list(frame_names)
            if self.contact.frame not in frames:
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
    from dataclasses import fields, is_dataclass

    from pydantic import BaseModel

    if isinstance(obj, BaseModel):
        return {str(k): _plain(v) for k, v in {**obj.__dict__,
                                                **(obj.__pydantic_extra__ or {})}.items()}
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
