"""The URDF layer (mobman_pin.robot.urdf, on yourdfpy): locking keeps poses, mounting renames,
errors name the problem, mesh names and "massless" marks survive the writer, every composed
robot equals the reference the former ElementTree composer left (tests/data/), and the cache
spares yourdfpy's import. Poses are checked against Pinocchio's kinematics of the unmodified
URDF."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from _urdf_reference import INERTIAL, NEW_ARM, REFERENCE, builders, quantities
from _urdf_reference import SURGERY_ARM as ARM

from mobman_pin.exceptions import JointNotFoundError, URDFError
from mobman_pin.robot import urdf


@pytest.fixture
def no_cache(monkeypatch):
    """Compose afresh (not from the user's cache)."""
    monkeypatch.setenv("MOBMAN_NO_CACHE", "1")


def _frame_poses(xml: str, q_by_name: dict[str, float]) -> dict[str, np.ndarray]:
    model = pin.buildModelFromXML(xml)
    q = pin.neutral(model)
    for name, value in q_by_name.items():
        j = model.joints[model.getJointId(name)]
        q[j.idx_q] = value
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return {f.name: data.oMf[i].homogeneous.copy() for i, f in enumerate(model.frames)
            if f.type == pin.FrameType.BODY}


def test_locking_keeps_every_link_pose():
    """Links of joints locked at values sit where the original model puts them at those values."""
    values = {"j1": 0.7, "j2": -0.3}
    expected = _frame_poses(ARM, values)  # j3 (continuous) and finger at their neutral 0
    desc = urdf.read_urdf(ARM, "arm")
    applied = urdf.normalize_joints(desc, values)
    assert applied == {"j1": 0.7, "j2": -0.3, "finger": 0.0}  # the mimic joint is locked at 0
    locked = _frame_poses(urdf.to_xml(desc), {})
    for link in ("a0", "a1", "a2", "a3", "a4"):
        np.testing.assert_allclose(locked[link], expected[link], atol=1e-12, err_msg=link)


def test_continuous_becomes_bounded_revolute_and_limits_are_complete():
    """A continuous joint is written as revolute with ±1e4 rad limits (one q entry)."""
    desc = urdf.read_urdf(ARM, "arm")
    urdf.normalize_joints(desc, {})
    model = pin.buildModelFromXML(urdf.to_xml(desc))
    assert model.nq == model.nv == 3  # j1, j2, j3; the mimic joint is locked
    jid = model.getJointId("j3")
    assert model.upperPositionLimit[model.joints[jid].idx_q] == urdf.WIDE_LIMIT
    assert model.effortLimit[model.joints[jid].idx_v] == 1000.0
    assert model.upperPositionLimit[model.joints[model.getJointId("j1")].idx_q] == 2.0


def test_planar_root_and_writer():
    """The planar root puts base_x, base_y, base_theta first; the writer drops transmissions;
    the written text reads back to the same model."""
    desc = urdf.read_urdf(ARM, "arm")
    urdf.normalize_joints(desc, {})
    urdf.add_planar_root(desc)
    assert urdf.has_planar_root(desc) and urdf.root_link(desc) == "world"
    xml = urdf.to_xml(desc)
    assert "transmission" not in xml and xml.startswith("<?xml")
    model = pin.buildModelFromXML(xml)
    assert tuple(model.names[1:4]) == urdf.BASE_JOINTS
    again = urdf.to_xml(urdf.read_urdf(xml, "again"))
    # (origins are 4x4 matrices in yourdfpy's model: rpy may move in the last digit)
    a, b = quantities(xml), quantities(again)
    assert a["joint_names"] == b["joint_names"] and a["frames"] == b["frames"]
    np.testing.assert_allclose(b["placement"], a["placement"], rtol=0, atol=1e-15)
    with pytest.raises(URDFError, match="reserved"):
        urdf.add_planar_root(desc)


def test_mount_drops_an_empty_root_and_renames_clashes():
    """An arm whose empty root has one fixed joint is mounted with that joint's origin; clashing
    names get the prefix and the kinematics follow."""
    base = urdf.read_urdf(f"""<robot name="b"><link name="base">{INERTIAL.format(m=5)}</link>
      <joint name="j1" type="fixed"><parent link="base"/><child link="arm_mount"/>
      <origin xyz="0 0 0.5"/></joint><link name="arm_mount"/></robot>""", "base")
    arm = urdf.read_urdf(f"""<robot name="a"><link name="world"/>
      <joint name="fix" type="fixed"><parent link="world"/><child link="base"/>
      <origin xyz="0.1 0 0" rpy="0 0 1.0"/></joint>
      <link name="base">{INERTIAL.format(m=1)}</link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
      <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <link name="l1">{INERTIAL.format(m=1)}</link></robot>""", "arm")
    urdf.mount(base, arm, "arm_mount", prefix="a_")
    names = {e.name for e in (*base.robot.links, *base.robot.joints)}
    assert {"a_base", "a_j1", "l1", "arm_mount_fixed"} <= names and "world" not in names
    assert {lk.name for lk in arm.robot.links} == {"world", "base", "l1"}  # the arm is unchanged
    poses = _frame_poses(urdf.to_xml(base), {"a_j1": 0.4})
    T = poses["l1"]
    expected = pin.SE3(np.eye(3), np.array([0, 0, 0.5])) * pin.SE3(
        pin.rpy.rpyToMatrix(0, 0, 1.0), np.array([0.1, 0, 0])) * pin.SE3(
        pin.rpy.rpyToMatrix(0, 0, 0.4), np.zeros(3))
    np.testing.assert_allclose(T, expected.homogeneous, atol=1e-12)
    with pytest.raises(URDFError, match="no mount link 'nowhere'"):
        urdf.mount(base, arm, "nowhere", prefix="a_")


def test_scale_inertials_and_body_links():
    """Masses and inertias scale per link; a joint's body includes the links fixed to it."""
    desc = urdf.read_urdf(ARM, "arm")
    urdf.normalize_joints(desc, {})  # finger is locked: a4 is fixed to a3
    assert urdf.body_links(desc, "j3") == ["a3", "a4"]
    urdf.scale_inertials(desc, 2.0, 3.0, ["a3", "a4"])
    model = pin.buildModelFromXML(urdf.to_xml(desc))
    body = model.inertias[model.getJointId("j3")]
    assert body.mass == pytest.approx(2.0 * (4 + 0.5))
    assert model.inertias[model.getJointId("j1")].mass == pytest.approx(2.0)


def test_mesh_names_and_massless_comments_survive_the_writer():
    """yourdfpy must not resolve mesh file names (the replay reads them through Pinocchio with
    the package folders), and a "massless" comment (check_inertials) stays in its <inertial>,
    also on a mounted arm whose link is renamed."""
    meshes = ["package://my_pkg/meshes/a.dae", "meshes/b.stl", "file:///abs/c.obj"]
    visuals = "".join(f'<visual><geometry><mesh filename="{m}" scale="0.001 0.001 0.001"/>'
                      f'</geometry></visual>' for m in meshes)
    arm = urdf.read_urdf(f"""<robot name="a"><link name="a0"><inertial><!-- massless on purpose -->
      <mass value="0"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
      {visuals}</link></robot>""", "a")
    base = urdf.read_urdf('<robot name="b"><link name="a0"/><link name="m"/><joint name="f" '
                          'type="fixed"><parent link="a0"/><child link="m"/></joint></robot>', "b")
    urdf.mount(base, arm, "m", prefix="arm_")
    xml = urdf.to_xml(base)
    for m in meshes:
        assert f'filename="{m}"' in xml
    desc = urdf.read_urdf(xml, "again")
    assert desc.notes == {"arm_a0": [" massless on purpose "]}
    import warnings

    from mobman_pin.robot.checks import check_inertials

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_inertials(urdf.parse_urdf(xml, "again"), "again")


@pytest.mark.parametrize("xml, words", [
    ("<robot name='x'><link name='a'></robot", "does not parse"),
    ("<robt name='x'><link name='a'/></robt>", "not <robot>"),
    ("<robot name='x'></robot>", "no links"),
    ("<robot name='x'><link name='a'/><link name='a'/></robot>", "'a' is used twice"),
    ("<robot name='x'><link name='a'/><joint name='j' type='hinge'><parent link='a'/>"
     "<child link='a'/></joint></robot>", "type 'hinge'"),
    ("<robot name='x'><link name='a'/><joint name='j' type='fixed'><parent link='a'/>"
     "<child link='b'/></joint></robot>", "child link 'b' does not exist"),
    ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='fixed'>"
     "<parent link='a'/><child link='b'/><origin xyz='1 2'/></joint></robot>",
     "must be 3 numbers"),
    ("<!DOCTYPE robot [<!ENTITY n 'x'>]><robot name='&n;'><link name='a'/></robot>",
     "does not parse.*declares XML entities"),
    ("<robot name='x'><link name='a'><inertial><mass value='1'/><inertia ixx='1' iyy='1' "
     "izz='1'/></inertial></link></robot>", "link 'a'.*ixy ixz iyz"),
    ("<robot name='x'><link name='a'><inertial><inertia ixx='1' iyy='1' izz='1' ixy='0' "
     "ixz='0' iyz='0'/></inertial></link></robot>", "link 'a'.*mass value"),
    ("<robot name='x'><link name='a'><visual><origin xyz='0 0 0'/></visual></link></robot>",
     "link 'a'.*<geometry> of one shape"),
    ("<robot name='x'><link name='a'><collision><geometry><capsule radius='1' length='1'/>"
     "</geometry></collision></link></robot>", "link 'a'.*got <capsule>"),
    ("<robot name='x'><link name='a'><visual><geometry><cylinder radius='1'/></geometry>"
     "</visual></link></robot>", "link 'a'.*<cylinder> has no length"),
])
def test_malformed_urdf_is_named(xml, words):
    """Malformed URDF text raises URDFError naming the source and the problem."""
    with pytest.raises(URDFError, match=words) as e:
        urdf.read_urdf(xml, "my.urdf")
    assert "my.urdf" in str(e.value)


