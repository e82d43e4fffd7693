<?xml version="1.0"?>
<!-- A 4-dof branched test robot for C^T qd on a tree: a trunk (revolute) with
     two branches, one revolute then revolute, one prismatic; a massive tool
     welded to a moving link; skewed axes, rotated joint and inertial frames,
     off-diagonal inertias. -->
<robot name="branched_tree">
  <link name="base_link"/>
  <joint name="base_weld" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0.2 0.1 0.4" rpy="0.2 -0.1 0.5"/>
  </joint>
  <link name="trunk">
    <inertial>
      <origin xyz="0.02 -0.03 0.2" rpy="0.1 0.2 0.3"/>
      <mass value="3.0"/>
      <inertia ixx="0.06" ixy="0.003" ixz="-0.002" iyy="0.05" iyz="0.001" izz="0.03"/>
    </inertial>
  </link>
  <joint name="trunk_joint" type="revolute">
    <parent link="base_link"/>
    <child link="trunk"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
  </joint>
  <link name="arm_a">
    <inertial>
      <origin xyz="0.15 0.01 0.0" rpy="0 0.3 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.01" ixy="0.001" ixz="0.0005" iyy="0.02" iyz="0.0" izz="0.015"/>
    </inertial>
  </link>
  <joint name="arm_a_joint" type="revolute">
    <parent link="trunk"/>
    <child link="arm_a"/>
    <origin xyz="0.1 0 0.4" rpy="0.5 0 0.2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
  </joint>
  <link name="forearm_a">
    <inertial>
      <origin xyz="0.1 0.0 0.02" rpy="0 0 0.4"/>
      <mass value="0.8"/>
      <inertia ixx="0.004" ixy="0.0" ixz="0.0003" iyy="0.006" iyz="0.0002" izz="0.005"/>
    </inertial>
  </link>
  <joint name="forearm_a_joint" type="revolute">
    <parent link="arm_a"/>
    <child link="forearm_a"/>
    <origin xyz="0.3 0 0" rpy="0 -0.4 0"/>
    <axis xyz="0 0.8 -0.6"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
  </joint>
  <link name="tool_a">
    <inertial>
      <origin xyz="0.05 0.02 -0.01" rpy="0.2 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.002" ixy="0.0001" ixz="0.0" iyy="0.003" iyz="0.0" izz="0.002"/>
    </inertial>
  </link>
  <joint name="tool_a_weld" type="fixed">
    <parent link="forearm_a"/>
    <child link="tool_a"/>
    <origin xyz="0.2 0.05 0" rpy="0.3 0.1 -0.2"/>
  </joint>
  <link name="slider_b">
    <inertial>
      <origin xyz="0.0 0.05 0.1" rpy="0.1 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.02" ixy="0.001" ixz="0.0" iyy="0.03" iyz="0.002" izz="0.015"/>
    </inertial>
  </link>
  <joint name="slider_b_joint" type="prismatic">
    <parent link="trunk"/>
    <child link="slider_b"/>
    <origin xyz="-0.1 0.05 0.3" rpy="0 0.3 -0.2"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
  </joint>
</robot>
