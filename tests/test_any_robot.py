"""Any robot from ten lines (issue 24): five example-robot-data robots that no other test uses,
each from a scenario of at most ten non-comment lines that moves the base, and the pieces that
make it work: the base's motion in task terms (the partition chosen with the named coordinates
moving, a rest-to-rest ``move``, a ramped ``sine``, a warned velocity step), drives sized from
the URDF, the oscillation check, the SRDF's disabled pairs, short lock suggestions."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mobman_pin.exceptions import (
    DiscontinuousStartWarning,
    MobmanWarning,
    MotorSaturationWarning,
    OscillationWarning,
    ScenarioError,
    URDFError,
)
from mobman_pin.plant.motors import PAPER_MOTOR
from mobman_pin.plant.sizing import SizingRule, drive_report, size_drives
from mobman_pin.results.bounds import DEFAULT_BOUNDS
from mobman_pin.results.oscillation import oscillation_report
from mobman_pin.robot import load_robot
from mobman_pin.robot.chains import chains_message, lock_prefixes, suggested_locks
from mobman_pin.robot.registry import example_robot_data_dir, resolve_erd
from mobman_pin.robot.srdf import disabled_pairs, find_srdf
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.scenarios.runner import build, run_scenario
from mobman_pin.scenarios.signals import SignalSpec, Trajectory, smoothstep5
from mobman_pin.sim import _engine

DATA = Path(__file__).parent / "data" / "any_robot"
ROBOTS = ["xarm7", "so101", "baxter", "talos", "tiago_dual"]
TRACKING = next(b for b in DEFAULT_BOUNDS if b.metric == "tracking_error")


def _lines(path: Path) -> int:
    """Non-comment, non-blank lines of a TOML file."""
    return sum(1 for ln in path.read_text().splitlines()
               if ln.strip() and not ln.strip().startswith("#"))


# -- the five robots ------------------------------------------------------------------------


@pytest.mark.xdist_group("any_robot")
@pytest.mark.skipif(_engine.load_core() is None, reason="compiled engine unavailable")
@pytest.mark.parametrize("name", ROBOTS)
def test_robot_from_ten_lines(name):
    """5 s of each robot on the compiled engine from its short scenario: the base moved 0.3 m
    (the move ends at rest), the force within 2 % of its set-point after 2 s, the tracking below
    the acceptance bound, no oscillation, saturation or start-step warning, every drive within
    its sized supply and rated current."""

    path = DATA / f"{name}.toml"
    assert _lines(path) <= 10
    sc = load_scenario(path)
    sc = sc.replace(simulation=sc.simulation.replace(duration=5.0))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res, summary, _ = run_scenario(sc, None, progress=False)
    bad = [w for w in caught if issubclass(w.category, (OscillationWarning,
                                                        MotorSaturationWarning,
                                                        DiscontinuousStartWarning))]
    assert not bad, [str(w.message) for w in bad]
    assert summary["info"]["engine"] == "compiled"
    t, sp = res["t"], sc.force.setpoint
    lam = res["lambda_h"][:, 0]
    assert np.abs(lam[t >= 2.0] - sp).max() < 0.02 * sp
    after = t >= TRACKING.after
    e = np.linalg.norm(res["zeta"] - res["zeta_d"], axis=1)
    assert e[after].max() < TRACKING.limit
    # the base drove the 0.3 m of its move and came to rest
    ix = list(summary["zeta_names"]).index("base_x")
    assert res["zeta"][-1, ix] == pytest.approx(0.3, abs=1e-6)
    assert abs(res["zeta_dot_d"][-1, ix]) < 1e-12
    # the drives: sized from the URDF, within the supply and their rated current
    d = summary["drives"]
    assert d["supply_V"] == 48.0 and not d["over"]
    volts = np.where(np.isfinite(res["voltage"]), np.abs(res["voltage"]), 0.0)
    assert volts.max() < 48.0
    sizing = summary["auto"]["motors"]["joints"]
    for i, j in enumerate(summary["auto"]["motors"]["joints"]):
        rated = sizing[j]["effort"] / (sizing[j]["G_r"] * sizing[j]["K_N"])
        assert np.abs(res["I"][:, i]).max() <= rated
    assert not summary["oscillation"]["oscillating"]
    # the partition was chosen with base_x moving, and said why
    co = summary["auto"]["coordinates"]
    assert "base_x" in co["motion"] and co["dependent"][0] in co["why"]


# -- the base's motion in task terms -------------------------------------------------------


def test_move_is_rest_to_rest_and_its_derivatives_are_exact():
    s = SignalSpec(kind="move", by=0.4, duration=2.0, start=0.5, offset=1.0)
    t = np.linspace(0.0, 3.0, 3001)
    x, v, a = s.evaluate(t)
    assert x[0] == 1.0 and x[-1] == pytest.approx(1.4, abs=1e-15)
    for arr in (v, a):
        assert abs(arr[0]) < 1e-15 and abs(arr[-1]) < 1e-15
    # central differences
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(x, h)[1:-1], v[1:-1], atol=2e-6)
    away = (np.abs(t - 0.5) > 2 * h) & (np.abs(t - 2.5) > 2 * h)  # the jerk steps there
    np.testing.assert_allclose(np.gradient(v, h)[away], a[away], atol=2e-5)
    # the minimum-jerk peak speed 15/8 by/duration at the middle
    assert v.max() == pytest.approx(15 / 8 * 0.4 / 2.0, rel=1e-6)
    s0, d1, d2 = smoothstep5(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s0, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(d1, [0.0, 1.875, 0.0])


def test_ramped_sine_starts_at_rest_and_becomes_the_sine():
    s = SignalSpec(kind="sine", amplitude=0.3, omega=2.0, phase=0.4, ramp=1.5)
    x, v, a = s.evaluate(np.array([0.0]))
    assert x[0] == 0.0 and v[0] == 0.0 and a[0] == 0.0
    t = np.linspace(1.5, 4.0, 50)
    x, v, _ = s.evaluate(t)
    np.testing.assert_allclose(x, 0.3 * np.sin(2.0 * t + 0.4), atol=1e-14)
    np.testing.assert_allclose(v, 0.6 * np.cos(2.0 * t + 0.4), atol=1e-13)
    tt = np.linspace(0, 2, 4001)
    xx, vv, aa = s.evaluate(tt)
    h = tt[1] - tt[0]
    np.testing.assert_allclose(np.gradient(xx, h)[1:-1], vv[1:-1], atol=5e-6)
    away = np.abs(tt - 1.5) > 2 * h  # the jerk steps at the ramp's end
    away[[0, -1]] = False
    np.testing.assert_allclose(np.gradient(vv, h)[away], aa[away], atol=5e-5)
    # in a trajectory the special columns are the signal's own values, the others unchanged
    tr = Trajectory.of(("a", "b"), (s, SignalSpec(kind="sine", amplitude=1.0, omega=1.0)))
    smp = tr.evaluate(t)
    np.testing.assert_allclose(smp.position[:, 0], x)
    np.testing.assert_allclose(smp.position[:, 1], np.sin(t))


_UR3 = ('[robot]\nspec = "example-robot-data:ur_description/urdf/ur3_robot.urdf"\n'
        '[contact]\nframe = "tool0"\nnormal = [0.0, 0.0, 1.0]\noffset = 0.35\n'
        '[force]\nsetpoint = 10.0\n')


@pytest.mark.parametrize(("signal", "warns"), [
    ('{ kind = "sine", amplitude = 0.2, omega = 1.0 }', True),
    ('{ kind = "sine", amplitude = 0.2, omega = 1.0, ramp = 0.0 }', False),
    ('{ kind = "sine", amplitude = 0.2, omega = 1.0, ramp = 1.0 }', False),
    ('{ kind = "move", by = 0.2, duration = 2.0 }', False),
])
def test_a_velocity_step_at_the_start_warns(signal, warns):
    sc = parse_scenario(_UR3 + f"[trajectory]\nbase_x = {signal}\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build(sc)
    got = [w for w in caught if issubclass(w.category, DiscontinuousStartWarning)]
    assert bool(got) == warns, [str(w.message) for w in got]
    if warns:
        assert "trajectory.base_x" in str(got[0].message) and "0.2 per s" in str(got[0].message)


def test_partition_chosen_with_the_named_coordinates_moving():
    """[trajectory] base_y without [coordinates]: base_x is solved from the wheels; the dependent
    joint is, of the arm joints without a signal, the one that moves the contact most along the
    normal (checked by finite differences of the contact height); the others hold their start."""
    sc = parse_scenario(_UR3 + '[initial]\nbase = [0.0, 0.0, 1.4]\n[trajectory]\n'
                               'base_y = { kind = "move", by = 0.1, duration = 1.0 }\n'
                               'elbow_joint = { kind = "move", by = 0.05, duration = 1.0 }\n')
    s = build(sc)
    co = s.scenario.coordinates
    assert "base_x" not in co.independent and "base_y" in co.motion
    assert "elbow_joint" in co.motion
    robot, q0 = s.robot, s.q0
    fid = robot.frame_id("tool0")
    data = robot.model.createData()

    def height(q):
        pin.framesForwardKinematics(robot.model, data, q)
        return float(data.oMf[fid].translation[2])

    free = [n for n in robot.arm_joints if n != "elbow_joint"]
    slope = {}
    for n in free:
        dq = np.zeros(robot.nq)
        dq[robot.joint_index(n)] = 1e-6
        slope[n] = abs(height(q0 + dq) - height(q0 - dq)) / 2e-6
    assert co.dependent == (max(slope, key=slope.get),)
    # every motion coordinate without a signal holds its start value
    tr = s.scenario.trajectory
    for n, sig in zip(tr.coordinates, tr.signals, strict=True):
        if n not in ("base_y", "elbow_joint"):
            assert sig.kind == "constant" and sig.offset == pytest.approx(
                q0[robot.joint_index(n)], abs=1e-9)


def test_a_constant_without_value_holds_the_start_value():
    sc = parse_scenario(_UR3 + '[trajectory]\nwrist_1_joint = { kind = "constant" }\n')
    s = build(sc)
    tr = s.scenario.trajectory
    sig = tr.signals[tr.coordinates.index("wrist_1_joint")]
    assert sig.offset == pytest.approx(s.q0[s.robot.joint_index("wrist_1_joint")], abs=1e-9)


def test_unknown_trajectory_coordinate_is_named():
    sc = parse_scenario(_UR3 + '[trajectory]\nelbow = { kind = "constant" }\n')
    with pytest.raises(ScenarioError, match=r"trajectory: unknown joint 'elbow'.*elbow_joint"):
        build(sc)


# -- drives from the URDF ------------------------------------------------------------------


def test_sizing_rule_recomputed():
    """The sized drives of xArm7 recomputed from the URDF's limits: at the velocity limit the
    motor turns at 3000 rpm and its back-EMF is half the supply; at the effort limit the current
    is the rated one and the resistive drop 0.4 of the supply (so speed and effort together need
    0.9 V); L / R = 2 ms; J_m by the 4/3 law."""
    r = load_robot(resolve_erd("example-robot-data:xarm_description/urdf/xarm7.urdf"))
    sz = size_drives(r, SizingRule(supply_V=24.0))
    m = sz.motors
    w_r = 3000 * 2 * math.pi / 60
    for i, j in enumerate(r.actuated_joints):
        if j in r.wheel_joints:
            continue  # the shipped base's wheels have no URDF limits: the fallback
        iv = r.model.joints[r.model.getJointId(j)].idx_v
        eff, vel = r.model.effortLimit[iv], r.model.velocityLimit[iv]
        assert m.G_r[i] * vel == pytest.approx(w_r)
        assert m.K_e[i] * m.G_r[i] * vel == pytest.approx(12.0)
        assert m.K_N[i] == m.K_e[i]
        I = eff / (m.G_r[i] * m.K_N[i])
        assert m.R_a[i] * I == pytest.approx(0.4 * 24.0)
        assert m.L_a[i] / m.R_a[i] == pytest.approx(2e-3)
        assert m.J_m[i] == pytest.approx(1.3e-5 * (eff / m.G_r[i] / 0.18) ** (4 / 3))
    assert set(sz.fallback) == set(r.wheel_joints)
    assert np.all(m.v_max == 24.0)


def test_paper_robot_keeps_the_paper_motors_and_given_values_win():
    base = ('[robot]\nspec = "{spec}"\n[contact]\nframe = "{frame}"\nnormal = [0.0, 0.0, 1.0]\n'
            'offset = {off}\n[force]\nsetpoint = 10.0\n')
    paper = build(parse_scenario(base.format(spec="paper", frame="tip", off=0.7)
                                 + "[initial]\nposition = { base_y = 2.0, base_theta = 0.6, "
                                   "arm_joint1 = 0.5 }\n"))
    assert "motors" not in paper.auto
    np.testing.assert_allclose(paper.plant.motors.K_N, PAPER_MOTOR["K_N"])
    assert paper.plant.motors.v_max is None
    ur = base.format(spec="example-robot-data:ur_description/urdf/ur3_robot.urdf",
                     frame="tool0", off=0.35)
    sized = build(parse_scenario(ur))
    assert sized.auto["motors"]["supply_V"] == 48.0
    assert not np.allclose(sized.plant.motors.K_N, PAPER_MOTOR["K_N"])
    # a motor value given: the paper's motor with it (sizing "auto")
    given = build(parse_scenario(ur + "[plant.true.motors]\nK_N = 0.1\n"))
    assert "motors" not in given.auto
    np.testing.assert_allclose(given.plant.motors.G_r, PAPER_MOTOR["G_r"])
    # sizing = "urdf" with a value: the value replaces the sized one, the rest stays sized
    both = build(parse_scenario(ur + '[plant.true.motors]\nsizing = "urdf"\nK_N = 0.1\n'
                                     'supply = 24.0\n'))
    np.testing.assert_allclose(both.plant.motors.K_N, 0.1)
    np.testing.assert_allclose(both.plant.motors.G_r, sized.plant.motors.G_r)
    np.testing.assert_allclose(both.plant.motors.v_max, 24.0)
    # the nominal model's motors: the same sized drives, scaled
    nom = build(parse_scenario(ur + "[plant.nominal.motors]\nscale = 0.8\n"))
    np.testing.assert_allclose(nom.nominal.motors.K_N, 0.8 * nom.plant.motors.K_N)


def test_drive_report_flags_the_supply_and_the_rated_current():
    from mobman_pin.plant.motors import MotorParameters

    m = MotorParameters.from_values(2, L_a=1e-3, R_a=1.0, K_e=0.1, K_N=0.1, G_r=10.0,
                                    v_max=48.0)
    I = np.array([[1.0, 2.0], [3.0, -6.0]])
    V = np.array([[10.0, 48.0], [np.nan, np.nan]])
    rep = drive_report(m, ["a", "b"], [5.0, 5.0], I, V)  # rated current 5 A
    assert rep["over"] == ["b"]
    assert rep["joints"]["b"]["current_over_rated"] == pytest.approx(6.0 / 5.0)
    assert rep["joints"]["b"]["at_supply_samples"] == 1
    assert rep["joints"]["a"]["peak_voltage_V"] == 10.0
    assert rep["at_supply_fraction"] == pytest.approx(0.5)


# -- the oscillation check ------------------------------------------------------------------


def test_oscillation_report_tells_sustained_from_settling():
    t = np.linspace(0.0, 10.0, 10001)
    ref = np.zeros((t.size, 2))
    sustained = 0.05 * np.sin(2 * np.pi * 2.5 * t)
    settling = 0.05 * np.exp(-3.0 * t) * np.sin(2 * np.pi * 2.5 * t)
    rep = oscillation_report(t, np.stack([sustained, settling], axis=1), ref, ["a", "b"])
    assert rep["oscillating"] == ["a"]
    assert rep["coordinates"]["a"]["frequency_Hz"] == pytest.approx(2.5, abs=0.2)
    assert rep["coordinates"]["a"]["error_rms"] == pytest.approx(0.05 / math.sqrt(2), rel=0.02)
    assert "a (velocity error rms" in rep["message"]
    # a moving reference raises the threshold by 5 % of its rms
    fast = np.stack([np.cos(t), np.cos(t)], axis=1)
    rep = oscillation_report(t, fast + 0.1 * np.sin(40 * t)[:, None], fast, ["a", "b"])
    assert rep["oscillating"] == ["a", "b"]
    rep = oscillation_report(t, fast + 0.1 * np.sin(40 * t)[:, None], 2 * fast, ["a", "b"],
                             rel=2.0)
    assert rep["oscillating"] == []
    # a steady gain and lag on a moving reference is a tracking error, not an oscillation
    lagging = 0.8 * np.cos(t - 0.3)[:, None] * np.ones((1, 2))
    lagging[:, 1] += 0.1 * np.sin(2 * np.pi * 2.5 * t)  # ... unless a mode rides on it
    rep = oscillation_report(t, lagging, fast, ["a", "b"])
    assert rep["oscillating"] == ["b"]
    assert rep["coordinates"]["b"]["error_rms"] == pytest.approx(0.1 / math.sqrt(2), rel=0.05)
    # a run shorter than 2 s is not checked (its second half is the start transient)
    short = t <= 1.0
    rep = oscillation_report(t[short], np.stack([sustained, settling], axis=1)[short],
                             ref[short], ["a", "b"])
    assert rep["oscillating"] == [] and "not checked" in rep["rule"]


# -- the robot's collision rules -----------------------------------------------------------


def test_srdf_disabled_pairs_make_baxters_start_pose():
    """Baxter's SRDF (found beside its URDF) disables right_wrist / right_upper_forearm_visual;
    without it every pose that meets the task collides there and the message names the pair and
    the key that turns it off; with it the start pose is found."""
    from mobman_pin.robot.startpose import StartPoseError, solve_start_pose

    urdf = resolve_erd("example-robot-data:baxter_description/urdf/baxter.urdf")
    srdf = find_srdf(urdf)
    assert srdf is not None and srdf.name == "baxter_manipulation.srdf"
    pairs = disabled_pairs(srdf)
    assert frozenset(("right_wrist", "right_upper_forearm_visual")) in pairs
    r = load_robot(urdf, locked_prefixes=("head_", "left_", "l_gripper", "r_gripper"))
    with pytest.raises(StartPoseError, match=r"right_wrist / right_upper_forearm_visual.*"
                                             r"allow_collisions"):
        solve_start_pose(r, "right_gripper", (0, 0, 1), 0.6, restarts=8)
    res = solve_start_pose(r, "right_gripper", (0, 0, 1), 0.6, disabled_pairs=pairs)
    assert res.collision_checked and res.position_error < 1e-9


def test_srdf_from_the_scenario_and_allow_collisions(tmp_path):
    bad = tmp_path / "x.srdf"
    bad.write_text('<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY a "b">]>\n<robot name="r"/>')
    with pytest.raises(URDFError, match="entities"):
        disabled_pairs(bad)
    good = tmp_path / "y.srdf"
    good.write_text('<robot name="r"><disable_collisions link1="a" link2="b" reason="x"/>'
                    '<disable_collisions link1="c" link2="c"/></robot>')
    assert disabled_pairs(good) == {frozenset(("a", "b"))}
    text = _UR3.replace("[robot]\n", '[robot]\nsrdf = "y.srdf"\n') + \
        '[initial]\nallow_collisions = [["wrist_1_link", "wrist_3_link"]]\n'
    sc = parse_scenario(text, path=tmp_path / "s.toml")
    assert sc.robot.srdf == good.resolve()
    from mobman_pin.scenarios.auto import collision_rules

    pairs, src = collision_rules(sc, load_robot("ur5"))
    assert src == str(good.resolve())
    assert pairs == {frozenset(("a", "b")), frozenset(("wrist_1_link", "wrist_3_link"))}
    with pytest.raises(ScenarioError, match=r"robot\.srdf: SRDF file not found"):
        parse_scenario(_UR3.replace("[robot]\n", '[robot]\nsrdf = "none.srdf"\n'),
                       path=tmp_path / "s.toml")


# -- short lock suggestions ----------------------------------------------------------------


def test_lock_prefixes():
    pre, names = lock_prefixes(["arm_left_1_joint", "arm_left_2_joint", "head_1_joint",
                                "hand_right_thumb_joint", "hand_left_x"],
                               ["arm_right_1_joint", "torso_lift_joint"])
    assert pre == ["arm_left_", "head_", "hand_"] and names == []
    pre, names = lock_prefixes(["joint7"], ["joint1"])
    assert pre == [] and names == ["joint7"]


def test_tiago_dual_suggestion_is_one_short_line():
    """TIAGo dual loaded whole (101 motors): the suggestion is one locked_prefixes line that
    keeps the wheels, the torso and the right arm and locks the rest, its hands included; loaded
    with it, exactly those joints move."""
    urdf = resolve_erd("example-robot-data:tiago_description/robots/tiago_dual.urdf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MobmanWarning)  # its antenna inertias
        r = load_robot(urdf)
    msg = chains_message(r, "arm_right_tool_link")
    line = msg.splitlines()[-1]
    assert "locked_prefixes = [" in line and len(line) < 250, line
    prefixes, names = suggested_locks(r, "arm_right_tool_link")
    assert "hand_" in prefixes and not names
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MobmanWarning)
        r2 = load_robot(urdf, locked_prefixes=prefixes)
    assert set(r2.arm_joints) == {"torso_lift_joint", *(f"arm_right_{i}_joint"
                                                         for i in range(1, 8))}


def test_example_robot_data_spec():
    p = resolve_erd("example-robot-data:xarm_description/urdf/xarm7.urdf")
    assert p == (example_robot_data_dir() / "robots" / "xarm_description/urdf/xarm7.urdf").resolve()
    assert resolve_erd("ur5") is None
    with pytest.raises(URDFError, match="leaves"):
        resolve_erd("example-robot-data:../../etc/passwd.urdf")
