"""Camera calibration files and the hand-eye calibration procedure."""
