"""Tests of the TOML scenario files (mobman_pin.scenarios)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.exceptions import MobmanError, ScenarioError
from mobman_pin.robot.load import RobotRecipe
from mobman_pin.scenarios import (
    ForceProfile,
    SignalSpec,
    Trajectory,
    load_scenario,
    parse_scenario,
)

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
PAPER_JOINTS = ["base_x", "base_y", "base_theta", "wheel_left", "wheel_right", "arm_joint1",
                "arm_joint2"]


@pytest.fixture(scope="module")
def paper_text() -> str:
    return PAPER.read_text(encoding="utf-8")


def _variant(tmp_path: Path, text: str, old: str, new: str) -> Path:
    assert old in text, f"test setup: {old!r} not in the paper scenario"
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


def test_paper_scenario_numbers():
    """The shipped paper scenario parses with the paper's values and the notes' corrections."""
    s = load_scenario(PAPER)
    assert s.name == "paper"
    assert s.robot.spec == "paper" and s.robot.urdf_path is None
    assert s.contact.frame == "tip"
    assert s.contact.normal == (0.0, 0.0, 1.0)
    assert s.contact.offset == pytest.approx(0.7)
    assert s.coordinates.independent == ("base_y", "base_theta", "arm_joint1", "arm_joint2")
    assert s.coordinates.motion == ("base_y", "base_theta", "arm_joint1")
    assert s.coordinates.dependent == ("arm_joint2",)
    # y_d = 1.5 sin t, θ_d = sin t, θ1d = π/4 (1 − cos t)
    for t in (0.0, 0.3, 2.0, 7.5):
        np.testing.assert_allclose(
            s.trajectory.evaluate(t).position,
            [1.5 * math.sin(t), math.sin(t), math.pi / 4 * (1 - math.cos(t))], atol=1e-15,
        )
    assert s.force.evaluate(3.0)[0] == pytest.approx(10.0)
    assert dict(s.initial.position) == {"base_x": 0.0, "base_y": 2.0, "base_theta": 0.6,
                                        "arm_joint1": 0.5}
    assert dict(s.initial.velocity) == {}
    g = s.controller.gains
    assert g["K_p"] == (1.0, 1.0, 1.0) and g["k_zeta"] == (1.0, 1.0, 1.0)
    assert g["K_i"] == (0.0, 0.0, 0.0)
    assert g["K_f"] == pytest.approx(0.995)
    assert g["c"] == (8.0,) * 5
    assert g["K_d"] == 10.0
    assert g["alpha"] == (0.008, 4.0, 0.03)
    assert g["rho"] == 0.05
    assert (g["delta_a"], g["delta_b"], g["delta_c"]) == (0.1, 0.5, 1e-3)
    true = s.plant_true.motors.parameters(4)
    np.testing.assert_allclose(true.L_a, 0.005)
    np.testing.assert_allclose(true.R_a, 2.5)
    np.testing.assert_allclose(true.K_e, 0.02)
    np.testing.assert_allclose(true.K_N, 0.01)
    np.testing.assert_allclose(true.G_r, 100.0)
    nominal = s.plant_nominal.motors.parameters(4)
    assert nominal == true.scaled(0.8)
    np.testing.assert_allclose(nominal.G_r, 100.0)
    assert s.plant_true.mass_scale == s.plant_nominal.mass_scale == 1.0
    assert s.disturbance.joints == ("base_x", "base_y")
    d = s.disturbance.generalized_force(1.3, {n: i for i, n in enumerate(PAPER_JOINTS)}, 7)
    np.testing.assert_allclose(d, [0.1 * math.sin(1.3), 0.1 * math.cos(1.3), 0, 0, 0, 0, 0],
                               atol=1e-16)
    sim = s.simulation
    assert (sim.duration, sim.dt_sim, sim.dt_control, sim.seed) == (20.0, 5e-4, 5e-4, 0)
    assert sim.baumgarte_alpha == 20.0
    assert (sim.control_every, sim.n_steps) == (1, 40000)
    assert s.source_text == PAPER.read_text(encoding="utf-8")
    s.check_names(PAPER_JOINTS, ["universe", "tip"])


def test_to_dict_is_json_and_follows_the_file():
    """to_dict gives JSON-ready data laid out like the TOML file."""
    s = load_scenario(PAPER)
    d = json.loads(json.dumps(s.to_dict()))
    assert d["controller"]["gains"]["K_p"] == [1.0, 1.0, 1.0]
    assert d["plant"]["nominal"]["motors"]["scale"]["R_a"] == 0.8
    assert d["trajectory"]["arm_joint1"]["kind"] == "cosine_ramp"
    assert d["simulation"]["dt_control"] == 5e-4 and d["simulation"]["seed"] == 0
    assert "dt_current" not in d["simulation"]
    assert "source_text" not in d


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("[robot]\n", "[robot]\ncolour = 'red'\n", "robot.colour"),
        ('name = "paper"\n', 'name = "paper"\nspeed = 1\n', "speed"),
        ("dt_sim = 5e-4", "dt_sim = 5e-4\ndt = 1e-3", "simulation.dt"),
        ("kind = \"cosine_ramp\"", "kind = \"cosine_ramp\"\namp = 1.0",
         "trajectory.arm_joint1.amp"),
        ("scale = 0.8", "scale = 0.8\nLa = 0.1", "plant.nominal.motors.La"),
        ('{ joint = "base_x",', '{ jiont = "x", joint = "base_x",', "disturbance.forces[0].jiont"),
        ("[plant.nominal]", "[plant.other]\n[plant.nominal]", "plant.other"),
        ("[contact]", "[contactt]\n[contact]", "contactt"),
    ],
)
def test_unknown_keys_are_named(tmp_path, paper_text, old, new, key):
    """An unknown key raises a ScenarioError that names its full dotted key and the file."""
    path = _variant(tmp_path, paper_text, old, new)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert str(info.value).startswith(f"{key}: unknown key")
    assert str(path) in str(info.value)
    assert isinstance(info.value, MobmanError)


@pytest.mark.parametrize(
    "old, new, key, words",
    [
        ("K_p = [1.0, 1.0, 1.0]", 'K_p = "abc"', "controller.gains.K_p", "'abc'"),
        ("K_p = [1.0, 1.0, 1.0]", "K_p = [1.0, true]", "controller.gains.K_p", "numbers"),
        ("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 1.0]", "contact.normal",
         "list of 3 numbers"),
        ("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 0.0, 0.0]", "contact.normal", "zero"),
        ("offset = 0.7", 'offset = "0.7"', "contact.offset", "expected a number"),
        ("seed = 0", "seed = 1.5", "simulation.seed", "integer"),
        ("duration = 20.0", "duration = -1.0", "simulation.duration", "> 0"),
        ("duration = 20.0", "", "simulation.duration", "missing"),
        ("dt_control = 5e-4", "dt_control = 7.5e-4", "simulation.dt_control", "multiple"),
        ("seed = 0", "seed = 0\ndt_current = 5e-4", "simulation.dt_current",
         "removed: the drives' current loop is continuous"),
        ('kind = "sine"', 'kind = "triangle"', "trajectory.base_y.kind", "'sine'"),
        ("amplitude = 1.5", "", "trajectory.base_y.amplitude", "missing"),
        ("[trajectory.base_theta]", "[trajectory.wheel_left]\nkind = 'constant'\nvalue = 0.0\n"
         "[trajectory.base_theta]", "trajectory.wheel_left", "not a motion coordinate"),
        ('motion = ["base_y", "base_theta", "arm_joint1"]', 'motion = ["base_y", "base_x"]',
         "coordinates.motion", "base_x"),
        ('dependent = ["arm_joint2"]', 'dependent = ["arm_joint1"]', "coordinates.dependent",
         "arm_joint1"),
        ('independent = ["base_y",', 'independent = ["base_y", "base_y",',
         "coordinates.independent", "twice"),
        ("base_y = 2.0", "base_y = '2.0'", "initial.position.base_y", "number"),
        ("R_a = 2.5 ", "R_a = -2.5 ", "plant.true.motors.R_a", "> 0"),
        ("scale = 0.8", "scale = {L_a = 'x'}", "plant.nominal.motors.scale.L_a", "'x'"),
        ("scale = 0.8", "scale = {Q = 1.0}", "plant.nominal.motors.scale.Q", "unknown key"),
        ('kind = "cos"', 'kind = "tan"', "disturbance.forces[1].kind", "'sin'"),
        ('force_law = "nominal"', "force_law = [1, 2]", "controller.options.force_law",
         "string"),
        ("setpoint = 10.0", "setpoint = 10.0\nkind = 'ramp'", "force.duration", "missing"),
        ('spec = "paper"', 'spec = "missing/robot.urdf"', "robot.spec", "not found"),
        ('name = "robust"', "name = 3", "controller.name", "expected a string"),
        ("position = {", "position = 3\nother = {", "initial.position", "expected a table"),
    ],
)
def test_wrong_values_are_named(tmp_path, paper_text, old, new, key, words):
    """A wrong type or an inconsistent value raises a ScenarioError naming the dotted key."""
    path = _variant(tmp_path, paper_text, old, new)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key, str(info.value)
    assert str(info.value).startswith(f"{key}: ")
    assert words in str(info.value)
    assert str(path) in str(info.value)


def test_gain_error_message_shows_the_value(tmp_path, paper_text):
    """The message reads 'controller.gains.K_p: expected ..., got 'abc' in <file>'."""
    path = _variant(tmp_path, paper_text, "K_p = [1.0, 1.0, 1.0]", 'K_p = "abc"')
    with pytest.raises(ScenarioError,
                       match=r"^controller\.gains\.K_p: expected a number or a list of numbers, "
                             r"got 'abc' in .*variant\.toml$"):
        load_scenario(path)


def test_invalid_toml_and_missing_file(tmp_path):
    """A file that is not TOML, or does not exist, raises a ScenarioError naming the file."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\nspec = 1", encoding="utf-8")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


