transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.25
  - 0.04
  - 0.45
  quaternion_xyzw:
  - -0.46238131815711536
  - 0.8228477982269482
  - -0.2897404707729981
  - 0.15866782020496012
method: 'twin.mounts: calibration error {''index'': 6, ''translation_mm'': [0.0, 0.0,
  0.0], ''rotation_deg'': [0.0, 0.0, -0.5]}'
