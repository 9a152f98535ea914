"""docs/new-robot.md works as written: its commands, on an arm URDF this test writes itself."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import numpy as np

from mobman_pin.cli.main import main
from mobman_pin.results import load

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "new-robot.md"


def _arm_urdf(lengths=(0.4, 0.35), masses=(2.0, 1.0)) -> str:
    """A yaw-pitch-pitch arm with a tool frame, written from its link lengths [m], masses [kg]."""
    l1, l2 = lengths
    m1, m2 = masses

    def box_inertia(m, length):
        return (f'<inertia ixx="{m * 0.001:.6g}" ixy="0" ixz="0" iyy="{m * length**2 / 12:.6g}" '
                f'iyz="0" izz="{m * length**2 / 12:.6g}"/>')

    return f"""<robot name="test_arm">
  <link name="arm_base"><inertial><mass value="2.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="yaw" type="continuous"><parent link="arm_base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/></joint>
  <link name="upper"><inertial><origin xyz="0 0 0.05"/><mass value="1.5"/>
    <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.003"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><box size="0.08 0.08 0.1"/></geometry></visual></link>
  <joint name="shoulder" type="revolute"><parent link="upper"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="50" velocity="2"/></joint>
  <link name="link1"><inertial><origin xyz="{l1 / 2} 0 0"/><mass value="{m1}"/>{box_inertia(m1, l1)}</inertial>
    <visual><origin xyz="{l1 / 2} 0 0"/><geometry><box size="{l1} 0.05 0.05"/></geometry></visual></link>
  <joint name="elbow" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="{l1} 0 0"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="30" velocity="2"/></joint>
  <link name="link2"><inertial><origin xyz="{l2 / 2} 0 0"/><mass value="{m2}"/>{box_inertia(m2, l2)}</inertial>
    <visual><origin xyz="{l2 / 2} 0 0"/><geometry><box size="{l2} 0.04 0.04"/></geometry></visual></link>
  <joint name="tool_joint" type="fixed"><parent link="link2"/><child link="tool"/>
    <origin xyz="{l2} 0 0"/></joint>
  <link name="tool"/>
</robot>
"""


def _part(n: int) -> str:
    """The guide's sections 1-4 (n = 0: the arm of one's own) or 5 on (n = 1: TIAGo dual)."""
    text = GUIDE.read_text()
    i = text.index("\n## 5.")
    return text[:i] if n == 0 else text[i:]


def _blocks(lang: str, part: int = 0) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", _part(part), flags=re.S)


def test_guide_commands_run_on_a_new_arm(tmp_path, monkeypatch, capsys):
    """Write an arm URDF, take the guide's two scenarios (the minimal one, and the one with
    motion), run every `mobman` command of the guide: the composed URDF, the run folders (force
    within 2 % of 10 N after 2 s, tracking error below 0.01 at the end), what the model chose
    printed and saved, and the replay."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my_arm.urdf").write_text(_arm_urdf())
    minimal, moving = _blocks("toml", 0)
    (tmp_path / "my_arm.toml").write_text(minimal)
    (tmp_path / "my_arm_moving.toml").write_text(moving)
    commands = [line for block in _blocks("sh", 0) for line in block.splitlines()
                if line.startswith("mobman ")]
    assert len(commands) == 6
    for cmd in commands:
        code = main(shlex.split(cmd)[1:])
        assert code == 0, (cmd, capsys.readouterr().err)
    out = capsys.readouterr().out
    assert "shoulder" in out and "wheel_left" in out and "kinematic tree" in out  # describe
    assert "gains sized for the scenario" in out  # describe my_arm.toml
    assert "start pose (IK" in out and "K_p = [" in out  # what the model chose
    assert (tmp_path / "my_robot.urdf").stat().st_size > 1000
    for name in ("my_arm", "my_arm_moving"):
        run = load(tmp_path / "runs" / name)
        t, lam = run["t"], run["lambda_h"][:, 0]
        e = np.linalg.norm(run["zeta"] - run["zeta_d"], axis=1)
        assert np.abs(lam[t >= 2.0] - 10.0).max() < 0.2, name
        assert e[-1] < 0.01, name
        assert run.summary["auto"]["gains"]["K_p"], name
    assert "start_pose" in load(tmp_path / "runs" / "my_arm").summary["auto"]
    html = (tmp_path / "my_arm.html").read_text()
    assert html.startswith("<!DOCTYPE html>") or "<html" in html[:200]


