transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.31
  - 0.04
  - 0.39
  quaternion_xyzw:
  - -0.477918984028303
  - 0.8139307777823359
  - -0.2905081477635582
  - 0.15721052689620657
method: 'twin.mounts: moved mount {''index'': 2, ''translation_mm'': [60.0, 0.0, -60.0],
  ''rotation_deg'': [-2.0, 0.0, 0.0]}'
