# The real Rethink Baxter with a RealSense D435.  The same executive runs on it as on the twin:
#   python -m twin.trial --config configs/real.yaml --objects set1
#   python -m twin.mirror --config configs/real.yaml --gui     # the twin follows the real robot
# Paths are relative to this file.  See docs/real_robot.md before the first run.
robot: ../robots/baxter.yaml
driver:
  type: baxter                 # twin.drivers.baxter.BaxterDriver: Baxter's ROS topics from Python 3 (docs/real_robot.md)
  arm: right                   # the grasping arm
  speed_scale: 0.3             # fraction of Baxter's joint velocity limits every command may use
  rate_hz: 100                 # held positions are re-sent this often (>= 2 / watchdog_timeout); trajectories stream at 100 Hz
  node_name: baxter_grasp_twin # ROS node name (made unique with a suffix); also the gripper commands' sender
  master_timeout: 3.0          # s, give up on a ROS master (ROS_MASTER_URI) that does not answer
  topic_timeout: 5.0           # s, wait for each robot topic's first message and for the robot to subscribe
  state_timeout: 0.5           # s, /robot/joint_states older than this stops a motion
  enable_timeout: 5.0          # s, wait for /robot/state to follow enable, disable and reset
  command_timeout: 0.2         # s, Baxter holds position when joint commands stop this long (joint_command_timeout)
  watchdog_timeout: 0.1        # s, the twin holds the arm when setpoints stop this long
  # position_speed: 0.45       # Baxter's position-mode speed ratio, set_speed_ratio (default 1.5 x speed_scale)
  raw: false                   # must stay false: RAW_POSITION_MODE bypasses Baxter's safety and collision avoidance (refused)
  # tracking_tolerance: 0.12   # rad a joint may trail its setpoint before the motion faults (default: per joint, from the speed)
  settle_timeout: 1.0          # s, hold the last setpoint at most this long for the arm to arrive
  settle_tolerance: 0.01       # rad, tracking error that counts as arrived
  gripper_timeout: 5.0         # s, wait for gripper calibrate / open / close (and each command's acknowledgement)
  gripper_velocity: 50.0       # percent of the gripper's speed (configure)
  gripper_dead_zone: 5.0       # percent of the stroke: a go is done this close to its target (configure)
  moving_force: 40.0           # percent of the gripper's force while closing (configure; baxter_interface's default); a close's force in N overrides it
  holding_force: 30.0          # percent, force kept on a held object (baxter_interface's default; at most the moving force)
  holding_force_max: 50.0      # percent, the cap: a holding force above it is refused (nothing sent), not clamped
  collision_clear: 0.5         # s collision_state must stay false before the next motion (Baxter pauses ~2 s after a collision)
  collision_wait: 3.0          # s, wait at most this long for it; a flag raised before the motion does not count
  tcp_warning: 0.005           # m, warn at connect when the twin's TCP and Baxter's endpoint_state differ by more
  wrench: on_arm               # endpoint_state's wrench is the force on the arm (on_arm) or the one it exerts (by_arm): docs/real_robot.md
  # wrench_max_age: 0.05       # s, a guarded move faults on an older endpoint_state (five of its 100 Hz messages)
  # noise_window: 1.0          # s standing still at connect: the wrench's bias and noise measured and logged
  preview: true                # run every trajectory in the twin first; refuse collisions
  preview_options:             # twin.sim.preview.TwinPreview
    finger_table_tolerance: 0.001   # m the finger pads may press into the table
executive:                   # twin.config.ExecutiveSettings: the guards, the recoveries, the shake
  guard_force: 15            # N: the descent and the close (until the fingers grip) stop above this
                             # endpoint force (null: off)
  touch_retries: 0           # a descent stopped by one finger on the object's top: re-aimed from the
                             # endpoint wrench and tried again this often (0: reported blocked at once).
                             # 0 until the wrench's frame and sign are checked by hand: python -m
                             # twin.wrenchcheck --config configs/real.yaml writes 2 (and driver.wrench)
                             # when the check passes (docs/real_robot.md, "The first day")
  second_tries: 1            # after both fingers touched, or a push moved the object: another candidate
  recoveries: {touch_reaim: true, centring: true, side_push: true, next_candidate: true, look_again: true,
               turn_after_empty_close: true}
  shake_amplitude: 0.02       # m: after the lift, sideways moves this far and back, along the gripper's
  shake_moves: 4              # y then x axis, before the hold and the judge (0 moves: no shake)
camera:
  # realsense: twin.drivers.realsense.RealSenseCamera, the D435 on this machine's USB (pip install pyrealsense2);
  # ros: twin.drivers.ros_camera.RosCamera, the topics of Intel's realsense2_camera node (or the twin emulator),
  #   with options color_topic, depth_topic, info_topic (realsense2_camera's by default), timeout, max_skew.
  type: realsense
  serial: ""                   # the D435's serial number (rs-enumerate-devices); "" = first found
  width: 640
  height: 480
  fps: 30
  # Depth range (and the nominal intrinsics); the device's own colour intrinsics are used.
  intrinsics: ../calibration/d435.yaml
  # T_base_camera: replace the design value with your hand-eye calibration
  # (python -m calibration.handeye writes this format).
  extrinsics: ../calibration/T_base_camera.yaml
  noise: false                 # a real camera brings its own
  housing: true                # the camera on its torso mount: a collision body the preview keeps the arm from (false: not on the robot)
# The TCP must stay inside this box (m, base frame).  Measure your table: its top must be at
# the height scene.table_height gives, and min z 8 mm above it (the pads reach ~5 mm below the TCP).
workspace:
  min: [0.25, -0.95, -0.172]
  max: [1.10, 0.95, 0.60]
# The twin's table, used by the preview's collision check: set it to the real one
# (m; table_height above the floor under the pedestal, x from the base origin).
# python -m twin.touchoff --config configs/real.yaml measures table_height with the robot and writes it here.
scene:
  table_height: 0.75
  table_x_min: 0.45
  table_x_max: 1.10
  table_y_half: 0.70
