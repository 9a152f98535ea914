"""Parsing scenario TOML into a :class:`~mobman_pin.scenarios.specs.Scenario`.

One function per section, each reading its keys through a checked
:class:`~mobman_pin.tables.Table`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from mobman_pin.defaults import (
    BAUMGARTE,
    DEFAULT_ENGINE,
    DEFAULT_INTEGRATOR,
    DT_CONTROL,
    DT_SIM,
    ENGINES,
    INTEGRATORS,
    LOG_EVERY,
    RESIDUAL_BOUND,
)
from mobman_pin.results.bounds import parse_bounds
from mobman_pin.scenarios.signals import (
    DISTURBANCE_KINDS,
    FORCE_KINDS,
    SIGNAL_KINDS,
    Disturbance,
    DisturbanceTerm,
    ForceProfile,
    SignalSpec,
    Trajectory,
)
from mobman_pin.scenarios.specs import (
    ContactSpec,
    ControllerSpec,
    CoordinatesSpec,
    InitialState,
    MotorSpec,
    PlantSpec,
    RobotSpec,
    Scenario,
    SimulationSpec,
)
from mobman_pin.tables import Numbers, Table, frozen, is_number, loads_toml, read_toml_file, show

if TYPE_CHECKING:
    from mobman_pin.plant.contact import FrictionSpec

__all__ = ["load_scenario", "parse_scenario"]

_MOTOR_FIELDS = ("L_a", "R_a", "K_e", "K_N", "G_r")


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Reads and checks a scenario file.

    Args:
        path: The TOML file.

    Returns:
        The scenario.

    Raises:
        ScenarioError: If the file is missing, is not TOML, passes a limit of
            :mod:`mobman_pin.tables` (its size: 1 MB unless ``MOBMAN_MAX_TOML_BYTES`` says
            otherwise; nesting, key length, integer range), or has an unknown key, a value of
            the wrong type or inconsistent values.
    """
    path = Path(path)
    return parse_scenario(read_toml_file(path, "scenario"), path=path)


def parse_scenario(text: str, *, path: str | os.PathLike[str] | None = None) -> Scenario:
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
    data = loads_toml(text, src, "scenario")
    top = Table(data, "", src)
    base_dir = p.parent if p is not None else Path.cwd()

    name = top.string("name", p.stem if p is not None else "scenario")
    description = top.string("description", "")
    robot = _robot(top.table("robot", required=True), base_dir)
    contact = _contact(top.table("contact", required=True))
    coords = _coordinates(top.table("coordinates"))
    trajectory = _trajectory(top.table("trajectory"), coords)
    force = _force(top.table("force", required=True))
    initial = _initial(top.table("initial"), absent=not top.has("initial"))
    controller = _controller(top.table("controller"))
    plant = top.table("plant")
    true_tbl = plant.table("true")
    plant_true = _plant(true_tbl, None)
    plant_nominal = _plant(plant.table("nominal"), plant_true.motors)
    plant.finish()
    disturbance = _disturbance(top.table("disturbance"))
    simulation = _simulation(top.table("simulation"), absent=not top.has("simulation"))
    targets = parse_bounds(top.table("targets"))
    sensors = None
    if top.has("sensors"):  # the sensor models load only for a scenario that uses them
        from mobman_pin.plant.sensors import parse_sensors

        sensors = parse_sensors(top.table("sensors"), simulation)
    top.finish()
    return Scenario(
        name=name, description=description, robot=robot, contact=contact, coordinates=coords,
        trajectory=trajectory, force=force, initial=initial, controller=controller,
        plant_true=plant_true, plant_nominal=plant_nominal, disturbance=disturbance,
        simulation=simulation, path=p, source_text=text, targets=targets, sensors=sensors,
    )


def _robot(t: Table, base_dir: Path) -> RobotSpec:
    spec = t.string("spec")
    urdf = None
    from mobman_pin.exceptions import URDFError
    from mobman_pin.robot.registry import resolve_erd

    try:
        erd = resolve_erd(spec) if spec.lower().endswith(".urdf") else None
    except URDFError as e:
        t.error("spec", str(e))
    if erd is not None:
        urdf = erd
        if not urdf.is_file():
            t.error("spec", f"URDF file not found in example-robot-data: {urdf}")
    elif spec.lower().endswith(".urdf"):
        urdf = (base_dir / spec).resolve()
        if not urdf.is_file():
            t.error("spec", f"URDF file not found: {urdf}")
    wheel_radius = t.optional_number("wheel_radius", positive=True)
    locked = t.number_map("locked_joints")
    wheels = t.names("wheel_joints", [])
    if wheels and len(wheels) != 2:
        t.error("wheel_joints", f"expected two joint names [left, right], got {list(wheels)}")
    prefixes = t.names("locked_prefixes", [])
    bad = [x for x in prefixes if not x.strip()]
    if bad:
        t.error("locked_prefixes", "an empty prefix would lock every joint; give name prefixes "
                                   'such as "arm_left_"')
    srdf = None
    if t.has("srdf"):
        srdf = (base_dir / t.string("srdf")).resolve()
        if not srdf.is_file():
            t.error("srdf", f"SRDF file not found: {srdf}")
    t.finish()
    return RobotSpec(spec=spec, urdf_path=urdf, wheel_radius=wheel_radius,
                     locked_joints=frozen(locked), wheel_joints=tuple(wheels),
                     locked_prefixes=tuple(prefixes), srdf=srdf)


