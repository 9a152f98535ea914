"""Replays of the composed robots (load_robot), from a real run folder, sizes and a browser check."""

from __future__ import annotations

from pathlib import Path

import _browser
import numpy as np
import pytest
from conftest import get_robot
from test_replay import _assert_in_view, _check_page, _commands, _meta, _open, _seek_and_draw, _set

from mobman_pin.replay import build_replay, replay_run, save_replay
from mobman_pin.scenarios.runner import run_scenario

# under pytest-xdist (make test), this module's tests share one worker:
# one Chromium and the module fixtures' pages for both replay modules
pytestmark = pytest.mark.xdist_group("chromium")


@pytest.mark.parametrize("name,limit", [("paper", 5e6), ("tiago", 30e6)])
def test_20_s_replay_size(name, limit, tmp_path, record_property):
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
    record_property(f"replay_size_bytes_{name}", size)  # benchmarks/bench_replay.py prints them
    assert 1e5 < size < limit


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "paper"
    run_scenario("scenarios/paper.toml", out, progress=False, duration=2.0)
    return out


def test_replay_of_a_real_run_in_chromium(paper_run, tmp_path, driver):
    """`replay_run` on a simulated paper run folder: the page renders offline from disk with no
    console error, a non-blank WebGL canvas and 2 s x 25 fps + 1 frames."""
    path = replay_run(paper_run, tmp_path / "paper.html", get_robot("paper"))
    info = _check_page(driver, Path(path), 51)
    # joints, force arrow, contact marker
    assert info["actions"] == len(_meta(path.read_text())["animated_groups"]) + 2
    assert not _browser.severe_console(driver)


def test_paper_replay_shows_the_arm_the_contact_and_the_force(paper_run, tmp_path, driver):
    """The paper robot's 1 m wheels are translucent, the robot and the contact point are in
    view at t = 0 and at the end, and the force arrow is drawn over everything: the pixels
    along its shaft are its red, even where a wheel or the arm is in front of it."""
    robot = get_robot("paper")
    path = replay_run(paper_run, tmp_path / "paper.html", robot, start="paused")
    html = path.read_text()
    meta = _meta(html)
    assert meta["translucent_joints"] == list(robot.wheel_joints)
    cmds = _commands(html)
    for w in robot.wheel_joints:
        jid = robot.model.getJointId(w)
        group = _set(cmds, "set_object", f"/meshcat/robot/j{jid}_{w}")["object"]
        assert all(m["transparent"] and m["opacity"] <= 0.3 for m in group["materials"])
    solid = replay_run(paper_run, tmp_path / "solid.html", robot, wheels="solid")
    assert _meta(solid.read_text())["translucent_joints"] == []
    _open(driver, path)
    for when, at in (("t = 0", 0.0), ("end", meta["duration"])):
        _seek_and_draw(driver, at)
        _assert_in_view(driver, f"paper at {when}")
        shaft = driver.execute_script("""
            const THREE = MeshCat.THREE, cam = viewer.camera, c = viewer.renderer.domElement;
            const o = viewer.scene_tree.find(['meshcat', 'contact_force', 'shaft']).object;
            viewer.scene.updateMatrixWorld(true);
            const out = [];
            for (const s of [0.3, 0.5, 0.7]) {  // along the shaft (unit arrow: y in [0, 0.8])
              const p = new THREE.Vector3(0, s * 0.8, 0).applyMatrix4(o.parent.matrixWorld)
                  .project(cam);
              out.push([(p.x + 1) / 2 * c.clientWidth, (1 - p.y) / 2 * c.clientHeight]);
            }
            return out;""")
        img = _browser.canvas_pixels(driver)
        scale = img.shape[1] / driver.execute_script(
            "return viewer.renderer.domElement.clientWidth")
        for x, y in shaft:
            r, g, b = img[int(round(y * scale)), int(round(x * scale))]
            assert r > 150 and g < 90 and b < 90, (when, (x, y), (r, g, b))
    assert not _browser.severe_console(driver)
