"""Loading and composing robots: names, q order, wheels, URDF round trip, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import get_robot, random_state

import mobman_pin as mp
from mobman_pin.exceptions import (
    FrameNotFoundError,
    JointNotFoundError,
    MobmanError,
    UnknownRobotError,
    URDFError,
    WheelConfigurationError,
)


def test_planar_root_and_one_entry_per_joint(robot_name):
    """q starts with base_x, base_y, base_theta and every joint has one entry (nq == nv)."""
    r = get_robot(robot_name)
    assert r.joint_names[:3] == ("base_x", "base_y", "base_theta")
    assert r.nq == r.nv == len(r.joint_names)
    assert len(r.wheel_joints) == 2
    assert r.B.shape == (r.nv, len(r.actuated_joints))
    assert np.allclose(r.B.sum(axis=0), 1.0)


def test_expected_sizes():
    """The composed robots have the joints expected of them."""
    assert get_robot("paper").nq == 7
    assert get_robot("ur5").nq == 3 + 2 + 6
    assert get_robot("panda").nq == 3 + 2 + 7  # fingers locked
    assert get_robot("tiago").nq == 3 + 2 + 1 + 7  # torso + arm; head, hand locked
    assert get_robot("tiago").wheel_radius == pytest.approx(0.0985)
    assert get_robot("paper").wheel_radius == pytest.approx(1.0)
    assert get_robot("paper").half_track == pytest.approx(1.0)


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")  # TIAGo's antenna links have physically invalid inertias (a warning)
def test_to_urdf_round_trip(robot_name, tmp_path, rng):
    """The written URDF loads back to the same M, C and G."""
    r = get_robot(robot_name)
    path = r.to_urdf(tmp_path / f"{robot_name}.urdf")
    r2 = mp.load_robot(path)
    assert r2.joint_names == r.joint_names
    q, v = random_state(r, rng)
    assert np.allclose(r2.mass_matrix(q), r.mass_matrix(q), atol=1e-10)
    assert np.allclose(r2.coriolis_matrix(q, v), r.coriolis_matrix(q, v), atol=1e-10)
    assert np.allclose(r2.gravity(q), r.gravity(q), atol=1e-10)


def test_scaled_robot_writes_its_scaled_masses(tmp_path, rng):
    """Robot.scaled(...).to_urdf() loads back to the scaled M(q), which is s M_m + k M_I.

    M(q) is linear in the link masses and, separately, in the rotational inertias:
    M(s, k) = s M_m + k M_I. Two other scalings give M_m and M_I independently of the one tested.
    """
    r = get_robot("ur5")
    s = r.scaled(1.3, 0.7)
    back = mp.load_robot(s.to_urdf(tmp_path / "scaled.urdf"))
    q, v = random_state(r, rng)
    M_11, M_21 = r.mass_matrix(q), r.scaled(2.0, 1.0).mass_matrix(q)
    M_m, M_I = M_21 - M_11, 2.0 * M_11 - M_21
    assert np.abs(M_I).max() > 1e-3 and np.abs(M_m).max() > 1e-3  # both parts matter
    np.testing.assert_allclose(s.mass_matrix(q), 1.3 * M_m + 0.7 * M_I, atol=1e-10)
    np.testing.assert_allclose(back.mass_matrix(q), s.mass_matrix(q), atol=1e-10)
    np.testing.assert_allclose(back.gravity(q), 1.3 * r.gravity(q), atol=1e-10)
    np.testing.assert_allclose(back.coriolis_matrix(q, v), s.coriolis_matrix(q, v), atol=1e-10)
    total = sum(i.mass for i in r.model.inertias)
    assert sum(i.mass for i in back.model.inertias) == pytest.approx(1.3 * total, rel=1e-12)
    assert back.joint_names == r.joint_names and back.wheel_radius == r.wheel_radius
    np.testing.assert_array_equal(s.q_home, r.q_home)


def test_scaling_named_bodies_only(rng):
    """bodies= scales only the bodies of the named joints: the mass added is that body's."""
    r = get_robot("ur5")
    jid = r.model.getJointId("elbow_joint")
    s = r.scaled(2.0, 1.0, bodies=["elbow_joint"])
    added = sum(i.mass for i in s.model.inertias) - sum(i.mass for i in r.model.inertias)
    assert added == pytest.approx(r.model.inertias[jid].mass, rel=1e-12)
    assert s.model.inertias[jid].mass == pytest.approx(2.0 * r.model.inertias[jid].mass)
    with pytest.raises(JointNotFoundError):
        r.scaled(2.0, bodies=["elbow"])


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")  # the whole body, TIAGo's antennas
def test_scaled_copy_keeps_wheels_found_by_name():
    """TIAGo dual loaded whole: its wheels, found by name, hang from the suspension joints. A
    scaled copy (a campaign's or [plant.true] mass_scale) has the same wheels; naming them
    explicitly is refused (they do not hang from the base's root), so the copy must find them
    as the original did (it stopped every such run with 'is not a drive wheel of the base')."""
    from mobman_pin.robot.registry import example_robot_data_dir

    path = example_robot_data_dir() / "robots/tiago_description/robots/tiago_dual.urdf"
    r = mp.load_robot(path)
    assert r.wheel_joints == ("wheel_left_joint", "wheel_right_joint")
    parent = r.model.names[r.model.parents[r.model.getJointId("wheel_left_joint")]]
    assert parent == "suspension_left_joint"
    s = r.scaled(0.9)
    assert s.wheel_joints == r.wheel_joints and s.wheel_radius == r.wheel_radius
    assert sum(i.mass for i in s.model.inertias) == pytest.approx(
        0.9 * sum(i.mass for i in r.model.inertias), rel=1e-12)
    with pytest.raises(WheelConfigurationError, match="not a drive wheel"):
        mp.load_robot(path, wheel_joints=r.wheel_joints)


