<?xml version="1.0"?>
<!-- aa_battery: a cylinder of radius 0.0072 m and length 0.050 m, 0.023 kg, axis along x (lying down). -->
<robot name="aa_battery">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.023"/>
      <inertia ixx="5.962e-07" ixy="0" ixz="0" iyy="5.090e-06" iyz="0" izz="5.090e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.0072" length="0.050"/></geometry>
      <material name="c"><color rgba="0.2 0.7 0.3 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.0072" length="0.050"/></geometry>
    </collision>
  </link>
</robot>
