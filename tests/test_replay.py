"""Tests of mobman_pin.replay: the scene data, the file size, and the page in a real browser."""

from __future__ import annotations

import base64
import json
import re
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path
from typing import Any, NamedTuple

import _browser  # tests/ is on sys.path (pytest's rootdir-less import)
import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from mobman_pin.replay import (
    ReplayError,
    build_replay,
    frame_indices,
    replay_run,
    save_replay,
)

# under pytest-xdist (make test), this module's tests share one worker:
# one Chromium and the module fixtures' pages for both replay modules
pytestmark = pytest.mark.xdist_group("chromium")

URDFS = {
    "ur5": "robots/ur_description/urdf/ur5_robot.urdf",
    "tiago": "robots/tiago_description/robots/tiago.urdf",
}
PLANE = (np.array([-1.0, 0.0, 0.0]), -0.9)  # the wall x = 0.9 m, normal towards the robot


def _share() -> Path:
    """The ``share`` folder that holds ``example-robot-data/`` (found through the package)."""
    dist = metadata.distribution("example-robot-data")
    for f in dist.files or []:
        if str(f).replace("\\", "/").endswith("example-robot-data/robots/ur_description/urdf/"
                                               "ur5_robot.urdf"):
            path = Path(str(dist.locate_file(f))).resolve()
            return path.parents[4]
    raise AssertionError("example-robot-data's ur5_robot.urdf not found in the installed files")


def _revolute(xml: str) -> str:
    """Continuous joints as wide revolute joints (one q entry each, nq == nv)."""
    root = ET.fromstring(xml)
    for j in root.iter("joint"):
        if j.get("type") == "continuous":
            j.set("type", "revolute")
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit", effort="100", velocity="100")
            if lim.get("lower") is None or lim.get("upper") is None:
                lim.set("lower", "-1e4")
                lim.set("upper", "1e4")
    return ET.tostring(root, encoding="unicode")


class Arm(NamedTuple):
    name: str
    model: pin.Model
    xml: str
    package_dirs: list[str]


def _planar_root() -> pin.JointModelComposite:
    root = pin.JointModelComposite(3)
    root.addJoint(pin.JointModelPX())
    root.addJoint(pin.JointModelPY())
    root.addJoint(pin.JointModelRZ())
    return root


@pytest.fixture(scope="module", params=sorted(URDFS))
def robot(request: pytest.FixtureRequest) -> Arm:
    return _load(request.param)


def _load(name: str) -> Arm:
    share = _share()
    xml = _revolute((share / "example-robot-data" / URDFS[name]).read_text())
    model = pin.buildModelFromXML(xml, _planar_root())  # x, y, θ like the package's base
    assert model.nq == model.nv
    return Arm(name, model, xml, [str(share)])


@pytest.fixture(scope="module")
def ur5() -> Arm:
    return _load("ur5")


@pytest.fixture(scope="module")
def tiago() -> Arm:
    return _load("tiago")


class Run(NamedTuple):
    t: np.ndarray
    q: np.ndarray
    contact_points: np.ndarray
    forces: np.ndarray
    base_path: np.ndarray


def _run(model: pin.Model, duration: float = 20.0, dt: float = 0.01, seed: int = 0) -> Run:
    """A smooth made-up run: the base drives along a wave, the joints swing within limits."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + dt / 2, dt)
    q = np.zeros((len(t), model.nq))
    q[:, 0] = 0.04 * t
    q[:, 1] = 0.2 * np.sin(0.3 * t)
    q[:, 2] = 0.3 * np.sin(0.2 * t)
    amp = rng.uniform(0.2, 0.8, model.nq - 3)
    freq = rng.uniform(0.2, 1.0, model.nq - 3)
    q[:, 3:] = amp * np.sin(np.outer(t, freq))
    lo, hi = model.lowerPositionLimit[3:], model.upperPositionLimit[3:]
    q[:, 3:] = np.clip(q[:, 3:], np.where(np.isfinite(lo), lo, -1e4), np.where(
        np.isfinite(hi), hi, 1e4))
    cp = np.column_stack([np.full_like(t, 0.9), 0.1 * np.sin(0.5 * t), 0.5 + 0.05 * t / duration])
    forces = 10.0 + 5.0 * np.sin(t)
    base_path = np.column_stack([0.04 * t, 0.2 * np.sin(0.3 * t)])
    return Run(t, q, cp, forces, base_path)


def _full(arm: Arm, run: Run, **kw: Any) -> str:
    return build_replay(arm.model, arm.xml, arm.package_dirs, run.t, run.q,
                        contact_points=run.contact_points, forces=run.forces, plane=PLANE,
                        base_path=run.base_path, title=f"{arm.name} test", **kw)


def _commands(html: str) -> list[dict[str, Any]]:
    """Decode the msgpack commands embedded in the page."""
    m = re.search(r'<script type="application/json" id="mobman-replay-commands">(.*?)</script>',
                  html, re.S)
    assert m, "the page has no embedded command block"
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(m.group(1))]


def _meta(html: str) -> dict[str, Any]:
    m = re.search(r'id="mobman-replay-meta">(.*?)</script>', html, re.S)
    assert m
    return json.loads(m.group(1))


def _f32(ext: Any) -> np.ndarray:
    assert isinstance(ext, umsgpack.Ext) and ext.type == 0x17
    return np.frombuffer(ext.data, dtype="<f4")


def _animation(cmds: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Scene path -> meshcat clip of the page's one set_animation command."""
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    return {a["path"]: a["clip"] for a in anim["animations"]}


