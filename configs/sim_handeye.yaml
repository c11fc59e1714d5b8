# The twin with the executive using the hand-eye calibration (calibration/handeye_twin.yaml,
# written by `python -m calibration.handeye --config configs/sim.yaml --poses 30`) instead of the
# true mount.  The simulated camera still renders from the true mount (true_extrinsics), so a
# trial with this file measures what the calibration error costs.  Otherwise as configs/sim.yaml.
robot: ../robots/baxter.yaml
driver:
  type: sim                  # twin.sim.driver.SimBaxter
  arm: right                 # the grasping arm
  speed_scale: 1.0           # fraction of Baxter's joint velocity limits
  rate_hz: 100               # setpoint rate, as on the real robot
executive:                   # twin.config.ExecutiveSettings: the guards, the recoveries, the shake
  guard_force: 15            # N: the descent and the close (until the fingers grip) stop above this
                             # contact force, as on the real robot (null: off)
  touch_retries: 3           # a descent stopped by one finger on the object's top: re-aimed from the
                             # wrench and tried again this often (0: reported blocked at once)
  second_tries: 1            # after both fingers touched, or a push moved the object: another candidate
  recoveries: {touch_reaim: true, centring: true, side_push: true, next_candidate: true, look_again: true,
               turn_after_empty_close: true}
  shake_amplitude: 0.02       # m: after the lift, sideways moves this far and back, along the gripper's
  shake_moves: 4              # y then x axis, before the hold and the judge (0 moves: no shake)
camera:
  type: sim
  intrinsics: ../calibration/d435.yaml
  extrinsics: ../calibration/handeye_twin.yaml        # what the executive believes
  true_extrinsics: ../calibration/T_base_camera.yaml  # twin only: where the camera really is
  noise: true                # D435 depth noise model
  housing: true              # the housing at the true mount is a collision body
# The TCP must stay inside this box (m, base frame): from 8 mm above the table top up.
workspace:
  min: [0.25, -0.95, -0.172]
  max: [1.10, 0.95, 0.60]
scene:
  finger_stiffness: 30000.0   # N/m: compliant finger pads, as configs/sim.yaml
