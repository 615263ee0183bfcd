<?xml version="1.0"?>
<!--
  Two-link planar arm with geared motors of seed 001 (Table 2.1), the textbook arm of
  Siciliano et al.: a1 = a2 = 1 m, centres of mass at 0.5 m, link masses 50 kg,
  link inertias 10 kg m^2, a 5 kg elbow motor, rotor inertia through a 100:1 gear.
  Link 2's Izz = 11 holds the 1 kg m^2 gear coupling term. Rotor inertias (armature,
  99 kg m^2 per joint) and gravity along -y live in planar_2dof.toml: URDF has no tag
  for them. The arm moves in the x-y plane; q is measured from +x.
-->
<robot name="planar_2dof">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1.0"/></material>
  <material name="link_blue"><color rgba="0.20 0.45 0.80 1.0"/></material>
  <material name="link_orange"><color rgba="0.90 0.50 0.15 1.0"/></material>
  <material name="motor_dark"><color rgba="0.15 0.15 0.15 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.12" length="0.08"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="4.71238898038469"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="50"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="10" iyz="0" izz="10"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.08 0.04"/></geometry>
      <material name="link_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.06"/></geometry>
      <material name="motor_dark"/>
    </visual>
  </link>

  <joint name="elbow_motor_joint" type="fixed">
    <parent link="link1"/>
    <child link="elbow_motor"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
  </joint>

  <!-- The elbow motor: a point mass of 5 kg at the end of link 1. -->
  <link name="elbow_motor">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.06"/></geometry>
      <material name="motor_dark"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000" velocity="4.71238898038469"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="50"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="11" iyz="0" izz="11"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0.08" rpy="0 0 0"/>
      <geometry><box size="1.0 0.08 0.04"/></geometry>
      <material name="link_orange"/>
    </visual>
  </link>

  <joint name="ee_joint" type="fixed">
    <parent link="link2"/>
    <child link="ee"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
  </joint>

  <link name="ee">
    <visual>
      <origin xyz="0 0 0.08" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="motor_dark"/>
    </visual>
  </link>
</robot>
