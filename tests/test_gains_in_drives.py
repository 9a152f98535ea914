"""The automatic gains stay inside the drives (issue 32, point 2): for the reference plus the
stated start error (controllers/autogains.py START_ERROR and the reference's own offset) the
commanded currents and voltages stay within the rated currents and the supply; the bandwidth
is lowered, and said so, only when they would not; the paper's robot keeps the paper's gains."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobman_pin.controllers import autogains
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.scenarios.feasibility import gain_limits, task_needs
from mobman_pin.scenarios.runner import build

ROOT = Path(__file__).resolve().parents[1]


def _limits(s):
    """The drives dict build() gives size_gains, recomputed from a built set-up."""
    needs = task_needs(s.nominal.model, s.plant.motors, s.reference, s.q0,
                       s.scenario.simulation.duration, s.plant.disturbance)
    return gain_limits(s.robot, s.nominal.model, s.plant.motors, s.auto.get("motors"), needs,
                       s.reference, s.q0, s.v0)


@pytest.mark.parametrize("name", ["tiago_dual", "baxter"])
def test_sized_gains_keep_the_start_command_inside_the_drives(name):
    """TIAGo dual and Baxter: the default bandwidth (62.5 rad/s) would ask a wheel drive for
    more than its supply through the command filter; the design lowers it to the largest that
    fits (within 1 %), notes why, and the start command then fits every drive."""
    s = build(load_scenario(ROOT / f"tests/data/any_robot/{name}.toml"))
    d = s.auto["design"]
    omega = d["bandwidth_rad_s"]
    assert omega < 62.5 and any("start error" in n for n in d["notes"])
    drives = _limits(s)
    t0 = s.nominal.model.evaluate(s.q0, np.zeros(s.nominal.model.n))
    m = np.asarray(d["apparent_inertia_min"])
    assert autogains._fits(t0, s.nominal.motors, drives, m, 1.0, omega)
    assert not autogains._fits(t0, s.nominal.motors, drives, m, 1.0, omega * 1.01)
    # the gains are those of that bandwidth: K_p + W Phi/rho = 2 omega m, K_i = omega^2 m
    g = s.scenario.controller.gains
    assert np.allclose(np.asarray(g["K_i"]), omega**2 * m, rtol=1e-9)


def test_gains_inside_the_drives_are_unchanged_where_they_fit():
    """xArm7: the default bandwidth fits its drives; nothing is lowered."""
    s = build(load_scenario(ROOT / "tests/data/any_robot/xarm7.toml"))
    assert s.auto["design"]["bandwidth_rad_s"] == pytest.approx(62.5)
    assert not any("start error" in n for n in s.auto["design"]["notes"])


def test_the_paper_keeps_the_paper_gains():
    """The paper's scenario keeps its printed gains (no automatic gains, no drive limits)."""
    s = build(load_scenario(ROOT / "scenarios/paper.toml"))
    g = s.scenario.controller.gains
    assert not s.scenario.controller.auto_gains and "design" not in s.auto
    assert tuple(g["K_p"]) == (1.0, 1.0, 1.0) and g["K_fI"] == 20.0 and g["K_d"] == 10.0
    assert tuple(g["c"]) == (8.0,) * 5 and g["rho"] == 0.05


def test_a_larger_start_error_lowers_the_bandwidth_further(tmp_path):
    """The xArm7 asked to start 0.05 rad off its reference on joint1: the start step is part of
    the start error, so the bandwidth drops until that command fits."""
    text = (ROOT / "tests/data/any_robot/xarm7.toml").read_text()
    s0 = build(parse_scenario(text, path=tmp_path / "a.toml"))
    q = s0.q0[s0.robot.joint_index("joint1")]
    text += f"joint1 = {{ kind = \"constant\", value = {q + 0.05} }}\n"
    s = build(parse_scenario(text, path=tmp_path / "b.toml"))
    assert s.auto["design"]["bandwidth_rad_s"] < 0.9 * 62.5


def test_the_command_filter_lengthens_where_the_start_would_reach_the_supply():
    """UR5 on the base (the corpus scenario): its shoulder lift's holding current, rising from
    zero through a 1 ms filter, would sit at the 48 V supply (the feasibility check predicts
    56 V with the robust loop's alpha_0 term); the design lengthens the filter, says so, and
    the start then fits (its predicted start voltage under 0.6 x the supply)."""
    from mobman_pin.scenarios.feasibility import TAU_FILTER, start_needs

    s = build(load_scenario(ROOT / "tests/data/erd/ur5.toml"))
    tau_f = s.scenario.controller.gains["tau_filter"]
    assert tau_f > 2e-3 and any("command filter lengthened" in n
                                for n in s.auto["design"]["notes"])
    start = s.feasibility["joints"]["shoulder_lift_joint"]["start"]["voltage"]
    assert start["ratio"] < 0.6
    # the same start through the default 1 ms filter: past the supply
    joints = list(s.robot.actuated_joints)
    i = joints.index("shoulder_lift_joint")
    fb = lambda tm: np.zeros(s.nominal.model.p - s.nominal.model.k)  # noqa: E731
    fast = start_needs(s.nominal.model, s.plant.motors, s.reference, s.q0, s.v0, fb,
                       tau_filter=TAU_FILTER, alpha0=0.008)
    assert abs(fast["voltage"][i]) > 48.0
