# The twin with what a real table has besides the objects: every attempt lays out 0-3 flat
# sheets in and around the object region (A4 paper 0.3 mm, a dark desk mat 2 mm, tape strips
# 0.2 mm; objects may land on them), a table-top texture made at run time (mottled, wood grain
# or a checker) in a random colour, sometimes the table's edge within 4-10 cm of the object region,
# and a random light (direction, colour, ambient/diffuse/specular), all drawn from the attempt's
# seed.  The sheets stay under 2.8 mm together, below the 4 mm above the table where the executive
# starts to see an object (twin.grasp_geometry.TABLE_TOLERANCE).
# Otherwise configs/sim.yaml: python -m twin.trial / python -m twin.mounts --config this file.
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
  extrinsics: ../calibration/T_base_camera.yaml
  noise: true                # D435 depth noise model
  # The camera's 90 x 25 x 25 mm housing at its mount is a collision body the arms avoid
  # (false: measured only; python -m twin.faults reports the clearance either way).
  housing: true
# The TCP must stay inside this box (m, base frame): from 8 mm above the table top up
# (the finger pads reach ~5 mm below the TCP).
workspace:
  min: [0.25, -0.95, -0.172]
  max: [1.10, 0.95, 0.60]
scene:                       # twin.config.SceneConfig
  finger_stiffness: 30000.0   # N/m: compliant finger pads, as configs/sim.yaml
  distractors: true          # sheets, texture, table edge and light per attempt (default false)
  max_distractors: 3         # sheets per attempt: 0 to this many
  table_edge_chance: 0.25    # chance per attempt of a table edge in the workspace crop
