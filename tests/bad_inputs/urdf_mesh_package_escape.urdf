<!-- bad input: a mesh path package://x/../../../../etc/passwd escapes the package root
     must: refused naming the link and the path
     expect: upper | mesh | outside
-->
<robot name="arm">
  <link name="arm_base">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <link name="upper">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://x/../../../../../../etc/passwd"/></geometry>
    </visual>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="arm_base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="50.0" velocity="2.0"/>
  </joint>
</robot>
