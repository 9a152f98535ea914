"""Suggestions that work (issue 32, point 5): every TOML line the package prints when it refuses
a robot or a start pose (locks, wheels, collisions) is applied to the scenario as printed, and
the scenario is built again: the refusal it answered is gone. Heights are stated from the
ground (and from the root link when the ground is elsewhere)."""

from __future__ import annotations

import re
import tomllib
import warnings

import pytest
import tomli_w

from mobman_pin.exceptions import MobmanError, WholeBodyWarning
from mobman_pin.scenarios import parse_scenario
from mobman_pin.scenarios.runner import build

_LINE = re.compile(r"\[(robot|initial)\] (\w+) = ")


def _value(text: str, start: int) -> str:
    """The TOML value (a balanced [...] or {...}) that starts at text[start]."""
    opening = text[start]
    closing = {"[": "]", "{": "}"}[opening]
    depth = 0
    for i in range(start, len(text)):
        depth += (text[i] == opening) - (text[i] == closing)
        if depth == 0:
            return text[start:i + 1]
    raise AssertionError(f"unbalanced value in {text[start:]!r}")


def suggestions(message: str) -> list[tuple[str, str, object]]:
    """Every ``[table] key = value`` of a message, parsed as TOML: (table, key, value).

    A ``; key = value`` after one (``add to [robot] locked_prefixes = [...]; locked_joints =
    { ... }``) belongs to the same table.
    """
    out = []
    for m in _LINE.finditer(message):
        table, key = m.group(1), m.group(2)
        pos = m.end()
        while True:
            val = _value(message, pos)
            out.append((table, key, tomllib.loads(f"v = {val}")["v"]))
            rest = re.match(r"; (\w+) = ", message[pos + len(val):])
            if not rest:
                break
            key, pos = rest.group(1), pos + len(val) + rest.end()
    return out


def test_suggestions_are_parsed_as_toml():
    msg = ('lock them: add to [robot] locked_prefixes = ["a_", "b_"]; locked_joints = '
           '{ j = 0.0 } or turn it off with [initial] allow_collisions = [["x", "y"]]')
    assert suggestions(msg) == [("robot", "locked_prefixes", ["a_", "b_"]),
                                ("robot", "locked_joints", {"j": 0.0}),
                                ("initial", "allow_collisions", [["x", "y"]])]


def _refusal(doc: dict) -> str | None:
    """What building the scenario refuses (an error, or a whole-body warning), or None."""
    error = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            build(parse_scenario(tomli_w.dumps(doc)))
        except MobmanError as e:
            error = f"{type(e).__name__}: {e}"
    whole = [str(w.message) for w in caught if issubclass(w.category, WholeBodyWarning)]
    return f"WholeBodyWarning: {whole[0]}" if whole else error


def _apply(doc: dict, found: list[tuple[str, str, object]]) -> None:
    for table, key, value in found:
        t = doc.setdefault(table, {})
        if isinstance(value, dict):
            t[key] = {**t.get(key, {}), **value}
        elif key == "allow_collisions":
            t[key] = [*t.get(key, []), *value]
        else:
            t[key] = value


def _erd(path: str, frame: str, offset: float, **robot) -> dict:
    return {"contact": {"frame": frame, "normal": [0.0, 0.0, 1.0], "offset": offset},
            "force": {"setpoint": 10.0},
            "robot": {"spec": f"example-robot-data:{path}", **robot}}


CASES = {
    # the gripper joint on the way to gripperMover: "lock it" (issue 32: Z1 left it free)
    "z1": (_erd("z1_description/urdf/z1.urdf", "gripperMover", 0.16), 1),
    # 101 motors: one locked_prefixes line keeps the right arm
    "tiago_dual": (_erd("tiago_description/robots/tiago_dual.urdf", "arm_right_tool_link",
                        0.7), 1),
    # self-collision of the start pose: the allow_collisions line (in rounds: 4 pairs a message)
    "ur5_collides": ({**_erd("ur_description/urdf/ur5_robot.urdf", "tool0", 0.2),
                      "initial": {"contact_point": [0.25, 0.0, 0.2]}}, 3),
    # four wheels: the wheel_joints line in TOML; then the legs they hang from, locked
    "centauro": (_erd("centauro_description/urdf/centauro.urdf", "arm1_8", 0.17), 2),
    # the corpus' robots from the frame and the table alone (tests/data/erd): PR2's chains,
    # then its start pose against its base (its torso lift keeps the URDF's real 10^4 N)
    "pr2": (_erd("pr2_description/urdf/pr2.urdf", "r_gripper_palm_link", 0.6), 2),
    # four wheels, then the chains
    "tiago_pro": (_erd("tiago_pro_description/robots/tiago_pro.urdf", "arm_right_tool_link",
                       0.7), 2),
    # the chains, then the start pose's collisions (two rounds of pairs)
    "icub": (_erd("icub_description/robots/icub_reduced.urdf", "r_hand", 0.25), 3),
    "romeo": (_erd("romeo_description/urdf/romeo_small.urdf", "r_wrist", 0.3), 1),
    "human": (_erd("human_description/robots/human.urdf", "right_hand", 0.5), 1),
    # the chains, then the waist that cannot hold the upper body: the feasibility check's lock
    "simple_humanoid": (_erd("simple_humanoid_description/urdf/simple_humanoid.urdf",
                             "r_wrist", 0.7), 2),
    # the collision with the wheel and the gripper, in one message
    "talos_left_arm": (_erd("talos_data/robots/talos_left_arm.urdf",
                            "gripper_left_motor_double_link", 0.1), 1),
}


