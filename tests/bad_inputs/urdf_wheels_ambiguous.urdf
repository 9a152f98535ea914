<!-- bad input: a mobile robot with four drive joints none named *wheel* (skid steer)
     must: refused: it says which joints look like wheels and how to name them (wheel_joints=)
     expect: wheel_joints | left_drive | left_rear
-->
<robot name="rover">
  <link name="chassis">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.8"/>
    </inertial>
  </link>
  <link name="left_drive_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.1" length="0.05"/></geometry></collision>
  </link>
  <link name="right_drive_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.1" length="0.05"/></geometry></collision>
  </link>
  <joint name="left_drive" type="continuous">
    <parent link="chassis"/><child link="left_drive_link"/>
    <origin xyz="0 0.25 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="right_drive" type="continuous">
    <parent link="chassis"/><child link="right_drive_link"/>
    <origin xyz="0 -0.25 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0 0 0.2"/><mass value="1.0"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.002"/></inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="chassis"/><child link="link1"/>
    <origin xyz="0.1 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="20" velocity="2"/>
  </joint>
  <link name="left_rear_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.1" length="0.05"/></geometry></collision>
  </link>
  <link name="right_rear_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.1" length="0.05"/></geometry></collision>
  </link>
  <joint name="left_rear" type="continuous">
    <parent link="chassis"/><child link="left_rear_link"/>
    <origin xyz="-0.3 0.25 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="right_rear" type="continuous">
    <parent link="chassis"/><child link="right_rear_link"/>
    <origin xyz="-0.3 -0.25 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
</robot>
