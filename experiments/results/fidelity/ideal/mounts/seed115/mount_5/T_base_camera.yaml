transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.21
  - 0.0
  - 0.51
  quaternion_xyzw:
  - -0.4714975967271685
  - 0.836079035551946
  - -0.24429800606047739
  - 0.13776917952106427
method: 'twin.mounts: moved mount {''index'': 5, ''translation_mm'': [-40.0, -40.0,
  60.0], ''rotation_deg'': [0.0, 6.0, 0.0]}'
