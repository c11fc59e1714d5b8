<?xml version="1.0"?>
<!-- marker: a cylinder of radius 0.009 m and length 0.130 m, 0.015 kg, axis along x (lying down). -->
<robot name="marker">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="6.075e-07" ixy="0" ixz="0" iyy="2.143e-05" iyz="0" izz="2.143e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.009" length="0.130"/></geometry>
      <material name="c"><color rgba="0.1 0.3 0.85 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.009" length="0.130"/></geometry>
    </collision>
  </link>
</robot>
