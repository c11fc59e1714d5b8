"""Camera calibration files and the hand-eye calibration procedure.

* ``calibration.target``: the ChArUco board, its detection, and the board in the twin.
* ``calibration.poses``: where the board goes in front of the camera and the arm moves there.
* ``calibration.collect``: visiting the poses and keeping what the robot and the camera saw.
* ``calibration.solve``: ``T_base_camera`` and ``T_tcp_target`` from the samples; the result file.
* ``calibration.rig``: the driver to calibrate, and the twin-only world, truth and noise.
* ``calibration.handeye``: the command line (``python -m calibration.handeye``).
* ``calibration.errors``: what the procedure raises.
"""
