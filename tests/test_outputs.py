"""Outputs never destroy inputs (issue 25, point 1): ``--out`` of every command.

A command writes its output only to a new path, an empty folder, or over a previous output of
the same kind, as that output's own marker says (``mobman_pin.results.checks.output_kind``);
any other file or folder, one of the command's inputs or a folder holding one, and (for a run,
which replaces its folder as a whole) the current folder are refused before any work, with a
message saying what is there and how to choose another path.

The refusals run the installed console script ``mobman`` in a subprocess on a folder holding a
user's files (a scenario, a campaign file, a URDF, notes, a data folder with a subfolder, a
hidden file) and compare the whole tree byte for byte before and after.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.exceptions import CampaignError, ResultsError
from mobman_pin.io import atomic_write_dir
from mobman_pin.resources import scenario_path, urdf_dir
from mobman_pin.results import checks
from mobman_pin.results.checks import (
    COMPOSE_MARKER,
    REPLAY_MARKER,
    REPRODUCE_MARKER,
    check_out_dir,
    check_output,
    check_reproduce_out,
    output_kind,
)
from mobman_pin.results.rundir import write_run

ROOT = Path(__file__).resolve().parents[1]
_SCRIPT = Path(sys.executable).with_name("mobman")
COMMAND = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1", "COLUMNS": "100"}
TIMEOUT = 120.0  # [s] per command (a refusal takes a second or two)

TINY_CAMPAIGN = """\
name = "tiny"
scenario = "paper"
controllers = ["robust"]
samples = 1
seed = 1

[run]
duration = 0.05

[parameters.plant.true]
mass_scale = { kind = "uniform", low = 0.9, high = 1.1 }
"""


def mobman(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """``mobman ARGS`` in ``cwd``, its output captured."""
    return subprocess.run([*COMMAND, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=TIMEOUT, env=ENV)


def tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` (relative) -> its bytes, or None for a folder."""
    return {str(p.relative_to(folder)): (None if p.is_dir() else p.read_bytes())
            for p in sorted(folder.rglob("*"))}


@pytest.fixture
def user_folder(tmp_path: Path) -> Path:
    """A user's project folder: a scenario, a campaign file, a URDF, notes, data/ with a
    subfolder, and a hidden file."""
    proj = tmp_path / "proj"
    (proj / "data" / "raw").mkdir(parents=True)
    (proj / "s.toml").write_bytes(scenario_path("paper").read_bytes())
    (proj / "c.toml").write_text(TINY_CAMPAIGN, encoding="utf-8")
    (proj / "robot.urdf").write_bytes((urdf_dir() / "paper_robot.urdf").read_bytes())
    (proj / "notes.txt").write_text("my notes\n", encoding="utf-8")
    (proj / "data" / "values.csv").write_text("t,x\n0,1\n", encoding="utf-8")
    (proj / "data" / "raw" / "log.bin").write_bytes(bytes(range(256)))
    (proj / ".settings").write_text("keep me\n", encoding="utf-8")
    return proj


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real run folder of the paper scenario (0.05 s)."""
    from mobman_pin.scenarios.runner import run_scenario

    out = tmp_path_factory.mktemp("outputs") / "run"
    run_scenario(scenario_path("paper"), out, progress=False, duration=0.05)
    return out


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny campaign file outside the user's folder."""
    path = tmp_path_factory.mktemp("campaign") / "tiny.toml"
    path.write_text(TINY_CAMPAIGN, encoding="utf-8")
    return path


def _refused(p: subprocess.CompletedProcess[str], *words: str) -> None:
    """Exit 1 with one short ``error:`` paragraph, no traceback, holding every word."""
    where = f"exit {p.returncode}\nstdout: {p.stdout[-500:]}\nstderr: {p.stderr}"
    assert p.returncode == 1, where
    err = p.stderr.strip()
    assert err.startswith("error: ") and "Traceback" not in err + p.stdout, where
    assert "\n\n" not in err and len(err) < 1500, where
    missing = [w for w in words if w.lower() not in err.lower()]
    assert not missing, f"the message lacks {missing}: {where}"


