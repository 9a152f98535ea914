"""A robot in minutes: the start pose from the task (inverse kinematics), gains from the model,
and three example-robot-data arms that no shipped scenario uses, each run from a minimal
scenario (robot, contact frame, surface, force)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mobman_pin.robot import load_robot
from mobman_pin.robot.registry import example_robot_data_dir
from mobman_pin.robot.startpose import StartPoseError, solve_start_pose
from mobman_pin.scenarios import parse_scenario
from mobman_pin.scenarios.runner import build, run_scenario
from mobman_pin.sim import _engine

ROOT = Path(__file__).resolve().parents[1]

#: example-robot-data arms no shipped scenario uses: (URDF, contact frame, table height [m],
#: locked joints)
ARMS = {
    "ur3": ("robots/ur_description/urdf/ur3_robot.urdf", "tool0", 0.35, {}),
    "ur10": ("robots/ur_description/urdf/ur10_robot.urdf", "tool0", 0.45, {}),
    "z1": ("robots/z1_description/urdf/z1.urdf", "gripperMover", 0.35, {"jointGripper": 0.0}),
}


def minimal_scenario(arm: str, force: float = 10.0) -> str:
    """The minimal scenario of an arm: robot, contact frame, surface, force."""
    urdf, frame, height, locked = ARMS[arm]
    lock = ("locked_joints = { " + ", ".join(f"{k} = {v}" for k, v in locked.items()) + " }\n"
            if locked else "")
    return (f'[robot]\nspec = "{example_robot_data_dir() / urdf}"\n{lock}\n'
            f'[contact]\nframe = "{frame}"\nnormal = [0.0, 0.0, 1.0]\noffset = {height}\n\n'
            f"[force]\nsetpoint = {force}\n")


def _tool(robot, q, frame, axis=2):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    M = data.oMf[robot.frame_id(frame)]
    return M.translation.copy(), M.rotation[:, axis].copy()


def test_start_pose_meets_the_task_within_limits():
    """UR5, base at (0.2, -0.1, 0.5 rad): the tool0 point at a given table point with its z axis
    down, checked by forward kinematics on a fresh Data; within the limits, well conditioned."""
    r = load_robot("ur5")
    target = np.array([0.65, 0.2, 0.45])
    res = solve_start_pose(r, "tool0", (0, 0, 1), 0.45, base=(0.2, -0.1, 0.5), target=target)
    p, z = _tool(r, res.q, "tool0")
    assert np.linalg.norm(p - target) < 1e-6
    assert np.dot(z, [0, 0, -1]) > 1 - 1e-8
    np.testing.assert_allclose(res.q[:3], [0.2, -0.1, 0.5])
    lo, hi = r.model.lowerPositionLimit, r.model.upperPositionLimit
    idx = r.joint_indices(r.arm_joints)
    assert np.all(res.q[idx] > lo[idx]) and np.all(res.q[idx] < hi[idx])
    assert res.condition < 1e3 and res.limit_margin > 0
    # a tilted approach: the tool's z axis along (0.3, 0, -1)
    d = np.array([0.3, 0.0, -1.0]) / np.linalg.norm([0.3, 0.0, -1.0])
    res2 = solve_start_pose(r, "tool0", (0, 0, 1), 0.45, base=(0.2, -0.1, 0.5), target=target,
                            approach=d)
    p2, z2 = _tool(r, res2.q, "tool0")
    assert np.linalg.norm(p2 - target) < 1e-6 and np.dot(z2, d) > 1 - 1e-8


def test_unreachable_start_pose_gives_the_closest_residual():
    r = load_robot("ur5")
    with pytest.raises(StartPoseError, match=r"closest has a position residual (\d|\.)+") as e:
        solve_start_pose(r, "tool0", (0, 0, 1), 0.45, target=(3.0, 0.0, 0.45), restarts=3)
    resid = float(str(e.value).split("position residual ")[1].split(" m")[0])
    assert 1.5 < resid < 3.0  # ~3 m away, the UR5 reaches ~0.85 m


def test_auto_pose_and_gains_are_recorded(tmp_path):
    """The minimal scenario: the chosen pose satisfies the contact (h = 0) and the tool points
    into the table; the gains respect the fastest-mode rule, recomputed here from M_L; all of it
    is in summary.json."""
    sc = parse_scenario(minimal_scenario("ur3"), path=tmp_path / "ur3.toml")
    s = build(sc)
    cm = s.nominal.model
    st = cm.state(s.q0, np.zeros(cm.n), dynamics=False)
    h, _, _ = cm.holonomic_terms(st)
    assert abs(h[0]) < 1e-10
    _, z = _tool(s.robot, s.q0, "tool0")
    assert z[2] < -0.999
    g = dict(s.scenario.controller.gains)
    t = cm.evaluate(s.q0, np.zeros(cm.n))
    K = np.asarray(g["K_p"]) + np.asarray(g["W"]) * 4.0 / g["rho"]  # Phi = c3 + c4 (hold)
    fastest = np.linalg.eigvals(np.linalg.solve(t.M_L, np.diag(K))).real.max()
    limit = 0.5 / sc.simulation.dt_control
    assert fastest <= limit
    assert s.auto["design"]["fastest_mode_1_s"] == pytest.approx(fastest, rel=1e-6)
    # K_i = omega^2 m with m the smallest apparent inertia 1/(M_L^-1)_ii over the sampled
    # configurations, which includes the start pose: m <= its value there
    w = s.auto["design"]["bandwidth_rad_s"]
    m = np.array(s.auto["design"]["apparent_inertia_min"])
    np.testing.assert_allclose(g["K_i"], w**2 * m)
    assert np.all(m <= 1.0 / np.diag(np.linalg.inv(t.M_L)) * (1 + 1e-12))
    res, summary, path = run_scenario(sc, tmp_path / "run", progress=False, duration=0.05)
    saved = json.loads((path / "summary.json").read_text())
    assert saved["auto"]["gains"]["K_p"] == pytest.approx(list(g["K_p"]))
    assert saved["scenario"]["initial"]["position"] == pytest.approx(
        {k: float(s.q0[s.robot.joint_index(k)]) for k in saved["scenario"]["initial"]["position"]},
        abs=1e-8)
    assert saved["scenario"]["controller"]["gains"]["K_i"] == pytest.approx(list(g["K_i"]))


@pytest.mark.skipif(_engine.load_core() is None, reason="compiled engine unavailable")
@pytest.mark.parametrize("arm", sorted(ARMS))
def test_new_arm_from_a_minimal_scenario(arm, tmp_path):
    """Each arm from its minimal scenario, 10 s on the compiled engine: the force within 2 % of
    the set-point after 2 s, tracking error below 0.01 at the end, no joint outside its limits,
    no joint drifting from the start pose."""
    import warnings

    from mobman_pin.exceptions import MobmanWarning

    sc = parse_scenario(minimal_scenario(arm), path=tmp_path / f"{arm}.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("error", MobmanWarning)  # no drift, limit or contact warning
        res, summary, _ = run_scenario(sc, None, progress=False)
    assert summary["drift"] == [] and summary["contact_loss"]["count"] == 0
    assert not any(summary["joint_limits"].values()), summary["joint_limits"]  # position,
    # velocity and effort limits of the URDF
    assert summary["info"]["engine"] == "compiled"
    t = res["t"]
    lam = res["lambda_h"][:, 0]
    assert np.abs(lam[t >= 2.0] - 10.0).max() < 0.02 * 10.0, arm
    assert summary["final"]["tracking_error"] < 0.01
    robot = build(sc).robot
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    q = res["q"]
    idx = robot.joint_indices(robot.arm_joints)
    assert np.all(q[:, idx] >= lo[idx]) and np.all(q[:, idx] <= hi[idx])
    # no drift: every arm joint stays within 0.05 rad of where it started
    assert np.abs(q[:, idx] - q[0, idx]).max() < 0.05
    assert not summary.get("warnings")


def test_new_robot_notebook_executes(tmp_path):
    """notebooks/new_robot.ipynb runs top to bottom (a 3 s run of the Kinova arm from its
    minimal scenario): it shows one figure and the inline replay, and its checks pass."""
    import os

    import nbformat
    from nbclient import NotebookClient

    path = ROOT / "notebooks" / "new_robot.ipynb"
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        "commit the notebook without outputs"
    env = {"MOBMAN_NOTEBOOK_DURATION": "3.0", "MOBMAN_NOTEBOOK_OUT": str(tmp_path / "nb")}
    os.environ.update(env)
    try:
        NotebookClient(nb, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(ROOT)}}).execute()
    finally:
        for k in env:
            os.environ.pop(k, None)
    outs = [o for c in nb.cells for o in c.get("outputs", [])]
    assert sum("image/png" in o.get("data", {}) for o in outs) == 1
    assert any("<iframe srcdoc=" in o.get("data", {}).get("text/html", "") for o in outs)
    assert (tmp_path / "nb" / "replay.html").stat().st_size > 10_000


def test_auto_gain_keys(tmp_path):
    """Per-gain "auto" sizes only those gains (the given ones are kept), [controller.auto]
    bandwidth/damping set the design (K = 2 zeta omega m, K_i = omega^2 m), a bandwidth past
    the step rate's limit is lowered with a note, and bad keys are named."""
    from mobman_pin.exceptions import GainError, ScenarioError

    base = minimal_scenario("ur3")
    text = base + '\n[controller]\nname = "robust"\n[controller.gains]\nK_p = "auto"\nK_i = 5.0\n'
    s = build(parse_scenario(text, path=tmp_path / "a.toml"))
    g = dict(s.scenario.controller.gains)
    assert g["K_i"] == 5.0 and "W" not in g and len(g["K_p"]) == 7
    assert sorted(s.auto["gains"]) == ["K_p"]
    slow = base + ('\n[controller]\ngains = "auto"\n[controller.auto]\nbandwidth = 10.0\n'
                   "damping = 0.7\n")
    s2 = build(parse_scenario(slow, path=tmp_path / "b.toml"))
    g2, d2 = dict(s2.scenario.controller.gains), s2.auto["design"]
    m = np.array(d2["apparent_inertia_min"])
    assert d2["bandwidth_rad_s"] == 10.0 and d2["damping"] == 0.7
    K = np.asarray(g2["K_p"]) + np.asarray(g2["W"]) * d2["phi_max"] / g2["rho"]
    np.testing.assert_allclose(K, 2 * 0.7 * 10.0 * m)
    np.testing.assert_allclose(g2["K_i"], 100.0 * m)
    fast = slow.replace("bandwidth = 10.0", "bandwidth = 5000.0")
    s3 = build(parse_scenario(fast, path=tmp_path / "c.toml"))
    assert s3.auto["design"]["fastest_mode_1_s"] <= 0.5 / s3.scenario.simulation.dt_control
    assert any("lowered" in n for n in s3.auto["design"]["notes"])
    with pytest.raises(ScenarioError, match=r"controller\.auto\.speed"):
        parse_scenario(slow.replace("damping = 0.7", "speed = 1.0"))
    with pytest.raises(ScenarioError, match=r"controller\.gains"):
        parse_scenario(base + '\n[controller]\ngains = "fast"\n')
    with pytest.raises(GainError, match="K_zz"):
        build(parse_scenario(base + '\n[controller]\n[controller.gains]\nK_zz = "auto"\n',
                             path=tmp_path / "d.toml"))


