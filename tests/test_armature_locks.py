"""Rotor inertia (armature J_m G_r^2), locked joints and wheel joints from the scenario and the
CLI, the whole-body message, `mobman describe --json`."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.cli.main import main
from mobman_pin.exceptions import ScenarioError
from mobman_pin.robot import load_robot
from mobman_pin.robot.armature import with_armature
from mobman_pin.scenarios import parse_scenario
from mobman_pin.scenarios.runner import build
from mobman_pin.sim import _engine
from mobman_pin.sim.loop import simulate

ROOT = Path(__file__).resolve().parents[1]


def _ur5_text(motor_extra: str = "") -> str:
    text = (ROOT / "scenarios" / "ur5.toml").read_text()
    return text.replace("G_r = 100.0\n", f"G_r = 100.0\n{motor_extra}", 1)


def test_armature_is_on_the_diagonal_of_M_and_in_M_L():
    """J_m = 2e-5 kg m^2 per motor, G_r = 100: the joint-space M gains J_m G_r^2 = 0.2 on every
    motor joint (and nothing elsewhere), and the reduced M_L gains (H L)^T A (H L), computed
    here from the armature-free model's H and L."""
    J_m = [2e-5] * 2 + [1e-5 * (i + 1) for i in range(6)]
    sc0 = parse_scenario(_ur5_text(), path=ROOT / "scenarios" / "ur5.toml")
    sc1 = parse_scenario(_ur5_text(f"J_m = {J_m}\n"), path=ROOT / "scenarios" / "ur5.toml")
    s0, s1 = build(sc0), build(sc1)
    rob = s0.robot
    q = s0.q0
    arm = np.array(J_m) * 100.0**2  # J_m G_r^2, by hand
    A = np.zeros(rob.nv)
    A[rob.joint_indices(rob.actuated_joints)] = arm
    for s in (s1.plant.model, s1.nominal.model):
        dM = s.robot.mass_matrix(q) - rob.mass_matrix(q)
        np.testing.assert_allclose(dM, np.diag(A), atol=1e-12)
    t0 = s0.nominal.model.evaluate(q, np.zeros(rob.nv))
    t1 = s1.nominal.model.evaluate(q, np.zeros(rob.nv))
    HL = t0.H @ t0.L
    np.testing.assert_allclose(t1.M_L - t0.M_L, HL.T @ np.diag(A) @ HL, atol=1e-10)
    # a motion coordinate that moves only its own joint (a unit column of H L: the last
    # wrist, about the tool axis normal to the table) gains exactly its own J_m G_r^2
    unit = 0
    for i, name in enumerate(s0.nominal.model.motion):
        col = np.abs(HL[:, i])
        if name in rob.arm_joints and col.max() == pytest.approx(1.0) and \
                np.sort(col)[-2] < 1e-12:
            unit += 1
            assert t1.M_L[i, i] - t0.M_L[i, i] == pytest.approx(
                arm[list(rob.actuated_joints).index(name)], rel=1e-9)
    assert unit >= 1
    assert s1.plant.motors.as_dict()["J_m"] == J_m


def test_armature_copy_leaves_the_robot_alone():
    r = load_robot("ur5")
    a = np.full(len(r.actuated_joints), 0.1)
    r2 = with_armature(r, a)
    assert r2 is not r and not np.any(r.model.armature)
    assert with_armature(r, np.zeros_like(a)) is r
    with pytest.raises(ValueError, match="armature"):
        with_armature(r, -a)


