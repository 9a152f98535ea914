"""The ``mobman`` command line, through :func:`mobman_pin.cli.main`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mobman_pin.cli.main import main
from mobman_pin.robot import load_robot, robot_names

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def test_robots_lists_every_name_and_urdf_paths(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    for name in robot_names():
        assert any(ln.split()[:1] == [name] and len(ln.split()) > 1 for ln in lines), name
    assert "URDF" in out and ".urdf" in out


def test_describe_ur5(capsys):
    assert main(["describe", "ur5"]) == 0
    out = capsys.readouterr().out
    r = load_robot("ur5")
    assert out.startswith(r.describe() + "\n")  # then the tree, chains, inertia, gains
    assert "kinematic tree" in out and "end-effector candidates" in out
    assert f"nq = nv = {r.nq}" in out and "shoulder_pan_joint" in out


def test_no_subcommand_describes_the_paper_robot(capsys):
    assert main([]) == 0
    assert capsys.readouterr().out.strip() == load_robot("paper").describe()
    assert main(["describe"]) == 0
    assert "robot 'paper'" in capsys.readouterr().out


def test_compose_writes_a_urdf_that_loads_back(tmp_path, capsys):
    out = tmp_path / "sub" / "ur5_on_base.urdf"
    assert main(["compose", "ur5", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    back = load_robot(out)
    orig = load_robot("ur5")
    assert back.nq == orig.nq == 11  # x, y, theta, 2 wheels, 6 arm joints
    assert back.joint_names == orig.joint_names


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli") / "run"
    code = main(["simulate", str(PAPER), "--out", str(d), "--duration", "0.5", "--quiet",
                 "--controller", "pd"])
    assert code == 0
    return d


def test_simulate_writes_a_run_folder(run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["controller"] == "pd"
    assert summary["robot"] == "paper"
    assert summary["duration_s"] == pytest.approx(0.5)
    assert (run_dir / "trajectory.npz").is_file() and (run_dir / "scenario.toml").is_file()


def test_simulate_prints_a_summary(tmp_path, capsys):
    d = tmp_path / "r"
    assert main(["simulate", str(PAPER), "--out", str(d), "--duration", "0.1", "--quiet",
                 "--controller", "pd"]) == 0
    out = capsys.readouterr().out
    for word in ("tracking error", "force error", "peak voltage", str(d.absolute())):
        assert word in out
    summary = json.loads((d / "summary.json").read_text())
    assert f"{summary['peak']['voltage_V']:.4g} V" in out


def test_replay_of_a_run(run_dir, tmp_path, capsys):
    out = tmp_path / "replay.html"
    assert main(["replay", str(run_dir), "--out", str(out), "--fps", "20"]) == 0
    assert out.is_file() and out.stat().st_size > 100_000
    assert str(out) in capsys.readouterr().out
    assert out.read_text(encoding="utf-8").lstrip().lower().startswith("<!doctype html")


def test_unknown_robot_is_exit_1_with_the_valid_names(capsys):
    assert main(["describe", "no_such_robot"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    for name in robot_names():
        assert name in err


def test_missing_scenario_is_exit_1(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    assert main(["simulate", str(missing), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "nope.toml" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_replay_of_a_missing_folder_is_exit_1(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none"), "--out", str(tmp_path / "x.html")]) == 1
    assert capsys.readouterr().err.startswith("error: ")


@pytest.mark.parametrize("argv", [
    ["frobnicate"],
    ["simulate", str(PAPER)],  # --out missing
    ["simulate", str(PAPER), "--out", "x", "--duration", "-1"],
    ["compose", "paper"],
    ["replay", "x", "--out", "y.html", "--fps", "zero"],
])
def test_bad_arguments_are_exit_2(argv, capsys):
    assert main(argv) == 2
    assert "usage: mobman" in capsys.readouterr().err


def test_help_is_exit_0_and_lists_the_subcommands(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in ("describe", "robots", "compose", "simulate", "replay"):
        assert cmd in out


def test_simulate_divergence_is_exit_1_naming_time_signal_and_folder(tmp_path, capsys):
    """A residual bound no run can meet: the run stops at once, exit 1, the message names the
    time, the signal and the folder where the data up to then was saved."""
    text = PAPER.read_text(encoding="utf-8")
    assert "residual_bound = 1e-3" in text
    sc = tmp_path / "strict.toml"
    sc.write_text(text.replace("residual_bound = 1e-3", "residual_bound = 1e-300"),
                  encoding="utf-8")
    out = tmp_path / "run"
    assert main(["simulate", str(sc), "--out", str(out), "--duration", "0.5", "--quiet",
                 "--controller", "pd"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: simulation diverged at t = ") and "Traceback" not in err
    assert "constraint residual" in err and str(out.absolute()) in err
    assert (out / "summary.json").is_file()


def test_output_into_a_closed_pipe_is_not_a_traceback(spawn):
    """`mobman describe ur5 | head -1`: the reader closes the pipe early (here `true`, which
    reads nothing and exits before Python starts writing); exit 0, no traceback. (Through the
    spawn fixture: a hung pipeline is killed whole, bash and python.)"""
    import sys

    cmd = f"{sys.executable} -m mobman_pin.cli describe ur5 | true"
    p = spawn.run(["bash", "-o", "pipefail", "-c", cmd])
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr
    assert p.returncode == 0, p.stderr
