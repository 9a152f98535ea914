"""The check before the run that a task fits its drives (mobman_pin/scenarios/feasibility.py):
misfits refused with the joint, the instant, the need, the limit and the ways out; warned
instead on request; the needs it predicts are those a run meets; every shipped scenario and
the any-robot corpus fit."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.exceptions import FeasibilityError, MotorSaturationWarning, ScenarioError
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.scenarios.feasibility import task_needs
from mobman_pin.scenarios.runner import build
from mobman_pin.sim import _engine
from mobman_pin.sim.compiled import simulate_compiled

ROOT = Path(__file__).resolve().parents[1]

#: the SO-100 (35 N m, 1 rad/s joints) on the shipped base, its shoulder swinging at 1.5 rad/s
SO100_FAST = """
contact = { frame = "gripper", normal = [0.0, 0.0, 1.0], offset = 0.35 }
force = { setpoint = 5.0 }
trajectory = { base_x = { kind = "move", by = 0.2, duration = 4.0 }, shoulder_pan = { kind = "sine", amplitude = 0.5, omega = 3.0, ramp = 1.0 } }
[robot]
spec = "example-robot-data:so_arm_description/urdf/so100.urdf"
locked_joints = { gripper = 0.0 }
[simulation]
duration = 4.0
"""


def test_a_task_beyond_its_drives_is_refused_naming_joint_instant_need_and_ways_out(tmp_path):
    """The SO-100's shoulder asked 1.5 rad/s against its 1 rad/s limit: refused before the run,
    naming the key, the joint, the instant, both numbers and the ways out; the report rides on
    the error."""
    sc = parse_scenario(SO100_FAST, path=tmp_path / "so100.toml")
    with pytest.raises(FeasibilityError) as ei:
        build(sc)
    e = ei.value
    assert isinstance(e, ScenarioError) and e.key == "simulation.feasibility"
    msg = str(e)
    assert "shoulder_pan" in msg and "1.5 rad/s" in msg and "velocity limit 1 rad/s" in msg
    assert "a slower motion" in msg and 'feasibility = "warn"' in msg and "so100.toml" in msg
    over = e.report["over"][0]
    assert over["joint"] == "shoulder_pan" and over["what"] == "speed"
    assert over["needed"] == pytest.approx(1.5, rel=0.02) and over["available"] == 1.0
    # the instant: the sine's velocity peaks where cos(3 t) = 1 after its 1 s ramp
    assert abs(np.cos(3.0 * over["t_s"])) > 0.99 and over["t_s"] >= 1.0


def test_warn_runs_the_task_and_off_skips_the_check(tmp_path):
    """feasibility = "warn" builds the run with a MotorSaturationWarning saying the same;
    "off" builds it silently without a report."""
    warn = parse_scenario(SO100_FAST.replace("duration = 4.0\n", 'duration = 4.0\nfeasibility = '
                                             '"warn"\n', 1), path=tmp_path / "w.toml")
    with pytest.warns(MotorSaturationWarning, match="does not fit the drives: shoulder_pan"):
        s = build(warn)
    assert s.feasibility["fits"] is False and s.feasibility["mode"] == "warn"
    off = parse_scenario(SO100_FAST.replace("duration = 4.0\n", 'duration = 4.0\nfeasibility = '
                                            '"off"\n', 1), path=tmp_path / "o.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("error", MotorSaturationWarning)
        assert build(off).feasibility is None


def test_a_supply_too_low_for_the_task_names_a_supply_that_fits(tmp_path):
    """Given motors at a 5 V supply on the xArm7: the voltage the motion needs is past it; the
    message proposes a v_max above the need."""
    text = (ROOT / "tests/data/any_robot/xarm7.toml").read_text() + \
        '[plant.true.motors]\nv_max = 5.0\n'
    with pytest.raises(FeasibilityError) as ei:
        build(parse_scenario(text, path=tmp_path / "x.toml"))
    over = [o for o in ei.value.report["over"] if o["what"] == "voltage"]
    assert over and all(o["available"] == 5.0 and o["needed"] > 5.0 for o in over)
    v = float(str(ei.value).split("v_max = ")[1].split(" ")[0])
    assert v > max(o["needed"] for o in over)


@pytest.mark.skipif(_engine.load_core() is None, reason="compiled engine unavailable")
def test_the_predicted_currents_are_those_the_run_draws():
    """xArm7, 2 s: after the start transient the currents the check predicts along the reference
    match the run's logged currents to 2 % of their peak (the nominal model is the true one
    here, the controller tracks to 1e-5)."""
    s = build(load_scenario(ROOT / "tests/data/any_robot/xarm7.toml"))
    res = simulate_compiled(s.plant, s.controller, s.nominal, s.reference, s.q0, s.v0, 2.0,
                            dt_sim=s.scenario.simulation.dt_sim,
                            dt_control=s.scenario.simulation.dt_control, progress=False)
    need = task_needs(s.nominal.model, s.plant.motors, s.reference, s.q0, 2.0,
                      s.plant.disturbance)
    t, current = res["t"], res["I"]
    keep = need["t"] >= 0.5
    logged = np.stack([np.interp(need["t"][keep], t, current[:, i])
                       for i in range(current.shape[1])], axis=1)
    peak = np.abs(logged).max(axis=0)
    err = np.abs(logged - need["current"][keep]).max(axis=0)
    assert np.all(err <= 0.02 * peak + 1e-6), (err / peak).tolist()


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml"))
                         + sorted((ROOT / "tests/data/any_robot").glob("*.toml")),
                         ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_every_shipped_scenario_fits_its_drives(path):
    """Every shipped scenario and the any-robot corpus pass the check (with headroom per drive
    recorded for speed, current and voltage, and each joint's margin to its position limits)."""
    s = build(load_scenario(path))
    rep = s.feasibility
    assert rep["fits"] and not rep["over"]
    assert set(rep["joints"]) == set(s.robot.actuated_joints)
    for row in rep["joints"].values():
        assert set(row) == {"speed", "current", "voltage", "start", "position"}
        m = row["position"]["margin"]  # inside the URDF's position limits (issue 32, point 2)
        assert m is None or m >= 0.0
        for what in ("speed", "current", "voltage"):
            r = row[what]
            assert r["ratio"] is None or r["ratio"] <= 1.0