def test_urdf_that_does_not_parse(tmp_path):
    """A broken URDF gives a URDFError that names the file."""
    p = tmp_path / "broken.urdf"
    p.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(URDFError, match="broken.urdf"):
        mp.load_robot(p)


def test_missing_urdf_file(tmp_path):
    """A path that does not exist is reported as such."""
    with pytest.raises(URDFError, match="no such file"):
        mp.load_robot(tmp_path / "nothing.urdf")


def test_unknown_robot_lists_valid_names():
    """An unknown name lists the valid ones."""
    with pytest.raises(UnknownRobotError) as e:
        mp.load_robot("ur55")
    assert "ur5" in str(e.value) and "tiago" in str(e.value) and "paper" in str(e.value)
    assert isinstance(e.value, MobmanError)


def test_frame_and_joint_not_found_list_near_names():
    """A misspelled frame or joint name is reported with the near names."""
    r = get_robot("ur5")
    with pytest.raises(FrameNotFoundError, match="tool0"):
        r.frame_id("tool1")
    with pytest.raises(JointNotFoundError, match="elbow_joint"):
        r.joint_index("elbow_jont")
    with pytest.raises(JointNotFoundError, match="shoulder_pan_joint"):
        mp.load_robot("ur5", locked={"shoulder_pan": 0.0})


def _base_with(tmp_path, wheels: list[tuple[str, str, str]]) -> str:
    joints = "".join(
        f"""<joint name="{n}" type="continuous"><parent link="base_link"/><child link="{n}_l"/>
        <origin xyz="{xyz}"/><axis xyz="{ax}"/></joint>
        <link name="{n}_l"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
        ixy="0" ixz="0" iyz="0"/></inertial><collision><geometry><cylinder radius="0.1"
        length="0.05"/></geometry></collision></link>"""
        for n, xyz, ax in wheels
    )
    text = f"""<robot name="b"><link name="base_link"><inertial><mass value="10"/>
    <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>{joints}</robot>"""
    p = tmp_path / "base.urdf"
    p.write_text(text)
    return str(p)


