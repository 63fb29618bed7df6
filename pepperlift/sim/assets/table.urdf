<?xml version="1.0"?>
<!-- A 0.6 m x 0.8 m table whose top surface is 0.70 m above the ground (base link = top, at z = 0.68). -->
<robot name="table">
  <link name="top">
    <contact>
      <lateral_friction value="0.8"/>
      <rolling_friction value="0.001"/>
      <spinning_friction value="0.001"/>
    </contact>
    <inertial><mass value="10.0"/><inertia ixx="0.5" ixy="0" ixz="0" iyy="0.3" iyz="0" izz="0.8"/></inertial>
    <visual><geometry><box size="0.6 0.8 0.04"/></geometry><material name="wood"><color rgba="0.76 0.6 0.42 1"/></material></visual>
    <collision><geometry><box size="0.6 0.8 0.04"/></geometry></collision>
  </link>
  <link name="leg0">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial>
    <visual><geometry><box size="0.04 0.04 0.68"/></geometry><material name="leg"><color rgba="0.35 0.25 0.15 1"/></material></visual>
    <collision><geometry><box size="0.04 0.04 0.68"/></geometry></collision>
  </link>
  <joint name="leg0_joint" type="fixed">
    <parent link="top"/><child link="leg0"/><origin xyz="0.27 0.37 -0.36"/>
  </joint>
  <link name="leg1">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial>
    <visual><geometry><box size="0.04 0.04 0.68"/></geometry><material name="leg"><color rgba="0.35 0.25 0.15 1"/></material></visual>
    <collision><geometry><box size="0.04 0.04 0.68"/></geometry></collision>
  </link>
  <joint name="leg1_joint" type="fixed">
    <parent link="top"/><child link="leg1"/><origin xyz="0.27 -0.37 -0.36"/>
  </joint>
  <link name="leg2">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial>
    <visual><geometry><box size="0.04 0.04 0.68"/></geometry><material name="leg"><color rgba="0.35 0.25 0.15 1"/></material></visual>
    <collision><geometry><box size="0.04 0.04 0.68"/></geometry></collision>
  </link>
  <joint name="leg2_joint" type="fixed">
    <parent link="top"/><child link="leg2"/><origin xyz="-0.27 0.37 -0.36"/>
  </joint>
  <link name="leg3">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial>
    <visual><geometry><box size="0.04 0.04 0.68"/></geometry><material name="leg"><color rgba="0.35 0.25 0.15 1"/></material></visual>
    <collision><geometry><box size="0.04 0.04 0.68"/></geometry></collision>
  </link>
  <joint name="leg3_joint" type="fixed">
    <parent link="top"/><child link="leg3"/><origin xyz="-0.27 -0.37 -0.36"/>
  </joint>
</robot>