#: every command with a user's folder (or a file in it) as --out: (args, words of the message)
EVERY_COMMAND = {
    "simulate": (["simulate", "paper", "--out", "{proj}", "--quiet"],
                 ["not a mobman-pin run", "notes.txt", "data/", "new or empty folder"]),
    "simulate_own_scenario": (["simulate", "{proj}/s.toml", "--out", "{proj}", "--quiet"],
                              ["holds the scenario you are running", "s.toml"]),
    "replay_folder": (["replay", "{run}", "--out", "{proj}"], ["is a folder", ".html"]),
    "replay_file": (["replay", "{run}", "--out", "{proj}/notes.txt"],
                    ["not a replay", "remove it yourself"]),
    "reproduce": (["reproduce", "--out", "{proj}", "--duration", "0.05", "--no-replay",
                   "--no-figures", "--quiet"], ["reproduce did not write", "notes.txt"]),
    "campaign": (["campaign", "{campaign}", "--out", "{proj}", "--quiet", "--no-report"],
                 ["not a mobman-pin campaign", "notes.txt"]),
    "campaign_own_file": (["campaign", "{proj}/c.toml", "--out", "{proj}", "--quiet",
                           "--no-report"], ["holds the campaign file", "c.toml"]),
    "compose_folder": (["compose", "paper", "--out", "{proj}"], ["is a folder", ".urdf"]),
    "compose_file": (["compose", "paper", "--out", "{proj}/notes.txt"],
                     ["not a URDF file written by mobman compose"]),
    "compose_own_input": (["compose", "{proj}/robot.urdf", "--out", "{proj}/robot.urdf"],
                          ["is the URDF being composed"]),
}


@pytest.mark.parametrize("name", list(EVERY_COMMAND))
def test_a_users_folder_as_out_is_untouched(name: str, user_folder: Path, run_dir: Path,
                                            campaign_file: Path) -> None:
    """Every command refuses a folder of a user's files (or one of them) as --out, before any
    work, and leaves every byte of it (and of its parent) as it was."""
    args, words = EVERY_COMMAND[name]
    if args[0] == "campaign":
        pytest.importorskip("distributed")
    fmt = {"proj": str(user_folder), "run": str(run_dir), "campaign": str(campaign_file)}
    before, parent = tree(user_folder), sorted(os.listdir(user_folder.parent))
    run_before = tree(run_dir)
    p = mobman([a.format(**fmt) for a in args], user_folder.parent)
    _refused(p, *words)
    assert tree(user_folder) == before
    assert sorted(os.listdir(user_folder.parent)) == parent  # no temporary left beside it
    assert tree(run_dir) == run_before


@pytest.mark.parametrize("args", [
    ["simulate", "paper", "--quiet"],
    ["simulate", "s.toml", "--quiet"],
    ["reproduce", "--duration", "0.05", "--no-replay", "--no-figures", "--quiet"],
    ["campaign", "c.toml", "--quiet", "--no-report"],
], ids=["simulate", "simulate_own_scenario", "reproduce", "campaign"])
def test_out_dot_in_a_users_folder(args: list[str], user_folder: Path) -> None:
    """``--out .`` where the current folder holds a user's files: refused, nothing changed."""
    if args[0] == "campaign":
        pytest.importorskip("distributed")
    before = tree(user_folder)
    p = mobman([*args, "--out", "."], user_folder)
    _refused(p, "--out")
    assert ("holds the" in p.stderr) if "toml" in args[1] else ("notes.txt" in p.stderr)
    assert tree(user_folder) == before


