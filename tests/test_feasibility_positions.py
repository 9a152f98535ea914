"""Position limits in the check before the run (issue 32, point 2): the reference and the start
pose are compared with the URDF's joint position limits; a joint past one is refused naming the
joint, the instant (or the start pose), the value, the limit and the ways out; "warn" warns
instead; the report keeps every joint's range and margin."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mobman_pin.exceptions import FeasibilityError, MotorSaturationWarning
from mobman_pin.scenarios import parse_scenario
from mobman_pin.scenarios.runner import build

#: Panda on the shipped base (panda_joint1: +-2.8973 rad in its URDF), its first joint swept
PANDA = """
contact = { frame = "panda_hand_tcp", normal = [0.0, 0.0, 1.0], offset = 0.43 }
force = { setpoint = 10.0 }
trajectory = { base_x = { kind = "move", by = 0.3, duration = 4.0 }, panda_joint1 = { kind = "move", by = BY, duration = 3.9 } }
[robot]
spec = "example-robot-data:panda_description/urdf/panda.urdf"
locked_prefixes = ["panda_finger_"]
[simulation]
duration = 4.0
"""


def _quiet_build(sc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build(sc)


def test_a_reference_past_a_position_limit_is_refused_naming_joint_instant_value_limit(tmp_path):
    """panda_joint1 moved by 4 rad in 3.9 s (1.9 rad/s at most, inside its 2.175 rad/s) from its
    start pose (-0.87 rad) passes its 2.8973 rad upper limit: refused, naming the joint, the
    instant it passes, the value, the limit and the ways out."""
    sc = parse_scenario(PANDA.replace("BY", "4.0"), path=tmp_path / "panda.toml")
    with pytest.raises(FeasibilityError) as ei:
        _quiet_build(sc)
    msg = str(ei.value)
    assert "panda_joint1" in msg and "upper position limit 2.897" in msg, msg
    assert "a motion that keeps the joint inside its range" in msg and "contact.offset" in msg
    assert 'feasibility = "warn"' in msg
    pos = [o for o in ei.value.report["over"] if o["what"] == "position"]
    assert [o["joint"] for o in pos] == ["panda_joint1"]
    o = pos[0]
    assert o["side"] == "upper" and o["available"] == pytest.approx(2.8973, abs=1e-4)
    assert o["needed"] > 2.8973 and 0.0 < o["t_s"] <= 3.9 + 1e-9 and not o["start"]
    assert [x["what"] for x in ei.value.report["over"]] == ["position"]  # nothing else


def test_a_reference_inside_the_limits_fits_and_reports_each_margin(tmp_path):
    """The same sweep by 1 rad fits: no position misfit, and every limited joint's range and
    margin in the report (the wheels and continuous joints without a limit)."""
    st = _quiet_build(parse_scenario(PANDA.replace("BY", "1.0"), path=tmp_path / "p.toml"))
    rep = st.feasibility
    assert not [o for o in rep["over"] if o["what"] == "position"]
    j1 = rep["joints"]["panda_joint1"]["position"]
    assert j1["upper"] == pytest.approx(2.8973, abs=1e-4)
    assert j1["max"] - j1["min"] == pytest.approx(1.0, abs=1e-6)
    assert 0.0 < j1["margin"] < 2.8973
    assert rep["joints"]["wheel_left"]["position"]["margin"] is None


def test_warn_builds_the_run_and_says_the_same(tmp_path):
    """feasibility = "warn": the run is built, with a warning naming the joint and the limit."""
    text = PANDA.replace("BY", "4.0").replace("duration = 4.0\n", 'duration = 4.0\nfeasibility'
                                               ' = "warn"\n', 1)
    sc = parse_scenario(text, path=tmp_path / "w.toml")
    with pytest.warns(MotorSaturationWarning, match="panda_joint1 at t = .* past its URDF upper"):
        st = build(sc)
    assert st.feasibility["over"] and not st.feasibility["fits"]


def test_a_start_pose_past_a_limit_is_refused_naming_the_start_pose(tmp_path):
    """A start pose given by joints with panda_joint4 (URDF range [-3.0718, -0.0698] rad) at
    +0.2: refused naming the start pose, the value and the upper limit."""
    text = PANDA.replace("BY", "0.5").replace(
        "[robot]", '[initial]\npose = "joints"\nposition = { panda_joint2 = 0.3, '
        'panda_joint4 = 0.2, panda_joint6 = 1.8 }\n[robot]', 1)
    sc = parse_scenario(text, path=tmp_path / "s.toml")
    try:
        _quiet_build(sc)
    except FeasibilityError as e:
        msg = str(e)
        assert "panda_joint4 at the start pose reaches 0.2" in msg, msg
        assert "upper position limit -0.0698" in msg
        o = next(o for o in e.report["over"] if o["what"] == "position" and o["start"])
        assert o["joint"] == "panda_joint4" and o["needed"] == pytest.approx(0.2)
        assert np.isclose(o["available"], -0.0698, atol=1e-4)
    except Exception as e:  # an earlier check may refuse such a pose first: it must name it
        assert "panda_joint4" in str(e), e
    else:
        pytest.fail("a start pose past panda_joint4's upper limit was not refused")
