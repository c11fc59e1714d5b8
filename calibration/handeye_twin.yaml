# Hand-eye (eye-to-hand) calibration of the torso D435: T_base_camera maps points in the
# camera's colour optical frame to the Baxter base frame.  Metres; quaternion x, y, z, w.
# Written by: python -m calibration.handeye --config configs/sim.yaml --poses 30
# residuals: per pose, corner reprojection RMS through the calibrated chain (px) and the
# board pose seen by the camera vs. given by the robot and T_tcp_target (mm, deg).
transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.2500178896899227
  - 0.03987152138635893
  - 0.4498476780025164
  quaternion_xyzw:
  - -0.46347619254396666
  - 0.8222258258742269
  - -0.287721878737787
  - 0.1623287734999311
method: shah (cv2.calibrateRobotWorldHandEye) + reprojection least squares over all
  corners (scipy, Huber 1 px)
date: '2026-12-18T01:38:45+00:00'
poses_used: 29
poses_skipped: 1
poses_unreachable: 71
skipped:
- pose: 2
  reason: 'the move was refused: TCP [0.246, 0.007, 0.239] m at setpoint 139 of 439
    would leave the workspace [0.25, -0.95, -0.172]..[1.1, 0.95, 0.6]'
reprojection_rms_px: 0.4703
residuals:
- pose: 7
  corners: 24
  reprojection_px: 0.246
  translation_mm: 0.1724
  rotation_deg: 0.14929
- pose: 18
  corners: 24
  reprojection_px: 0.3009
  translation_mm: 0.4644
  rotation_deg: 0.24429
- pose: 16
  corners: 24
  reprojection_px: 0.7795
  translation_mm: 0.8193
  rotation_deg: 0.87142
- pose: 21
  corners: 24
  reprojection_px: 0.1772
  translation_mm: 0.0367
  rotation_deg: 0.34023
- pose: 15
  corners: 24
  reprojection_px: 0.5147
  translation_mm: 0.3544
  rotation_deg: 0.11582
- pose: 12
  corners: 24
  reprojection_px: 0.2884
  translation_mm: 0.2316
  rotation_deg: 0.01101
- pose: 23
  corners: 24
  reprojection_px: 0.6328
  translation_mm: 0.468
  rotation_deg: 0.15789
- pose: 19
  corners: 21
  reprojection_px: 0.4824
  translation_mm: 0.3256
  rotation_deg: 0.09275
- pose: 17
  corners: 24
  reprojection_px: 0.6687
  translation_mm: 0.3187
  rotation_deg: 0.59625
- pose: 27
  corners: 24
  reprojection_px: 0.5366
  translation_mm: 1.623
  rotation_deg: 0.64225
- pose: 11
  corners: 24
  reprojection_px: 0.5465
  translation_mm: 0.4048
  rotation_deg: 0.04022
- pose: 28
  corners: 20
  reprojection_px: 0.6009
  translation_mm: 0.5763
  rotation_deg: 0.10876
- pose: 5
  corners: 19
  reprojection_px: 0.5703
  translation_mm: 0.4892
  rotation_deg: 0.31402
- pose: 26
  corners: 24
  reprojection_px: 0.2673
  translation_mm: 0.1707
  rotation_deg: 0.14927
- pose: 13
  corners: 22
  reprojection_px: 0.4933
  translation_mm: 0.3708
  rotation_deg: 0.22157
- pose: 0
  corners: 21
  reprojection_px: 0.4427
  translation_mm: 1.1552
  rotation_deg: 0.31381
- pose: 29
  corners: 17
  reprojection_px: 0.2769
  translation_mm: 0.1511
  rotation_deg: 0.23164
- pose: 20
  corners: 24
  reprojection_px: 0.35
  translation_mm: 0.1527
  rotation_deg: 0.08424
- pose: 4
  corners: 21
  reprojection_px: 0.2731
  translation_mm: 0.2035
  rotation_deg: 0.22532
- pose: 14
  corners: 21
  reprojection_px: 0.3023
  translation_mm: 0.1622
  rotation_deg: 0.35821
- pose: 22
  corners: 22
  reprojection_px: 0.6219
  translation_mm: 0.6681
  rotation_deg: 0.08244
- pose: 6
  corners: 19
  reprojection_px: 0.2539
  translation_mm: 0.3692
  rotation_deg: 0.2929
- pose: 1
  corners: 24
  reprojection_px: 0.3801
  translation_mm: 0.3083
  rotation_deg: 0.19753
- pose: 25
  corners: 24
  reprojection_px: 0.1829
  translation_mm: 0.1654
  rotation_deg: 0.08012
- pose: 8
  corners: 24
  reprojection_px: 0.5829
  translation_mm: 0.8481
  rotation_deg: 0.30697
- pose: 24
  corners: 24
  reprojection_px: 0.3354
  translation_mm: 0.946
  rotation_deg: 0.11424
- pose: 9
  corners: 24
  reprojection_px: 0.4524
  translation_mm: 0.5649
  rotation_deg: 0.45813
- pose: 3
  corners: 24
  reprojection_px: 0.6897
  translation_mm: 0.9849
  rotation_deg: 0.2881
- pose: 10
  corners: 24
  reprojection_px: 0.4842
  translation_mm: 1.0319
  rotation_deg: 0.19878
T_tcp_target:
  parent: right_gripper
  child: calibration_target
  translation:
  - 0.030475895961288402
  - -0.08803789439623587
  - 0.015259186222574581
  quaternion_xyzw:
  - -0.49735673818143017
  - -0.5006725048996085
  - 0.509891645688703
  - 0.49190835272431177
target:
  type: charuco
  squares:
  - 7
  - 5
  square_length: 0.025
  marker_length: 0.018
  dictionary: DICT_4X4_50
driver: sim
config: configs/sim.yaml
intrinsics: calibration/d435.yaml
twin:
  truth: calibration/T_base_camera.yaml
  T_base_camera_error_mm: 0.2001
  T_base_camera_error_deg: 0.02249
  T_tcp_target_error_mm: 0.1655
  T_tcp_target_error_deg: 0.02792
  noise:
    image_sigma_grey_levels: 2.0
    blur_sigma_px: 0.7
    tcp_position_sigma_m: 0.0002
    tcp_rotation_sigma_deg: 0.02
  mount_error:
    mm: 3.0
    deg: 1.5
  seed: 0
