"""Every key of the scenario and campaign files is used or refused (issue 29, point 2).

The keys come from the model (:func:`mobman_pin.scenarios.schema.scenario_keys`; the campaign's
from :class:`mobman_pin.campaigns.model.CampaignFile` and its distributions), their placeholders
(``<plant>``, ``<coordinate>``, ``<bound>``, ``forces[]``, ...) made concrete. For every key,
:data:`CASES` names a small base scenario and the non-default value it sets there; the run is
then either refused (a :class:`~mobman_pin.exceptions.ScenarioError` whose ``key`` is that
dotted key) or differs from the base run: its logged signals, its summary (less what writes the
scenario back: ``scenario``, ``seed``, ``rates``, ``plane``, the robot's recipe, and the wall
clock and versions), its warnings, or the error it stopped with. A base run repeated is
identical to the bit (a test checks it), so the runs are compared exactly. A key of the model
without a case fails :func:`test_every_key_has_a_case`: a new key cannot go untested.

:data:`CANNOT` holds settings in which a key cannot take effect (a prefix or a link that matches
nothing, a supply voltage on motors that are not sized, ...): each must be refused, or warned
about, naming the key.

A campaign is checked at the parse level (each of its runs is a scenario run): a key changes
what the campaign makes (its runs, their scenario texts, their bounds, the run folders kept) or
is refused; every registered parameter path reaches the scenario.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mobman_pin.exceptions import MobmanError, ScenarioError, StartPoseError
from mobman_pin.resources import urdf_dir
from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.runner import run_scenario
from mobman_pin.scenarios.schema import scenario_keys

try:  # the TOML writer the campaigns use
    from tomli_w import dumps as toml_dumps
except ImportError:  # pragma: no cover - before tomli-w is a dependency
    from mobman_pin.campaigns import toml_dumps

ROOT = Path(__file__).resolve().parents[1]

# ----------------------------------------------------------------------------- the model's keys

#: placeholders of the model -> the concrete names the cases use
CONCRETE = {
    "<plant>": ("true", "nominal"),
    "<coordinate>": ("base_y",),
    "<bound>": ("force", "mine"),  # a default bound overridden, a new one
    "forces[]": ("forces[0]",),
}
#: the type of a key whose value is a table of keys of their own (tested through them)
_CONTAINER_TYPES = ("table", "list of table", "list of tables")


def _expand(table: str, concrete: dict[str, tuple[str, ...]] = CONCRETE) -> list[str]:
    """The concrete names of a dotted table with placeholders."""
    out = [""]
    for part in table.split(".") if table else []:
        out = [f"{o}.{c}" if o else c for o in out for c in concrete.get(part, (part,))]
    return out


def _leaf_keys(infos: list[tuple[str, str, str]],
               concrete: dict[str, tuple[str, ...]] = CONCRETE) -> list[str]:
    """The leaf keys of (table, key, type) entries, dotted, their placeholders made concrete.

    A key whose value is a table of keys listed themselves (a container) is left out.
    """
    tables = {t for t, _, _ in infos}
    keys: list[str] = []
    for table, key, kind in infos:
        own = f"{table}.{key}" if table else key
        if kind in _CONTAINER_TYPES and any(t in (own, own + "[]") or t.startswith(own + ".")
                                            for t in tables):
            continue  # a table of keys: covered by them
        assert not key.startswith("<"), f"{own}: a placeholder key without its table"
        keys += [f"{t}.{key}" if t else key for t in _expand(table, concrete)]
    return keys


def model_keys() -> list[str]:
    """Every leaf key of the scenario model, dotted, its placeholders made concrete."""
    return _leaf_keys([(k.table, k.key, k.type) for k in scenario_keys()])


SENSOR_CHANNELS = [k.key for k in scenario_keys() if k.table == "sensors"]


# ---------------------------------------------------------------------------------- the bases

DURATION = 0.1  # [s] of every base run (200 steps of the paper's 0.5 ms)
Files = dict[str, str | Callable[[], str]]  # written beside a scenario: relative path -> text


def _paper() -> dict:
    doc = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text(encoding="utf-8"))
    doc["simulation"]["duration"] = DURATION
    return doc


_SIMPLE_TAIL = {"force": {"setpoint": 10.0}, "simulation": {"duration": 0.05}}
#: the minimal scenario of an arm on the shipped base: start pose, coordinates and gains automatic
_UR5 = {"robot": {"spec": "ur5"},
        "contact": {"frame": "tool0", "normal": [0.0, 0.0, 1.0], "offset": 0.45},
        **_SIMPLE_TAIL}
_TIAGO = {"robot": {"spec": "tiago"},
          "contact": {"frame": "arm_tool_link", "normal": [0.0, 0.0, 1.0], "offset": 0.65},
          **_SIMPLE_TAIL}
#: the link pairs that meet in the start poses of "ur5_collides" (allowed, one is found)
_UR5_TOUCHING = [*(["base_link", f"{link}_link"] for link in (
    "forearm", "wrist_1", "wrist_2", "wrist_3", "upper_arm", "ee")),
    ["ur5_base_link", "forearm_link"], ["ur5_base_link", "wrist_1_link"]]
_UR5_INDEPENDENT = ["base_x", "base_theta", "shoulder_pan_joint", "shoulder_lift_joint",
                    "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]

#: a controller file: the pd controller's laws, its update run in Python (so it is timed)
_PY_CONTROLLER = '''\
from mobman_pin.control import Controller
from mobman_pin.controllers import CONTROLLERS


class Slow(Controller):
    name = "slow"

    def __init__(self, **kwargs):
        self.inner = CONTROLLERS["pd"]()

    def reset(self, nominal, t0=0.0):
        super().reset(nominal, t0)
        self.inner.reset(nominal, t0)

    def update(self, meas, ref):
        return self.inner.update(meas, ref)
'''


@dataclasses.dataclass(frozen=True)
class Base:
    """A base scenario: its document, changes on it, and the files beside it.

    ``fails``: the error the base stops with (its cases' key lifts it), or None.
    """

    doc: Callable[[], dict]
    set: dict[str, Any] = dataclasses.field(default_factory=dict)
    files: Files = dataclasses.field(default_factory=dict)
    fails: type[MobmanError] | None = None

    def build(self) -> dict:
        doc = copy.deepcopy(self.doc())
        for key, value in self.set.items():
            _set(doc, key, value)
        return doc


BASES: dict[str, Base] = {
    "paper": Base(_paper),
    "paper_move": Base(_paper, {"trajectory.base_y": {"kind": "move", "by": 0.3,
                                                       "duration": 0.08}}),
    "paper_constant": Base(_paper, {"trajectory.base_y": {"kind": "constant"}}),
    "paper_step": Base(_paper, {"force": {"kind": "step", "setpoint": 10.0, "time": 0.05}}),
    "paper_ramp": Base(_paper, {"force": {"kind": "ramp", "setpoint": 10.0, "duration": 0.06}}),
    "paper_friction": Base(_paper, {"contact.friction": {"mu": 0.3}}),
    "paper_sized": Base(_paper, {"plant.true.motors": {"sizing": "urdf"}}),
    "paper_targets": Base(_paper, {"targets": {"force": {"after": 0.0}, "mine": {
        "metric": "force_error", "limit": 1.0, "after": 0.0}}}),
    "paper_noise": Base(_paper, {"sensors.encoders.noise_std": 1e-3}),
    "paper_counts": Base(_paper, {"sensors.encoders.counts_per_rev": 256}),
    # each sensor channel present and exact (its keys' cases then differ by their value only)
    **{f"paper_{ch}": Base(_paper, {f"sensors.{ch}": {}}) for ch in SENSOR_CHANNELS},
    "paper_no_force_bound": Base(_paper, {"targets.force.enabled": False}),
    "paper_pose_external": Base(_paper, {"sensors.pose.source": "external"}),
    "paper_differentiated": Base(_paper, {"sensors.velocity.kind": "differentiated"}),
    "paper_py": Base(_paper, {"controller": {"name": "slow.py:Slow"}},
                     {"slow.py": _PY_CONTROLLER}),
    "paper_outside": Base(_paper, {"controller": {"name": "../shared/slow.py:Slow"}},
                          {"../shared/slow.py": _PY_CONTROLLER}, ScenarioError),
    "ur5": Base(lambda: copy.deepcopy(_UR5)),
    "ur5_joints": Base(lambda: copy.deepcopy(_UR5), {"initial.pose": "joints"}),
    # a contact point so near the base that every start pose meeting the task collides
    "ur5_collides": Base(lambda: copy.deepcopy(_UR5), {
        "contact.offset": 0.2, "initial.contact_point": [0.25, 0.0, 0.2]}, fails=StartPoseError),
    "ur5_coordinates": Base(lambda: copy.deepcopy(_UR5), {"coordinates": {  # the automatic ones
        "independent": _UR5_INDEPENDENT,
        "motion": [j for j in _UR5_INDEPENDENT if j != "shoulder_lift_joint"],
        "dependent": ["shoulder_lift_joint"]}}),
    "tiago": Base(lambda: copy.deepcopy(_TIAGO)),
    "tiago_encoders": Base(lambda: copy.deepcopy(_TIAGO), {"sensors.encoders": {}}),
}


def _paper_urdf_heavier() -> str:
    """The paper robot's URDF with its first mass 1.5 times heavier."""
    text = (urdf_dir() / "paper_robot.urdf").read_text(encoding="utf-8")
    m = re.search(r'<mass\s+value="([^"]+)"', text)
    assert m, "test setup: the paper URDF has no <mass value=...>"
    return text[:m.start(1)] + repr(1.5 * float(m.group(1))) + text[m.end(1):]


# ---------------------------------------------------------------------------------- the cases


@dataclasses.dataclass(frozen=True)
class Case:
    """A key set to a non-default value on a base: the run must change or be refused.

    ``set`` maps dotted keys to values (the key under test and the keys it needs, e.g. the
    ``time`` of a step); ``files`` are written beside the scenario (a path relative to its
    folder -> the text, or a function giving it). ``recorded``: a key of free
    text whose only effect is to be recorded in the run's summary (its ``scenario`` entry).
    """

    base: str
    set: dict[str, Any]
    files: Files = dataclasses.field(default_factory=dict)
    recorded: bool = False


def _k(base: str, **kw: Any) -> Case:
    """A case setting keys given as keyword arguments with ``__`` for ``.``."""
    return Case(base, {k.replace("__", "."): v for k, v in kw.items()})


_MOTOR_VALUES = {"L_a": 0.006, "R_a": 3.0, "K_e": 0.03, "K_N": 0.012, "G_r": 90.0,
                 "v_max": 50.0, "J_m": 1e-5}


def _plant_cases(plant: str) -> dict[str, Case]:
    p = f"plant.{plant}"
    out = {
        f"{p}.mass_scale": Case("paper", {f"{p}.mass_scale": 1.2}),
        f"{p}.inertia_scale": Case("paper", {f"{p}.inertia_scale": 1.5}),
        f"{p}.link_mass_scale": Case("paper", {f"{p}.link_mass_scale": {"arm_joint1": 1.5}}),
        f"{p}.link_inertia_scale": Case("paper", {f"{p}.link_inertia_scale":
                                                  {"arm_joint1": 1.5}}),
        f"{p}.motors.sizing": Case("paper", {f"{p}.motors": {"sizing": "urdf"}}),
        # the supply of drives sized from the URDF (nominal inherits the true sizing)
        f"{p}.motors.supply": Case("paper_sized", {f"{p}.motors.supply": 24.0}),
        f"{p}.motors.scale": Case("paper", {f"{p}.motors.scale": 0.7}),
    }
    out |= {f"{p}.motors.{k}": Case("paper", {f"{p}.motors.{k}": v})
            for k, v in _MOTOR_VALUES.items()}
    # one factor changed against the nominal's 0.8 on L_a, R_a, K_e, K_N
    base_scale = {"L_a": 0.8, "R_a": 0.8, "K_e": 0.8, "K_N": 0.8} if plant == "nominal" else {}
    for k in ("L_a", "R_a", "K_e", "K_N", "G_r"):
        out[f"{p}.motors.scale.{k}"] = Case("paper", {f"{p}.motors.scale": {**base_scale,
                                                                          k: 0.7}})
    return out


_TRAJ = "trajectory.base_y"

CASES: dict[str, Case] = {
    "name": Case("paper", {"name": "renamed"}, recorded=True),
    "description": Case("paper", {"description": "another text"}, recorded=True),
    # [robot]
    "robot.spec": Case("paper", {"robot.spec": "heavier.urdf"},
                       {"heavier.urdf": _paper_urdf_heavier}),
    "robot.wheel_radius": _k("ur5", robot__wheel_radius=0.2),
    "robot.locked_joints": _k("ur5", robot__locked_joints={"wrist_3_joint": 0.5}),
    "robot.locked_prefixes": _k("ur5", robot__locked_prefixes=["wrist_3"]),
    "robot.wheel_joints": _k("paper", robot__wheel_joints=["wheel_right", "wheel_left"]),
    "robot.srdf": Case("ur5_collides", {"robot.srdf": "ur5.srdf"}, {"ur5.srdf": "".join(
        ['<robot name="ur5">', *(f'<disable_collisions link1="{a}" link2="{b}" reason="test"/>'
                                 for a, b in _UR5_TOUCHING), "</robot>\n"])}),
    # [contact]
    "contact.frame": _k("ur5", contact__frame="wrist_3_link"),
    "contact.normal": _k("ur5", contact__normal=[0.1, 0.0, 1.0]),
    "contact.offset": _k("paper", contact__offset=0.75),
    "contact.point": _k("paper", contact__point=[0.0, 0.0, 0.02]),
    "contact.unilateral": _k("tiago", contact__unilateral=True),
    "contact.friction.mu": _k("paper", contact__friction__mu=0.3),
    "contact.friction.viscous": _k("paper", contact__friction__viscous=5.0),
    "contact.friction.v_eps": _k("paper_friction", contact__friction__v_eps=0.1),
    # [coordinates] on the ur5, whose automatic partition is _UR5_INDEPENDENT, shoulder_lift
    # dependent
    "coordinates.independent": Case("ur5", {"coordinates": {
        "independent": ["base_y", *_UR5_INDEPENDENT[1:]],
        "motion": ["base_y", *(j for j in _UR5_INDEPENDENT[1:] if j != "shoulder_lift_joint")]}}),
    "coordinates.motion": Case("ur5", {"coordinates": {
        "independent": _UR5_INDEPENDENT,
        "motion": [j for j in _UR5_INDEPENDENT if j != "elbow_joint"],
        "dependent": ["elbow_joint"]}}),
    "coordinates.dependent": Case("ur5", {"coordinates": {
        "independent": _UR5_INDEPENDENT,
        "motion": [j for j in _UR5_INDEPENDENT if j != "wrist_1_joint"],
        "dependent": ["wrist_1_joint"]}}),
    # the ur5's wheel block has a condition number of 14 at its start pose
    "coordinates.max_condition": _k("ur5_coordinates", coordinates__max_condition=10.0),
    # [trajectory.<coordinate>]
    f"{_TRAJ}.kind": Case("paper", {f"{_TRAJ}.kind": "cosine_ramp"}),
    f"{_TRAJ}.amplitude": Case("paper", {f"{_TRAJ}.amplitude": 1.0}),
    f"{_TRAJ}.omega": Case("paper", {f"{_TRAJ}.omega": 2.0}),
    f"{_TRAJ}.phase": Case("paper", {f"{_TRAJ}.phase": 0.5}),
    f"{_TRAJ}.offset": Case("paper", {f"{_TRAJ}.offset": 0.1}),
    f"{_TRAJ}.ramp": Case("paper", {f"{_TRAJ}.ramp": 0.05}),
    f"{_TRAJ}.by": Case("paper_move", {f"{_TRAJ}.by": 0.5}),
    f"{_TRAJ}.duration": Case("paper_move", {f"{_TRAJ}.duration": 0.05}),
    f"{_TRAJ}.start": Case("paper_move", {f"{_TRAJ}.start": 0.02}),
    f"{_TRAJ}.value": Case("paper_constant", {f"{_TRAJ}.value": 2.1}),
    # [force]
    "force.kind": _k("paper", force__kind="step", force__time=0.05),
    "force.setpoint": _k("paper", force__setpoint=5.0),
    "force.initial": _k("paper_step", force__initial=5.0),
    "force.time": _k("paper_step", force__time=0.03),
    "force.start": _k("paper_ramp", force__start=0.02),
    "force.duration": _k("paper_ramp", force__duration=0.03),
    # [initial]
    "initial.position": _k("paper", initial__position__base_y=2.2),
    "initial.velocity": _k("paper", initial__velocity={"base_y": 0.3}),
    "initial.pose": _k("ur5", initial__pose="joints"),
    "initial.base": _k("ur5", initial__base=[0.2, 0.1, 0.3]),
    "initial.contact_point": _k("ur5", initial__contact_point=[0.6, 0.1, 0.45]),
    "initial.approach": _k("ur5", initial__approach=[0.2, 0.0, -1.0]),
    "initial.tool_axis": _k("ur5", initial__tool_axis="-z"),
    "initial.allow_collisions": _k("ur5_collides", initial__allow_collisions=_UR5_TOUCHING),
    # [controller]
    "controller.name": _k("paper", controller__name="nonrobust"),
    "controller.gains": _k("paper", controller__gains__K_d=5.0),
    "controller.options": _k("paper", controller__options__force_law="printed"),
    "controller.update_limit_s": _k("paper_py", controller__update_limit_s=1e-9),
    "controller.allow_outside": _k("paper_outside", controller__allow_outside=True),
    # (gains = "auto" is the ur5's default without [controller], written out)
    "controller.auto.bandwidth": _k("ur5", controller__gains="auto",
                                    controller__auto__bandwidth=5.0),
    "controller.auto.damping": _k("ur5", controller__gains="auto",
                                  controller__auto__damping=0.5),
    "controller.auto.fastest_mode": _k("ur5", controller__gains="auto",
                                       controller__auto__fastest_mode=100.0),
    "controller.auto.contact_stiffness": _k("ur5", controller__gains="auto",
                                            controller__auto__contact_stiffness=1e4),
    # [plant.true], [plant.nominal]
    **_plant_cases("true"),
    **_plant_cases("nominal"),
    # [[disturbance.forces]]
    "disturbance.forces[0].joint": _k("paper", **{"disturbance__forces[0]__joint": "base_theta"}),
    "disturbance.forces[0].amplitude": _k("paper", **{"disturbance__forces[0]__amplitude": 5.0}),
    "disturbance.forces[0].omega": _k("paper", **{"disturbance__forces[0]__omega": 3.0}),
    "disturbance.forces[0].phase": _k("paper", **{"disturbance__forces[0]__phase": 0.5}),
    "disturbance.forces[0].kind": _k("paper", **{"disturbance__forces[0]__kind": "cos"}),
    # [simulation]
    "simulation.duration": _k("paper", simulation__duration=0.12),
    "simulation.dt_sim": _k("paper", simulation__dt_sim=2.5e-4),
    "simulation.dt_control": _k("paper", simulation__dt_control=1e-3),
    "simulation.baumgarte_alpha": _k("paper", simulation__baumgarte_alpha=5.0),
    "simulation.residual_bound": _k("paper", simulation__residual_bound=1e-18),
    "simulation.seed": _k("paper_noise", simulation__seed=7),
    "simulation.log_every": _k("paper", simulation__log_every=5),
    "simulation.engine": _k("paper", simulation__engine="python"),
    "simulation.integrator": _k("paper", simulation__integrator="heun"),
    "simulation.feasibility": _k("paper", simulation__feasibility="off"),
    # [targets]
    "targets.use_defaults": _k("paper", targets__use_defaults=False),
    "targets.force.metric": _k("paper_targets", targets__force__metric="force_error"),
    "targets.force.limit": _k("paper_targets", targets__force__limit=0.5),
    "targets.force.after": _k("paper", targets__force__after=0.0),
    "targets.force.stat": _k("paper_targets", targets__force__stat="rms"),
    "targets.force.enabled": _k("paper", targets__force__enabled=False),
    "targets.mine.metric": _k("paper_targets", targets__mine__metric="tracking_error"),
    "targets.mine.limit": _k("paper_targets", targets__mine__limit=0.01),
    "targets.mine.after": _k("paper_targets", targets__mine__after=0.05),
    "targets.mine.stat": _k("paper_targets", targets__mine__stat="final"),
    "targets.mine.enabled": _k("paper", targets__mine__enabled=False),  # no such default
    # [sensors.<channel>]
    "sensors.encoders.counts_per_rev": _k("paper_encoders", sensors__encoders__counts_per_rev=4096),
    "sensors.encoders.linear_resolution": _k("tiago_encoders", sensors__encoders__linear_resolution=1e-3),
    "sensors.encoders.noise_std": _k("paper_encoders", sensors__encoders__noise_std=1e-3),
    "sensors.encoders.linear_noise_std": _k("tiago_encoders", sensors__encoders__linear_noise_std=1e-3),
    "sensors.encoders.delay": _k("paper_encoders", sensors__encoders__delay=2),
    "sensors.encoders.location": _k("paper_counts", sensors__encoders__location="joint"),
    "sensors.velocity.kind": _k("paper_velocity", sensors__velocity__kind="differentiated"),
    "sensors.velocity.noise_std": _k("paper_velocity", sensors__velocity__noise_std=0.01),
    "sensors.velocity.cutoff_hz": _k("paper_differentiated", sensors__velocity__cutoff_hz=50.0),
    "sensors.velocity.delay": _k("paper_velocity", sensors__velocity__delay=2),
    "sensors.force.noise_std": _k("paper_force", sensors__force__noise_std=0.1),
    "sensors.force.bias": _k("paper_force", sensors__force__bias=0.5),
    "sensors.force.bandwidth_hz": _k("paper_force", sensors__force__bandwidth_hz=50.0),
    "sensors.force.saturation": _k("paper_force", sensors__force__saturation=5.0),
    "sensors.force.delay": _k("paper_force", sensors__force__delay=2),
    "sensors.current.noise_std": _k("paper_current", sensors__current__noise_std=0.01),
    "sensors.current.resolution": _k("paper_current", sensors__current__resolution=0.01),
    "sensors.current.delay": _k("paper_current", sensors__current__delay=2),
    "sensors.pose.source": _k("paper_pose", sensors__pose__source="external"),
    "sensors.pose.noise_std_xy": _k("paper_pose_external", sensors__pose__noise_std_xy=0.01),
    "sensors.pose.noise_std_theta": _k("paper_pose_external",
                                       sensors__pose__noise_std_theta=0.01),
}

#: (key, case): settings in which the key cannot take effect; each must be refused (or warned
#: about) naming the key
CANNOT: list[tuple[str, Case]] = [
    # a prefix or a link name that matches nothing (a typo)
    ("robot.locked_prefixes", _k("ur5", robot__locked_prefixes=["wrist_9"])),
    ("initial.allow_collisions", _k("ur5", initial__pose="auto", initial__allow_collisions=[
        ["shoulder_lnk", "forearm_link"]])),
    # the start-pose search is off: nothing checks collisions
    ("initial.allow_collisions", _k("ur5_joints", initial__allow_collisions=[
        ["shoulder_link", "forearm_link"]])),
    ("robot.srdf", Case("paper", {"robot.srdf": "paper.srdf"}, {"paper.srdf": (
        '<robot name="paper"><disable_collisions link1="base_link" link2="link1" '
        'reason="test"/></robot>\n')})),
    # the paper's motors are not sized: no supply to set
    ("plant.true.motors.supply", _k("paper", plant__true__motors__supply=24.0)),
    ("plant.nominal.motors.supply", _k("paper", plant__nominal__motors__supply=24.0)),
    # a built-in controller on the compiled engine runs in C++: its updates are not timed
    ("controller.update_limit_s", _k("paper", controller__update_limit_s=0.5)),
    # no controller file
    ("controller.allow_outside", _k("paper", controller__allow_outside=True)),
    # a key of another kind of signal
    ("force.time", _k("paper", force__time=0.05)),
    ("force.duration", _k("paper_step", force__duration=0.05)),
    ("force.initial", _k("paper", force__initial=5.0)),
    ("trajectory.arm_joint1.ramp", _k("paper", trajectory__arm_joint1__ramp=0.5)),  # cosine_ramp
    (f"{_TRAJ}.by", Case("paper", {f"{_TRAJ}.by": 0.5})),
    (f"{_TRAJ}.amplitude", Case("paper_move", {f"{_TRAJ}.amplitude": 0.5})),
    # automatic gain settings with every gain given
    ("controller.auto.bandwidth", _k("paper", controller__auto__bandwidth=5.0)),
    # the paper robot has no prismatic joint an encoder measures (the base's x, y come from
    # the pose)
    ("sensors.encoders.linear_resolution", _k("paper_encoders", sensors__encoders__linear_resolution=1e-3)),
    ("sensors.encoders.linear_noise_std", _k("paper_encoders", sensors__encoders__linear_noise_std=1e-3)),
    # where the encoder sits matters only to its quantization step
    ("sensors.encoders.location", _k("paper_encoders", sensors__encoders__location="joint")),
    # a filter of differentiated velocities on measured ones, and the reverse
    ("sensors.velocity.cutoff_hz", _k("paper_velocity", sensors__velocity__cutoff_hz=50.0)),
    ("sensors.velocity.noise_std", _k("paper_differentiated", sensors__velocity__noise_std=0.01)),
    ("sensors.pose.noise_std_xy", _k("paper_pose", sensors__pose__noise_std_xy=0.01)),
    # the regularization of a Coulomb friction that is zero
    ("contact.friction.v_eps", _k("paper", contact__friction__v_eps=0.1)),
    # a bound that is disabled
    ("targets.force.limit", _k("paper_no_force_bound", targets__force__limit=0.5)),
    # a seed of sensor noise that is not modelled (the lead's decision: a warning)
    ("simulation.seed", _k("paper", simulation__seed=7)),
]


# ------------------------------------------------------------------------------ running them

_PATH = re.compile(r"([^.\[\]]+)(?:\[(\d+)\])?")


def _steps(key: str) -> Iterator[tuple[str, int | None]]:
    for part in key.split("."):
        m = _PATH.fullmatch(part)
        assert m, f"test setup: bad key {key!r}"
        yield m.group(1), int(m.group(2)) if m.group(2) is not None else None


def _set(doc: dict, key: str, value: Any) -> None:
    """Sets a dotted key of a TOML document (``forces[0]``: an item of a list)."""
    steps = list(_steps(key))
    node: Any = doc
    for name, index in steps[:-1]:
        node = node.setdefault(name, {})
        if index is not None:
            node = node[index]
    name, index = steps[-1]
    if index is None:
        node[name] = copy.deepcopy(value)
    else:
        node[name][index] = copy.deepcopy(value)


@dataclasses.dataclass
class Outcome:
    """What a run gave: its error, or its logged signals and summary; its warnings either way."""

    error: MobmanError | None
    signals: dict[str, np.ndarray]
    summary: dict
    warnings: list[str]
    folder: Path

    def scenario_echo(self) -> dict:
        return self.summary.get("scenario", {})


#: the summary's entries that write the scenario back (not what the run did) or the machine
_ECHO = {"scenario", "seed", "rates", "plane", "versions", "robot_record.recipe"}
_WALL = {"wall_time_s"}


_USER_MODULE = re.compile(r"(mobman_user_\w+?)_[0-9a-f]{10}\b")


def _normal(text: str, folder: str) -> str:
    """A text with the run's folder and the hash of a user module's name left out."""
    return _USER_MODULE.sub(r"\1", text.replace(folder, "<dir>"))


def _leaves(obj: Any, folder: str, prefix: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(obj, dict):
        for k, v in obj.items():
            path = f"{prefix}.{k}" if prefix else str(k)
            if path not in _ECHO and k not in _WALL:
                yield from _leaves(v, folder, path)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _leaves(v, folder, f"{prefix}[{i}]")
    elif isinstance(obj, str):
        yield prefix, _normal(obj, folder)
    else:
        yield prefix, obj


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def difference(a: Outcome, b: Outcome) -> str | None:
    """The first difference of two runs (error, warnings, signals, summary), or None."""
    def show(o: Outcome, text: str) -> str:
        return _normal(text, str(o.folder))

    if (a.error is None) != (b.error is None) or (
            a.error is not None and (type(a.error), show(a, str(a.error)))
            != (type(b.error), show(b, str(b.error)))):
        return f"error: {a.error!r} -> {b.error!r}"
    wa = [show(a, w) for w in a.warnings]
    wb = [show(b, w) for w in b.warnings]
    if wa != wb:
        return f"warnings: {sorted(set(wa) ^ set(wb))[:2]}"
    if a.signals.keys() != b.signals.keys():
        return f"logged signals: {sorted(a.signals.keys() ^ b.signals.keys())}"
    for k in a.signals:
        x, y = a.signals[k], b.signals[k]
        if x.shape != y.shape or not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            return f"logged signal {k}"
    la = dict(_leaves(a.summary, str(a.folder)))
    lb = dict(_leaves(b.summary, str(b.folder)))
    for k in la.keys() | lb.keys():
        if k not in la or k not in lb or not _same(la[k], lb[k]):
            return f"summary {k}: {la.get(k, '<absent>')!r} -> {lb.get(k, '<absent>')!r}"
    return None


def run_doc(doc: dict, folder: Path, files: Files) -> Outcome:
    """Writes the scenario (and its files) in ``folder``/run and runs it in-process."""
    where = folder / "run"
    where.mkdir(parents=True, exist_ok=True)
    for rel, text in files.items():
        (where / rel).parent.mkdir(parents=True, exist_ok=True)
        (where / rel).write_text(text if isinstance(text, str) else text(), encoding="utf-8")
    path = where / "scenario.toml"
    path.write_text(toml_dumps(doc), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res, summary, _ = run_scenario(load_scenario(path), progress=False)
        except MobmanError as e:
            return Outcome(e, {}, {}, _messages(caught), where)
    signals = {k: np.asarray(res[k]) for k in res.signals}
    return Outcome(None, signals, summary, _messages(caught), where)


def _messages(caught: list[warnings.WarningMessage]) -> list[str]:
    return [f"{w.category.__name__}: {w.message}" for w in caught]


def names_key(err: BaseException | None, key: str) -> bool:
    """Whether ``err`` is a ScenarioError of ``key`` (or of a key inside it)."""
    return isinstance(err, ScenarioError) and (
        err.key == key or err.key.startswith((key + ".", key + "[")))


class Runs:
    """The base runs (each once) and the runs of the cases, in folders of one temporary root."""

    def __init__(self, root: Path):
        self.root = root
        self.bases: dict[str, Outcome] = {}
        self.count = 0

    def folder(self, label: str) -> Path:
        self.count += 1
        return self.root / f"{self.count:03d}_{re.sub(r'[^A-Za-z0-9_]+', '_', label)}"

    def base(self, name: str) -> Outcome:
        if name not in self.bases:
            b = BASES[name]
            self.bases[name] = run_doc(b.build(), self.folder(f"base_{name}"), b.files)
        return self.bases[name]

    def case(self, key: str, case: Case) -> Outcome:
        b = BASES[case.base]
        doc = b.build()
        for k, v in case.set.items():
            _set(doc, k, v)
        return run_doc(doc, self.folder(key), {**b.files, **case.files})


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Runs:
    return Runs(tmp_path_factory.mktemp("keys"))


# ----------------------------------------------------------------------------------- the tests

KEYS = model_keys()


def test_every_key_has_a_case():
    """The table of cases has exactly the model's keys: a new key needs its case here."""
    missing = [k for k in KEYS if k not in CASES]
    stale = sorted(set(CASES) - set(KEYS))
    assert not missing, f"keys of the model without a case in tests/test_keys.py: {missing}"
    assert not stale, f"cases for keys the model does not have: {stale}"
    assert len(KEYS) == len(set(KEYS))


def test_the_base_runs_run_and_repeat_exactly(runs: Runs):
    """Every base runs without an error, and again to the same bit (the exact comparison's
    premise: an unchanged run is identical)."""
    for name, base in BASES.items():
        first = runs.base(name)
        if base.fails is not None:  # refused, or no start pose, without the key of its cases
            assert isinstance(first.error, base.fails), f"base {name}: {first.error!r}"
            continue
        assert first.error is None, f"base {name}: {first.error}"
        again = run_doc(BASES[name].build(), runs.folder(f"again_{name}"), BASES[name].files)
        assert difference(first, again) is None, (name, difference(first, again))


@pytest.mark.parametrize("key", KEYS)
def test_key_changes_the_run_or_is_refused(runs: Runs, key: str):
    """The key set to a non-default value changes the run (or is refused naming it)."""
    case = CASES.get(key)
    assert case is not None, f"{key}: no case in CASES"
    base = runs.base(case.base)
    out = runs.case(key, case)
    if names_key(out.error, key):
        return
    assert not isinstance(out.error, ScenarioError), (
        f"{key}: the case is refused for another key (a test setup error?): {out.error}")
    if case.recorded:
        leaf = key.rsplit(".", 1)[-1]
        assert out.error is None and out.scenario_echo().get(leaf) == case.set[key], key
        return
    diff = difference(base, out)
    assert diff is not None, (
        f"{key} = {case.set} on the base {case.base!r} is accepted and changes nothing: not "
        f"the logged signals, the summary, the warnings or the error")


@pytest.mark.parametrize(("key", "case"), CANNOT, ids=[f"{k}-{i}" for i, (k, _) in
                                                      enumerate(CANNOT)])
def test_key_that_cannot_take_effect_is_refused(runs: Runs, key: str, case: Case):
    """A key set where it cannot take effect is an error naming it (or a warning naming it)."""
    out = runs.case(f"cannot_{key}", case)
    if names_key(out.error, key):
        return
    warned = [w for w in out.warnings if key in w]
    if not warned:
        diff = difference(runs.base(case.base), out)
        pytest.fail(f"{key}: {case.set} on the base {case.base!r} cannot take effect, and is "
                    f"neither refused nor warned about naming {key} (error: {out.error!r}; the "
                    f"run against the base: {diff or 'identical'})")


def test_allow_collisions_alone_keeps_the_start_pose_search(runs: Runs):
    """[initial] allow_collisions alone (the key the collision message advises) keeps the
    automatic start pose on: it is a setting of that search."""
    out = runs.case("allow_collisions_alone", _k(
        "ur5", initial__allow_collisions=[["shoulder_link", "forearm_link"]]))
    assert out.error is None, out.error
    assert "start_pose" in out.summary.get("auto", {}), (
        "[initial] allow_collisions alone switched the start-pose search off")



# =============================================================================== campaign files
#
# A campaign is checked at the parse level (one of its runs is a scenario run, tested above):
# what it makes of its file is the runs it lists, the scenario text of each, the bounds they are
# judged by and the run folders it keeps.

#: the campaign model's placeholders -> the concrete names the cases use
CAMPAIGN_CONCRETE = {"<name>": ("force", "mine"), "<path>": ("plant.true.mass_scale",)}


def campaign_model_keys() -> list[str]:
    """Every leaf key of the campaign model, dotted; a distribution's as ``parameters.<kind>.<key>``."""
    from mobman_pin.campaigns.model import DISTRIBUTIONS, CampaignFile
    from mobman_pin.results.bounds_model import BoundTable
    from mobman_pin.schema_base import model_keys as keys_of

    infos = [*keys_of(CampaignFile, names={BoundTable: "<name>"}),
             *keys_of(BoundTable, "bounds.<name>")]
    entries = [(k.table, k.key, k.type) for k in infos]
    entries.append(("parameters", "<path>", "table"))  # a parameter's table: its distribution
    entries += [(f"parameters.<path>.{kind}", k.key, k.type)
                for kind, model in DISTRIBUTIONS.items() for k in keys_of(model)]
    return _leaf_keys(entries, CAMPAIGN_CONCRETE)


CAMPAIGN_BASE = {  # 3 samples of the paper scenario with the true masses drawn
    "scenario": "paper", "samples": 3,
    "parameters": {"plant": {"true": {"mass_scale": {"kind": "uniform", "low": 0.8,
                                                     "high": 1.2}}}},
}
_MASS = "parameters.plant.true.mass_scale"
#: a table of each distribution kind on the parameter, the base of its keys' cases
_DISTRIBUTION_BASES = {
    "uniform": {"kind": "uniform", "low": 0.8, "high": 1.2},
    "log_uniform": {"kind": "log_uniform", "low": 0.8, "high": 1.2},
    "normal": {"kind": "normal", "mean": 1.0, "std": 0.1},
    "grid": {"kind": "grid", "values": [0.9, 1.1]},
}


@dataclasses.dataclass(frozen=True)
class CampaignCase:
    """A campaign key set to a non-default value: ``set`` on ``base`` (both changes of
    :data:`CAMPAIGN_BASE`); ``recorded``: free text the campaign only records."""

    set: dict[str, Any]
    base: dict[str, Any] = dataclasses.field(default_factory=dict)
    recorded: bool = False


def _dist(of: str, **changes: Any) -> CampaignCase:
    """The parameter as a table of kind ``of``, against the same table with ``changes``."""
    table = _DISTRIBUTION_BASES[of]
    if of == "grid" and {"start", "stop", "num"} & set(changes):
        table = {"kind": "grid", "start": 0.8, "stop": 1.2, "num": 2}
    return CampaignCase({_MASS: {**table, **changes}}, {_MASS: table})


_D = "parameters.plant.true.mass_scale"  # the <path> of the distribution keys
_BOUND_MINE = {"bounds.mine": {"metric": "force_error", "limit": 1.0}}

CAMPAIGN_CASES: dict[str, CampaignCase] = {
    "name": CampaignCase({"name": "renamed"}, recorded=True),
    "description": CampaignCase({"description": "another text"}, recorded=True),
    "scenario": CampaignCase({"scenario": "ur5"}),
    "controllers": CampaignCase({"controllers": ["robust", "nonrobust"]}),
    "samples": CampaignCase({"samples": 4}),
    "seed": CampaignCase({"seed": 7}),
    "run.duration": CampaignCase({"run.duration": 0.5}),
    "run.engine": CampaignCase({"run.engine": "python"}),
    "run.keep": CampaignCase({"run.keep": "all"}),
    "run.keep_samples": CampaignCase({"run.keep_samples": [1]}),
    "bounds.use_defaults": CampaignCase({"bounds.use_defaults": False}),
    "bounds.force.metric": CampaignCase({"bounds.force.metric": "force_error"}),
    "bounds.force.limit": CampaignCase({"bounds.force.limit": 0.5}),
    "bounds.force.after": CampaignCase({"bounds.force.after": 0.0}),
    "bounds.force.stat": CampaignCase({"bounds.force.stat": "rms"}),
    "bounds.force.enabled": CampaignCase({"bounds.force.enabled": False}),
    "bounds.mine.metric": CampaignCase({**_BOUND_MINE, "bounds.mine.metric": "tracking_error"},
                                       _BOUND_MINE),
    "bounds.mine.limit": CampaignCase({**_BOUND_MINE, "bounds.mine.limit": 0.5}, _BOUND_MINE),
    "bounds.mine.after": CampaignCase({**_BOUND_MINE, "bounds.mine.after": 0.5}, _BOUND_MINE),
    "bounds.mine.stat": CampaignCase({**_BOUND_MINE, "bounds.mine.stat": "final"}, _BOUND_MINE),
    "bounds.mine.enabled": CampaignCase({"bounds.mine.enabled": False}),  # no such default
    f"{_D}.uniform.kind": _dist("uniform", kind="log_uniform"),
    f"{_D}.uniform.low": _dist("uniform", low=0.9),
    f"{_D}.uniform.high": _dist("uniform", high=1.3),
    f"{_D}.uniform.seed": _dist("uniform", seed=3),
    f"{_D}.log_uniform.kind": _dist("log_uniform", kind="uniform"),
    f"{_D}.log_uniform.low": _dist("log_uniform", low=0.9),
    f"{_D}.log_uniform.high": _dist("log_uniform", high=1.3),
    f"{_D}.log_uniform.seed": _dist("log_uniform", seed=3),
    # (kind: a uniform of the same mean and spread needs its own keys)
    f"{_D}.normal.kind": CampaignCase({_MASS: {"kind": "uniform", "low": 0.9, "high": 1.1}},
                                      {_MASS: _DISTRIBUTION_BASES["normal"]}),
    f"{_D}.normal.mean": _dist("normal", mean=1.1),
    f"{_D}.normal.std": _dist("normal", std=0.2),
    f"{_D}.normal.low": _dist("normal", low=1.15),
    f"{_D}.normal.high": _dist("normal", high=0.85),
    f"{_D}.normal.seed": _dist("normal", seed=3),
    f"{_D}.grid.kind": CampaignCase({_MASS: {"kind": "uniform", "low": 0.9, "high": 1.1}},
                                    {_MASS: _DISTRIBUTION_BASES["grid"]}),
    f"{_D}.grid.values": _dist("grid", values=[0.8, 1.2]),
    f"{_D}.grid.start": _dist("grid", start=0.9),
    f"{_D}.grid.stop": _dist("grid", stop=1.3),
    f"{_D}.grid.num": _dist("grid", num=3),
}


def campaign_products(doc: dict, folder: Path) -> tuple[Exception | None, dict]:
    """Parses a campaign document written in ``folder``: its error, or what it makes.

    What it makes: its name and description, its runs (ids), the scenario text of each (up to
    twelve), the bounds they are judged by and which run folders it keeps.
    """
    from mobman_pin.campaigns import parse_campaign
    from mobman_pin.exceptions import CampaignError

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "campaign.toml"
    text = toml_dumps(doc)
    path.write_text(text, encoding="utf-8")
    try:
        c = parse_campaign(text, path=path)
        runs = list(c.runs())
        return None, {
            "name": c.name, "description": c.description,
            "runs": [r.run_id for r in runs],
            "texts": [c.run_text(r.sample, r.controller) for r in runs[:12]],
            "bounds": [dataclasses.asdict(b) if dataclasses.is_dataclass(b) else repr(b)
                       for b in c.bounds],
            "keeps": [c.keeps(r.sample, failed) for r in runs for failed in (False, True)],
        }
    except (CampaignError, ScenarioError) as e:
        return e, {}


CAMPAIGN_KEYS = campaign_model_keys()


def test_every_campaign_key_has_a_case():
    """The campaign cases have exactly the campaign model's keys."""
    missing = [k for k in CAMPAIGN_KEYS if k not in CAMPAIGN_CASES]
    stale = sorted(set(CAMPAIGN_CASES) - set(CAMPAIGN_KEYS))
    assert not missing, f"keys of the campaign model without a case in tests/test_keys.py: {missing}"
    assert not stale, f"campaign cases for keys the model does not have: {stale}"


@pytest.mark.parametrize("key", CAMPAIGN_KEYS)
def test_campaign_key_changes_the_campaign_or_is_refused(tmp_path: Path, key: str):
    """The campaign key set to a non-default value changes what the campaign runs (its runs,
    their scenarios, their bounds, the folders kept) or is refused naming it."""
    from mobman_pin.exceptions import CampaignError

    case = CAMPAIGN_CASES.get(key)
    assert case is not None, f"{key}: no case in CAMPAIGN_CASES"
    base_doc, doc = copy.deepcopy(CAMPAIGN_BASE), copy.deepcopy(CAMPAIGN_BASE)
    for k, v in case.base.items():
        _set(base_doc, k, v)
        _set(doc, k, v)
    for k, v in case.set.items():
        _set(doc, k, v)
    base_err, base = campaign_products(base_doc, tmp_path / "base")
    assert base_err is None, f"the base campaign of {key}: {base_err}"
    err, out = campaign_products(doc, tmp_path / "case")
    if isinstance(err, CampaignError) and (err.key == key or err.key.startswith(key + ".")):
        return
    assert err is None, f"{key}: the case is refused for another key (a test setup error?): {err}"
    if case.recorded:
        assert out[key] == case.set[key], key
        return
    la = dict(_leaves(base, str(tmp_path / "base")))
    lb = dict(_leaves(out, str(tmp_path / "case")))
    assert la != lb, (f"{key} = {case.set} is accepted and changes nothing the campaign makes "
                      f"(its runs, their scenario texts, bounds, kept folders)")


#: (key, changes of CAMPAIGN_BASE) where the key cannot take effect: refused naming it
CAMPAIGN_CANNOT: list[tuple[str, dict[str, Any]]] = [
    # every run keeps its folder anyway
    ("run.keep_samples", {"run.keep": "all", "run.keep_samples": [1]}),
    # the bound is dropped
    ("bounds.force.limit", {"bounds.force.enabled": False, "bounds.force.limit": 0.5}),
]


@pytest.mark.parametrize(("key", "changes"), CAMPAIGN_CANNOT,
                         ids=[f"{k}-{i}" for i, (k, _) in enumerate(CAMPAIGN_CANNOT)])
def test_campaign_key_that_cannot_take_effect_is_refused(tmp_path: Path, key: str,
                                                         changes: dict[str, Any]):
    """A campaign key set where it cannot take effect is an error naming it."""
    from mobman_pin.exceptions import CampaignError

    doc = copy.deepcopy(CAMPAIGN_BASE)
    for k, v in changes.items():
        _set(doc, k, v)
    err, _ = campaign_products(doc, tmp_path)
    assert isinstance(err, CampaignError) and (err.key == key or err.key.startswith(key + ".")), (
        f"{key}: {changes} cannot take effect, and is not refused naming {key} (error: {err!r})")


# -------------------------------------------------------------------- the campaign's parameters

#: a parameter pattern's free placeholders -> a name of the paper scenario
_PARAMETER_NAMES = {"joint": "arm_joint1", "gain": "K_d", "index": "0"}


def parameter_paths() -> list[tuple[str, bool]]:
    """Every path a campaign parameter may take, from the registered kinds: (path, integer)."""
    from mobman_pin.campaigns.parameters import PARAMETER_KINDS

    out = []
    for kind in PARAMETER_KINDS:
        paths = [""]
        for seg in kind.pattern.split("."):
            name = seg[1:-1] if seg.startswith("{") else None
            options = (kind.choices.get(name) or (_PARAMETER_NAMES[name],)) if name else (seg,)
            paths = [f"{p}.{o}" if p else o for p in paths for o in options]
        out += [(p, kind.integer) for p in paths]
    return out


#: the base scenario of the parameter paths: the paper's, every sensor channel present and a
#: Coulomb friction (so that every registered path has a key to reach)
def _parameter_scenario() -> dict:
    doc = _paper()
    doc["sensors"] = {ch: {} for ch in SENSOR_CHANNELS}
    doc["contact"]["friction"] = {"mu": 0.3}
    return doc


@pytest.mark.parametrize(("path", "integer"), parameter_paths(),
                         ids=[p for p, _ in parameter_paths()])
def test_every_parameter_path_reaches_the_scenario(tmp_path: Path, path: str, integer: bool):
    """A grid of two values on each registered parameter path gives two different parsed
    scenarios (the value reaches a key the scenario reads), or is refused naming the parameter
    (a key the base scenario cannot take, e.g. the value of a sine)."""
    from mobman_pin.exceptions import CampaignError

    (tmp_path / "base.toml").write_text(toml_dumps(_parameter_scenario()), encoding="utf-8")
    values = [1, 2] if integer else [0.9, 1.1]
    doc: dict[str, Any] = {"scenario": "base.toml"}
    _set(doc, f"parameters.{path}", {"kind": "grid", "values": values})
    err, _ = campaign_products(doc, tmp_path)
    if isinstance(err, CampaignError) and err.key == f"parameters.{path}":
        return
    assert err is None, f"{path}: {err}"
    from mobman_pin.campaigns import parse_campaign

    c = parse_campaign(toml_dumps(doc), path=tmp_path / "campaign.toml")
    a, b = (c.scenario_for(s).to_dict() for s in (0, 1))
    for d in (a, b):
        d["simulation"].pop("seed")  # each sample's own
    assert a != b, f"{path}: the two grid values give the same parsed scenario"
