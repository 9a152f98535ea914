"""``--out`` through a symbolic link (issue 34, point 4): the output is written into what the link
points to, and the link stays a link.

Before, a run folder was swapped into place by renaming over ``--out``, so a link ``runs`` to an
empty folder on another disk was moved aside and replaced by a local folder (the target stayed
empty), and a replay or a composed URDF replaced a link to a file. Each command runs the installed
console script in a subprocess: simulate, replay, compose and campaign; the atomic writes of
:mod:`mobman_pin.io` are tested on their own, and so are the refusals (a link into a folder that
does not exist, a run folder that is a mount point).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mobman_pin import io
from mobman_pin.exceptions import ResultsError
from mobman_pin.results.checks import check_output, output_kind
from mobman_pin.results.rundir import load

_SCRIPT = Path(sys.executable).with_name("mobman")
COMMAND = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1", "COLUMNS": "100"}
TIMEOUT = 180.0  # [s] per command (each takes a few seconds)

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
    """``mobman ARGS`` in ``cwd``; fails the test with its output when it exits non-zero."""
    r = subprocess.run([*COMMAND, *args], cwd=cwd, capture_output=True, text=True,
                       timeout=TIMEOUT, env=ENV)
    assert r.returncode == 0, f"mobman {' '.join(args)} failed:\n{r.stdout}\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def disk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A project folder ``proj`` (the working directory) and a folder ``disk`` elsewhere."""
    root = tmp_path_factory.mktemp("links")
    (root / "proj").mkdir()
    (root / "disk").mkdir()
    return root


def _is_link_to(link: Path, target: Path) -> bool:
    return link.is_symlink() and Path(os.path.realpath(link)) == target.resolve()


def _nothing_left_beside(link: Path, target: Path) -> None:
    """No moved-aside link, no temporary or old folder beside the link or its target."""
    for folder in (link.parent, target.parent):
        left = [p.name for p in folder.iterdir() if p.name.startswith(".")]
        assert left == [], f"left in {folder}: {left}"


@pytest.fixture(scope="module")
def linked_run(disk: Path) -> tuple[Path, Path]:
    """``proj/runs`` -> ``disk/runs`` (an empty folder), after ``mobman simulate --out runs``."""
    target = disk / "disk" / "runs"
    target.mkdir()
    link = disk / "proj" / "runs"
    link.symlink_to(target, target_is_directory=True)
    mobman(["simulate", "paper", "--out", "runs", "--duration", "0.1", "--quiet"], disk / "proj")
    return link, target


def test_simulate_writes_the_run_into_the_links_target(linked_run: tuple[Path, Path]) -> None:
    link, target = linked_run
    assert _is_link_to(link, target), "the link was replaced"
    assert output_kind(target) == "run"
    assert (target / "trajectory.npz").is_file() and (target / "summary.json").is_file()
    _nothing_left_beside(link, target)


def test_simulate_again_replaces_the_run_through_the_link(linked_run: tuple[Path, Path]) -> None:
    link, target = linked_run
    assert load(target)["t"][-1] == pytest.approx(0.1, abs=1e-3)
    mobman(["simulate", "paper", "--out", "runs", "--duration", "0.05", "--quiet"], link.parent)
    assert _is_link_to(link, target)
    assert load(target)["t"][-1] == pytest.approx(0.05, abs=1e-3), "the new run is not there"
    _nothing_left_beside(link, target)


def test_replay_writes_through_a_link_to_a_file(linked_run: tuple[Path, Path], disk: Path) -> None:
    link, _ = linked_run
    page = disk / "disk" / "page.html"
    mobman(["replay", "runs", "--out", str(page)], link.parent)  # a replay to replace
    first = page.read_bytes()
    html = link.parent / "replay.html"
    html.symlink_to(page)
    mobman(["replay", "runs", "--out", "replay.html", "--fps", "10"], link.parent)
    assert _is_link_to(html, page)
    assert output_kind(page) == "replay" and page.read_bytes() != first


def test_compose_writes_through_a_link_to_a_new_file(disk: Path) -> None:
    proj, target = disk / "proj", disk / "disk" / "ur5.urdf"
    (proj / "ur5.urdf").symlink_to(target)  # the target does not exist yet: its folder does
    r = mobman(["compose", "ur5", "--out", "ur5.urdf"], proj)
    assert "ur5.urdf" in r.stdout
    assert _is_link_to(proj / "ur5.urdf", target)
    assert output_kind(target) == "compose"
    assert not [p for p in target.parent.iterdir() if p.name.startswith(".")], "temporary file left"


def test_campaign_writes_into_a_link_to_a_new_folder(disk: Path) -> None:
    proj, target = disk / "proj", disk / "disk" / "camp"
    (proj / "c.toml").write_text(TINY_CAMPAIGN, encoding="utf-8")
    (proj / "camp").symlink_to(target, target_is_directory=True)  # a folder still to make
    mobman(["campaign", "c.toml", "--out", "camp", "--workers", "1", "--quiet"], proj)
    assert _is_link_to(proj / "camp", target)
    assert output_kind(target) == "campaign"
    assert (target / "results.parquet").is_file()


def test_a_link_into_a_missing_folder_is_refused(tmp_path: Path) -> None:
    link = tmp_path / "runs"
    link.symlink_to(tmp_path / "unmounted" / "runs", target_is_directory=True)
    for kind in ("run", "campaign", "replay", "compose"):
        with pytest.raises(ResultsError) as e:
            check_output(link, kind)
        msg = str(e.value)
        assert "symbolic link" in msg and str(tmp_path / "unmounted") in msg and "create" in msg
    assert link.is_symlink() and not (tmp_path / "unmounted").exists()


def test_a_run_folder_that_is_a_mount_point_is_refused(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "disk"
    target.mkdir()
    link = tmp_path / "runs"
    link.symlink_to(target, target_is_directory=True)
    real_ismount = os.path.ismount
    monkeypatch.setattr(os.path, "ismount", lambda p: Path(p) == target or real_ismount(p))
    with pytest.raises(ResultsError, match="mount point.*give a new folder inside it"):
        check_output(link, "run")
    check_output(link, "campaign")  # a campaign writes into its folder: fine
    filled: list[Path] = []
    with pytest.raises(OSError, match="mount point"):
        io.atomic_write_dir(link, filled.append)
    assert filled == [], "the folder was filled before the refusal"
    assert link.is_symlink() and sorted(tmp_path.iterdir()) == [target, link]


def test_atomic_writes_go_through_links(tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "old.txt").write_text("old")
    folder_link = tmp_path / "out"
    folder_link.symlink_to(elsewhere, target_is_directory=True)
    back = io.atomic_write_dir(folder_link, lambda d: (d / "new.txt").write_text("new"))
    assert back == folder_link and folder_link.is_symlink()
    assert sorted(p.name for p in elsewhere.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere", "out"]

    file_target = elsewhere / "f.txt"
    file_link = tmp_path / "f.txt"
    file_link.symlink_to(file_target)
    io.atomic_write_text(file_link, "one")  # a link to a file still to make
    io.atomic_write_text(file_link, "two")
    assert file_link.is_symlink() and file_target.read_text() == "two"
    chain = tmp_path / "chain.txt"  # a link to a link
    chain.symlink_to(file_link)
    io.atomic_write_text(chain, "three")
    assert chain.is_symlink() and file_link.is_symlink() and file_target.read_text() == "three"
    assert io.through_links(chain) == file_target.resolve()
    assert io.through_links(tmp_path / "plain") == tmp_path / "plain"