def test_initial_task_keys_are_checked():
    from mobman_pin.exceptions import ScenarioError

    base = minimal_scenario("ur3")
    with pytest.raises(ScenarioError, match=r'initial\.base: .*pose = "auto"'):
        parse_scenario(base + '\n[initial]\npose = "joints"\nbase = [0.0, 0.0, 0.0]\n')
    with pytest.raises(ScenarioError, match=r"initial\.tool_axis"):
        parse_scenario(base + '\n[initial]\ntool_axis = "w"\n')
    with pytest.raises(ScenarioError, match=r"initial\.approach"):
        parse_scenario(base + "\n[initial]\napproach = [0.0, 0.0, 0.0]\n")
    sc = parse_scenario(base + "\n[initial]\nbase = [0.1, 0.2, 0.3]\ncontact_point = [0.5, 0.3,"
                        " 0.35]\n")
    assert sc.initial.auto_pose and sc.initial.base == (0.1, 0.2, 0.3)
    s = build(sc)
    np.testing.assert_allclose(s.q0[:3], [0.1, 0.2, 0.3], atol=1e-12)
    p, _ = _tool(s.robot, s.q0, "tool0")
    np.testing.assert_allclose(p, [0.5, 0.3, 0.35], atol=1e-8)


def test_simulate_prints_what_the_model_chose(tmp_path, capsys):
    from mobman_pin.cli.main import main

    path = tmp_path / "ur3.toml"
    path.write_text(minimal_scenario("ur3"))
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "--quiet",
                 "--duration", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "chosen from the model" in out and "start pose (IK" in out and "K_p = [" in out
    assert "fastest mode" in out