def _contact(t: Table) -> ContactSpec:
    frame = t.string("frame")
    normal = np.array(t.vector("normal", 3))
    offset = t.number("offset")
    point = t.vector("point", 3, [0.0, 0.0, 0.0])
    unilateral = _flag(t, "unilateral")
    friction = _friction(t.table("friction")) if t.has("friction") else None
    n, norm = _unit_normal(t, normal)
    t.finish()
    c = offset / norm
    if not np.isfinite(c):
        t.error("offset", f"offset / |normal| = {offset:g} / {norm:g} is not a finite number: "
                          f"give the normal with components near 1")
    return ContactSpec(frame=frame, normal=(float(n[0]), float(n[1]), float(n[2])),
                       offset=float(c), point=point,  # type: ignore[arg-type]
                       unilateral=unilateral, friction=friction)


def _unit_normal(t: Table, normal: np.ndarray) -> tuple[np.ndarray, float]:
    """The unit normal and |normal|; a normal below 1e-12 is zero.

    The normal is scaled by its largest component first (no overflow for 1e200, no underflow
    for 1e-200).
    """
    big = float(np.max(np.abs(normal)))
    if big == 0.0:
        t.error("normal", "the plane normal must not be zero")
    scaled = normal / big
    norm = big * float(np.linalg.norm(scaled))
    if norm < 1e-12:
        t.error("normal", f"the plane normal {normal.tolist()} is zero (length {norm:.3g}, "
                          f"below 1e-12): give a nonzero direction")
    return scaled / np.linalg.norm(scaled), norm


def _flag(t: Table, name: str) -> bool:
    value = t.raw(name, False)
    if not isinstance(value, bool):
        t.error(name, f"expected true or false, got {show(value)}")
    return value


def _friction(t: Table) -> FrictionSpec:
    from mobman_pin.plant.contact import FrictionSpec

    spec = FrictionSpec(mu=t.number("mu", 0.0, nonnegative=True),
                        viscous=t.number("viscous", 0.0, nonnegative=True),
                        v_eps=t.number("v_eps", 1e-3, positive=True))
    t.finish()
    return spec


def _coordinates(t: Table) -> CoordinatesSpec:
    if not t.data:  # no [coordinates]: the model chooses them at the start pose
        t.finish()
        return CoordinatesSpec(independent=(), motion=())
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
    max_condition = t.number("max_condition", CoordinatesSpec.max_condition, positive=True)
    if max_condition < 10:
        t.error("max_condition", f"expected a condition number >= 10, got {max_condition:g}")
    t.finish()
    return CoordinatesSpec(independent=independent, motion=motion, dependent=dependent,
                           max_condition=max_condition)


def _trajectory(t: Table, coords: CoordinatesSpec) -> Trajectory:
    """[trajectory]: one signal per named coordinate; the coordinates left out hold their start.

    Without [coordinates] the keys name any coordinates of the robot (checked once it is
    loaded): the partition is then chosen with them among the motion coordinates
    (:func:`~mobman_pin.scenarios.auto.resolve_task`).
    """
    if not t.data:  # no [trajectory]: hold the start pose
        t.finish()
        return Trajectory(coordinates=(), signals=())
    if coords.motion:
        extra = [k for k in t.data if k not in coords.motion]
        if extra:
            dep = [k for k in extra if k in coords.dependent]
            why = (f"{', '.join(dep)} is dependent (coordinates.dependent): it is solved from the "
                   f"contact and takes no signal; " if dep else "")
            t.error(extra[0], f"not a motion coordinate: {why}the motion coordinates are "
                              f"{', '.join(coords.motion)} (or leave [coordinates] out: the "
                              f"partition is then chosen with the named coordinates moving)")
    names, signals = [], []
    for joint in list(t.data):
        s = t.table(joint, required=True)
        kind = s.string("kind", choices=SIGNAL_KINDS)
        if kind == "constant":
            # without a value: the coordinate's start value
            sig = SignalSpec(kind=kind, offset=s.optional_number("value"))
        elif kind == "move":
            sig = SignalSpec(kind=kind, by=s.number("by"),
                             duration=s.number("duration", positive=True),
                             start=s.number("start", 0.0, nonnegative=True),
                             offset=s.optional_number("offset"))
        else:
            sig = SignalSpec(
                kind=kind, amplitude=s.number("amplitude"), omega=s.number("omega"),
                phase=s.number("phase", 0.0), offset=s.number("offset", 0.0),
                ramp=(s.number("ramp", nonnegative=True) if s.has("ramp") else None),
            )
        s.finish()
        names.append(joint)
        signals.append(sig)
    t.finish()
    return Trajectory(coordinates=tuple(names), signals=tuple(signals))


