transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.25
  - 0.1
  - 0.45
  quaternion_xyzw:
  - -0.478063851627438
  - 0.8125290668622149
  - -0.2630607867995704
  - 0.2050621654999965
method: 'twin.mounts: moved mount {''index'': 4, ''translation_mm'': [0.0, 60.0, 0.0],
  ''rotation_deg'': [0.0, 0.0, 6.0]}'
