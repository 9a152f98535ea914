"""URDF surgery (mobman_pin.robot.urdf): locking keeps poses, mounting renames, errors name the
problem. Poses are checked against Pinocchio's kinematics of the unmodified URDF."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mobman_pin.exceptions import JointNotFoundError, URDFError
from mobman_pin.robot import urdf

INERTIAL = """<inertial><mass value="{m}"/><origin xyz="0.1 0 0"/>
  <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>"""

ARM = f"""<robot name="arm">
  <link name="a0">{INERTIAL.format(m=1)}</link>
  <joint name="j1" type="revolute"><parent link="a0"/><child link="a1"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 0.9"/><axis xyz="0 1 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/></joint>
  <link name="a1">{INERTIAL.format(m=2)}</link>
  <joint name="j2" type="prismatic"><parent link="a1"/><child link="a2"/>
    <origin xyz="0.4 0 0" rpy="0 0.5 0"/><axis xyz="1 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="3"/></joint>
  <link name="a2">{INERTIAL.format(m=3)}</link>
  <joint name="j3" type="continuous"><parent link="a2"/><child link="a3"/>
    <axis xyz="0 0 1"/></joint>
  <link name="a3">{INERTIAL.format(m=4)}</link>
  <joint name="finger" type="revolute"><parent link="a3"/><child link="a4"/>
    <origin xyz="0 0 0.1"/><axis xyz="1 0 0"/><mimic joint="j3"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="a4">{INERTIAL.format(m=0.5)}</link>
  <transmission name="t1"><type>SimpleTransmission</type></transmission>
</robot>"""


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
    tree = urdf.read_urdf(ARM, "arm")
    applied = urdf.normalize_joints(tree, values)
    assert applied == {"j1": 0.7, "j2": -0.3, "finger": 0.0}  # the mimic joint is locked at 0
    locked = _frame_poses(urdf.to_xml(tree), {})
    for link in ("a0", "a1", "a2", "a3", "a4"):
        np.testing.assert_allclose(locked[link], expected[link], atol=1e-12, err_msg=link)


def test_continuous_becomes_bounded_revolute_and_limits_are_complete():
    """A continuous joint is written as revolute with ±1e4 rad limits (one q entry)."""
    tree = urdf.read_urdf(ARM, "arm")
    urdf.normalize_joints(tree, {})
    model = pin.buildModelFromXML(urdf.to_xml(tree))
    assert model.nq == model.nv == 3  # j1, j2, j3; the mimic joint is locked
    jid = model.getJointId("j3")
    assert model.upperPositionLimit[model.joints[jid].idx_q] == urdf.WIDE_LIMIT
    assert model.effortLimit[model.joints[jid].idx_v] == 1000.0
    assert model.upperPositionLimit[model.joints[model.getJointId("j1")].idx_q] == 2.0


def test_planar_root_and_writer():
    """The planar root puts base_x, base_y, base_theta first; the writer drops transmissions."""
    tree = urdf.read_urdf(ARM, "arm")
    urdf.normalize_joints(tree, {})
    urdf.add_planar_root(tree)
    assert urdf.has_planar_root(tree) and urdf.root_link(tree) == "world"
    xml = urdf.to_xml(tree)
    assert "transmission" not in xml
    model = pin.buildModelFromXML(xml)
    assert tuple(model.names[1:4]) == urdf.BASE_JOINTS
    again = urdf.to_xml(urdf.read_urdf(xml, "again"))
    assert again == xml  # the writer's output is a fixed point
    with pytest.raises(URDFError, match="reserved"):
        urdf.add_planar_root(tree)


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
    names = {e.get("name") for e in (*base.findall("link"), *base.findall("joint"))}
    assert {"a_base", "a_j1", "l1", "arm_mount_fixed"} <= names and "world" not in names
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
    tree = urdf.read_urdf(ARM, "arm")
    urdf.normalize_joints(tree, {})  # finger is locked: a4 is fixed to a3
    assert urdf.body_links(tree, "j3") == ["a3", "a4"]
    urdf.scale_inertials(tree, 2.0, 3.0, ["a3", "a4"])
    model = pin.buildModelFromXML(urdf.to_xml(tree))
    body = model.inertias[model.getJointId("j3")]
    assert body.mass == pytest.approx(2.0 * (4 + 0.5))
    assert model.inertias[model.getJointId("j1")].mass == pytest.approx(2.0)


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
