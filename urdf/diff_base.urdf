<?xml version="1.0"?>
<!--
  A two-wheel differential-drive base that arms are mounted on.
  Base frame base_link: origin on the ground below the midpoint of the wheel axle, +x forward,
  +y to the left, +z up (the ROS convention, REP 103). Wheels of radius 0.1 m on an axle along
  y with half-track 0.25 m; a positive wheel speed drives the base forward. The chassis is a
  40 kg box (0.6 x 0.5 x 0.2 m) whose weight a pair of passive casters would carry; the model
  is planar (x, y, theta), so the casters are not modelled. An arm's root link is attached to
  the link "arm_mount", on top of the chassis, 0.1 m ahead of the axle.
-->
<robot name="diff_base">
  <material name="base_grey"><color rgba="0.55 0.57 0.6 1"/></material>
  <material name="tyre"><color rgba="0.1 0.1 0.1 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="40.0"/>
      <inertia ixx="0.9667" ixy="0" ixz="0" iyy="1.3333" iyz="0" izz="2.0333"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><box size="0.6 0.5 0.2"/></geometry>
      <material name="base_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><box size="0.6 0.5 0.2"/></geometry>
    </collision>
  </link>

  <joint name="wheel_left" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left_link"/>
    <origin xyz="0 0.25 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="wheel_left_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.0075" iyz="0" izz="0.004"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.05"/></geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.05"/></geometry>
    </collision>
  </link>

  <joint name="wheel_right" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right_link"/>
    <origin xyz="0 -0.25 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="wheel_right_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.0075" iyz="0" izz="0.004"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.05"/></geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.05"/></geometry>
    </collision>
  </link>

  <joint name="arm_mount_joint" type="fixed">
    <parent link="base_link"/>
    <child link="arm_mount"/>
    <origin xyz="0.1 0 0.3" rpy="0 0 0"/>
  </joint>
  <link name="arm_mount"/>
</robot>
