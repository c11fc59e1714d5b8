# The ideal twin, for comparison with configs/sim.yaml (Baxter as it is): the same setup, the
# fidelity profile "ideal" (the exact wrench, independent fingers, a stiff arm, the robot file's
# finger friction, no D435 artefacts).  tests/test_fidelity.py checks it differs from sim.yaml only there.
# The twin: simulated Baxter and D435 in PyBullet.  Paths are relative to this file.
# To run the same executive on the real robot, use configs/real.yaml instead.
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
scene:                       # overrides of twin.sim.world.SceneConfig (table, object region, time step)
  finger_stiffness: 30000.0   # N/m: compliant finger pads (a real pad gives ~0.7 mm under 20 N), so the
                              # guard reads a contact force, not a rigid-contact spike
  freeze_parked: true         # the other arm and the head stand exactly still until commanded (no motors
                              # in the solver: faster); false: their motors hold them, sagging a little
  weld_parked: true           # in the trial's twin, which commands the grasping arm alone, they are fixed
                              # joints instead (fewer in the solver: faster still); a command to move them
                              # is refused; false: frozen (or held) as above
  merge_fixed_links: true     # the robot's fixed-joint links folded into their parents, same masses and
                              # shapes (a faster physics step); false: Baxter's URDF link by link
  robotless_picture: true     # frames the robot cannot change (none of it in view, no shadow of it seen)
                              # rendered without it: the same frames, faster; false: always with it
# How much of Baxter as it is the twin plays (twin.fidelity): "baxter" models the endpoint wrench
# Baxter estimates from its joint torques (bias, noise, drift, payload, 100 Hz, a cycle late), the
# gripper's coupled fingers, the arm's lag and joint noise, the pads' friction per material, the
# D435's invalid pixels and 1 mm steps; "ideal" is the exact twin, for comparison.  Items can be
# overridden or switched off, e.g. {profile: baxter, wrench: {noise_force: 2.0}, gripper: off}.
fidelity:
  profile: ideal