def test_out_dot_in_an_empty_folder_is_refused_for_a_run(tmp_path: Path, run_dir: Path
                                                          ) -> None:
    """A run replaces its folder as a whole: not the current folder (even empty, or a run),
    nor a run holding it."""
    here = tmp_path / "here"
    here.mkdir()
    _refused(mobman(["simulate", "paper", "--out", ".", "--quiet"], here),
             "is the current folder")
    assert here.is_dir() and not any(here.iterdir())
    run = tmp_path / "run"
    (run / "sub").mkdir(parents=True)
    for f in run_dir.iterdir():
        (run / f.name).write_bytes(f.read_bytes())
    before = tree(run)
    _refused(mobman(["simulate", "paper", "--out", ".", "--quiet"], run),
             "is the current folder")
    _refused(mobman(["simulate", "paper", "--out", "..", "--quiet"], run / "sub"),
             "holds the current folder")
    assert tree(run) == before


def test_replay_over_the_runs_own_files_is_refused(run_dir: Path) -> None:
    """``replay RUN --out RUN/trajectory.npz`` (or RUN, or its summary) is refused and the
    run's files are unchanged; RUN/replay.html is fine."""
    before = tree(run_dir)
    for out, words in ((run_dir / "trajectory.npz", ["trajectory.npz", "which the replay reads"]),
                       (run_dir / "summary.json", ["summary.json"]),
                       (run_dir, ["the run folder being replayed"])):
        _refused(mobman(["replay", str(run_dir), "--out", str(out)], run_dir.parent), *words)
        assert tree(run_dir) == before


def test_replay_and_compose_replace_their_own_outputs(run_dir: Path, tmp_path: Path) -> None:
    """A previous replay and a previous composed URDF are replaced; each is marked."""
    page = tmp_path / "replay.html"
    for _ in range(2):
        p = mobman(["replay", str(run_dir), "--out", str(page), "--fps", "5"], tmp_path)
        assert p.returncode == 0, p.stderr
    head = page.read_text(encoding="utf-8")[:2000]
    assert REPLAY_MARKER in head.split("</head>")[0] and output_kind(page) == "replay"
    urdf = tmp_path / "robot.urdf"
    for _ in range(2):
        p = mobman(["compose", "paper", "--out", str(urdf)], tmp_path)
        assert p.returncode == 0, p.stderr
    text = urdf.read_text(encoding="utf-8")
    assert text.startswith("<?xml") and text.count(COMPOSE_MARKER) == 1
    assert output_kind(urdf) == "compose"
    p = mobman(["describe", str(urdf)], tmp_path)  # the marked file loads back
    assert p.returncode == 0 and "nq = nv = 7" in p.stdout, p.stderr
    # and each refuses the other's output
    _refused(mobman(["compose", "paper", "--out", str(page)], tmp_path),
             "is a replay page written by mobman replay")
    _refused(mobman(["replay", str(run_dir), "--out", str(urdf)], tmp_path),
             "is a URDF file written by mobman compose")


def test_simulate_twice_into_the_same_out_replaces_the_run(tmp_path: Path) -> None:
    """A previous run is replaced (as a whole) by the next run into the same --out."""
    out = tmp_path / "run"
    for duration in ("0.02", "0.04"):
        p = mobman(["simulate", "paper", "--out", str(out), "--quiet", "--duration", duration],
                   tmp_path)
        assert p.returncode == 0, p.stderr
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        assert summary["duration_s"] == pytest.approx(float(duration))
    assert sorted(os.listdir(tmp_path)) == ["run"]  # no temporary or old folder left


def test_a_run_folder_as_a_campaign_out_is_refused(run_dir: Path, campaign_file: Path) -> None:
    """A previous output of another kind is refused: a run folder as a campaign's --out."""
    pytest.importorskip("distributed")
    before = tree(run_dir)
    _refused(mobman(["campaign", str(campaign_file), "--out", str(run_dir), "--quiet",
                     "--no-report"], run_dir.parent),
             "is a mobman-pin run folder", "campaign")
    assert tree(run_dir) == before


