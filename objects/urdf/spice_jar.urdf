<?xml version="1.0"?>
<!-- spice_jar: an upright cylinder of radius 0.019 m and height 0.070 m, 0.08 kg. -->
<robot name="spice_jar">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.08"/>
      <inertia ixx="3.989e-05" ixy="0" ixz="0" iyy="3.989e-05" iyz="0" izz="1.444e-05"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="0.019" length="0.070"/></geometry>
      <material name="c"><color rgba="0.6 0.35 0.2 1"/></material>
    </visual>
    <collision>
      <geometry><cylinder radius="0.019" length="0.070"/></geometry>
    </collision>
  </link>
</robot>