def test_urdf_path_is_relative_to_the_scenario(tmp_path, paper_text):
    """A .urdf spec resolves against the scenario's folder."""
    (tmp_path / "robots").mkdir()
    urdf = tmp_path / "robots" / "my.urdf"
    urdf.write_text("<robot name='x'/>", encoding="utf-8")
    path = _variant(tmp_path, paper_text, 'spec = "paper"', 'spec = "robots/my.urdf"\n'
                    "wheel_radius = 0.1\nlocked_joints = { arm_joint3 = 0.25 }")
    s = load_scenario(path)
    assert s.robot.urdf_path == urdf.resolve()
    assert RobotRecipe.from_robot_spec(s.robot, path.parent).spec == str(urdf.resolve())
    assert s.robot.wheel_radius == 0.1
    assert dict(s.robot.locked_joints) == {"arm_joint3": 0.25}
    with pytest.raises(ScenarioError, match=r"robot\.locked_joints: unknown joint 'arm_joint3'"):
        s.check_names(PAPER_JOINTS)


def test_check_names(paper_text):
    """Unknown joints and frames are reported with the key that uses them."""
    s = parse_scenario(paper_text.replace('joint = "base_y"', 'joint = "base_z"'))
    with pytest.raises(ScenarioError, match=r"^disturbance\.forces: unknown joint 'base_z'"):
        s.check_names(PAPER_JOINTS)
    s = parse_scenario(paper_text.replace('frame = "tip"', 'frame = "tool"'))
    with pytest.raises(ScenarioError, match=r"^contact\.frame: unknown frame 'tool'"):
        s.check_names(PAPER_JOINTS, ["universe", "tip", "tool0_link"])


