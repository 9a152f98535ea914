"""One robot loader (issue 29): every command builds a scenario's robot the same way, and a run
folder records what rebuilds exactly its robot.

* the README's ten-line TIAGo dual scenario (``[robot] locked_prefixes``) runs, replays and is
  described and composed from its run folder, with the robot the run used;
* another locked_prefixes scenario (Baxter, tests/data/any_robot) the same;
* the run folder's record (summary.json ``robot_record``) rebuilds the robot, and a URDF that
  changed since the run is a clear error, not a Pinocchio traceback;
* a relative URDF (or XML) path resolves against the scenario's folder, not the working
  directory: the same run from two working directories, one of them holding a decoy file;
* a locked prefix or an ``[initial] allow_collisions`` link that matches nothing is an error
  with a did-you-mean.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mobman_pin.cli.main import main
from mobman_pin.exceptions import ResultsError, ScenarioError
from mobman_pin.results.rundir import ROBOT_RECORD_KEY, load_run_robot, read_summary
from mobman_pin.robot.chains import load_scenario_robot
from mobman_pin.robot.load import RobotRecipe
from mobman_pin.scenarios import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
ANY_ROBOT = ROOT / "tests" / "data" / "any_robot"
PAPER_URDF = ROOT / "urdf" / "paper_robot.urdf"
BASE_URDF = ROOT / "urdf" / "diff_base.urdf"
DURATION = "0.2"

# the URDF files' own inertia warnings (TIAGo's antenna links) are not what is tested here
pytestmark = pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")


def readme_tiago_dual() -> str:
    """The README's TIAGo dual scenario, as printed (the ```toml block that loads tiago_dual)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```toml\n(.*?)```", text, re.S)
    block = next(b for b in blocks if "tiago_dual.urdf" in b)
    assert "locked_prefixes" in block and len(block.strip().splitlines()) <= 10
    return block


def _simulate_and_replay(scenario: Path, tmp: Path, capsys: pytest.CaptureFixture[str]
                         ) -> tuple[Path, dict]:
    run = tmp / "run"
    assert main(["simulate", str(scenario), "--out", str(run), "--quiet",
                 "--duration", DURATION]) == 0
    out = capsys.readouterr().out
    assert f"replay {run}" in out  # what it tells the user to do next, done next
    html = tmp / "replay.html"
    assert main(["replay", str(run), "--out", str(html), "--fps", "10"]) == 0
    capsys.readouterr()
    assert html.stat().st_size > 100_000 and "<html" in html.read_text(encoding="utf-8")[:500]
    return run, read_summary(run)