def test_lock_unknown_joint_lists_names():
    """Locking a joint that does not exist names the near ones."""
    with pytest.raises(JointNotFoundError, match="j1"):
        urdf.normalize_joints(urdf.read_urdf(ARM, "arm"), {"j11": 0.0})


# -- every composed robot against the reference ---------------------------------------------------

_REFERENCE = json.loads(REFERENCE.read_text(encoding="utf-8"))
_EXACT = ("joint_names", "nq", "frames")


def test_reference_covers_every_robot(tmp_path):
    """The reference has the named robots and the test robots, and nothing else."""
    from mobman_pin.robot import robot_names

    names = set(builders(tmp_path))
    assert set(robot_names()) <= names and names == set(_REFERENCE)
    assert REFERENCE.stat().st_size < 100_000


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")  # TIAGo's antennas
@pytest.mark.parametrize("name", sorted(_REFERENCE))
def test_composed_model_equals_the_reference(name, tmp_path, no_cache):
    """The yourdfpy composer gives each robot the model the ElementTree composer gave (names,
    masses, lever arms, inertias, joint placements, frames, limits, M(q) and G(q)), to 1e-12."""
    got = quantities(builders(tmp_path)[name]())
    ref = _REFERENCE[name]
    for key in _EXACT:
        assert got[key] == ref[key], key
    for key in set(ref) - set(_EXACT):
        np.testing.assert_allclose(np.asarray(got[key], float), np.asarray(ref[key], float),
                                   rtol=1e-12, atol=1e-12, err_msg=f"{name}: {key}")


