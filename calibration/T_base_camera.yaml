# Nominal mount of the RealSense D435 on Baxter's torso (eye-to-hand), as designed:
# 0.25 m in front of the base origin, 0.04 m to the left of the torso's centre line, 0.45 m above
# it, looking down at about 51 degrees and 31 degrees to the right onto the workspace centre
# (0.68, -0.22, -0.18).  Here the right arm's grasp motions keep about 10 cm from the camera's
# housing (python -m twin.faults, "camera clearance"); the mount above the right shoulder that
# this replaces, (0.20, -0.22, 0.45), was where the right upper elbow passes.  In the twin this is
# the ground truth; a hand-eye calibration (python -m calibration.handeye) writes the same format.
# T_base_camera maps points in the camera's optical frame (z forward, x right, y down) to the
# Baxter base frame.  Metres; quaternion order x, y, z, w.
transform:
  parent: base
  child: camera_color_optical_frame
  translation: [0.25, 0.04, 0.45]
  quaternion_xyzw: [-0.4636411439065113, 0.822147648535873, -0.28772019995393394, 0.16225664923960603]
method: design            # how the numbers were obtained
