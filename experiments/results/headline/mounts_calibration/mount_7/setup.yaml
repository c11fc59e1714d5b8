# twin.mounts, mount 7 (calibration error) of /work/main/configs/sim.yaml
robot: /work/main/robots/baxter.yaml
driver:
  type: sim
  arm: right
  speed_scale: 1.0
  rate_hz: 100
executive:
  guard_force: 15
  touch_retries: 3
  second_tries: 1
  recoveries:
    touch_reaim: true
    centring: true
    side_push: true
    next_candidate: true
    look_again: true
    turn_after_empty_close: true
  shake_amplitude: 0.02
  shake_moves: 4
camera:
  type: sim
  intrinsics: /work/main/calibration/d435.yaml
  extrinsics: /work/main/experiments/results/headline/mounts_calibration/mount_7/T_base_camera.yaml
  noise: true
  housing: true
  true_extrinsics: /work/main/calibration/T_base_camera.yaml
workspace:
  min:
  - 0.25
  - -0.95
  - -0.172
  max:
  - 1.1
  - 0.95
  - 0.6
scene:
  finger_stiffness: 30000.0
  freeze_parked: true
  weld_parked: true
  merge_fixed_links: true
  robotless_picture: true
fidelity:
  profile: baxter
