<?xml version="1.0"?>
<!-- glue_stick: a cylinder of radius 0.014 m and length 0.090 m, 0.03 kg, axis along x (lying down). -->
<robot name="glue_stick">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="2.940e-06" ixy="0" ixz="0" iyy="2.172e-05" iyz="0" izz="2.172e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.014" length="0.090"/></geometry>
      <material name="c"><color rgba="0.95 0.75 0.1 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.014" length="0.090"/></geometry>
    </collision>
  </link>
</robot>