def _force(t: Table) -> ForceProfile:
    kind = t.string("kind", "constant", choices=FORCE_KINDS)
    setpoint = t.number("setpoint")
    if setpoint < 0:
        t.error("setpoint", f"the desired force {setpoint:g} N is negative: the surface cannot "
                            "pull the end effector; give a pressing force >= 0 N")
    if kind != "constant" and t.has("initial") and is_number(t.data["initial"]) \
            and t.data["initial"] < 0:
        t.error("initial", f"the initial desired force {t.data['initial']:g} N is negative: the "
                           "surface cannot pull the end effector; give a force >= 0 N")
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


_TASK_KEYS = ("base", "contact_point", "approach", "tool_axis")


def _initial(t: Table, absent: bool = False) -> InitialState:
    task = [k for k in _TASK_KEYS if t.has(k)]
    pose = t.string("pose", "auto" if (absent or task) else "joints",
                    choices=("joints", "auto"))
    if task and pose != "auto":
        t.error(task[0], 'is a key of the automatic start pose: set pose = "auto" (or drop it)')
    base = tuple(t.vector("base", 3)) if t.has("base") else None
    cp = tuple(t.vector("contact_point", 3)) if t.has("contact_point") else None
    ap = tuple(t.vector("approach", 3)) if t.has("approach") else None
    if ap is not None and float(np.linalg.norm(ap)) < 1e-12:
        t.error("approach", "the approach direction must not be zero")
    axis: str | tuple[float, ...] = "auto"
    if t.has("tool_axis"):
        raw = t.raw("tool_axis")
        if isinstance(raw, str):
            if raw.strip().lower().lstrip("+-") not in ("x", "y", "z", "auto"):
                t.error("tool_axis", f'expected "auto", "x", "y", "z" (optionally signed) or a '
                                     f"3-vector, got {raw!r}")
            axis = raw
        else:
            axis = tuple(t.vector("tool_axis", 3))
    allow: list[tuple[str, str]] = []
    raw_allow = t.raw("allow_collisions", [])
    if not isinstance(raw_allow, list) or not all(
            isinstance(x, list) and len(x) == 2 and all(isinstance(y, str) for y in x)
            for x in raw_allow):
        t.error("allow_collisions", f'expected a list of link-name pairs such as '
                                    f'[["link_a", "link_b"]], got {show(raw_allow)}')
    allow = [(str(a), str(b)) for a, b in raw_allow]
    st = InitialState(position=frozen(t.number_map("position")),
                      velocity=frozen(t.number_map("velocity")), pose=pose, base=base,
                      contact_point=cp, approach=ap, tool_axis=axis,
                      allow_collisions=tuple(allow))
    t.finish()
    return st


_AUTO_KEYS = ("bandwidth", "damping", "fastest_mode", "contact_stiffness")


def _controller(t: Table) -> ControllerSpec:
    name = t.string("name", "robust")
    gains: dict[str, Numbers] = {}
    auto_gains: list[str] = []
    if not t.has("gains") and not t.data:
        auto_gains = ["*"]  # no [controller] at all: the robust controller, gains sized
    if t.has("gains") and isinstance(t.data["gains"], str):
        if t.data["gains"] != "auto":
            t.error("gains", f'expected a table of gains or "auto", got {t.data["gains"]!r}')
        t.used.add("gains")
        auto_gains = ["*"]
    else:
        g = t.table("gains")
        for k in list(g.data):
            if g.data[k] == "auto":
                g.used.add(k)
                auto_gains.append(k)
                continue
            gains[k] = cast(Numbers, g.numbers(k))
        g.finish()
    a = t.table("auto")
    auto = {k: a.number(k, positive=True) for k in _AUTO_KEYS if a.has(k)}
    a.finish()
    if auto and not auto_gains:
        t.error("auto", 'sizes the gains: give gains = "auto" or some gains as "auto"')
    o = t.table("options")
    options: dict[str, str | bool | float | int] = {}
    for k, v in o.data.items():
        o.used.add(k)
        if not isinstance(v, (str, bool, int, float)):
            o.error(k, f"expected a string, boolean or number, got {show(v)}")
        options[k] = v
    # user code: a time limit on each update [s], and whether a file may be outside the folder
    update_limit = t.optional_number("update_limit_s", positive=True)
    allow_outside = _flag(t, "allow_outside")
    t.finish()
    return ControllerSpec(name=name, gains=frozen(gains), options=frozen(options),
                          auto_gains=tuple(auto_gains), auto=frozen(auto),
                          update_limit_s=update_limit, allow_outside=allow_outside)


