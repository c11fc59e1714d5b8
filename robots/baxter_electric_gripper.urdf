<?xml version="1.0"?>
<!-- Baxter's right electric gripper with the narrow fingers and half-round tips, as a free body.

     Extracted from example-robot-data's robots/baxter_description/urdf/baxter.urdf: the links
     right_hand_link (its collision cylinder only: it can hit tall objects), right_gripper_base_link,
     r_gripper_{l,r}_finger, r_gripper_{l,r}_finger_tip and the TCP link right_gripper, with the same
     joint origins, limits, masses, inertias, meshes and collision shapes.  Meshes resolve through
     the package:// path once RobotConfig.mesh_search_path() is on PyBullet's search path.

     PyBullet ignores <mimic>: the data generator drives both finger joints, as the twin's World
     does for the robot (r finger = -1 x l finger).  The TCP link right_gripper lies between the
     finger tips, 0.1327 m along the gripper base's z axis (the approach direction); the fingers
     close along its y axis. -->
<robot name="baxter_electric_gripper">
  <link name="right_hand_link">
    <collision>
      <origin rpy="0 0 0" xyz="0 0 -0.0232"/>
      <geometry>
        <cylinder length="0.0464" radius="0.04"/>
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.01093 0.00042 -0.01532"/>
      <mass value="0.19125"/>
      <inertia ixx="0.00017588" ixy="0.00000147073" ixz="0.0000243633" iyy="0.00021166377" iyz="0.00000172689" izz="0.00023745397"/>
    </inertial>
  </link>
  <link name="right_gripper_base_link">
    <visual>
      <origin rpy="-1.57079632679 3.14159265359 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://example-robot-data/robots/baxter_description/meshes/electric_gripper/electric_gripper_base.DAE"/>
      </geometry>
    </visual>
    <collision>
      <origin rpy="-1.57079632679 3.14159265359 0" xyz="0.0 0.0 0"/>
      <geometry>
        <cylinder length="0.1" radius="0.029"/>
      </geometry>
    </collision>
    <inertial>
      <origin rpy="-1.57079632679 3.14159265359 0" xyz="0.0 0.0 0.0"/>
      <mass value="0.3"/>
      <inertia ixx="2e-08" ixy="0" ixz="0" iyy="3e-08" iyz="0" izz="2e-08"/>
    </inertial>
  </link>
  <link name="r_gripper_l_finger">
    <visual>
      <origin rpy="0 0 -3.14159265359" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://example-robot-data/robots/baxter_description/meshes/electric_gripper/fingers/extended_narrow.DAE"/>
      </geometry>
    </visual>
    <collision>
      <origin rpy="0 0 -3.14159265359" xyz="0 0.01725 0.0615"/>
      <geometry>
        <box size="0.01 0.0135 0.1127"/>
      </geometry>
    </collision>
    <collision>
      <origin rpy="0 0 -3.14159265359" xyz="-0.005 -0.003 0.0083"/>
      <geometry>
        <box size="0.01 0.05 0.017"/>
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 -3.14159265359" xyz="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <link name="r_gripper_l_finger_tip">
    <visual>
      <origin rpy="0 0 3.14159265359" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://example-robot-data/robots/baxter_description/meshes/electric_gripper/fingers/half_round_tip.DAE"/>
      </geometry>
    </visual>
    <collision>
      <origin rpy="0 0 3.14159265359" xyz="0 -0.0045 -0.015"/>
      <geometry>
        <cylinder length="0.037" radius="0.008"/>
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 3.14159265359" xyz="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <link name="r_gripper_r_finger">
    <visual>
      <origin rpy="0 0 -0.0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://example-robot-data/robots/baxter_description/meshes/electric_gripper/fingers/extended_narrow.DAE"/>
      </geometry>
    </visual>
    <collision>
      <origin rpy="0 0 -0.0" xyz="0 -0.01725 0.0615"/>
      <geometry>
        <box size="0.01 0.0135 0.1127"/>
      </geometry>
    </collision>
    <collision>
      <origin rpy="0 0 -0.0" xyz="0.005 0.003 0.0083"/>
      <geometry>
        <box size="0.01 0.05 0.017"/>
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 -0.0" xyz="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <link name="r_gripper_r_finger_tip">
    <visual>
      <origin rpy="0 0 0.0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://example-robot-data/robots/baxter_description/meshes/electric_gripper/fingers/half_round_tip.DAE"/>
      </geometry>
    </visual>
    <collision>
      <origin rpy="0 0 0.0" xyz="0 0.0045 -0.015"/>
      <geometry>
        <cylinder length="0.037" radius="0.008"/>
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0.0" xyz="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <link name="right_gripper">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <mass value="0.0001"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.0"/>
    </inertial>
  </link>
  <joint name="right_gripper_base_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.025"/>
    <parent link="right_hand_link"/>
    <child link="right_gripper_base_link"/>
  </joint>
  <joint name="right_endpoint" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.1327"/>
    <parent link="right_gripper_base_link"/>
    <child link="right_gripper"/>
  </joint>
  <joint name="r_gripper_l_finger_joint" type="prismatic">
    <origin rpy="0 0 0" xyz="0.0 -0.0015 0.02"/>
    <axis xyz="0 1 0"/>
    <parent link="right_gripper_base_link"/>
    <child link="r_gripper_l_finger"/>
    <limit effort="20.0" lower="0.0" upper="0.020833" velocity="5.0"/>
    <dynamics damping="0.7" friction="0.0"/>
  </joint>
  <joint name="r_gripper_r_finger_joint" type="prismatic">
    <origin rpy="0 0 0" xyz="0.0 0.0015 0.02"/>
    <axis xyz="0 1 0"/>
    <parent link="right_gripper_base_link"/>
    <child link="r_gripper_r_finger"/>
    <limit effort="20.0" lower="-0.020833" upper="0.0" velocity="5.0"/>
    <mimic joint="r_gripper_l_finger_joint" multiplier="-1.0"/>
    <dynamics damping="0.7" friction="0.0"/>
  </joint>
  <joint name="r_gripper_l_finger_tip_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0.0 0.01725 0.1127"/>
    <parent link="r_gripper_l_finger"/>
    <child link="r_gripper_l_finger_tip"/>
  </joint>
  <joint name="r_gripper_r_finger_tip_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0.0 -0.01725 0.1127"/>
    <parent link="r_gripper_r_finger"/>
    <child link="r_gripper_r_finger_tip"/>
  </joint>
</robot>