def test_a_users_interrupted_sibling_is_refused(run_dir: Path, tmp_path: Path) -> None:
    """--out holding a previous run saves a Ctrl-C's partial run to OUT.interrupted: a user's
    folder there is refused before the run, and both are untouched."""
    out = tmp_path / "run"
    out.mkdir()
    for f in run_dir.iterdir():
        (out / f.name).write_bytes(f.read_bytes())
    sibling = tmp_path / "run.interrupted"
    sibling.mkdir()
    (sibling / "mine.txt").write_text("mine\n", encoding="utf-8")
    before, sib = tree(out), tree(sibling)
    _refused(mobman(["simulate", "paper", "--out", str(out), "--quiet"], tmp_path),
             "run.interrupted", "mine.txt", "Ctrl-C")
    assert tree(out) == before and tree(sibling) == sib
    # a previous interrupted run there is fine (it is replaced by the next one)
    (sibling / "mine.txt").unlink()
    for f in run_dir.iterdir():
        (sibling / f.name).write_bytes(f.read_bytes())
    assert check_out_dir(out) == out


# -- the Python API: the same checks ---------------------------------------------------------------


def test_api_refuses_a_users_folder(user_folder: Path, run_dir: Path) -> None:
    """run_scenario, write_run, save_replay, replay_run and reproduce refuse a user's folder
    (or file) and leave it untouched."""
    from mobman_pin.cli.reproduce import reproduce
    from mobman_pin.replay import replay_run, save_replay
    from mobman_pin.scenarios.runner import run_scenario

    before = tree(user_folder)
    with pytest.raises(ResultsError, match="not a mobman-pin run"):
        run_scenario(scenario_path("paper"), user_folder, progress=False, duration=0.02)
    with pytest.raises(ResultsError, match="not a mobman-pin run"):
        write_run(user_folder, {"t": (np.zeros(3), "s")}, {})
    with pytest.raises(ResultsError, match="not a replay"):
        save_replay(user_folder / "notes.txt", "<html></html>")
    with pytest.raises(ResultsError, match="is a folder"):
        save_replay(user_folder, "<html></html>")
    with pytest.raises(ResultsError, match="trajectory.npz"):  # before the run is read
        replay_run(run_dir, run_dir / "trajectory.npz", robot=None)
    with pytest.raises(ResultsError, match="reproduce did not write"):
        reproduce(user_folder, ["robust"], duration=0.02, progress=False, replay=False,
                  figures=False, log=None)
    assert tree(user_folder) == before


def test_api_run_campaign_refuses_a_users_folder(user_folder: Path, campaign_file: Path
                                                 ) -> None:
    """run_campaign refuses a user's folder, and the campaign file's own folder."""
    pytest.importorskip("distributed")
    from mobman_pin.campaigns.run import run_campaign

    before = tree(user_folder)
    with pytest.raises(CampaignError, match="not a mobman-pin campaign"):
        run_campaign(campaign_file, user_folder, progress=False, report=False, log=None)
    with pytest.raises(CampaignError, match="holds the campaign file"):
        run_campaign(user_folder / "c.toml", user_folder, progress=False, report=False,
                     log=None)
    assert tree(user_folder) == before