def test_base_without_two_wheels(tmp_path):
    """A base with one wheel, or three, is refused with the wheels it found."""
    one = _base_with(tmp_path, [("wheel_left", "0 0.2 0.1", "0 1 0")])
    with pytest.raises(WheelConfigurationError, match="exactly two wheel joints"):
        mp.load_robot(one)
    three = _base_with(tmp_path, [("wheel_left", "0 0.2 0.1", "0 1 0"),
                                  ("wheel_right", "0 -0.2 0.1", "0 1 0"),
                                  ("wheel_mid", "0.3 0 0.1", "0 1 0")])
    with pytest.raises(WheelConfigurationError, match="wheel_mid"):
        mp.load_robot(three)


def test_wheels_not_on_one_axle(tmp_path):
    """Two wheels whose axes are not collinear are refused."""
    p = _base_with(tmp_path, [("wheel_left", "0 0.2 0.1", "0 1 0"),
                              ("wheel_right", "0.3 -0.2 0.1", "0 1 0")])
    with pytest.raises(WheelConfigurationError, match="not on one axle"):
        mp.load_robot(p)


def test_good_custom_base_loads(tmp_path):
    """The same writer with wheels on one axle gives a valid robot (the negative tests above
    fail for the stated reason, not for a broken file)."""
    p = _base_with(tmp_path, [("wheel_left", "0 0.2 0.1", "0 1 0"),
                              ("wheel_right", "0 -0.2 0.1", "0 1 0")])
    r = mp.load_robot(p)
    assert r.wheel_radius == pytest.approx(0.1) and r.half_track == pytest.approx(0.2)


def test_arm_urdf_is_mounted_on_the_base(tmp_path):
    """A URDF without wheels is taken as an arm and mounted on the shipped base."""
    arm = tmp_path / "arm.urdf"
    arm.write_text("""<robot name="arm"><link name="a0"/><joint name="j1" type="revolute">
      <parent link="a0"/><child link="a1"/><axis xyz="0 0 1"/>
      <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
      <link name="a1"><inertial><mass value="2"/><origin xyz="0.2 0 0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
      </robot>""")
    r = mp.load_robot(arm)
    assert "j1" in r.joint_names and r.wheel_joints == ("wheel_left", "wheel_right")
    assert r.actuated_joints == ("wheel_left", "wheel_right", "j1")


def test_public_api_all_is_sorted_and_importable():
    """mobman_pin.__all__ is sorted and names only things that exist."""
    assert mp.__all__ == sorted(mp.__all__)
    assert all(hasattr(mp, n) for n in mp.__all__)


def test_continuous_joints_start_in_minus_pi_pi():
    """Kinova's continuous joints (revolute, +-1e4 rad once composed) start wrapped to
    (-pi, pi] (issue 32: values like 7145.53 rad), from a seed far out and from random restarts;
    the pose still meets the task."""
    import math
    import warnings as _w

    from mobman_pin.robot.registry import resolve_erd
    from mobman_pin.robot.startpose import solve_start_pose

    with _w.catch_warnings():
        _w.simplefilter("ignore")
        r = mp.load_robot(resolve_erd("example-robot-data:kinova_description/robots/kinova.urdf"))
    cont = ["j2s6s200_joint_1", "j2s6s200_joint_4", "j2s6s200_joint_6"]
    assert all(r.model.upperPositionLimit[r.joint_index(j)] > 100 for j in cont)
    for seed in range(2):
        qs = r.q_home.copy()
        for j in cont:
            qs[r.joint_index(j)] = 7145.53 + seed
        res = solve_start_pose(r, "j2s6s200_end_effector", (0, 0, 1), 0.5, seed=seed,
                               q_seed=qs, restarts=5)
        assert res.position_error < 1e-9
        for j in cont:
            assert -math.pi < res.q[r.joint_index(j)] <= math.pi