def _keys(track: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(times in frames, values (n_keys, size)) of a meshcat track (its ``keys`` list)."""
    times = np.array([k["time"] for k in track["keys"]], dtype=float)
    return times, np.array([k["value"] for k in track["keys"]], dtype=float)


def _robot_clips(cmds: list[dict[str, Any]]) -> dict[str, dict[str, np.ndarray]]:
    """Joint node name -> {track name: values} of the robot's clips."""
    return {path.rsplit("/", 1)[1]: {tr["name"]: _keys(tr)[1] for tr in clip["tracks"]}
            for path, clip in _animation(cmds).items() if path.startswith("/meshcat/robot/")}


def _set(cmds: list[dict[str, Any]], kind: str, path: str) -> dict[str, Any]:
    (cmd,) = [c for c in cmds if c["type"] == kind and c["path"] == path]
    return cmd


def _matrix(values: list[float]) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(4, 4).T


@pytest.fixture(scope="module")
def ur5_html(ur5: Arm) -> str:
    return _full(ur5, _run(ur5.model))


# -- thinning and animation data ---------------------------------------------------------------


def test_frame_indices_pick_nearest_sample_at_fps() -> None:
    """Frames fall every 1/fps s from t[0], each on the logged sample nearest to its time."""
    t = np.array([0.0, 0.03, 0.07, 0.11, 0.16, 0.2])
    idx = frame_indices(t, fps=10.0)
    np.testing.assert_array_equal(idx, [0, 3, 5])  # 0.0 -> 0.0, 0.1 -> 0.11, 0.2 -> 0.2
    assert len(frame_indices(np.arange(0, 20.0 + 1e-9, 0.001), 25.0)) == 501
    np.testing.assert_array_equal(frame_indices(np.array([3.0]), 25.0), [0])


def test_animation_holds_one_key_per_frame(ur5: Arm, ur5_html: str) -> None:
    """A 20 s run at the default 25 fps gives 501 keys on every track, 201 at 10 fps."""
    clips = _animation(_commands(ur5_html))
    meta = _meta(ur5_html)
    robot_paths = {f"/meshcat/robot/{g}" for g in meta["animated_groups"]}
    assert set(clips) == robot_paths | {"/meshcat/contact_force", "/meshcat/contact_point"}
    sizes = {"vector3": 3, "quaternion": 4}
    for clip in clips.values():
        assert clip["fps"] == 25.0
        for track in clip["tracks"]:
            times, values = _keys(track)
            np.testing.assert_array_equal(times, np.arange(501))
            assert values.shape == (501, sizes[track["type"]])
    assert meta["n_frames"] == 501 and meta["duration"] == pytest.approx(20.0)
    slow = _animation(_commands(build_replay(ur5.model, ur5.xml, ur5.package_dirs,
                                             *_run(ur5.model)[:2], fps=10)))
    assert {len(_keys(tr)[0]) for p in robot_paths for tr in slow[p]["tracks"]} == {201}


def test_joint_tracks_match_pinocchio_kinematics(ur5: Arm, ur5_html: str) -> None:
    """Each joint group's keys equal Pinocchio's oMi at the sample shown in that frame."""
    run = _run(ur5.model)
    clips = _robot_clips(_commands(ur5_html))
    idx = frame_indices(run.t, 25.0)
    data = ur5.model.createData()
    for k in (0, 137, 500):
        pin.forwardKinematics(ur5.model, data, run.q[idx[k]])
        for jid in range(1, ur5.model.njoints):
            name = f"j{jid}_{ur5.model.names[jid]}"
            if name not in clips:
                continue
            p = clips[name][".position"][k]
            xyzw = clips[name][".quaternion"][k]
            np.testing.assert_allclose(p, data.oMi[jid].translation, atol=1e-5)
            R = pin.Quaternion(xyzw).normalized().matrix()  # [x, y, z, w]
            np.testing.assert_allclose(R, data.oMi[jid].rotation, atol=1e-5)
    # The visual links of the UR5 hang on all 6 arm joints (the base link on the planar root).
    assert len(clips) == 7 and all(len(c) == 2 for c in clips.values())


def test_joint_nodes_start_at_frame_0(ur5: Arm, ur5_html: str) -> None:
    """Each joint node's set_transform is its pose at frame 0 (right before the clip runs)."""
    run = _run(ur5.model)
    cmds = _commands(ur5_html)
    data = ur5.model.createData()
    pin.forwardKinematics(ur5.model, data, run.q[frame_indices(run.t, 25.0)[0]])
    for name in _meta(ur5_html)["animated_groups"]:
        jid = int(name.split("_")[0][1:])
        T = _matrix(_set(cmds, "set_transform", f"/meshcat/robot/{name}")["matrix"])
        np.testing.assert_allclose(T, data.oMi[jid].homogeneous, atol=1e-12)


def test_force_arrow_follows_contact_and_scales_with_force(ur5: Arm, ur5_html: str) -> None:
    """The arrow sits on the contact point, its length is λ_h times the force scale, and the
    scale makes the reference force (95th percentile of |λ_h|) a quarter of the robot's size;
    the contact marker follows the contact point."""
    run = _run(ur5.model)
    idx = frame_indices(run.t, 25.0)
    clips = _animation(_commands(ur5_html))
    clip = clips["/meshcat/contact_force"]
    tracks = {tr["name"]: _keys(tr)[1] for tr in clip["tracks"]}
    np.testing.assert_allclose(tracks[".position"], run.contact_points[idx], atol=1e-6)
    meta = _meta(ur5_html)
    k = meta["force_scale"]
    f_ref = np.percentile(np.abs(run.forces), 95)
    assert meta["arrow"]["reference_force"] == pytest.approx(f_ref)
    assert k == pytest.approx(0.25 * meta["robot_size"] / f_ref)
    assert meta["arrow"]["reference_length"] == pytest.approx(k * f_ref)
    np.testing.assert_allclose(tracks[".scale"][:, 1], run.forces[idx] * k, rtol=1e-6)
    np.testing.assert_allclose(tracks[".scale"][:, [0, 2]], 0.008 * meta["robot_size"],
                               rtol=1e-6)
    marker = {tr["name"]: _keys(tr)[1] for tr in clips["/meshcat/contact_point"]["tracks"]}
    np.testing.assert_allclose(marker[".position"], run.contact_points[idx], atol=1e-6)
    # both are drawn on top of the robot: no depth test, drawn last
    for path in ("/meshcat/contact_force/shaft", "/meshcat/contact_force/head",
                 "/meshcat/contact_point"):
        obj = _set(_commands(ur5_html), "set_object", path)["object"]
        assert obj["materials"][0]["depthTest"] is False
        assert obj["object"]["renderOrder"] > 0
    tf = _set(_commands(ur5_html), "set_transform", "/meshcat/contact_force")
    axis = _matrix(tf["matrix"])[:3, 1]  # the arrow's +y axis, scaled by its length
    np.testing.assert_allclose(axis / np.linalg.norm(axis), PLANE[0], atol=1e-9)


def test_contact_surface_lies_on_the_plane(ur5: Arm, ur5_html: str) -> None:
    """The box's front face is on n·p = c, its normal is n, and it covers the contact points."""
    cmds = _commands(ur5_html)
    cmd = _set(cmds, "set_object", "/meshcat/contact_surface")
    obj, (geom,) = cmd["object"]["object"], cmd["object"]["geometries"]
    T = _matrix(_set(cmds, "set_transform", "/meshcat/contact_surface")["matrix"]) @ _matrix(
        obj["matrix"])
    n, c = PLANE
    np.testing.assert_allclose(T[:3, 2], n, atol=1e-9)
    front = T[:3, 3] + 0.5 * geom["depth"] * T[:3, 2]
    assert float(n @ front) == pytest.approx(c, abs=1e-9)
    local = (_run(ur5.model).contact_points - T[:3, 3]) @ T[:3, :3]
    assert np.all(np.abs(local[:, 0]) < geom["width"] / 2)
    assert np.all(np.abs(local[:, 1]) < geom["height"] / 2)
    mat = cmd["object"]["materials"][0]
    assert mat["transparent"] and 0 < mat["opacity"] < 1


def test_base_path_is_a_line_through_the_points(ur5: Arm, ur5_html: str) -> None:
    """The desired base path is a three.js Line through the given xy points, just above z = 0."""
    cmd = _set(_commands(ur5_html), "set_object", "/meshcat/desired_base_path")
    assert cmd["object"]["object"]["type"] == "Line"
    pos = _f32(cmd["object"]["geometries"][0]["data"]["attributes"]["position"]["array"])
    pts = pos.reshape(-1, 3)
    np.testing.assert_allclose(pts[:, :2], _run(ur5.model).base_path, atol=1e-6)
    assert np.all((pts[:, 2] > 0) & (pts[:, 2] < 0.01))


def test_each_mesh_file_is_embedded_once(tiago: Arm) -> None:
    """TIAGo's repeated meshes (fingers, casters, wheels) are stored once and referenced."""
    run = _run(tiago.model, duration=1.0)
    html = build_replay(tiago.model, tiago.xml, tiago.package_dirs, run.t, run.q)
    groups = {c["path"].rsplit("/", 1)[1]: c["object"] for c in _commands(html)
              if c["type"] == "set_object" and c["path"].startswith("/meshcat/robot/")}
    gm = pin.buildGeomFromUrdfString(tiago.model, tiago.xml, pin.GeometryType.VISUAL,
                                     package_dirs=tiago.package_dirs)
    meshes: dict[int, set[tuple[str, tuple[float, ...]]]] = {}
    for g in gm.geometryObjects:
        if g.meshPath.endswith((".stl", ".dae", ".obj")):
            meshes.setdefault(g.parentJoint, set()).add((g.meshPath, tuple(g.meshScale)))
    n_mesh_objects = sum(g.meshPath.endswith((".stl", ".dae", ".obj")) for g in gm.geometryObjects)
    n_stored, kinds, n_objects = 0, set(), 0
    for name, group in groups.items():
        stored = group["geometries"]
        n_buffers = sum(g["type"] == "BufferGeometry" for g in stored)
        assert n_buffers == len(meshes.get(int(name.split("_")[0][1:]), ())), name
        n_stored += n_buffers
        kinds |= {g["type"] for g in stored}
        objects = group["object"]["children"]
        n_objects += len(objects)
        assert {o["geometry"] for o in objects} == {g["uuid"] for g in stored}
    assert n_stored < n_mesh_objects  # repeated meshes are shared within a joint's group
    assert {"BoxGeometry", "CylinderGeometry", "SphereGeometry"} <= kinds  # URDF primitives
    assert n_objects == gm.ngeoms


def test_page_is_self_contained_and_deterministic(ur5: Arm, ur5_html: str) -> None:
    """The page inlines meshcat's viewer, loads nothing by URL, and is the same on rebuild."""
    assert "MeshCat" in ur5_html and "<title>ur5 test</title>" in ur5_html
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", ur5_html)
    assert "fetch(" not in ur5_html.split("id=\"mobman-replay-meta\"")[1].split("<script>")[0]
    assert _full(ur5, _run(ur5.model)) == ur5_html


def test_file_size_of_a_20_s_replay(robot: Arm, tmp_path: Path, record_property: Any) -> None:
    """A 20 s replay at 25 fps stays under 5 MB for the UR5 and 30 MB for TIAGo (the sizes
    are in the junit properties; benchmarks/bench_replay.py prints them with build and load
    times)."""
    html = _full(robot, _run(robot.model))
    path = save_replay(tmp_path / f"{robot.name}.html", html)
    size = path.stat().st_size
    record_property(f"replay_size_bytes_{robot.name}", size)
    limit = {"ur5": 5e6, "tiago": 30e6}[robot.name]
    assert size < limit
    assert size > 1e6  # the meshes are really in there


# -- files -------------------------------------------------------------------------------------


def test_save_replay_writes_atomically(tmp_path: Path) -> None:
    """save_replay creates folders, replaces an old file, and leaves no temporary file."""
    from mobman_pin.results.checks import REPLAY_MARKER

    out = tmp_path / "a" / "replay.html"
    one, two = (f"<head>{REPLAY_MARKER}</head>{n}" for n in ("one", "two"))  # marked pages
    assert save_replay(out, one) == out
    assert save_replay(out, two) == out  # a previous replay is replaced
    assert out.read_text() == two
    assert sorted(p.name for p in out.parent.iterdir()) == ["replay.html"]


def test_replay_run_reads_a_run_folder(ur5: Arm, tmp_path: Path) -> None:
    """replay_run reads trajectory.npz and summary.json and writes the page in the folder."""
    run = _run(ur5.model, duration=2.0)
    zeta_d = np.column_stack([run.q[:, 1] + 0.05, run.q[:, 2], run.q[:, 3]])
    np.savez(tmp_path / "trajectory.npz", t=run.t, q=run.q, lambda_h=run.forces[:, None],
             contact_point=run.contact_points, zeta_d=zeta_d)
    (tmp_path / "summary.json").write_text(json.dumps({
        "plane": {"normal": PLANE[0].tolist(), "offset": PLANE[1]},
        "zeta_names": ["y", "theta", "shoulder_pan_joint"]}))

    class Stub:
        name = "ur5"
        model = ur5.model
        package_dirs = ur5.package_dirs
        joint_names = ("x", "y", "theta", *ur5.model.names[2:])

        def urdf_string(self) -> str:
            return ur5.xml

    out = replay_run(tmp_path, None, Stub())
    assert out == tmp_path / "replay.html" and out.is_file()
    cmds = _commands(out.read_text())
    line = _set(cmds, "set_object", "/meshcat/desired_base_path")
    pts = _f32(line["object"]["geometries"][0]["data"]["attributes"]["position"]["array"])
    np.testing.assert_allclose(pts.reshape(-1, 3)[:, 0], run.q[:, 0], atol=1e-6)  # x logged
    np.testing.assert_allclose(pts.reshape(-1, 3)[:, 1], zeta_d[:, 0], atol=1e-6)  # y desired
    assert "/meshcat/contact_force" in _animation(cmds)
    with pytest.raises(ReplayError, match="cannot read the run folder"):
        replay_run(tmp_path / "missing", None, Stub())


# -- argument checks ---------------------------------------------------------------------------


def test_bad_inputs_raise_clear_errors(ur5: Arm) -> None:
    """Wrong shapes, unsorted times, nq != nv and forces without a plane are refused."""
    run = _run(ur5.model, duration=0.5)
    args = (ur5.model, ur5.xml, ur5.package_dirs)
    with pytest.raises(ReplayError, match=r"q must have shape \(51, 9\)"):
        build_replay(*args, run.t, run.q[:, :-1])
    with pytest.raises(ReplayError, match="non-decreasing"):
        build_replay(*args, run.t[::-1], run.q)
    with pytest.raises(ReplayError, match="need plane"):
        build_replay(*args, run.t, run.q, forces=run.forces, contact_points=run.contact_points)
    with pytest.raises(ReplayError, match="fps"):
        build_replay(*args, run.t, run.q, fps=0)
    with pytest.raises(ReplayError, match="nonzero"):
        build_replay(*args, run.t, run.q, plane=(np.zeros(3), 1.0))
    bad = run.q.copy()
    bad[3, 4] = np.nan
    with pytest.raises(ReplayError, match="NaN"):
        build_replay(*args, run.t, bad)
    xml = (_share() / "example-robot-data" / URDFS["tiago"]).read_text()
    continuous = pin.buildModelFromXML(xml)  # continuous joints: nq = nv + 2 per joint
    with pytest.raises(ReplayError, match="nq = .* != nv"):
        build_replay(continuous, xml, ur5.package_dirs, run.t, np.zeros((len(run.t),
                                                                          continuous.nq)))
    with pytest.raises(ReplayError, match="visual geometry"):
        build_replay(ur5.model, ur5.xml, [], run.t, run.q)


# -- in a real browser -------------------------------------------------------------------------


def _open(driver: Any, path: Path, pause: bool = False) -> None:
    """Load the page; once it is ready (and, with ``pause``, paused where it is), draw 5 frames:
    one command (each command to a playing page costs seconds on the software renderer)."""
    driver.get("about:blank")
    _browser.requested_urls(driver)  # drop what the start page did
    _browser.severe_console(driver)
    driver.get(_browser.file_url(path))
    _browser.wait_for(driver, "window.mobmanReplayReady === true",
                      then_js="mobmanReplay.setPlaying(false)" if pause else "", then_frames=5)


def _check_page(driver: Any, path: Path, n_frames: int) -> dict[str, Any]:
    """Offline, error-free, drawn, and animated with n_frames keys: the checks both robots share.
    (Its pages play from the start: paused once ready, the checks run on a still page; playing
    is checked by test_controls_move_the_time_and_the_robot and the looping test.)"""
    _open(driver, path, pause=True)
    urls = _browser.requested_urls(driver)
    assert _browser.file_url(path) in urls
    outside = [u for u in urls if not u.startswith(("file:", "data:", "blob:"))]
    assert not outside, f"the page requested URLs outside the file: {outside}"
    # read the animation, then (the page's player drives meshcat's animator) stop it and seek
    # to the middle
    info = driver.execute_script("""
        const a = viewer.animator;
        const info = {duration: a.duration, actions: a.actions.length,
                lengths: a.actions.flatMap(x => x._clip.tracks.map(t => t.times.length)),
                // three.js silently binds a track whose node is missing to the clip's root
                unbound: a.actions.flatMap(x => x._clip.tracks.map(t => t.name.split('.')[0])
                    .filter(n => n && !x.getRoot().getObjectByName(n))),
                webgl: !!document.querySelector('canvas').getContext('webgl2')
                       || !!document.querySelector('canvas').getContext('webgl')};
        mobmanReplay.setPlaying(false);
        mobmanReplay.setTime(a.duration / 2);
        info.playing = mobmanReplay.state.playing;
        info.time = mobmanReplay.state.time;
        return info;""")
    assert info["webgl"]
    assert set(info["lengths"]) == {n_frames}
    assert info["unbound"] == [], f"tracks whose node is not in the scene: {info['unbound']}"
    assert info["duration"] == pytest.approx((n_frames - 1) / 25.0)
    assert info["playing"] is False and info["time"] == pytest.approx(info["duration"] / 2)
    _browser.render_frames(driver)
    shown = _browser.canvas_pixels(driver)
    assert shown.std() > 10.0, "the canvas is blank"
    driver.execute_script("viewer.scene_tree.find(['meshcat', 'robot']).object.visible = false;")
    _browser.render_frames(driver)
    hidden = _browser.canvas_pixels(driver)
    changed = float(np.mean(np.abs(shown - hidden).sum(axis=2) > 30))
    assert changed > 0.002, f"hiding the robot changed only {changed:.2%} of the pixels"
    severe = _browser.severe_console(driver)
    assert not severe, f"console errors: {severe}"
    return info


def test_ur5_replay_in_chromium(ur5: Arm, ur5_html: str, tmp_path: Path, driver: Any) -> None:
    """The UR5 page renders offline with no console error and its poses follow the run."""
    path = save_replay(tmp_path / "ur5.html", ur5_html)
    info = _check_page(driver, path, 501)
    # joints, arrow, contact marker
    assert info["actions"] == len(_meta(ur5_html)["animated_groups"]) + 2
    # The last arm joint's group in the page, at frame 250, is where Pinocchio puts it.
    run = _run(ur5.model)
    k = 250
    i = frame_indices(run.t, 25.0)[k]
    data = ur5.model.createData()
    pin.forwardKinematics(ur5.model, data, run.q[i])
    jid = ur5.model.njoints - 1
    name = f"j{jid}_{ur5.model.names[jid]}"
    driver.execute_script("mobmanReplay.setTime(arguments[0]);", k / 25.0)
    xyz = driver.execute_script(
        "const o = viewer.scene_tree.find(['meshcat', 'robot']).object"
        ".getObjectByName(arguments[0]); o.updateWorldMatrix(true, false);"
        "const p = o.getWorldPosition(o.position.clone());"
        "return [p.x, p.y, p.z];", name)
    # The scene is z-up in meshcat's world (its root rotates three.js' y-up view).
    np.testing.assert_allclose(_to_meshcat_world(xyz), data.oMi[jid].translation, atol=1e-4)


def _to_meshcat_world(p: list[float]) -> np.ndarray:
    """three.js scene coordinates (y up) to meshcat's z-up world: (x, y, z) = (x, -z, y)."""
    return np.array([p[0], -p[2], p[1]])


def test_tiago_replay_in_chromium(tiago: Arm, tmp_path: Path, driver: Any) -> None:
    """TIAGo (meshes and box/cylinder/sphere primitives) renders offline without errors."""
    run = _run(tiago.model, duration=4.0)
    html = _full(tiago, run)
    path = save_replay(tmp_path / "tiago.html", html)
    info = _check_page(driver, path, 101)
    # joints, arrow, contact marker
    assert info["actions"] == len(_meta(html)["animated_groups"]) + 2
    n_meshes = driver.execute_script(
        "let n = 0; viewer.scene_tree.find(['meshcat', 'robot']).object.traverse("
        "o => { if (o.isMesh && o.geometry.attributes.normal) n++; }); return n;")
    gm = pin.buildGeomFromUrdfString(tiago.model, tiago.xml, pin.GeometryType.VISUAL,
                                     package_dirs=tiago.package_dirs)
    assert n_meshes == gm.ngeoms  # every geometry object is drawn, with normals


# -- the page's controls, overlay and camera, in a real browser -------------------------------

# Where the robot's meshes and the contact marker land on the canvas: every corner of every
# mesh's world box, and the marker's centre, projected with the page's camera [canvas px].
_PROJECT_JS = """
const THREE = MeshCat.THREE, camera = viewer.camera, canvas = viewer.renderer.domElement;
viewer.scene.updateMatrixWorld(true);
camera.updateMatrixWorld(true);
const W = canvas.clientWidth, H = canvas.clientHeight;
function px(v) {
  const p = v.clone().project(camera);
  return [(p.x + 1) / 2 * W, (1 - p.y) / 2 * H, p.z];
}
const corners = [];
viewer.scene_tree.find(['meshcat', 'robot']).object.traverse(o => {
  if (!o.isMesh) return;
  o.geometry.computeBoundingBox();
  const b = o.geometry.boundingBox.clone().applyMatrix4(o.matrixWorld);
  for (let m = 0; m < 8; m++) {
    corners.push(px(new THREE.Vector3(m & 4 ? b.max.x : b.min.x, m & 2 ? b.max.y : b.min.y,
                                      m & 1 ? b.max.z : b.min.z)));
  }
});
const marker = new THREE.Vector3();
viewer.scene_tree.find(['meshcat', 'contact_point']).object.getWorldPosition(marker);
const bar = document.getElementById('mobman-controls').getBoundingClientRect();
return {corners: corners, marker: px(marker), width: W, height: H, bar_top: bar.top};
"""


def _assert_in_view(driver: Any, when: str, min_span: float = 0.25) -> dict[str, Any]:
    """Every corner of the robot's mesh boxes and the contact point are on the canvas, above
    the control bar, and in front of the camera; the robot spans at least ``min_span`` of the
    view's width or height."""
    v = driver.execute_script(_PROJECT_JS)
    pts = np.array(v["corners"] + [v["marker"]])
    assert len(v["corners"]) >= 8
    x, y, z = pts.T
    assert np.all((x >= 0) & (x <= v["width"])), f"{when}: off the canvas sideways: {x.min()}, {x.max()}"
    assert np.all((y >= 0) & (y <= v["bar_top"])), (
        f"{when}: off the canvas or under the control bar: y in [{y.min()}, {y.max()}], "
        f"bar at {v['bar_top']}")
    assert np.all(np.abs(z) < 1), f"{when}: behind the camera or past its far plane"
    # ... and the robot fills a fair part of the view (the framing is not just far away)
    span = max(np.ptp(x[:-1]) / v["width"], np.ptp(y[:-1]) / v["bar_top"])
    assert span > min_span, f"{when}: the robot covers only {span:.0%} of the view"
    return v


def _seek_and_draw(driver: Any, at: float) -> None:
    driver.execute_script("mobmanReplay.setTime(arguments[0]);", at)
    _browser.render_frames(driver, 2)


@pytest.mark.parametrize("name", ["ur5", "tiago"])
def test_robot_and_contact_in_view_at_start_and_end(name: str, tmp_path: Path, driver: Any) -> None:
    """At t = 0 and at the last frame, the robot's meshes and the contact point project inside
    the canvas (above the control bar) with the page's camera."""
    arm = _load(name)
    run = _run(arm.model, duration=4.0)
    html = _full(arm, run, start="paused")
    path = save_replay(tmp_path / f"{name}.html", html)
    _open(driver, path)
    assert driver.execute_script("return mobmanReplay.state.follow") is False
    for when, at in (("t = 0", 0.0), ("end", _meta(html)["duration"])):
        _seek_and_draw(driver, at)
        _assert_in_view(driver, f"{name} at {when}")
    assert not _browser.severe_console(driver)


def test_camera_follows_a_robot_that_drives_far(ur5: Arm, tmp_path: Path, driver: Any) -> None:
    """A base that drives 12 m: the camera follows it (the run's extent is many robot sizes),
    and the robot and contact are in view at the start, in the middle and at the end."""
    run = _run(ur5.model, duration=6.0)
    q = run.q.copy()
    q[:, 0] = 2.0 * run.t  # 12 m along x
    cp = run.contact_points.copy()
    cp[:, 0] += 2.0 * run.t
    html = build_replay(ur5.model, ur5.xml, ur5.package_dirs, run.t, q, contact_points=cp,
                        forces=run.forces, plane=PLANE, start="paused")
    assert _meta(html)["camera"]["follow"] is True
    path = save_replay(tmp_path / "far.html", html)
    _open(driver, path)
    for at in (0.0, 3.0, 6.0):
        _seek_and_draw(driver, at)
        # the arm's reach over the whole run sets the distance: a smaller share at a time
        _assert_in_view(driver, f"following, t = {at}", min_span=0.2)


def _readout_time(driver: Any) -> float:
    from selenium.webdriver.common.by import By

    text = driver.find_element(By.ID, "mobman-readout").text
    m = re.match(r"t = ([0-9.]+) s / ([0-9.]+) s", text)
    assert m, f"unexpected time readout {text!r}"
    return float(m.group(1))


def _world_position(driver: Any, node: str) -> np.ndarray:
    xyz = driver.execute_script(
        "const o = viewer.scene_tree.find(['meshcat', 'robot']).object"
        ".getObjectByName(arguments[0]); o.updateWorldMatrix(true, false);"
        "const p = o.getWorldPosition(o.position.clone()); return [p.x, p.y, p.z];", node)
    return _to_meshcat_world(xyz)


def _cursor_x(driver: Any) -> float:
    """Mean x [canvas px] of the overlay's red cursor pixels in its first plot's middle row."""
    return driver.execute_script("""
        const c = document.getElementById('mobman-overlay'), ctx = c.getContext('2d');
        const row = Math.round(c.height / 4), d = ctx.getImageData(0, row, c.width, 1).data;
        let n = 0, s = 0;
        for (let x = 0; x < c.width; x++) {
          const r = d[4 * x], g = d[4 * x + 1], b = d[4 * x + 2], a = d[4 * x + 3];
          if (a > 128 && r > 180 && g < 90 && b < 90) { n++; s += x; }
        }
        return n ? s / n / (window.devicePixelRatio || 1) : null;""")


def test_controls_move_the_time_and_the_robot(ur5: Arm, tmp_path: Path, driver: Any) -> None:
    """The page's own controls, driven like a user: the slider (keys), play/pause, speed and
    loop move the time readout, the robot's pose, the overlay's values and its cursor."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import Select

    run = _run(ur5.model, duration=4.0)
    lam_d = np.full_like(run.t, 10.0)
    err = 0.1 * np.exp(-run.t)
    html = _full(ur5, run, start="paused", force_desired=lam_d, tracking_error=err)
    meta = _meta(html)
    n, T = meta["n_frames"], meta["duration"]
    idx = frame_indices(run.t, 25.0)
    jid = ur5.model.njoints - 1
    node = f"j{jid}_{ur5.model.names[jid]}"
    data = ur5.model.createData()

    def pinocchio_position(frame: int) -> np.ndarray:
        pin.forwardKinematics(ur5.model, data, run.q[idx[frame]])
        return np.array(data.oMi[jid].translation)

    path = save_replay(tmp_path / "controls.html", html)
    _open(driver, path)
    for id_ in ("mobman-play", "mobman-time", "mobman-speed", "mobman-loop",
                "mobman-readout", "mobman-overlay", "mobman-values"):
        assert driver.find_element(By.ID, id_).is_displayed(), id_
    # started paused at t = 0, and stays there
    assert _readout_time(driver) == 0.0
    _browser.render_frames(driver, 5)
    assert _readout_time(driver) == 0.0
    np.testing.assert_allclose(_world_position(driver, node), pinocchio_position(0),
                               atol=1e-4)
    x0 = _cursor_x(driver)

    # the slider, by keyboard: End -> the last frame, Home -> the first, Right -> +1 frame
    slider = driver.find_element(By.ID, "mobman-time")
    slider.send_keys(Keys.END)
    assert _readout_time(driver) == pytest.approx(T)
    np.testing.assert_allclose(_world_position(driver, node), pinocchio_position(n - 1),
                               atol=1e-4)
    assert not np.allclose(pinocchio_position(n - 1), pinocchio_position(0), atol=1e-2)
    x_end = _cursor_x(driver)
    assert x0 is not None and x_end is not None and x_end - x0 > 200  # across the plot
    slider.send_keys(Keys.HOME)
    slider.send_keys(Keys.ARROW_RIGHT * 10)  # ten key presses in one command
    assert _readout_time(driver) == pytest.approx(10 / 25.0)
    np.testing.assert_allclose(_world_position(driver, node), pinocchio_position(10),
                               atol=1e-4)
    values = driver.find_element(By.ID, "mobman-values").text
    m = re.search(r"λ_h = ([-0-9.e]+) N\s+λ_d = ([-0-9.e]+) N", values)
    assert m, values
    assert float(m.group(1)) == pytest.approx(run.forces[idx[10]], rel=1e-3)
    assert float(m.group(2)) == pytest.approx(10.0)
    m = re.search(r"‖ζ − ζ_d‖ = ([-0-9.e]+)", values)
    assert m and float(m.group(1)) == pytest.approx(err[idx[10]], rel=1e-3)

    # play moves the time on, pause stops it (loop off: a slow browser that plays past
    # the end before the pause click lands stops there instead of coming round)
    loop = driver.find_element(By.ID, "mobman-loop")
    assert loop.is_selected()  # looping by default
    loop.click()
    assert driver.execute_script("return mobmanReplay.state.loop") is False
    # (at 0.1x: 3.6 s of run take 36 s, time enough for the pause click on a slow machine)
    speed = Select(driver.find_element(By.ID, "mobman-speed"))
    speed.select_by_value("0.1")
    assert driver.execute_script("return mobmanReplay.state.speed") == 0.1
    play = driver.find_element(By.ID, "mobman-play")
    play.click()
    # The pause: once the time is past 0.5 s, the same button's click, dispatched in the page
    # (in the same command as the wait). A native click waits for the busy software renderer
    # of a playing page (~11 s); this one still runs the button's own click handler, which is
    # what has to stop the clock.
    _browser.wait_for(driver, "mobmanReplay.state.time > 0.5", timeout=60,
                      then_js="document.getElementById('mobman-play').click()")
    stopped = _readout_time(driver)
    _browser.render_frames(driver, 10)
    assert _readout_time(driver) == stopped and 0.5 <= stopped < T
    assert driver.execute_script("return mobmanReplay.state.playing") is False

    # speed: the select sets the rate the clock runs at
    speed.select_by_value("4")
    assert driver.execute_script("return mobmanReplay.state.speed") == 4

    # no loop: playing from near the end stops on the last frame
    slider.send_keys(Keys.END)
    slider.send_keys(Keys.ARROW_LEFT * 5)
    play.click()
    _browser.wait_for(driver, "!mobmanReplay.state.playing", timeout=60)
    assert _readout_time(driver) == pytest.approx(T)
    # loop: playing past the end starts again from the beginning
    loop.click()
    slider.send_keys(Keys.ARROW_LEFT * 5)
    play.click()
    looped = _browser.wait_for(
        driver, "mobmanReplay.state.playing && mobmanReplay.state.wraps > 0"
                " && {time: mobmanReplay.state.time}", timeout=60)
    assert looped["time"] < T
    assert not _browser.severe_console(driver)


def test_replay_starts_looping_by_default(ur5: Arm, tmp_path: Path, driver: Any) -> None:
    """Without start=..., the page plays as soon as it is ready and wraps around at the end."""
    run = _run(ur5.model, duration=1.0)
    html = build_replay(ur5.model, ur5.xml, ur5.package_dirs, run.t, run.q)
    assert _meta(html)["start"] == "loop"
    path = save_replay(tmp_path / "loop.html", html)
    driver.get(_browser.file_url(path))
    # What the page does, watched from inside it in one command (each command to a playing page
    # costs seconds): its state when it is ready, when its time passes 0.2 s, after it wraps.
    seen = driver.execute_async_script("""
        const done = arguments[arguments.length - 1], end = Date.now() + 60000, seen = {};
        const st = () => ({playing: mobmanReplay.state.playing, loop: mobmanReplay.state.loop,
                           time: mobmanReplay.state.time});
        (function poll() {
          if (!seen.ready && window.mobmanReplayReady === true) seen.ready = st();
          if (seen.ready && !seen.moved && mobmanReplay.state.time > 0.2) seen.moved = st();
          if (seen.moved && mobmanReplay.state.wraps > 0) { seen.wrapped = st(); done(seen); }
          else if (Date.now() > end) { done(seen); } else { setTimeout(poll, 10); }
        })();""")
    assert "ready" in seen, "the page never became ready"
    assert seen["ready"]["playing"] and seen["ready"]["loop"]
    assert "moved" in seen, f"the time never passed 0.2 s: {seen}"
    # it comes back round to the start, and keeps playing
    assert "wrapped" in seen, f"it never wrapped round: {seen}"
    assert seen["wrapped"]["playing"] is True
    severe = _browser.severe_console(driver)
    assert not severe, f"console errors while playing: {severe}"
