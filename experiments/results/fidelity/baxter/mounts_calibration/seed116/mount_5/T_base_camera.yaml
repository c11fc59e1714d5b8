transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.25
  - 0.04
  - 0.45
  quaternion_xyzw:
  - -0.46434470632112257
  - 0.8233952345026773
  - -0.28413017659671114
  - 0.16023209496525145
method: 'twin.mounts: calibration error {''index'': 5, ''translation_mm'': [0.0, 0.0,
  0.0], ''rotation_deg'': [0.0, 0.5, 0.0]}'
