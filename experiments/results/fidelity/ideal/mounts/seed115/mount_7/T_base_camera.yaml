transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.19
  - -0.019999999999999997
  - 0.39
  quaternion_xyzw:
  - -0.5115790472657561
  - 0.7797251852220354
  - -0.30577633869897963
  - 0.19187585731657525
method: 'twin.mounts: moved mount {''index'': 7, ''translation_mm'': [-60.0, -60.0,
  -60.0], ''rotation_deg'': [-6.0, -4.0, 4.0]}'
