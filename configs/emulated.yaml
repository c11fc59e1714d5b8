# The real-robot driver against the twin emulating Baxter on a ROS master (hardware in the loop):
#   roscore &                                                 # or any master: export ROS_MASTER_URI
#   python -m twin.emulate --objects set1 &                   # the twin as Baxter and its D435
#   python -m twin.trial --config configs/emulated.yaml --objects set1
#   python -m twin.mirror --config configs/emulated.yaml --gui
# The trial asks the operator to place each object: type `p NAME` into the emulator (or publish
# NAME on /twin/emulator/place), then press Enter in the trial.  Everything below is what
# configs/real.yaml says for the real robot, with the twin's calibration (configs/sim.yaml's).
# Paths are relative to this file.
robot: ../robots/baxter.yaml
driver:
  type: baxter                 # twin.drivers.baxter.BaxterDriver: Baxter's ROS topics
  arm: right
  speed_scale: 0.3             # as on the real robot
  rate_hz: 100
  node_name: baxter_grasp_twin
  master_timeout: 3.0
  topic_timeout: 5.0
  state_timeout: 0.5
  enable_timeout: 5.0
  command_timeout: 0.2
  # The emulator shares this machine's CPU with the driver (configs/real.yaml: 0.1 s); Baxter's
  # command_timeout still bounds how long the arm runs on without setpoints.
  watchdog_timeout: 0.2
  # Likewise a guarded move's endpoint_state may be 0.1 s old here (configs/real.yaml: 0.05 s, five
  # of Baxter's 100 Hz messages), so a busy machine's late message is no fault.
  wrench_max_age: 0.1
  raw: false                   # refused when true (as on the real robot); the emulator runs position mode only
  settle_timeout: 1.0
  settle_tolerance: 0.01
  gripper_timeout: 5.0
  gripper_velocity: 50.0
  gripper_dead_zone: 5.0
  moving_force: 40.0           # baxter_interface's defaults, as configs/real.yaml
  holding_force: 30.0
  holding_force_max: 50.0
  collision_clear: 0.5
  collision_wait: 3.0
  tcp_warning: 0.005
  preview: true
  preview_options:
    finger_table_tolerance: 0.001
executive:                   # twin.config.ExecutiveSettings: the guards, the recoveries, the shake
  guard_force: 15            # N: the descent and the close (until the fingers grip) stop above this
                             # contact force, as on the real robot (null: off)
  touch_retries: 3           # a descent stopped by one finger on the object's top: re-aimed from the
                             # wrench and tried again this often (0: reported blocked at once).  The
                             # emulator publishes Baxter's base frame, on_arm: configs/real.yaml ships
                             # with 0 until python -m twin.wrenchcheck has checked the robot; rehearse
                             # it here with --config configs/emulated.yaml --operator emulator
  second_tries: 1            # after both fingers touched, or a push moved the object: another candidate
  recoveries: {touch_reaim: true, centring: true, side_push: true, next_candidate: true, look_again: true,
               turn_after_empty_close: true}
  shake_amplitude: 0.02       # m: after the lift, sideways moves this far and back, along the gripper's
  shake_moves: 4              # y then x axis, before the hold and the judge (0 moves: no shake)
camera:
  type: ros                    # twin.drivers.ros_camera.RosCamera on realsense2_camera's topics
  intrinsics: ../calibration/d435.yaml
  extrinsics: ../calibration/T_base_camera.yaml
  noise: false                 # the emulated camera adds the D435's own
  housing: true                # the camera on its torso mount: a collision body the preview keeps the arm from (false: not on the robot)
  timeout: 10.0                # s, the emulator renders a frame in ~0.1-1 s
# As configs/sim.yaml: the twin's table and workspace.
workspace:
  min: [0.25, -0.95, -0.172]
  max: [1.10, 0.95, 0.60]
scene:
  finger_stiffness: 30000.0     # N/m: compliant finger pads, so the guard (executive.guard_force) reads real forces
