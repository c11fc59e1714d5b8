# Nominal mount of the RealSense D435 on Baxter's torso (eye-to-hand), as designed:
# 0.20 m in front of the base origin, 0.22 m to the right (above the right arm's workspace),
# 0.45 m above it, looking straight ahead and down at about 53 degrees onto the workspace centre
# (0.68, -0.22, -0.18).  In the twin this is the
# ground truth; a hand-eye calibration (python -m calibration.handeye) writes the same format.
# T_base_camera maps points in the camera's optical frame (z forward, x right, y down) to the
# Baxter base frame.  Metres; quaternion order x, y, z, w.
transform:
  parent: base
  child: camera_color_optical_frame
  translation: [0.20, -0.22, 0.45]
  quaternion_xyzw: [0.6699686037480597, -0.6699686037480597, 0.22614612530811867, -0.22614612530811867]
method: design            # how the numbers were obtained