def _plant(t: Table, inherit: MotorSpec | None) -> PlantSpec:
    mass = t.number("mass_scale", 1.0, positive=True)
    inertia = t.number("inertia_scale", 1.0, positive=True)
    links: dict[str, Mapping[str, float]] = {}
    for key in ("link_mass_scale", "link_inertia_scale"):
        sub = t.table(key)
        links[key] = frozen({j: sub.number(j, positive=True) for j in list(sub.data)})
    m = t.table("motors")
    base = inherit if inherit is not None else MotorSpec()
    values: dict[str, Any] = {}
    for k in _MOTOR_FIELDS:
        values[k] = m.numbers(k, getattr(base, k), positive=True)
    values["v_max"] = m.numbers("v_max", base.v_max, positive=True)
    values["J_m"] = m.numbers("J_m", base.J_m)
    given = tuple(sorted({*base.given, *(k for k in (*_MOTOR_FIELDS, "v_max", "J_m")
                                         if m.has(k))}))
    values["sizing"] = m.string("sizing", base.sizing, choices=("auto", "urdf", "paper"))
    values["supply"] = m.optional_number("supply", positive=True) if m.has("supply") \
        else base.supply
    values["given"] = given
    if values["J_m"] is not None and min(np.atleast_1d(values["J_m"])) < 0:
        m.error("J_m", f"rotor inertias must be >= 0 kg m^2, got {values['J_m']!r}")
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
    motors = MotorSpec(scale=frozen(scale), **values)
    return PlantSpec(mass_scale=mass, inertia_scale=inertia, motors=motors, **links)


def _disturbance(t: Table) -> Disturbance:
    raw = t.raw("forces", [])
    if not isinstance(raw, list):
        t.error("forces", f"expected a list of tables, got {show(raw)}")
    terms = []
    for i, item in enumerate(raw):
        d = Table(item, f"{t.path('forces')}[{i}]", t.source)
        terms.append(DisturbanceTerm(
            joint=d.string("joint"), amplitude=d.number("amplitude"),
            omega=d.number("omega", 1.0), phase=d.number("phase", 0.0),
            kind=d.string("kind", "sin", choices=DISTURBANCE_KINDS),
        ))
        d.finish()
    t.finish()
    return Disturbance(forces=tuple(terms))


_REMOVED_KEYS = {
    "dt_current": "the drives' current loop is continuous: the armature electrics are integrated "
                  "implicitly with the mechanics (see docs/deviations.md), so there is no current-"
                  "loop period to set; delete this key",
}


#: the simulation engines and integrators a scenario may ask for


#: floats in one logged row, for the memory estimate before the robot is known (the paper
#: robot logs ~70; the runner checks again with the robot's own count)
_ROW_VALUES = 64


def _simulation(t: Table, absent: bool = False) -> SimulationSpec:
    for key, why in _REMOVED_KEYS.items():
        if t.has(key):
            t.error(key, f"this key was removed: {why}")
    spec = SimulationSpec(
        # no [simulation] at all (a minimal scenario): 10 s; a table must say how long
        duration=t.number("duration", 10.0, positive=True) if absent
        else t.number("duration", positive=True),
        dt_sim=t.number("dt_sim", DT_SIM, positive=True),
        dt_control=t.number("dt_control", DT_CONTROL, positive=True),
        baumgarte_alpha=t.number("baumgarte_alpha", BAUMGARTE, nonnegative=True),
        residual_bound=t.number("residual_bound", RESIDUAL_BOUND, positive=True),
        seed=t.integer("seed", 0, minimum=0),
        log_every=t.integer("log_every", LOG_EVERY, minimum=1),
        engine=t.string("engine", DEFAULT_ENGINE, choices=ENGINES),
        integrator=t.string("integrator", DEFAULT_INTEGRATOR, choices=INTEGRATORS),
    )
    from mobman_pin.results.checks import check_run_size

    check_run_size(spec.duration, spec.dt_sim, spec.log_every, _ROW_VALUES, t.key, t.source)
    ratio = spec.dt_control / spec.dt_sim
    if abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio) or round(ratio) < 1:
        t.error("dt_control", f"must be a whole multiple of dt_sim = {spec.dt_sim:g} s, "
                              f"got {spec.dt_control:g} s")
    t.finish()
    return spec
