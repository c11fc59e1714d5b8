transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.25
  - 0.04
  - 0.45
  quaternion_xyzw:
  - -0.46364114390651134
  - 0.8221476485358731
  - -0.28772019995393394
  - 0.16225664923960606
method: 'twin.mounts: moved mount {''index'': 0, ''translation_mm'': [0.0, 0.0, 0.0],
  ''rotation_deg'': [0.0, 0.0, 0.0]}'
