"""The perception layer: from an RGB-D frame to ranked grasp rectangles.

    crop        the workspace crop as the camera sees it
    preprocess  crop, depth filling and normalisation exactly as in training
    decode      network maps <-> grasp rectangles
    precision   bf16 or fp32, and the folded model inference runs
    selfmask    the robot's own pixels replaced by the bare table plane
    support     grasps only on objects on the table: not on the robot, inside the workspace
    detector    the grasp detector the executive calls on every frame
"""