@pytest.mark.skipif(_engine.load_core() is None, reason="compiled engine unavailable")
def test_armature_python_and_compiled_engines_agree():
    """With nonzero armature in plant and nominal model (the compiled engine gets it through the
    serialized Pinocchio model: crba adds it) both engines give the same run to 1e-9."""
    from mobman_pin.sim.compiled import simulate_compiled

    sc = parse_scenario(_ur5_text("J_m = 3e-5\n"), path=ROOT / "scenarios" / "ur5.toml")
    s = build(sc)
    assert np.any(s.plant.model.robot.model.armature)
    args = (s.plant, s.controller, s.nominal, s.reference, s.q0, s.v0, 0.2)
    kw = dict(dt_sim=5e-4, dt_control=5e-4, log_every=1, progress=False, integrator="ab2")
    rp = simulate(*args, **kw)
    s2 = build(sc)
    rc = simulate_compiled(s2.plant, s2.controller, s2.nominal, s2.reference, s2.q0, s2.v0,
                           0.2, **kw)
    for key in ("q", "v", "I", "lambda_h", "voltage"):
        a, b = np.asarray(rp[key]), np.asarray(rc[key])
        assert np.array_equal(np.isnan(a), np.isnan(b)), key  # the last voltage row: NaN
        scale = max(1.0, float(np.nanmax(np.abs(a))))
        assert np.nanmax(np.abs(a - b)) <= 1e-9 * scale, key
    # and the armature changed the run (so the agreement is not trivially about a zero term)
    s3 = build(parse_scenario(_ur5_text(), path=ROOT / "scenarios" / "ur5.toml"))
    r0 = simulate_compiled(s3.plant, s3.controller, s3.nominal, s3.reference, s3.q0, s3.v0,
                           0.2, **kw)
    assert np.abs(np.asarray(r0["v"]) - np.asarray(rc["v"])).max() > 1e-6


def test_bad_J_m_is_refused():
    with pytest.raises(ScenarioError, match="J_m"):
        parse_scenario(_ur5_text("J_m = -1.0\n"))


# -- locks and wheels ---------------------------------------------------------------------


def _minimal(spec: str, frame: str, offset: float, extra_robot: str = "", rest: str = "") -> str:
    return (f'[robot]\nspec = "{spec}"\n{extra_robot}\n[contact]\nframe = "{frame}"\n'
            f"normal = [0.0, 0.0, 1.0]\noffset = {offset}\n\n[force]\nsetpoint = 10.0\n{rest}")


def test_locked_joints_from_the_scenario(tmp_path):
    """[robot] locked_joints names joints of the URDF (not of the loaded robot): it works, the
    joint is gone from q at its value, an unknown name and a locked joint used elsewhere are
    explained."""
    text = _minimal("ur5", "tool0", 0.45, "locked_joints = { wrist_3_joint = 0.3 }")
    s = build(parse_scenario(text, path=tmp_path / "a.toml"))
    assert "wrist_3_joint" not in s.robot.joint_names
    assert s.robot.locked["wrist_3_joint"] == 0.3
    assert len(s.robot.actuated_joints) == 2 + 5
    with pytest.raises(ScenarioError, match=r"robot\.locked_joints.*wrist_9_joint"):
        build(parse_scenario(_minimal("ur5", "tool0", 0.45, "locked_joints = { wrist_9_joint = 0 }"),
                             path=tmp_path / "b.toml"))
    bad = text + '\n[initial]\nposition = { wrist_3_joint = 0.1 }\n'
    with pytest.raises(ScenarioError, match=r"initial\.position: joint 'wrist_3_joint' is locked"):
        build(parse_scenario(bad, path=tmp_path / "c.toml"))


def test_wheel_joints_from_the_scenario(tmp_path):
    text = _minimal("tiago", "arm_tool_link", 0.6,
                    'wheel_joints = ["wheel_left_joint", "wheel_right_joint"]')
    sc = parse_scenario(text, path=tmp_path / "a.toml")
    assert sc.robot.wheel_joints == ("wheel_left_joint", "wheel_right_joint")
    from mobman_pin.robot.chains import load_scenario_robot

    assert load_scenario_robot(sc).wheel_joints == ("wheel_left_joint", "wheel_right_joint")
    with pytest.raises(ScenarioError, match="wheel_joints"):
        parse_scenario(_minimal("tiago", "arm_tool_link", 0.6, 'wheel_joints = ["a"]'))
    bad = parse_scenario(_minimal("tiago", "arm_tool_link", 0.6,
                                  'wheel_joints = ["wheel_left_joint", "nope_joint"]'))
    with pytest.raises(ScenarioError, match=r"robot\.wheel_joints.*nope_joint"):
        load_scenario_robot(bad)


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")  # the antenna inertias
def test_whole_body_robot_without_locks_lists_its_chains(tmp_path):
    """TIAGo's URDF loaded whole (by path: nothing locked) has motors on the torso/arm, head
    and hand chains: the warning lists them and says which to lock for the contact frame."""
    from mobman_pin.robot.chains import WholeBodyWarning, load_scenario_robot
    from mobman_pin.robot.registry import TIAGO, example_robot_data_dir

    path = example_robot_data_dir() / TIAGO.urdf
    sc = parse_scenario(_minimal(str(path), "arm_tool_link", 0.6), path=tmp_path / "a.toml")
    with pytest.warns(WholeBodyWarning) as rec:
        robot = load_scenario_robot(sc)
    # (the URDF's two antenna links also warn: their inertias are not physically valid)
    msg = next(str(r.message) for r in rec if issubclass(r.category, WholeBodyWarning))
    assert "head_1_joint" in msg and "arm_1_joint" in msg and "hand_" in msg
    assert "(moves the contact frame)" in msg
    lock_line = [ln for ln in msg.splitlines() if ln.startswith("lock the")][0]
    # one short line by name prefix (issue 24), not every joint by name
    assert lock_line.endswith('locked_prefixes = ["hand_", "head_"]')
    # locking what it says leaves one chain
    from mobman_pin.robot.chains import motor_chains

    heads = [n for n in robot.arm_joints if n.startswith(("head_", "hand_"))]
    r2 = load_robot(str(path), locked={n: 0.0 for n in heads})
    assert len(motor_chains(r2)) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", WholeBodyWarning)
        load_scenario_robot(sc.replace(robot=sc.robot.replace(locked_joints={n: 0.0 for n in heads})))


