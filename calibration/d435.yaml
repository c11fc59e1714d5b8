# Intel RealSense D435 colour stream at 640x480 (depth aligned to colour).
# Pixels: u = column, v = row, origin at the top-left pixel centre.  Metres.
camera: realsense_d435
frame: camera_color_optical_frame     # z forward, x right, y down
intrinsics:
  width: 640
  height: 480
  fx: 614.0
  fy: 614.0
  cx: 317.0
  cy: 249.0
  depth_min: 0.11      # m, closest valid depth
  depth_max: 3.0       # m, far clipping of the simulated depth
# D435 stereo depth error: RMS = Z^2 * subpixel / (focal_px * baseline), plus invalid pixels at
# depth discontinuities and z16 quantisation.  Used by the twin only.
depth_noise:
  enabled: true
  baseline: 0.050
  subpixel: 0.08
  focal_px: 383.0
  edge_dropout: 0.5
  edge_threshold: 0.02
  quantisation: 0.001
