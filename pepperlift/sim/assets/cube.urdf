<?xml version="1.0"?>
<!-- 4 cm, 100 g cube. Friction, damping and contact stiffness/damping are set so that
     Pepper's right hand can grasp and lift it (see README, "Grasp"). -->
<robot name="cube">
  <link name="cube">
    <contact>
      <lateral_friction value="1.5"/>
      <rolling_friction value="0.001"/>
      <spinning_friction value="0.001"/>
      <stiffness value="30000.0"/>
      <damping value="1000.0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="2.667e-5" ixy="0" ixz="0" iyy="2.667e-5" iyz="0" izz="2.667e-5"/>
    </inertial>
    <visual>
      <geometry><box size="0.04 0.04 0.04"/></geometry>
      <material name="cube_color"><color rgba="0.85 0.1 0.1 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.04 0.04 0.04"/></geometry>
    </collision>
  </link>
</robot>
