transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.255
  - 0.045
  - 0.455
  quaternion_xyzw:
  - -0.4580592570792951
  - 0.8236170407646628
  - -0.29260426992552696
  - 0.1619241439297221
method: 'twin.mounts: calibration error {''index'': 8, ''translation_mm'': [5.0, 5.0,
  5.0], ''rotation_deg'': [0.5, -0.5, -0.5]}'
