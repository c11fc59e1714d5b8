transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.25
  - -0.019999999999999997
  - 0.45
  quaternion_xyzw:
  - -0.44794762803743765
  - 0.8295127806516764
  - -0.31159099203940965
  - 0.11900639878197125
method: 'twin.mounts: moved mount {''index'': 3, ''translation_mm'': [0.0, -60.0,
  0.0], ''rotation_deg'': [0.0, 0.0, -6.0]}'
