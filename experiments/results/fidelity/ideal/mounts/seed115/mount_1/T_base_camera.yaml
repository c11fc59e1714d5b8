transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.19
  - 0.09
  - 0.5
  quaternion_xyzw:
  - -0.44196094916902745
  - 0.8340026293277594
  - -0.2833742215076282
  - 0.16973268473968692
method: 'twin.mounts: moved mount {''index'': 1, ''translation_mm'': [-60.0, 50.0,
  50.0], ''rotation_deg'': [3.0, 0.0, 0.0]}'
