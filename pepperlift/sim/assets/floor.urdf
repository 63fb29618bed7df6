<?xml version="1.0"?>
<!-- Floor: a plain quad to look at, a thick box to stand on. -->
<robot name="floor">
  <link name="floor">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual>
      <geometry><mesh filename="floor.obj"/></geometry>
      <material name="floor"><color rgba="0.82 0.84 0.88 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.5"/>
      <geometry><box size="20 20 1"/></geometry>
    </collision>
  </link>
</robot>
