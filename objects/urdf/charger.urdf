<?xml version="1.0"?>
<!-- charger: a 0.060 x 0.030 x 0.020 m box, 0.06 kg. -->
<robot name="charger">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="6.500e-06" ixy="0" ixz="0" iyy="2.000e-05" iyz="0" izz="2.250e-05"/>
    </inertial>
    <visual>
      <geometry><box size="0.060 0.030 0.020"/></geometry>
      <material name="c"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.060 0.030 0.020"/></geometry>
    </collision>
  </link>
</robot>
