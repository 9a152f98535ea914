<?xml version="1.0"?>
<!--
  The robot of the paper's simulation (Section 6, Figure 1): a two-wheel differential-drive
  platform carrying a 2-DOF arm, with the paper's parameters
    m_p = m1 = m2 = 1 kg, I_w = I_p = 1 kg m^2, I1 = 0.5 kg m^2, I2 = 1 kg m^2,
    d = l = r = 1 m, 2 l1 = 1.0 m, 2 l2 = 0.6 m.

  Geometry (base frame base_link, origin on the ground at the midpoint of the wheel axle):
  * The wheel axle lies along the base x axis; the platform drives forward along +y. This is the
    geometry of (6.1): the constraint x' cos(theta) + y' sin(theta) = 0 says the base has no
    velocity along its axle, and the corrected B has forward direction (-sin(theta), cos(theta)).
  * The left wheel is at x = -l, the right wheel at x = +l, both at height r (radius r = 1 m).
    Both wheel joints turn about -x, so that a positive wheel speed drives the base forward:
    phi_L' = (v - l theta')/r, phi_R' = (v + l theta')/r.
  * The arm is mounted at x = d along the axle direction, as (6.1)'s M_v has it (its -m12 d sin
    theta entry puts the arm's mass at (x + d cos theta, y + d sin theta)).
  * arm_joint1 turns about the vertical axis (theta1); link 1 is a vertical column of length
    2 l1 = 1.0 m with inertia I1 about its axis, its mass on the axis.
  * arm_joint2 (theta2) sits at the top of link 1 and turns about the link's x axis; link 2 points
    forward along its own +y with length 2 l2 = 0.6 m, centre of mass at l2 = 0.3 m, and inertia
    I2 = 1 kg m^2 about the joint axis (0.91 about its centre of mass). theta2 is measured from
    the horizontal: the tip height is 2 l1 + 2 l2 sin(theta2) (paper-notes item 9).
  * The frame "tip" is the end of link 2, the contact point with the surface.
  Wheel masses are zero (the paper counts them in m_p); a wheel's inertia is I_w about its axle
  and I_w/2 about its diameters (a thin disc), which the paper leaves out. docs/deviations.md lists
  every difference from (6.1).
-->
<robot name="paper_robot">
  <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="orange"><color rgba="0.95 0.5 0.1 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 1.0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 1.0" rpy="0 0 0"/>
      <geometry><box size="1.8 0.8 0.2"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="wheel_left" type="revolute">
    <parent link="base_link"/>
    <child link="wheel_left_link"/>
    <origin xyz="-1.0 0 1.0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-10000" upper="10000" effort="1000" velocity="100"/>
  </joint>
  <link name="wheel_left_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <!-- massless on purpose: the paper counts the wheel masses in m_p, not their inertia -->
      <mass value="0.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="1.0" length="0.1"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="1.0" length="0.1"/></geometry>
    </collision>
  </link>

  <joint name="wheel_right" type="revolute">
    <parent link="base_link"/>
    <child link="wheel_right_link"/>
    <origin xyz="1.0 0 1.0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-10000" upper="10000" effort="1000" velocity="100"/>
  </joint>
  <link name="wheel_right_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <!-- massless on purpose: the paper counts the wheel masses in m_p, not their inertia -->
      <mass value="0.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="1.0" length="0.1"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="1.0" length="0.1"/></geometry>
    </collision>
  </link>

  <joint name="arm_joint1" type="revolute">
    <parent link="base_link"/>
    <child link="arm_link1"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-10000" upper="10000" effort="1000" velocity="100"/>
  </joint>
  <link name="arm_link1">
    <inertial>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="1.0"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="arm_joint2" type="revolute">
    <parent link="arm_link1"/>
    <child link="arm_link2"/>
    <origin xyz="0 0 1.0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="1000" velocity="100"/>
  </joint>
  <link name="arm_link2">
    <inertial>
      <origin xyz="0 0.3 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.91" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.91"/>
    </inertial>
    <visual>
      <origin xyz="0 0.3 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.6"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="tip_joint" type="fixed">
    <parent link="arm_link2"/>
    <child link="tip"/>
    <origin xyz="0 0.6 0" rpy="0 0 0"/>
  </joint>
  <link name="tip">
    <visual>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="dark"/>
    </visual>
  </link>
</robot>