def test_guide_bad_choices_are_explained(tmp_path):
    """The checks the guide promises: a table out of reach (the closest residual), a dependent
    joint that cannot move the contact along the normal."""
    import pytest

    from mobman_pin.exceptions import SingularPartitionError, UnreachableContactError
    from mobman_pin.robot.startpose import StartPoseError
    from mobman_pin.scenarios import parse_scenario
    from mobman_pin.scenarios.runner import build

    (tmp_path / "my_arm.urdf").write_text(_arm_urdf())
    minimal, moving = _blocks("toml", 0)
    with pytest.raises(StartPoseError, match="closest has a position residual"):
        build(parse_scenario(minimal.replace("offset = 0.3 ", "offset = 3.0 "),
                             path=tmp_path / "a.toml"))
    with pytest.raises(UnreachableContactError, match="shoulder"):
        build(parse_scenario(moving.replace("offset = 0.18", "offset = 3.0"),
                             path=tmp_path / "b.toml"))
    yaw_dep = (moving.replace('motion = ["base_x", "base_theta", "yaw", "elbow"]',
                              'motion = ["base_x", "base_theta", "shoulder", "elbow"]')
               .replace('dependent = ["shoulder"]', 'dependent = ["yaw"]')
               .replace("[trajectory.yaw]", "[trajectory.shoulder]"))
    with pytest.raises((SingularPartitionError, UnreachableContactError), match="yaw"):
        build(parse_scenario(yaw_dep, path=tmp_path / "c.toml"))


def test_swap_robot_notebook_executes(tmp_path):
    """notebooks/swap_robot.ipynb runs top to bottom (short runs of ur5 and tiago) and shows
    one constraint-force figure per robot."""
    import os

    import nbformat
    from nbclient import NotebookClient

    path = GUIDE.parents[1] / "notebooks" / "swap_robot.ipynb"
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        "commit the notebook without outputs"
    env = {"MOBMAN_NOTEBOOK_DURATION": "1.0", "MOBMAN_NOTEBOOK_OUT": str(tmp_path / "nb"),
           "MOBMAN_NOTEBOOK_ROBOTS": "ur5 tiago"}
    os.environ.update(env)
    try:
        NotebookClient(nb, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(path.parents[1])}}).execute()
    finally:
        for k in env:
            os.environ.pop(k, None)
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) == 2


def test_guide_walks_tiago_dual_from_nothing(tmp_path, monkeypatch, capsys):
    """Section 5 as written: describe the URDF, describe the four-line scenario (its warning
    ends with the lock line the guide quotes), add the locks and run 5 s: the force within 2 %
    after 2 s, the tracking error below the acceptance bound after 5 s, the base at 0.3 m, no
    drive past its sized limits, no oscillation."""
    import warnings

    from mobman_pin.exceptions import MotorSaturationWarning, OscillationWarning
    from mobman_pin.results.bounds import DEFAULT_BOUNDS

    monkeypatch.chdir(tmp_path)
    unlocked, locked = _blocks("toml", 1)
    commands = [line for block in _blocks("sh", 1) for line in block.splitlines()
                if line.startswith("mobman ")]
    assert len(commands) == 3
    assert sum(1 for ln in locked.splitlines() if ln.strip() and not ln.startswith("#")) <= 10
    (tmp_path / "tiago_dual.toml").write_text(unlocked)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for cmd in commands[:2]:
            assert main(shlex.split(cmd)[1:]) == 0, cmd
    out = capsys.readouterr()
    assert "arm_right_tool_link" in out.out
    said = "\n".join(str(w.message) for w in caught) + out.err
    lock = next(ln for ln in locked.splitlines() if ln.startswith("locked_prefixes"))
    assert lock in said  # the line the guide tells to add is the one printed
    (tmp_path / "tiago_dual.toml").write_text(locked)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(shlex.split(commands[2])[1:]) == 0
    bad = [w for w in caught if issubclass(w.category, (OscillationWarning,
                                                        MotorSaturationWarning))]
    assert not bad, [str(w.message) for w in bad]
    err = capsys.readouterr().err
    assert "drives past" not in err and "oscillating" not in err
    run = load(tmp_path / "runs" / "tiago_dual")
    t, lam = run["t"], run["lambda_h"][:, 0]
    assert np.abs(lam[t >= 2.0] - 10.0).max() < 0.2
    track = next(b for b in DEFAULT_BOUNDS if b.metric == "tracking_error")
    e = np.linalg.norm(run["zeta"] - run["zeta_d"], axis=1)
    assert e[t >= track.after].max() < track.limit
    ix = run.summary["zeta_names"].index("base_x")
    assert abs(run["zeta"][-1, ix] - 0.3) < 1e-6  # the move's 0.3 m, at rest
    assert run.summary["drives"]["over"] == [] and run.summary["drives"]["supply_V"] == 48.0
    assert run.summary["oscillation"]["oscillating"] == []
    assert "why" in run.summary["auto"]["coordinates"]