def test_plane_normal_is_normalized(paper_text):
    """A non-unit normal is normalized, and the offset with it (the plane is unchanged)."""
    s = parse_scenario(paper_text.replace("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 0.0, 2.0]")
                       .replace("offset = 0.7", "offset = 1.4"))
    assert s.contact.normal == (0.0, 0.0, 1.0)
    assert s.contact.offset == pytest.approx(0.7)


def test_motor_values_per_motor_and_inheritance(paper_text):
    """Lists give per-motor values; nominal values not given are the true ones; scale tables
    act per field."""
    text = paper_text.replace("R_a = 2.5 ", "R_a = [2.0, 2.5, 3.0, 3.5] ").replace(
        "scale = 0.8", "scale = { R_a = 0.5, G_r = 2.0 }\nK_N = 0.2")
    s = parse_scenario(text)
    true = s.plant_true.motors.parameters(4)
    nominal = s.plant_nominal.motors.parameters(4)
    np.testing.assert_allclose(true.R_a, [2.0, 2.5, 3.0, 3.5])
    np.testing.assert_allclose(nominal.R_a, [1.0, 1.25, 1.5, 1.75])
    np.testing.assert_allclose(nominal.L_a, true.L_a)
    np.testing.assert_allclose(nominal.K_N, 0.2)
    np.testing.assert_allclose(nominal.G_r, 200.0)