def test_force_loop_from_the_contact_stiffness(tmp_path):
    """With a compliant contact of stiffness k, K_fI stays a decade below the contact mode
    sqrt(k / m_c), m_c = 1 / (J M^-1 J^T) the effective mass along the normal (computed here
    from the nominal model's M and J at the start pose)."""
    text = minimal_scenario("ur3") + ('\n[controller]\ngains = "auto"\n[controller.auto]\n'
                                      "contact_stiffness = 2000.0\n")
    s = build(parse_scenario(text, path=tmp_path / "a.toml"))
    t = s.nominal.model.evaluate(s.q0, np.zeros(s.nominal.model.n))
    m_c = 1.0 / float((t.J @ np.linalg.solve(t.M, t.J.T))[0, 0])
    assert s.auto["design"]["contact_effective_mass_kg"] == pytest.approx(m_c)
    assert dict(s.scenario.controller.gains)["K_fI"] == pytest.approx(
        min(s.auto["design"]["bandwidth_rad_s"] / 4, np.sqrt(2000.0 / m_c) / 10))
    assert dict(s.scenario.controller.gains)["K_fI"] < 0.5 * s.auto["design"]["bandwidth_rad_s"] / 4


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")  # the shipped panda and tiago runs pass some URDF effort/velocity limits (reported in summary.json)
@pytest.mark.skipif(_engine.load_core() is None, reason="compiled engine unavailable")
@pytest.mark.parametrize("name", ["ur5", "panda", "tiago"])
def test_shipped_scenarios_with_automatic_gains(name):
    """The shipped robot scenarios (moving bases, a nominal model with weaker motors) with their
    hand-tuned gains replaced by gains = "auto": 10 s on the compiled engine, the force within
    2 % of the set-point after 2 s and the tracking error below 0.01 at the end."""
    import re

    path = ROOT / "scenarios" / f"{name}.toml"
    text = re.sub(r"\[controller\.gains\].*?(?=\n\[)", 'gains = "auto"\n', path.read_text(),
                  flags=re.S)
    sc = parse_scenario(text, path=path)
    assert sc.controller.auto_gains == ("*",)
    res, summary, _ = run_scenario(sc, None, progress=False)
    t, lam = res["t"], res["lambda_h"][:, 0]
    sp = sc.force.setpoint
    assert np.abs(lam[t >= 2.0] - sp).max() < 0.02 * sp
    assert summary["final"]["tracking_error"] < 0.01
    d = summary["auto"]["design"]
    assert d["fastest_mode_1_s"] <= d["fastest_mode_limit_1_s"]


