transform:
  parent: base
  child: camera_color_optical_frame
  translation:
  - 0.245
  - 0.035
  - 0.455
  quaternion_xyzw:
  - -0.4691604680212929
  - 0.8206660866782407
  - -0.2827998679287384
  - 0.16254188420758395
method: 'twin.mounts: calibration error {''index'': 7, ''translation_mm'': [-5.0,
  -5.0, 5.0], ''rotation_deg'': [-0.5, 0.5, 0.5]}'
