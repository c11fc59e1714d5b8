<?xml version="1.0"?>
<!-- eraser: a 0.050 x 0.022 x 0.014 m box, 0.02 kg. -->
<robot name="eraser">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="1.133e-06" ixy="0" ixz="0" iyy="4.493e-06" iyz="0" izz="4.973e-06"/>
    </inertial>
    <visual>
      <geometry><box size="0.050 0.022 0.014"/></geometry>
      <material name="c"><color rgba="0.95 0.95 0.9 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.050 0.022 0.014"/></geometry>
    </collision>
  </link>
</robot>