def test_write_run_checks_again_before_the_swap(tmp_path: Path) -> None:
    """A folder that turns into a user's folder while the run is written is kept."""
    target = tmp_path / "run"

    def fill(tmp: Path) -> None:
        (tmp / "a.txt").write_text("new")
        target.mkdir()
        (target / "mine.txt").write_text("mine")  # appears meanwhile

    with pytest.raises(ResultsError, match="mine.txt"):
        atomic_write_dir(target, fill, check=lambda p: checks.check_replaceable(p, "run"))
    assert tree(target) == {"mine.txt": b"mine"}
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_reproduce_replaces_its_own_folder(tmp_path: Path) -> None:
    """reproduce writes its marker; a second reproduce into the folder works; a run does not
    replace it; a user's folder where a controller's run goes is refused."""
    from mobman_pin.cli.reproduce import reproduce

    out = tmp_path / "paper"
    for _ in range(2):
        res = reproduce(out, ["pd"], duration=0.02, progress=False, replay=False,
                        figures=False, log=None)
        assert res.runs["pd"] == out / "pd"
    assert output_kind(out) == "reproduce" and (out / REPRODUCE_MARKER).is_file()
    assert output_kind(out / "pd") == "run"
    with pytest.raises(ResultsError, match="is a folder written by mobman reproduce"):
        check_out_dir(out)
    (out / "robust").mkdir()
    (out / "robust" / "mine.txt").write_text("mine")
    with pytest.raises(ResultsError, match="robust/.*mine.txt"):
        check_reproduce_out(out, ["pd", "robust"])


def test_a_reproduce_folder_of_an_earlier_version_is_recognized(run_dir: Path,
                                                                tmp_path: Path) -> None:
    """Without the marker: summary.md (its title), figures/ and run folders only."""
    out = tmp_path / "paper"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "fig2.png").write_bytes(b"png")
    (out / "summary.md").write_text("# Paper scenario: controllers compared\n\ntext\n")
    (out / "robust").mkdir()
    for f in run_dir.iterdir():
        (out / "robust" / f.name).write_bytes(f.read_bytes())
    assert output_kind(out) == "reproduce"
    assert check_reproduce_out(out, ["robust"]) == out
    (out / "notes.txt").write_text("mine")
    assert output_kind(out) is None
    with pytest.raises(ResultsError, match="notes.txt"):
        check_reproduce_out(out, ["robust"])


def test_output_kinds_by_their_markers(run_dir: Path, tmp_path: Path) -> None:
    """Each kind is known by its own marker only; look-alikes are not outputs."""
    assert output_kind(run_dir) == "run"
    fake = tmp_path / "fake_run"
    fake.mkdir()
    (fake / "manifest.json").write_text('{"format": "something-else"}')
    (fake / "trajectory.npz").write_bytes(b"x")
    assert output_kind(fake) is None
    camp = tmp_path / "camp"
    camp.mkdir()
    (camp / "campaign.json").write_text('{"definition": {}, "controllers": ["robust"]}')
    assert output_kind(camp) == "campaign"
    assert check_output(camp, "campaign") == camp
    (camp / "campaign.json").write_text("[1, 2]")
    assert output_kind(camp) is None
    legacy = tmp_path / "old.html"
    legacy.write_text('<!DOCTYPE html>\n<html><head></head><body>\n<script '
                      'type="application/json" id="mobman-replay-meta">{}</script>')
    assert output_kind(legacy) == "replay"
    plain = tmp_path / "plain.html"
    plain.write_text("<!DOCTYPE html><html><head></head></html>")
    assert output_kind(plain) is None
    urdf = tmp_path / "r.urdf"
    urdf.write_text('<?xml version="1.0"?>\n<robot name="r"/>')
    assert output_kind(urdf) is None  # an unmarked URDF, even one compose wrote long ago
    empty = tmp_path / "empty"
    empty.mkdir()
    for kind in ("run", "reproduce", "campaign"):
        assert check_output(empty, kind) == empty
        assert check_output(tmp_path / "new" / kind, kind) == tmp_path / "new" / kind


def test_the_message_counts_and_names_what_is_there(user_folder: Path) -> None:
    """The refusal says how many files and folders are there and names the first ones."""
    with pytest.raises(ResultsError) as e:
        check_out_dir(user_folder)
    msg = str(e.value)
    assert "5 files and 1 folder that are not a mobman-pin run" in msg
    assert ".settings, c.toml, data/, notes.txt, robot.urdf, s.toml" in msg
    assert f"--out {user_folder / 'run'}" in msg or "--out proj/run" in msg