@pytest.mark.parametrize("name", list(CASES))
def test_each_printed_suggestion_gets_past_its_refusal(name):
    doc, rounds = CASES[name]
    seen: list[str] = []
    for _ in range(rounds):
        refusal = _refusal(doc)
        if refusal is None:
            break
        found = suggestions(refusal)
        assert found, f"a refusal without a TOML line to apply: {refusal}"
        assert refusal not in seen, f"the suggestion did not get past: {refusal}"
        seen.append(refusal)
        _apply(doc, found)
    assert seen, "the case is refused to begin with"
    last = _refusal(doc)
    assert last not in seen
    if name == "centauro":  # past the wheels and the legs
        assert seen[0].startswith("WheelConfigurationError") and "wheel_joints = [" in seen[0]
        assert "locked_joints = { ankle_yaw_1 = 0.0" in seen[1]
        assert last is None or not last.startswith("WheelConfigurationError"), last
    elif name == "simple_humanoid":  # the waist's drive: lock it where it starts
        assert seen[1].startswith("FeasibilityError") and "WAIST_P" in seen[1]
        assert "[robot] locked_joints = { WAIST_P = " in seen[1]
        assert last is None, last
    elif name == "tiago_dual":  # past the chains (its torso is the scenario's to place)
        assert seen[0].startswith("WholeBodyWarning")
        assert last is None or not last.startswith("WholeBodyWarning"), last
    else:
        assert last is None, last


def test_legs_through_the_floor_are_said():
    """A legged robot mounted on the base (TALOS) has its legs through the floor: said, with
    the heights from the ground; an arm (Kinova), a robot on its own wheels and an arm whose
    hanging links the start pose places (TALOS's left arm alone) are quiet."""
    from pathlib import Path

    from mobman_pin.exceptions import MobmanWarning
    from mobman_pin.robot.chains import links_below_ground, load_scenario_robot
    from mobman_pin.scenarios import load_scenario

    data = Path(__file__).parent / "data"
    with pytest.warns(MobmanWarning, match=r"left_sole_link at -0\.\d\d m.*heights from the "
                                           r"ground\): legs mounted on the base"):
        load_scenario_robot(load_scenario(data / "any_robot" / "talos.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = load_scenario_robot(load_scenario(data / "erd" / "kinova.toml"))
    assert links_below_ground(arm) == []
    # TALOS's left arm alone hangs its gripper below the ground at its home pose; the start
    # pose places it (the contact frame's chain): quiet, while the links are below the ground
    sc = load_scenario(data / "erd" / "talos_left_arm.toml")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        talos_arm = load_scenario_robot(sc)
    assert not [w for w in caught if "below the ground" in str(w.message)]
    assert links_below_ground(talos_arm) and not links_below_ground(
        talos_arm, moving=["arm_left_2_joint"])


def test_a_lift_screw_keeps_its_real_effort():
    """A prismatic joint's 10^4 N is a real limit (PR2's torso lift, a lead screw at 0.013 m/s),
    a revolute joint's 10^4 N m a placeholder; PR2's torso drive is sized from its URDF."""
    from mobman_pin.plant.sizing import placeholder_reason, size_drives
    from mobman_pin.robot import load_robot
    from mobman_pin.robot.registry import resolve_erd

    assert placeholder_reason(1.0e4, "effort", "prismatic") is None
    assert placeholder_reason(1.0e5, "effort", "prismatic")
    assert placeholder_reason(1.0e4, "effort")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pr2 = load_robot(resolve_erd("example-robot-data:pr2_description/urdf/pr2.urdf"))
        sz = size_drives(pr2)
    i = sz.joints.index("torso_lift_joint")
    assert sz.effort[i] == 1.0e4 and "torso_lift_joint" not in sz.placeholders
