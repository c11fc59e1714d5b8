# Rethink Baxter: the robot description the twin and the real driver share.
# Units: metres, radians, seconds, newtons.  Limits from the Baxter URDF / Rethink hardware
# specification; acceleration and jerk limits are the conservative values this project
# plans with (the URDF carries none).
name: baxter
urdf:
  package: example-robot-data            # PyPI package that ships the URDF and meshes
  path: robots/baxter_description/urdf/baxter.urdf   # inside the package's share folder
# Pose of the URDF's `base` link (the Baxter base frame, at the torso) in the world.
# The pedestal reaches 0.926 m below it, so it stands on the floor.
base_pose:
  frame: world
  child: base
  xyz: [0.0, 0.0, 0.93]
  rpy: [0.0, 0.0, 0.0]
default_arm: right
arms:
  right:
    joints: [right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2]
    tcp_link: right_gripper
    gripper:
      joints: [r_gripper_l_finger_joint, r_gripper_r_finger_joint]
      mimic: {joint: r_gripper_r_finger_joint, of: r_gripper_l_finger_joint, multiplier: -1.0}
  left:
    joints: [left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2]
    tcp_link: left_gripper
    gripper:
      joints: [l_gripper_l_finger_joint, l_gripper_r_finger_joint]
      mimic: {joint: l_gripper_r_finger_joint, of: l_gripper_l_finger_joint, multiplier: -1.0}
# Per joint suffix, the same for both arms.
joint_limits:
  s0: {lower: -1.70168, upper: 1.70168, velocity: 1.5, acceleration: 3.0, jerk: 15.0, effort: 50.0}
  s1: {lower: -2.147,   upper: 1.047,   velocity: 1.5, acceleration: 3.0, jerk: 15.0, effort: 100.0}
  e0: {lower: -3.05418, upper: 3.05418, velocity: 1.5, acceleration: 3.0, jerk: 15.0, effort: 50.0}
  e1: {lower: -0.05,    upper: 2.618,   velocity: 1.5, acceleration: 3.0, jerk: 15.0, effort: 50.0}
  w0: {lower: -3.059,   upper: 3.059,   velocity: 4.0, acceleration: 6.0, jerk: 30.0, effort: 15.0}
  w1: {lower: -1.5708,  upper: 2.094,   velocity: 4.0, acceleration: 6.0, jerk: 30.0, effort: 15.0}
  w2: {lower: -3.059,   upper: 3.059,   velocity: 4.0, acceleration: 6.0, jerk: 30.0, effort: 15.0}
neutral: {s0: 0.0, s1: -0.55, e0: 0.0, e1: 0.75, w0: 0.0, w1: 1.26, w2: 0.0}
# The arm that does not grasp waits out of the camera's view.
parked:
  left: {s0: 0.8, s1: -0.55, e0: 0.0, e1: 0.75, w0: 0.0, w1: 1.26, w2: 0.0}
  right: {s0: -0.8, s1: -0.55, e0: 0.0, e1: 0.75, w0: 0.0, w1: 1.26, w2: 0.0}
gripper:
  type: electric
  finger_travel: 0.020833      # m per finger (prismatic joint range)
  stroke: 0.041666             # m, both fingers together
  # Usable gap between the narrow finger pads, fully closed and fully open.
  gap_closed: 0.005
  gap_open: 0.046
  force_limit: 20.0            # N per finger
  finger_friction: 1.5
  tcp_offset: 0.1327           # m, TCP below the gripper base (the URDF's {side}_endpoint joint), between the finger tips; the TCP itself is each arm's tcp_link
  # What sweeps down around a top-down grasp (twin.finger_clearance), from the URDF's collision
  # meshes: the half-round tips 23.1-41.1 mm from the TCP along the closing direction, +-9 mm across.
  fingers:
    tip_size: 0.018            # m, the tips' size, along and across
    finger_proud: 0.0023       # m, the finger behind the tip beyond the tip's outer face (43.3 mm from the TCP at the full gap)
    tip_below_tcp: 0.0053      # m, the tips' lowest point below the TCP
    palm_half: [0.045, 0.030]  # m, the palm's half extents along and across the closing direction
    palm_above_tcp: 0.105      # m, the palm's lowest point above the TCP
    margin: 0.001              # m, added around every footprint (position error)
