# Hand-eye (eye-to-hand) calibration of the torso D435: T_base_camera maps points in the
# camera's colour optical frame to the Baxter base frame.  Metres; quaternion x, y, z, w.
# Written by: python -m calibration.handeye --config configs/sim.yaml --poses 30
# residuals: per pose, corner reprojection RMS through the calibrated chain (px) and the
# board pose seen by the camera vs. given by the robot and T_tcp_target (mm, deg).
transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.199923477110928
  - -0.22006865746559193
  - 0.4501696386004125
  quaternion_xyzw:
  - -0.6698818534978072
  - 0.6700097465409957
  - -0.22619021513293913
  - 0.22623710675423692
method: shah (cv2.calibrateRobotWorldHandEye) + reprojection least squares over all
  corners (scipy, Huber 1 px)
date: '2026-12-13T15:40:41+00:00'
poses_used: 30
poses_skipped: 0
poses_unreachable: 72
skipped: []
reprojection_rms_px: 0.4965
residuals:
- pose: 10
  corners: 24
  reprojection_px: 0.6384
  translation_mm: 0.6818
  rotation_deg: 0.21491
- pose: 16
  corners: 24
  reprojection_px: 0.3208
  translation_mm: 0.528
  rotation_deg: 0.66185
- pose: 18
  corners: 24
  reprojection_px: 0.4775
  translation_mm: 0.5881
  rotation_deg: 0.40645
- pose: 12
  corners: 24
  reprojection_px: 0.1956
  translation_mm: 0.3319
  rotation_deg: 0.52764
- pose: 22
  corners: 24
  reprojection_px: 0.4305
  translation_mm: 0.4909
  rotation_deg: 0.2409
- pose: 19
  corners: 21
  reprojection_px: 0.1991
  translation_mm: 0.341
  rotation_deg: 0.30565
- pose: 17
  corners: 24
  reprojection_px: 0.8367
  translation_mm: 0.5067
  rotation_deg: 0.4451
- pose: 26
  corners: 24
  reprojection_px: 0.6365
  translation_mm: 0.4124
  rotation_deg: 0.35743
- pose: 11
  corners: 24
  reprojection_px: 0.5928
  translation_mm: 0.5918
  rotation_deg: 0.34089
- pose: 27
  corners: 20
  reprojection_px: 0.7567
  translation_mm: 0.5309
  rotation_deg: 0.19917
- pose: 29
  corners: 24
  reprojection_px: 0.5595
  translation_mm: 0.3598
  rotation_deg: 0.4187
- pose: 23
  corners: 24
  reprojection_px: 0.4973
  translation_mm: 0.5047
  rotation_deg: 0.16252
- pose: 8
  corners: 24
  reprojection_px: 0.4017
  translation_mm: 1.079
  rotation_deg: 0.43086
- pose: 24
  corners: 24
  reprojection_px: 0.4303
  translation_mm: 0.2826
  rotation_deg: 0.03347
- pose: 2
  corners: 24
  reprojection_px: 0.482
  translation_mm: 0.3514
  rotation_deg: 0.16416
- pose: 7
  corners: 19
  reprojection_px: 0.2967
  translation_mm: 0.2589
  rotation_deg: 0.0733
- pose: 21
  corners: 22
  reprojection_px: 0.4291
  translation_mm: 0.2221
  rotation_deg: 0.1071
- pose: 14
  corners: 21
  reprojection_px: 0.3505
  translation_mm: 0.1611
  rotation_deg: 0.42931
- pose: 5
  corners: 21
  reprojection_px: 0.6651
  translation_mm: 0.4165
  rotation_deg: 0.50741
- pose: 6
  corners: 19
  reprojection_px: 0.4669
  translation_mm: 0.5944
  rotation_deg: 0.4544
- pose: 25
  corners: 24
  reprojection_px: 0.3993
  translation_mm: 0.4028
  rotation_deg: 0.18601
- pose: 13
  corners: 22
  reprojection_px: 0.348
  translation_mm: 0.2725
  rotation_deg: 0.05685
- pose: 0
  corners: 21
  reprojection_px: 0.2799
  translation_mm: 0.5879
  rotation_deg: 0.25954
- pose: 28
  corners: 17
  reprojection_px: 0.6454
  translation_mm: 0.448
  rotation_deg: 0.12867
- pose: 20
  corners: 24
  reprojection_px: 0.5178
  translation_mm: 0.4177
  rotation_deg: 0.13865
- pose: 15
  corners: 24
  reprojection_px: 0.3455
  translation_mm: 0.2377
  rotation_deg: 0.15158
- pose: 1
  corners: 22
  reprojection_px: 0.4667
  translation_mm: 0.2889
  rotation_deg: 0.1061
- pose: 4
  corners: 24
  reprojection_px: 0.5279
  translation_mm: 0.2632
  rotation_deg: 0.42551
- pose: 9
  corners: 24
  reprojection_px: 0.5347
  translation_mm: 0.558
  rotation_deg: 0.52037
- pose: 3
  corners: 20
  reprojection_px: 0.4802
  translation_mm: 0.13
  rotation_deg: 0.28398
T_tcp_target:
  parent: right_gripper
  child: calibration_target
  translation:
  - 0.030654395385269755
  - -0.08790550421353163
  - 0.015406619915605624
  quaternion_xyzw:
  - -0.497245939929166
  - -0.5005941658366011
  - 0.5101362176297015
  - 0.4918465165239856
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
  T_base_camera_error_mm: 0.1984
  T_base_camera_error_deg: 0.01598
  T_tcp_target_error_mm: 0.2101
  T_tcp_target_error_deg: 0.03059
  noise:
    image_sigma_grey_levels: 2.0
    blur_sigma_px: 0.7
    tcp_position_sigma_m: 0.0002
    tcp_rotation_sigma_deg: 0.02
  mount_error:
    mm: 3.0
    deg: 1.5
  seed: 0