def test_another_controller_by_name_gets_the_sized_gains(tmp_path):
    """`mobman simulate --controller X` on a gains = "auto" scenario: X (of the scenario's
    family) is built after the gains are sized and gets them, as the scenario's own controller
    does; a built Controller passed in is used as it is."""
    from mobman_pin.cli.main import main
    from mobman_pin.scenarios.controller_loader import controller_for_scenario

    sc = parse_scenario(minimal_scenario("ur3") + '\n[controller]\nname = "robust"\n'
                        'gains = "auto"\n')
    own = build(sc)
    other = build(sc, "nonrobust")
    assert other.controller.name == "nonrobust"
    sized = own.auto["gains"]
    assert other.auto["gains"] == sized
    for key in ("K_p", "K_i", "K_f"):
        np.testing.assert_allclose(np.ravel(other.controller.motion.gains.get(key, 0.0)
                                            if key != "K_f" else other.controller.force.gains[key]),
                                   np.ravel(sized[key]), err_msg=key)
    built = controller_for_scenario("nonrobust", sc)  # from the unsized scenario: defaults
    assert build(sc, built).controller is built
    path = tmp_path / "ur3.toml"
    path.write_text(minimal_scenario("ur3") + '\n[controller]\nname = "robust"\n'
                    'gains = "auto"\n')
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "--quiet",
                 "--duration", "0.5", "--controller", "nonrobust"]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["controller"] == "nonrobust"
    assert summary["final"]["force_error_N"] < 1e-2  # sized gains hold the force
