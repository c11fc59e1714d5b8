transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.25
  - 0.04
  - 0.45
  quaternion_xyzw:
  - -0.4600494459086943
  - 0.8241628319908069
  - -0.28700948512086116
  - 0.16351051689311738
method: 'twin.mounts: calibration error {''index'': 4, ''translation_mm'': [0.0, 0.0,
  0.0], ''rotation_deg'': [0.5, 0.0, 0.0]}'
