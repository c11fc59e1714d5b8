<?xml version="1.0"?>
<!-- toy_cube: a 0.030 x 0.030 x 0.030 m box, 0.03 kg. -->
<robot name="toy_cube">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="4.500e-06" ixy="0" ixz="0" iyy="4.500e-06" iyz="0" izz="4.500e-06"/>
    </inertial>
    <visual>
      <geometry><box size="0.030 0.030 0.030"/></geometry>
      <material name="c"><color rgba="0.9 0.2 0.2 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.030 0.030 0.030"/></geometry>
    </collision>
  </link>
</robot>
