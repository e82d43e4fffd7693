<?xml version="1.0"?>
<!-- A 3-dof test robot (revolute, prismatic, revolute; non-parallel axes,
     off-diagonal inertias, joint damping) for the dynamics and observer tests. -->
<robot name="three_link_prismatic">
  <link name="base_link"/>
  <joint name="base_weld" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.1 0.2 0.3"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.05 0.02 0.3" rpy="0.3 0 0.1"/>
      <mass value="2.0"/>
      <inertia ixx="0.05" ixy="0.002" ixz="0.001" iyy="0.04" iyz="0.003" izz="0.02"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.1 0.0 0.05" rpy="0 0.2 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.02" ixy="0.001" ixz="0.0" iyy="0.03" iyz="0.002" izz="0.015"/>
    </inertial>
  </link>
  <joint name="joint2" type="prismatic">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.05 0 0.5" rpy="0.4 0 0"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
    <dynamics damping="2.0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.0 0.2 0.0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0.0" ixz="0.001" iyy="0.005" iyz="0.0" izz="0.012"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.2 0 0.1" rpy="0 0.5 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
    <dynamics damping="0.3"/>
  </joint>
</robot>
