<?xml version="1.0"?>
<!-- soap_bar: a 0.085 x 0.040 x 0.025 m box, 0.10 kg. -->
<robot name="soap_bar">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.10"/>
      <inertia ixx="1.854e-05" ixy="0" ixz="0" iyy="6.542e-05" iyz="0" izz="7.354e-05"/>
    </inertial>
    <visual>
      <geometry><box size="0.085 0.040 0.025"/></geometry>
      <material name="c"><color rgba="0.55 0.8 0.95 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.085 0.040 0.025"/></geometry>
    </collision>
  </link>
</robot>
