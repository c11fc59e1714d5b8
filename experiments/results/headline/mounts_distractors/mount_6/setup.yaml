# twin.mounts, mount 6 (moved mount) of configs/sim_distractors.yaml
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
  extrinsics: /work/main/experiments/results/headline/mounts_distractors/mount_6/T_base_camera.yaml
  noise: true
  housing: true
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
  distractors: true
  max_distractors: 3
  table_edge_chance: 0.25