def test_describe_and_compose_take_lock_and_wheels(tmp_path, capsys):
    assert main(["describe", "ur5", "--lock", "wrist_3_joint=0.2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert "wrist_3_joint" not in d["motors"] and d["locked"] == {"wrist_3_joint": 0.2}
    names = [j["joint"] for j in d["tree"]]
    assert names[:3] == ["base_x", "base_y", "base_theta"]
    assert "tool0" in d["end_effector_candidates"]
    assert d["wheels"]["radius_m"] == pytest.approx(0.1)
    # the inertia column is diag M at the home pose (independently: crba)
    r = load_robot("ur5", locked={"wrist_3_joint": 0.2})
    M = r.mass_matrix(r.q_home)
    for n, v in d["inertia"].items():
        i = r.joint_index(n)
        assert v["link_kg_m2"] == pytest.approx(M[i, i], rel=1e-12)
    assert main(["describe", "tiago", "--wheels", "wheel_left_joint", "wheel_right_joint"]) == 0
    out = capsys.readouterr().out
    assert "kinematic tree" in out and "arm_1_joint" in out and "suggested" in out
    f = tmp_path / "r.urdf"
    assert main(["compose", "ur5", "--lock", "wrist_3_joint=0.2", "--out", str(f)]) == 0
    assert load_robot(str(f)).nq == load_robot("ur5").nq - 1
    assert main(["describe", "ur5", "--lock", "wrist_3_joint"]) == 2  # no value: bad argument
    assert main(["describe", "ur5", "--lock", "wrist_9_joint=0"]) == 1  # unknown: explained
    assert "wrist_9_joint" in capsys.readouterr().err


def test_describe_a_scenario_shows_rotor_inertia_and_its_gains(tmp_path, capsys):
    """`mobman describe S.toml`: the scenario's motors (J_m G_r^2 per joint, 1e-5 * 100^2 =
    0.1) and the gains sized for it at its start pose (the fastest mode below its limit)."""
    path = tmp_path / "ur5.toml"
    path.write_text(_ur5_text("J_m = 1e-5\n").replace(
        'spec = "ur5"', 'spec = "ur5"\nlocked_joints = { wrist_3_joint = 0.0 }').replace(
        ', "wrist_3_joint"]', "]").replace(
        '"wrist_2_joint", "wrist_3_joint"]', '"wrist_2_joint"]').replace(
        "[trajectory.wrist_3_joint]\nkind = \"constant\"\nvalue = 0.0\n", ""))
    assert main(["describe", str(path), "--json"]) == 0, capsys.readouterr().err
    d = json.loads(capsys.readouterr().out)
    assert "wrist_3_joint" not in d["motors"]
    for v in d["inertia"].values():
        assert v["rotor_reflected_kg_m2"] == pytest.approx(1e-5 * 100.0**2)
        assert v["total_kg_m2"] == pytest.approx(v["link_kg_m2"] + 0.1)
    sg = d["suggested_gains"]["scenario"]
    assert len(sg["gains"]["K_p"]) == 6
    assert sg["design"]["fastest_mode_1_s"] <= sg["design"]["fastest_mode_limit_1_s"]
    assert main(["describe", str(path)]) == 0
    assert "gains sized for the scenario" in capsys.readouterr().out