def _check_run_robot(run: Path, summary: dict, sc_text: str, path: Path,
                     capsys: pytest.CaptureFixture[str], tmp: Path) -> None:
    """The run's record equals the scenario's robot; describe and compose of the run use it."""
    robot = load_scenario_robot(parse_scenario(sc_text, path=path), warn=False)
    rec = summary[ROBOT_RECORD_KEY]
    assert rec["nq"] == robot.nq and rec["joint_names"] == list(robot.joint_names)
    assert rec["recipe"]["locked_prefixes"] == list(robot.recipe.locked_prefixes)
    assert Path(rec["recipe"]["spec"]).is_absolute() and Path(rec["source"]).is_file()
    rebuilt = load_run_robot(run)
    assert rebuilt.joint_names == robot.joint_names and rebuilt.locked == robot.locked
    # the whole model, not only the names: the same masses
    assert [i.mass for i in rebuilt.model.inertias] == [i.mass for i in robot.model.inertias]
    assert main(["describe", str(run), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["q"] == list(robot.joint_names) and d["nq"] == robot.nq
    assert main(["compose", str(run), "--out", str(tmp / "composed.urdf")]) == 0
    assert f"(nq = {robot.nq})" in capsys.readouterr().out
    again = load_run_robot(run)  # unchanged by the compose beside it
    assert again.nq == robot.nq


def test_readme_tiago_dual_runs_replays_and_describes(tmp_path, capsys):
    """The README's ten lines: simulate prints `next: mobman replay ...`, and that replay works
    (it stopped with Pinocchio's 'expected 37, got 12' when the replay rebuilt the robot
    without the locked prefixes)."""
    text = readme_tiago_dual()
    sc = tmp_path / "tiago_dual.toml"
    sc.write_text(text, encoding="utf-8")
    run, summary = _simulate_and_replay(sc, tmp_path, capsys)
    assert summary[ROBOT_RECORD_KEY]["nq"] == 12  # 37 without the prefixes
    assert summary[ROBOT_RECORD_KEY]["recipe"]["locked"] == {"torso_lift_joint": 0.25}
    _check_run_robot(run, summary, text, sc, capsys, tmp_path)
    # describe and compose of the scenario itself: the same robot
    assert main(["describe", str(sc), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["nq"] == 12
    assert main(["compose", str(sc), "--out", str(tmp_path / "sc.urdf")]) == 0
    assert "(nq = 12)" in capsys.readouterr().out


def test_baxter_locked_prefixes_runs_and_replays(tmp_path, capsys):
    """Another locked_prefixes scenario (a prefix without an underscore end: l_gripper)."""
    src = ANY_ROBOT / "baxter.toml"
    text = src.read_text(encoding="utf-8")
    run, summary = _simulate_and_replay(src, tmp_path, capsys)
    rec = summary[ROBOT_RECORD_KEY]
    assert rec["recipe"]["locked_prefixes"] == ["head_", "left_", "l_gripper", "r_gripper"]
    assert not any(n.startswith(("head_", "left_")) for n in rec["joint_names"])
    _check_run_robot(run, summary, text, src, capsys, tmp_path)


def _paper_on_file(folder: Path, spec: str, urdf: Path = PAPER_URDF) -> Path:
    """The paper scenario with its robot given as the file ``spec`` beside it (a copy of
    ``urdf``)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / spec).write_bytes(urdf.read_bytes())
    text = (ROOT / "scenarios" / "paper.toml").read_text(encoding="utf-8")
    text, n = re.subn(r'(?m)^spec = "paper"', f'spec = "{spec}"', text)
    assert n == 1
    path = folder / "scenario.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_urdf_changed_since_the_run_is_a_clear_error(tmp_path, capsys):
    sc = _paper_on_file(tmp_path / "sc", "robot.urdf")
    run = tmp_path / "run"
    assert main(["simulate", str(sc), "--out", str(run), "--quiet", "--duration", "0.05"]) == 0
    assert load_run_robot(run).nq == 7
    urdf = tmp_path / "sc" / "robot.urdf"
    urdf.write_text(urdf.read_text().replace('"arm_joint2"', '"arm_joint9"'))
    capsys.readouterr()
    assert main(["replay", str(run), "--out", str(tmp_path / "r.html")]) == 1
    err = capsys.readouterr().err
    assert "summary.json" in err and "not the run's robot" in err
    assert "arm_joint2" in err and "changed since the run" in err, err
    assert "Traceback" not in err and not (tmp_path / "r.html").exists()
    urdf.unlink()  # gone: said, naming the file
    with pytest.raises(ResultsError, match=r"cannot rebuild the run's robot.*robot\.urdf"):
        load_run_robot(run)


def test_a_run_folder_holding_its_robot_file_rebuilds_from_it(tmp_path):
    """A campaign's kept run was made from its worker's scratch copy of the URDF (gone after
    the campaign) and holds the file itself, under the name its scenario.toml gives."""
    sc = _paper_on_file(tmp_path / "scratch", "robot.xml")
    run = tmp_path / "run"
    assert main(["simulate", str(sc), "--out", str(run), "--quiet", "--duration", "0.05"]) == 0
    (run / "robot.xml").write_bytes((tmp_path / "scratch" / "robot.xml").read_bytes())
    (tmp_path / "scratch" / "robot.xml").unlink()
    robot = load_run_robot(run)
    assert robot.nq == 7 and Path(robot.source) == (run / "robot.xml").resolve()
    # the copy must be the run's robot too
    (run / "robot.xml").write_bytes(BASE_URDF.read_bytes())
    with pytest.raises(ResultsError, match="not the run's robot.*changed since the run"):
        load_run_robot(run)


def test_the_record_round_trips_and_older_runs_still_replay(tmp_path):
    text = readme_tiago_dual()
    sc = parse_scenario(text, path=tmp_path / "a.toml")
    recipe = load_scenario_robot(sc, warn=False).recipe
    assert recipe is not None
    assert RobotRecipe.from_dict(json.loads(json.dumps(recipe.to_dict()))) == recipe
    assert recipe.given == "example-robot-data:tiago_description/robots/tiago_dual.urdf"
    with pytest.raises(ValueError, match="unknown entries"):
        RobotRecipe.from_dict({**recipe.to_dict(), "colour": "red"})
    # a run folder written before the record: its summary's scenario.robot (prefixes too)
    run = tmp_path / "old"
    run.mkdir()
    (run / "summary.json").write_text(json.dumps({"robot": "tiago_dual",
                                                  "scenario": sc.to_dict()}, default=str))
    assert load_run_robot(run).nq == 12
    (run / "summary.json").write_text(json.dumps({"robot": "paper"}))
    assert load_run_robot(run).name == "paper"
    (run / "summary.json").write_text(json.dumps({ROBOT_RECORD_KEY: {"version": 99}}))
    with pytest.raises(ResultsError, match="newer mobman-pin"):
        load_run_robot(run)


def _mobman(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "COLUMNS": "100"}
    return subprocess.run([sys.executable, "-m", "mobman_pin.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("spec", ["robot.urdf", "robot.xml"])
def test_a_relative_robot_path_is_relative_to_the_scenario(tmp_path, spec, monkeypatch):
    """The same scenario run from its folder and from another one that holds a decoy file of
    the same name (the bare base, other joints): the same robot and the same run."""
    sc = _paper_on_file(tmp_path / "sc", spec)
    other = tmp_path / "other"
    other.mkdir()
    (other / spec).write_bytes(BASE_URDF.read_bytes())  # the decoy
    summaries = []
    for cwd, arg, out in ((sc.parent, sc.name, "run_here"),
                          (other, os.path.relpath(sc, other), "run_there")):
        r = _mobman("simulate", arg, "--out", str(tmp_path / out), "--quiet", "--duration",
                    "0.05", cwd=cwd)
        assert r.returncode == 0, r.stderr
        summaries.append(read_summary(tmp_path / out))
        d = _mobman("describe", arg, "--json", cwd=cwd)
        assert d.returncode == 0, d.stderr
        assert json.loads(d.stdout)["source"] == str((sc.parent / spec).resolve())
        c = _mobman("compose", arg, "--out", str(tmp_path / f"{out}.urdf"), cwd=cwd)
        assert c.returncode == 0 and "(nq = 7)" in c.stdout, c.stderr
    here, there = summaries
    assert here[ROBOT_RECORD_KEY]["recipe"]["spec"] == str((sc.parent / spec).resolve())
    assert here[ROBOT_RECORD_KEY] == there[ROBOT_RECORD_KEY]
    assert here["final"] == there["final"] and here["peak"] == there["peak"]
    # the replay from a third folder rebuilds it from the record
    r = _mobman("replay", str(tmp_path / "run_there"), "--out", str(tmp_path / "r.html"),
                cwd=other)
    assert r.returncode == 0, r.stderr
    # a campaign on it, read from the decoy's folder: its check and the files its runs take
    (other / "c.toml").write_text(
        f'name = "c"\nscenario = "{os.path.relpath(sc, other)}"\ncontrollers = ["robust"]\n'
        'samples = 2\nseed = 1\n[run]\nduration = 0.05\n[parameters.plant.true]\n'
        'mass_scale = { kind = "uniform", low = 0.9, high = 1.1 }\n', encoding="utf-8")
    from mobman_pin.campaigns.spec import load_campaign

    monkeypatch.chdir(other)
    campaign = load_campaign("c.toml")
    assert campaign.check() == 2
    assert list(campaign.own_files().values()) == [(sc.parent / spec).resolve()]


def test_a_scenario_without_a_file_resolves_against_the_working_directory(tmp_path,
                                                                         monkeypatch):
    """parse_scenario(text) without a path: as documented, the working directory."""
    _paper_on_file(tmp_path, "robot.xml")
    monkeypatch.chdir(tmp_path)
    sc = parse_scenario((tmp_path / "scenario.toml").read_text())
    robot = load_scenario_robot(sc, warn=False)
    assert robot.recipe is not None and robot.recipe.spec == str((tmp_path / "robot.xml").resolve())


def _tiago_dual_with(extra_robot: str = "", initial: str = "") -> str:
    text = readme_tiago_dual().replace('"head_"]', '"head_"' + extra_robot + "]")
    return text + (f"[initial]\n{initial}\n" if initial else "")


def test_a_locked_prefix_that_matches_nothing_is_an_error_with_the_near_prefix(tmp_path):
    sc = parse_scenario(readme_tiago_dual().replace('"arm_left_"', '"arm_lft_"'),
                        path=tmp_path / "a.toml")
    with pytest.raises(ScenarioError, match=r"robot\.locked_prefixes.*'arm_lft_'.*did you mean "
                                            r"'arm_left_'") as e:
        load_scenario_robot(sc)
    assert str(tmp_path / "a.toml") in str(e.value)
    # a prefix that names a fixed joint only locks nothing either
    sc = parse_scenario(_tiago_dual_with(', "base_footprint_"'), path=tmp_path / "b.toml")
    with pytest.raises(ScenarioError, match="robot.locked_prefixes.*base_footprint_"):
        load_scenario_robot(sc)


def test_allow_collisions_naming_no_link_is_an_error_with_the_near_link(tmp_path):
    sc = parse_scenario(_tiago_dual_with(initial='allow_collisions = [["arm_right_7_link", '
                                                 '"base_lnk"]]'), path=tmp_path / "a.toml")
    with pytest.raises(ScenarioError, match=r"initial\.allow_collisions.*'base_lnk'.*did you "
                                            r"mean 'base_link'"):
        load_scenario_robot(sc)
    ok = parse_scenario(_tiago_dual_with(initial='allow_collisions = [["arm_right_7_link", '
                                                 '"base_link"]]'), path=tmp_path / "b.toml")
    assert load_scenario_robot(ok).nq == 12


def test_the_campaign_check_loads_the_scenario_robot(tmp_path, capsys):
    """A campaign on the README's TIAGo dual scenario: its check builds the robot with the
    locked prefixes (it loaded the 37-coordinate robot before)."""
    (tmp_path / "tiago_dual.toml").write_text(readme_tiago_dual(), encoding="utf-8")
    (tmp_path / "c.toml").write_text(
        'name = "c"\nscenario = "tiago_dual.toml"\ncontrollers = ["robust"]\nsamples = 2\n'
        'seed = 1\n[run]\nduration = 0.2\n[parameters.plant.true]\n'
        'mass_scale = { kind = "uniform", low = 0.9, '
        'high = 1.1 }\n', encoding="utf-8")
    from mobman_pin.campaigns.spec import load_campaign
    from mobman_pin.exceptions import CampaignError

    campaign = load_campaign(tmp_path / "c.toml")
    assert campaign.check() == 2
    # a start value for a joint the prefixes lock: refused by the check (a robot loaded
    # without the prefixes has that joint, and let it through)
    (tmp_path / "tiago_dual.toml").write_text(
        readme_tiago_dual() + "[initial]\nposition = { head_1_joint = 0.1 }\n", encoding="utf-8")
    with pytest.raises((CampaignError, ScenarioError), match="head_1_joint.*locked"):
        load_campaign(tmp_path / "c.toml").check()