def test_defaults_of_optional_sections(paper_text):
    """Without [plant], [disturbance] and [initial], the paper motors, no disturbance and a
    zero initial state are used."""
    start = paper_text.index("[plant.true]")
    end = paper_text.index("[simulation]")
    text = paper_text[:start] + paper_text[end:]
    start, end = text.index("[initial]"), text.index("[controller]")
    text = text[:start] + text[end:]
    s = parse_scenario(text)
    assert s.disturbance.forces == ()
    np.testing.assert_array_equal(s.disturbance.generalized_force(1.0, {}, 7), np.zeros(7))
    assert s.plant_nominal.motors.parameters(4) == s.plant_true.motors.parameters(4)
    assert dict(s.initial.position) == {}
    assert parse_scenario(text.replace('name = "paper"', "")).name == "scenario"


def _random_trajectory(rng: np.random.Generator) -> Trajectory:
    signals = []
    for kind in ("sine", "cosine_ramp", "constant", "sine", "cosine_ramp"):
        if kind == "constant":
            signals.append(SignalSpec(kind=kind, offset=float(rng.normal())))
        else:
            signals.append(SignalSpec(kind=kind, amplitude=float(rng.normal()),
                                      omega=float(rng.uniform(0.2, 3.0)),
                                      phase=float(rng.uniform(-3, 3)),
                                      offset=float(rng.normal())))
    return Trajectory.of(tuple(f"j{i}" for i in range(len(signals))), tuple(signals))


def test_trajectory_derivatives_match_finite_differences():
    """ζ̇_d and ζ̈_d equal central finite differences of ζ_d and ζ̇_d."""
    rng = np.random.default_rng(7)
    traj = _random_trajectory(rng)
    eps = 1e-6
    for t in rng.uniform(0.0, 20.0, 10):
        mid, plus, minus = traj.evaluate(t), traj.evaluate(t + eps), traj.evaluate(t - eps)
        np.testing.assert_allclose(mid.velocity, (plus.position - minus.position) / (2 * eps),
                                   rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(mid.acceleration,
                                   (plus.velocity - minus.velocity) / (2 * eps),
                                   rtol=1e-6, atol=1e-8)
    assert np.all(traj.evaluate(3.0).velocity[2] == 0.0)


def test_trajectory_formulas_and_vectorization():
    """Each kind follows its formula, and an array of times gives one row per time."""
    sig = [SignalSpec(kind="sine", amplitude=2.0, omega=1.5, phase=0.3, offset=0.1), SignalSpec(kind="cosine_ramp", amplitude=0.5, omega=2.0, phase=0.0,
                      offset=-1.0),
           SignalSpec(kind="constant", offset=4.0)]
    traj = Trajectory.of(("a", "b", "c"), tuple(sig))
    ts = np.linspace(0.0, 5.0, 11)
    many = traj.evaluate(ts)
    assert many.position.shape == (11, 3)
    np.testing.assert_allclose(many.position[:, 0], 0.1 + 2.0 * np.sin(1.5 * ts + 0.3))
    np.testing.assert_allclose(many.position[:, 1], -1.0 + 0.5 * (1 - np.cos(2.0 * ts)))
    np.testing.assert_allclose(many.position[:, 2], 4.0)
    for i, t in enumerate(ts):
        one = traj.evaluate(t)
        np.testing.assert_allclose(one.acceleration, many.acceleration[i])


def test_force_profiles():
    """Constant, step and ramp set-points have the right values and derivative."""
    np.testing.assert_allclose(ForceProfile(kind="constant", setpoint=10.0).evaluate([0.0, 5.0])[0], 10.0)
    step = ForceProfile(kind="step", setpoint=10.0, initial=2.0, time=1.0)
    np.testing.assert_allclose(step.evaluate([0.5, 1.0, 3.0])[0], [2.0, 10.0, 10.0])
    ramp = ForceProfile(kind="ramp", setpoint=10.0, initial=0.0, start=1.0, duration=2.0)
    val, rate = ramp.evaluate(np.array([0.0, 1.5, 2.0, 4.0]))
    np.testing.assert_allclose(val, [0.0, 2.5, 5.0, 10.0])
    np.testing.assert_allclose(rate, [0.0, 5.0, 5.0, 0.0])
    eps = 1e-7
    fd = (ramp.evaluate(2.2 + eps)[0] - ramp.evaluate(2.2 - eps)[0]) / (2 * eps)
    assert float(fd) == pytest.approx(float(ramp.evaluate(2.2)[1]), rel=1e-6)
