"""Replays of the composed robots (load_robot), from a real run folder, sizes and a browser check."""

from __future__ import annotations

from pathlib import Path

import _browser
import numpy as np
import pytest
from conftest import get_robot
from test_replay import _check_page, _meta

from mobman_pin.replay import build_replay, replay_run, save_replay
from mobman_pin.runner import run_scenario


@pytest.mark.parametrize("name,limit", [("paper", 5e6), ("tiago", 30e6)])
def test_20_s_replay_size(name, limit, tmp_path):
    """A 20 s replay at the default 25 fps: under 5 MB for the paper robot, 30 MB for TIAGo."""
    r = get_robot(name)
    t = np.linspace(0.0, 20.0, 4001)
    q = np.tile(r.q_home, (t.size, 1))
    q[:, 1] = 1.5 * np.sin(t)
    q[:, 2] = np.sin(t)
    q[:, 3:] += 0.2 * np.sin(np.outer(t, np.arange(1, r.nq - 2)) * 0.3)
    pts = np.column_stack([q[:, 0], q[:, 1], np.full(t.size, 0.7)])
    html = build_replay(r.model, r.urdf_string(), r.package_dirs, t, q, contact_points=pts,
                        forces=np.full(t.size, 10.0), plane=((0, 0, 1), 0.7),
                        base_path=q[:, :2], title=name)
    size = save_replay(tmp_path / f"{name}.html", html).stat().st_size
    print(f"\n[replay] {name}: 20 s at 25 fps -> {size / 1e6:.2f} MB (limit {limit / 1e6:.0f} MB)")
    assert 1e5 < size < limit


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "paper"
    run_scenario("scenarios/paper.toml", out, progress=False, duration=2.0)
    return out


def test_replay_of_a_real_run_in_chromium(paper_run, tmp_path):
    """`replay_run` on a simulated paper run folder: the page renders offline from disk with no
    console error, a non-blank WebGL canvas and 2 s x 25 fps + 1 frames."""
    path = replay_run(paper_run, tmp_path / "paper.html", get_robot("paper"))
    with _browser.browser_or_skip() as driver:
        info = _check_page(driver, Path(path), 51)
        assert info["actions"] == len(_meta(path.read_text())["animated_groups"]) + 1
        assert not _browser.severe_console(driver)
