transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.31
  - 0.1
  - 0.51
  quaternion_xyzw:
  - -0.41694730216595954
  - 0.8596468766618549
  - -0.26387611467220096
  - 0.1324069135942277
method: 'twin.mounts: moved mount {''index'': 8, ''translation_mm'': [60.0, 60.0,
  60.0], ''rotation_deg'': [6.0, 4.0, -4.0]}'
