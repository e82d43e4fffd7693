<?xml version="1.0"?>
<!-- KUKA/DLR lightweight arm (LWR4 / LWR4+), 7 revolute joints, link-side rigid-body model.
     Every number and its source: models/README.md. Link frames are aligned with the base at q = 0.
     Generated once from the tables of models/README.md; edit both together. -->
<robot name="lwr" xmlns:drake="http://drake.mit.edu">
  <link name="lwr_base_link">
    <inertial>
      <origin xyz="0 0 0.0563907" rpy="0 0 0"/>
      <mass value="1.45916"/>
      <inertia ixx="0.00295708" iyy="0.00295708" izz="0.00388174" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual name="lwr_base_link_visual">
      <origin xyz="0 0 0.055" rpy="0.0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.11"/></geometry>
      <material name="lwr_base_link_color"><color rgba="0.35 0.35 0.38 1"/></material>
    </visual>
    <collision name="lwr_base_link_collision">
      <origin xyz="0 0 0.055" rpy="0.0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.11"/></geometry>
      <drake:proximity_properties>
        <drake:rigid_hydroelastic/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:point_contact_stiffness value="1e8"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="lwr_link_1">
    <inertial>
      <origin xyz="0 0.0386931 0.151891" rpy="0 0 0"/>
      <mass value="2.59818"/>
      <inertia ixx="0.0140598" iyy="0.0132166" izz="0.00593429" ixy="0" ixz="0" iyz="-0.00304055"/>
    </inertial>
    <visual name="lwr_link_1_visual">
      <origin xyz="0 0.03 0.1" rpy="-0.2915 0 0"/>
      <geometry><capsule radius="0.07" length="0.2088"/></geometry>
      <material name="lwr_link_1_color"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="lwr_link_1_collision">
      <origin xyz="0 0.03 0.1" rpy="-0.2915 0 0"/>
      <geometry><capsule radius="0.07" length="0.2088"/></geometry>
      <drake:proximity_properties>
        <drake:rigid_hydroelastic/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:point_contact_stiffness value="1e8"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="lwr_link_2">
    <inertial>
      <origin xyz="0.000328475 -0.00411322 0.0823648" rpy="0 0 0"/>
      <mass value="4.29968"/>
      <inertia ixx="0.0161827" iyy="0.0149762" izz="0.00626288" ixy="0" ixz="0" iyz="-0.00431396"/>
    </inertial>
    <visual name="lwr_link_2_visual">
      <origin xyz="0 -0.03 0.1" rpy="-0.2915 0 0"/>
      <geometry><capsule radius="0.07" length="0.2088"/></geometry>
      <material name="lwr_link_2_color"><color rgba="1.0 0.45 0.0 1"/></material>
    </visual>
    <collision name="lwr_link_2_collision">
      <origin xyz="0 -0.03 0.1" rpy="-0.2915 0 0"/>
      <geometry><capsule radius="0.07" length="0.2088"/></geometry>
      <drake:proximity_properties>
        <drake:rigid_hydroelastic/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:point_contact_stiffness value="1e8"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="lwr_link_3">
    <inertial>
      <origin xyz="0.000259333 -0.000100257 0.0862568" rpy="0 0 0"/>
      <mass value="3.65853"/>
      <inertia ixx="0.0140598" iyy="0.0132166" izz="0.00593429" ixy="0" ixz="0" iyz="0.00304055"/>
    </inertial>
    <visual name="lwr_link_3_visual">
      <origin xyz="0 -0.03 0.1" rpy="0.2915 0 0"/>
      <geometry><capsule radius="0.07" length="0.2088"/></geometry>
      <material name="lwr_link_3_color"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="lwr_link_3_collision">
      <origin xyz="0 -0.03 0.1" rpy="0.2915 0 0"/>
      <geometry><capsule radius="0.07" length="0.2088"/></geometry>
      <drake:proximity_properties>
        <drake:rigid_hydroelastic/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:point_contact_stiffness value="1e8"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="lwr_link_4">
    <inertial>
      <origin xyz="-0.00146488 -4.61e-05 0.148581" rpy="0 0 0"/>
      <mass value="2.38467"/>
      <inertia ixx="0.0161827" iyy="0.0149762" izz="0.00626288" ixy="0" ixz="0" iyz="0.00431396"/>
    </inertial>
    <visual name="lwr_link_4_visual">
      <origin xyz="0 0.03 0.1" rpy="0.2915 0 0"/>
      <geometry><capsule radius="0.07" length="0.2088"/></geometry>
      <material name="lwr_link_4_color"><color rgba="1.0 0.45 0.0 1"/></material>
    </visual>
    <collision name="lwr_link_4_collision">
      <origin xyz="0 0.03 0.1" rpy="0.2915 0 0"/>
      <geometry><capsule radius="0.07" length="0.2088"/></geometry>
      <drake:proximity_properties>
        <drake:rigid_hydroelastic/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:point_contact_stiffness value="1e8"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="lwr_link_5">
    <inertial>
      <origin xyz="-0.000379148 0.0101255 0.134647" rpy="0 0 0"/>
      <mass value="1.70356"/>
      <inertia ixx="0.00893394" iyy="0.0086489" izz="0.00430939" ixy="-3.38e-05" ixz="-3.81e-05" iyz="-0.00270664"/>
    </inertial>
    <visual name="lwr_link_5_visual">
      <origin xyz="0 0.02 0.095" rpy="-0.2075 0 0"/>
      <geometry><capsule radius="0.07" length="0.1942"/></geometry>
      <material name="lwr_link_5_color"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="lwr_link_5_collision">
      <origin xyz="0 0.02 0.095" rpy="-0.2075 0 0"/>
      <geometry><capsule radius="0.07" length="0.1942"/></geometry>
      <drake:proximity_properties>
        <drake:rigid_hydroelastic/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:point_contact_stiffness value="1e8"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="lwr_link_6">
    <inertial>
      <origin xyz="0.0020739 0.0586185 -0.0448" rpy="0 0 0"/>
      <mass value="0.400071"/>
      <inertia ixx="0.00232355" iyy="0.00285878" izz="0.00246875" ixy="0" ixz="0" iyz="3.21e-05"/>
    </inertial>
    <visual name="lwr_link_6_visual">
      <origin xyz="0 -0.01 0" rpy="0.0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
      <material name="lwr_link_6_color"><color rgba="1.0 0.45 0.0 1"/></material>
    </visual>
    <collision name="lwr_link_6_collision">
      <origin xyz="0 -0.01 0" rpy="0.0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
      <drake:proximity_properties>
        <drake:rigid_hydroelastic/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:point_contact_stiffness value="1e8"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="lwr_link_7">
    <inertial>
      <origin xyz="-0.00046013 0.00147892 -0.00643917" rpy="0 0 0"/>
      <mass value="0.650144"/>
      <inertia ixx="2.5223e-05" iyy="2.5223e-05" izz="4.69429e-05" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual name="lwr_link_7_visual">
      <origin xyz="0 0 0" rpy="0.0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.05"/></geometry>
      <material name="lwr_link_7_color"><color rgba="0.35 0.35 0.38 1"/></material>
    </visual>
    <collision name="lwr_link_7_collision">
      <origin xyz="0 0 0" rpy="0.0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.05"/></geometry>
      <drake:proximity_properties>
        <drake:rigid_hydroelastic/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:point_contact_stiffness value="1e8"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.5"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <joint name="lwr_joint_1" type="revolute">
    <parent link="lwr_base_link"/>
    <child link="lwr_link_1"/>
    <origin xyz="0 0 0.11" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" effort="200" velocity="1.919862"/>
  </joint>
  <joint name="lwr_joint_2" type="revolute">
    <parent link="lwr_link_1"/>
    <child link="lwr_link_2"/>
    <origin xyz="0 0 0.2005" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.094395" upper="2.094395" effort="200" velocity="1.919862"/>
  </joint>
  <joint name="lwr_joint_3" type="revolute">
    <parent link="lwr_link_2"/>
    <child link="lwr_link_3"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" effort="100" velocity="2.234021"/>
  </joint>
  <joint name="lwr_joint_4" type="revolute">
    <parent link="lwr_link_3"/>
    <child link="lwr_link_4"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" effort="100" velocity="2.234021"/>
  </joint>
  <joint name="lwr_joint_5" type="revolute">
    <parent link="lwr_link_4"/>
    <child link="lwr_link_5"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" effort="100" velocity="3.560472"/>
  </joint>
  <joint name="lwr_joint_6" type="revolute">
    <parent link="lwr_link_5"/>
    <child link="lwr_link_6"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.094395" upper="2.094395" effort="40" velocity="3.211406"/>
  </joint>
  <joint name="lwr_joint_7" type="revolute">
    <parent link="lwr_link_6"/>
    <child link="lwr_link_7"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" effort="40" velocity="3.211406"/>
  </joint>
  <transmission name="lwr_transmission_1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="lwr_joint_1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="lwr_motor_1"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="lwr_transmission_2">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="lwr_joint_2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="lwr_motor_2"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="lwr_transmission_3">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="lwr_joint_3"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="lwr_motor_3"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="lwr_transmission_4">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="lwr_joint_4"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="lwr_motor_4"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="lwr_transmission_5">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="lwr_joint_5"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="lwr_motor_5"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="lwr_transmission_6">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="lwr_joint_6"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="lwr_motor_6"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="lwr_transmission_7">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="lwr_joint_7"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="lwr_motor_7"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
</robot>
