# The twin: simulated Baxter and D435 in PyBullet.  Paths are relative to this file.
# To run the same executive on the real robot, use configs/real.yaml instead.
robot: ../robots/baxter.yaml
driver:
  type: sim                  # twin.sim.driver.SimBaxter
  arm: right                 # the grasping arm
  speed_scale: 1.0           # fraction of Baxter's joint velocity limits
  rate_hz: 100               # setpoint rate, as on the real robot
  guard_force: null          # N: the descent and the close stop above this contact force (null: off)
camera:
  type: sim
  intrinsics: ../calibration/d435.yaml
  extrinsics: ../calibration/T_base_camera.yaml
  noise: true                # D435 depth noise model
  # The camera's 90 x 25 x 25 mm housing at its mount: true, a collision body the arms hit and
  # the preview avoids; false, measured only (python -m twin.faults reports its clearance).
  # The design mount sits where the right arm's upper elbow passes on the way to the object
  # region (it overlaps the housing by up to ~40 mm), so it is measured only until it moves.
  housing: false
# The TCP must stay inside this box (m, base frame): from 8 mm above the table top up
# (the finger pads reach ~5 mm below the TCP).
workspace:
  min: [0.25, -0.95, -0.172]
  max: [1.10, 0.95, 0.60]
scene: {}                    # overrides of twin.sim.world.SceneConfig (table, object region, time step)