# -- the cache ------------------------------------------------------------------------------------

_PROBE = """
import json, sys, warnings
import mobman_pin
r = mobman_pin.load_robot({spec!r})
s = r.scaled(1.2, 0.8)
print(json.dumps({{"yourdfpy": "yourdfpy" in sys.modules, "trimesh": "trimesh" in sys.modules,
                  "xml": r.urdf_string(), "scaled": s.urdf_string(), "radius": r.wheel_radius}}))
"""


def _probe(spec: str, env: dict[str, str]) -> dict:
    import os

    out = subprocess.run([sys.executable, "-c", _PROBE.format(spec=spec)], capture_output=True,
                         text=True, env={**os.environ, **env}, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


def test_cache_spares_yourdfpy_and_gives_the_same_robot(tmp_path):
    """The first load composes with yourdfpy and stores the result; the next process loads the
    same text (and the scaled copy's) without importing yourdfpy or trimesh. A damaged entry is
    composed again; MOBMAN_NO_CACHE composes every time."""
    env = {"MOBMAN_CACHE_DIR": str(tmp_path / "cache")}
    first = _probe("ur5", env)
    assert first["yourdfpy"]
    entries = sorted((tmp_path / "cache").glob("*.json"))
    assert len(entries) == 2  # the robot and its scaled copy
    second = _probe("ur5", env)
    assert not second["yourdfpy"] and not second["trimesh"]
    assert (second["xml"], second["scaled"], second["radius"]) == (
        first["xml"], first["scaled"], first["radius"])
    for p in entries:
        p.write_text("{not json")
    third = _probe("ur5", env)
    assert third["yourdfpy"] and third["xml"] == first["xml"]
    assert _probe("ur5", {**env, "MOBMAN_NO_CACHE": "1"})["yourdfpy"]


def test_cache_key_follows_the_inputs(tmp_path, monkeypatch):
    """Another lock value, or another URDF text, is another entry; the same inputs one entry."""
    from mobman_pin.robot import load_robot

    monkeypatch.setenv("MOBMAN_CACHE_DIR", str(tmp_path / "cache"))
    arm = tmp_path / "my_arm.urdf"
    arm.write_text(NEW_ARM)
    a = load_robot(arm)
    load_robot(arm)
    assert len(list((tmp_path / "cache").glob("*.json"))) == 1
    b = load_robot(arm, locked={"elbow": 0.3})
    assert "elbow" not in b.joint_names and "elbow" in a.joint_names
    arm.write_text(arm.read_text().replace('<mass value="1.5"/>', '<mass value="1.6"/>'))
    c = load_robot(arm)
    assert len(list((tmp_path / "cache").glob("*.json"))) == 3
    assert sum(i.mass for i in c.model.inertias) == pytest.approx(
        sum(i.mass for i in a.model.inertias) + 0.1)


# -- quirks Pinocchio accepts, and yourdfpy's own failures (issue 32, point 4) --------------

_QUIRK = ('<?xml version="1.0"?>\n<robot name="quirk">\n'
          '  <link name="a"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" '
          'iyy="0.01" iyz="0" izz="0.01"/></inertial>\n'
          '    <visual><geometry><box size="0.1 0.1 0.1"/></geometry>'
          '<material name="m"><texture/><color rgba="0 0 0 1"/></material></visual></link>\n'
          '  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>'
          '<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>'
          '<limit lower="-2" upper="2" effort="50" velocity="2"/></joint>\n'
          '  <link name="b"><inertial><origin xyz="0.2 0 0"/><mass value="1"/><inertia '
          'ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>\n'
          '</robot>\n')


def test_an_empty_texture_loads_as_pinocchio_reads_it(tmp_path):
    """iCub's ``<texture/>`` (no file name): Pinocchio ignores it; yourdfpy read it as a texture
    without a file and its writer raised a TypeError. It is left out, the colour kept."""
    from mobman_pin.robot import load_robot

    desc = urdf.read_urdf(_QUIRK, "quirk.urdf")
    text = urdf.to_xml(desc)
    assert "<texture" not in text and 'rgba="0.0 0.0 0.0 1.0"' in text
    path = tmp_path / "quirk.urdf"
    path.write_text(_QUIRK)
    assert "j1" in load_robot(path).arm_joints


def test_a_failure_inside_yourdfpy_is_one_line_naming_the_element():
    """Whatever yourdfpy fails on becomes a URDFError naming the element, its link and the
    file, not a traceback from inside yourdfpy."""
    desc = urdf.read_urdf(_QUIRK, "quirk.urdf")
    desc.robot.links[0].visuals[0].material.color.rgba = None  # yourdfpy cannot write it
    with pytest.raises(URDFError) as err:
        urdf.to_xml(desc, "/some/where/quirk.urdf")
    msg = str(err.value)
    assert "\n" not in msg and "/some/where/quirk.urdf" in msg
    assert "<color>" in msg and "link 'a'" in msg and "yourdfpy cannot write it" in msg


def test_placeholder_limits_take_the_fallback_with_a_notice():
    """The documented rule (plant/sizing.py): finger_edu's velocity="1000" and its missing
    effort are placeholders, the fallback drive is used and a warning names the joints; real
    limits (xArm7's) are kept; a zero, a huge effort and a 100 rad/s velocity are placeholders."""
    import warnings

    from mobman_pin.exceptions import PlaceholderLimitWarning
    from mobman_pin.plant.sizing import FALLBACK, placeholder_reason, size_drives
    from mobman_pin.robot import load_robot
    from mobman_pin.robot.registry import resolve_erd

    assert placeholder_reason(0.0, "effort") and placeholder_reason(5e4, "effort")
    assert placeholder_reason(float("nan"), "velocity")
    assert placeholder_reason(100.0, "velocity") and placeholder_reason(1000.0, "velocity")
    assert placeholder_reason(12.0, "velocity", "prismatic")
    assert placeholder_reason(87.0, "effort") is None
    assert placeholder_reason(2.175, "velocity") is None
    finger = load_robot(resolve_erd(
        "example-robot-data:finger_edu_description/robots/finger_edu.urdf"))
    with pytest.warns(PlaceholderLimitWarning, match=r"finger_base_to_upper_joint \(velocity "
                                                     r"1000 rad/s: 100 or more"):
        sz = size_drives(finger)
    arm = [j for j in finger.actuated_joints if j not in finger.wheel_joints]
    for j in arm:
        i = sz.joints.index(j)
        assert (sz.effort[i], sz.velocity[i]) == FALLBACK["arm"]
        assert "velocity 1000 rad/s" in sz.placeholders[j]
    assert sz.rated_current.max() < 20.0  # was a direct drive rated 654 A
    assert sz.report()["placeholder_limits"] == sz.placeholders
    xarm = load_robot(resolve_erd("example-robot-data:xarm_description/urdf/xarm7.urdf"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlaceholderLimitWarning)
        sz = size_drives(xarm)
    assert set(sz.placeholders) == set(xarm.wheel_joints)  # the shipped base's: none given
