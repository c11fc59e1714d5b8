"""The robot taken out of a frame: its pixels become the bare table the camera would see there.

The mask comes from ``twin.selfmask.RobotMask`` (the robot rendered at its measured joints from
the frame's camera pose).  The masked pixels get the depth of the table plane along their rays and
the table's colour, so that neither the object crop nor the network finds anything on them; the
mask travels on in the frame's metadata (``"robot_mask"``) for the grasp filter
(``twin.perception.support``).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from twin.camera import RGBDFrame
from twin.config import Intrinsics

__all__ = ["ROBOT_MASK_KEY", "remove_robot", "table_plane_depth"]

#: The frame metadata key under which :func:`remove_robot` leaves the mask.
ROBOT_MASK_KEY = "robot_mask"
#: Colour of the table when too few bare-table pixels are seen to measure it (RGB).
NEUTRAL_GREY = (128, 128, 128)
#: Fewest bare-table pixels whose median colour is taken as the table's.
MIN_TABLE_PIXELS = 200


def table_plane_depth(intr: Intrinsics, T_base_camera: np.ndarray, table_z: float) -> np.ndarray:
    """Depth (H, W, float32, m along the optical axis) at which each pixel's ray meets the
    plane z = ``table_z`` (m, base frame); 0 where it meets it behind the camera or never."""
    v, u = np.mgrid[0:intr.height, 0:intr.width]
    # Rays with unit optical-axis component: the plane parameter along one is its depth.
    d_camera = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(u.shape)], axis=-1)
    T = np.asarray(T_base_camera, dtype=float)
    dz_base = d_camera @ T[2, :3]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (table_z - T[2, 3]) / dz_base
    depth[~np.isfinite(depth) | (depth <= 0)] = 0.0
    return depth.astype(np.float32)


def remove_robot(frame: RGBDFrame, mask: np.ndarray, table_z: float, table_tolerance: float = 0.005) -> RGBDFrame:
    """A copy of ``frame`` in which the robot's pixels show the bare table.

    Args:
        frame: the capture.
        mask: (H, W) bool, True = robot (``twin.selfmask.RobotMask.render``).
        table_z: the table top's height, m, base frame.
        table_tolerance: a pixel outside the mask whose depth lies within this many metres of
            the table plane's shows the table: the median colour of those is the table's
            (``NEUTRAL_GREY`` when fewer than ``MIN_TABLE_PIXELS`` are seen).

    Returns:
        The frame with masked pixels at the table plane's depth along their rays (0 = invalid
        where the ray does not meet the plane in front of the camera) and the table's colour;
        other pixels, the intrinsics, the pose and the timestamp unchanged; the mask (a copy) in
        ``metadata["robot_mask"]``.

    Raises:
        ValueError: ``mask`` is not of the frame's (H, W).
    """
    mask = np.asarray(mask)
    if mask.shape != frame.depth.shape:
        raise ValueError(f"robot mask of shape {mask.shape} does not fit a frame of shape {frame.depth.shape}")
    mask = mask.astype(bool, copy=True)
    rgb, depth = frame.rgb.copy(), frame.depth.copy()
    if mask.any():          # (no robot in view: nothing to replace, the table's colour not needed)
        plane = table_plane_depth(frame.intrinsics, frame.T_base_camera, table_z)
        with np.errstate(invalid="ignore"):
            bare = ~mask & (plane > 0) & (np.abs(frame.depth - plane) <= table_tolerance)
        colour = (np.median(frame.rgb[bare], axis=0).round().astype(np.uint8) if bare.sum() >= MIN_TABLE_PIXELS
                  else np.array(NEUTRAL_GREY, dtype=np.uint8))
        rgb[mask] = colour
        depth[mask] = plane[mask]
    metadata = dict(frame.metadata, **{ROBOT_MASK_KEY: mask})
    return dataclasses.replace(frame, rgb=rgb, depth=depth, T_base_camera=frame.T_base_camera.copy(),
                               metadata=metadata)
