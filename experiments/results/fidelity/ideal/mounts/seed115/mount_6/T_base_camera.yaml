transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.29
  - 0.08
  - 0.41000000000000003
  quaternion_xyzw:
  - -0.45451388293770717
  - 0.8059628119619457
  - -0.3303537727785027
  - 0.1862993847609035
method: 'twin.mounts: moved mount {''index'': 6, ''translation_mm'': [40.0, 40.0,
  -40.0], ''rotation_deg'': [0.0, -6.0, 0.0]}'
