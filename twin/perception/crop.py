"""From camera frames to network inputs: the workspace crop shared by data generation,
training on twin data and the grasp executive."""
from __future__ import annotations

import numpy as np

from twin import transforms as tf
from twin.camera import project
from twin.config import Intrinsics


def workspace_crop(intr: Intrinsics, T_base_camera: np.ndarray, x_range, y_range, table_z: float,
                   margin: float = 0.04) -> tuple[int, int, int]:
    """Square pixel box ``(u0, v0, side)`` around the object region as the camera sees it.

    The corners of the region ``x_range`` x ``y_range`` (m, base frame), grown by ``margin`` (m),
    are projected at the table height ``table_z`` (m, base frame); the box is the square around
    their bounding box, centred on it, kept inside the image.
    """
    xs = (x_range[0] - margin, x_range[1] + margin)
    ys = (y_range[0] - margin, y_range[1] + margin)
    corners = np.array([[x, y, table_z] for x in xs for y in ys])
    uv = project(tf.apply(tf.inv(T_base_camera), corners), intr)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    side = int(np.ceil(max(hi - lo)))
    side = min(side, intr.width, intr.height)
    cu, cv = (lo + hi) / 2
    u0 = int(np.clip(round(cu - side / 2), 0, intr.width - side))
    v0 = int(np.clip(round(cv - side / 2), 0, intr.height - side))
    return u0, v0, side
