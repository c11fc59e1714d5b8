"""Grasps only where objects can be: on something standing on the table, inside the workspace,
not on the robot.

The grasp detector asks a :class:`SupportFilter` about each candidate rectangle before ranking
(``GraspDetector.detect(frame, support=...)``); the filter looks at the surface point seen at the
rectangle's centre, found as the executive finds it (``twin.grasp_geometry.image_to_table_grasp``:
the median depth of a small window).
"""
from __future__ import annotations

import numpy as np

from twin import transforms as tf
from twin.camera import RGBDFrame, deproject, robust_depth
from twin.config import Workspace
from twin.grasp import GraspRectangle
from twin.grasp_geometry import TABLE_TOLERANCE
from twin.perception.selfmask import ROBOT_MASK_KEY

__all__ = ["SupportFilter", "CENTRE_DEPTH_RADIUS", "MASK_GROW"]

#: Half side of the window whose median depth is the centre's (pixels): that of
#: ``twin.grasp_geometry.image_to_table_grasp``, so the filter judges the point the grasp goes to.
CENTRE_DEPTH_RADIUS = 3
#: Network-input pixels the detector's search region (``SupportFilter.pixel_mask``) is grown by.
MASK_GROW = 3


class SupportFilter:
    """Says why a grasp rectangle cannot be on an object on the table, or nothing.

    Args:
        table_z: the table top's height, m, base frame.
        workspace: where objects may be (only its x and y ranges are used: the centre's surface
            lies on or just above the table); None: anywhere.
        min_height, max_height: the centre's surface must stand this high above the table, m
            (below ``min_height`` it is the table itself; above ``max_height`` it is no object
            the gripper can take, such as the robot's own arm).

    Raises:
        ValueError: ``min_height`` not below ``max_height``.
    """

    def __init__(self, table_z: float, workspace: Workspace | None = None, min_height: float = TABLE_TOLERANCE,
                 max_height: float = 0.25):
        if not min_height < max_height:
            raise ValueError(f"min_height {min_height} m must be below max_height {max_height} m")
        self.table_z = float(table_z)
        self.workspace = workspace
        self.min_height, self.max_height = float(min_height), float(max_height)

    def pixel_mask(self, frame: RGBDFrame, T_net_image: np.ndarray, shape: tuple[int, int],
                   grow: int = MASK_GROW) -> np.ndarray:
        """Where in the network's input (``shape`` pixels; ``T_net_image``: image pixels ->
        network-input pixels) a grasp centre could be: the surface seen there (the depth through
        a 5 x 5 median) stands ``min_height`` to ``max_height`` above the table, inside the
        workspace, not on the robot; grown by ``grow`` pixels, so that a peak at an object's
        border is still found and :meth:`reject` judges it as before.  (H, W) bool.

        The detector searches the Q map's peaks only there: the flat sheets, tape and texture
        on a table, the floor beyond its edge and the robot never outrank the objects."""
        import cv2
        from scipy import ndimage

        h, w = shape
        A = np.vstack([np.asarray(T_net_image, dtype=float)[:2], [0.0, 0.0, 1.0]])
        vv, uu = np.mgrid[0:h, 0:w].astype(float)
        img = np.linalg.inv(A) @ np.stack([uu.ravel(), vv.ravel(), np.ones(h * w)])
        H, W = frame.depth.shape
        xi, yi = np.round(img[0]).astype(int), np.round(img[1]).astype(int)
        inside = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
        xi, yi = np.clip(xi, 0, W - 1), np.clip(yi, 0, H - 1)
        d = np.where(np.isfinite(frame.depth) & (frame.depth > 0), frame.depth, 0.0).astype(np.float32)
        z = cv2.medianBlur(d, 5)[yi, xi].astype(float)
        ok = inside & (z > 0)
        p = tf.apply(frame.T_base_camera, deproject(np.stack([img[0], img[1]], axis=1), z, frame.intrinsics))
        height = p[:, 2] - self.table_z
        ok &= (height >= self.min_height) & (height <= self.max_height)
        if self.workspace is not None:
            lo, hi = self.workspace.min, self.workspace.max
            ok &= (p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1])
        robot = frame.metadata.get(ROBOT_MASK_KEY)
        if robot is not None:
            ok &= ~np.asarray(robot, dtype=bool)[yi, xi]
        ok = ok.reshape(h, w)
        return ndimage.binary_dilation(ok, iterations=grow) if grow > 0 and ok.any() else ok

    def centre_point(self, frame: RGBDFrame, grasp: GraspRectangle) -> np.ndarray:
        """The surface point (3, m, base frame) seen at the rectangle's centre.

        Raises:
            ValueError: no valid depth around the centre.
        """
        x, y = grasp.center
        d = np.where(np.isfinite(frame.depth), frame.depth, 0.0)
        z = robust_depth(d, x, y, radius=CENTRE_DEPTH_RADIUS)
        return tf.apply(frame.T_base_camera, deproject(np.array([x, y]), z, frame.intrinsics))

    def reject(self, frame: RGBDFrame, grasp: GraspRectangle) -> str | None:
        """Why ``grasp`` (camera-image pixels of ``frame``) is refused, or None if it is not.

        Returns one of "on the robot" (its centre pixel is in ``frame.metadata["robot_mask"]``),
        "no valid depth" (none around the centre), "not above the table: height X mm" (the
        centre's surface outside [min_height, max_height] above the table), "outside the
        workspace" (the centre's x, y outside the workspace's).
        """
        x, y = grasp.center
        mask = frame.metadata.get(ROBOT_MASK_KEY)
        if mask is not None:
            r, c = int(round(y)), int(round(x))
            if 0 <= r < mask.shape[0] and 0 <= c < mask.shape[1] and mask[r, c]:
                return "on the robot"
        try:
            p = self.centre_point(frame, grasp)
        except ValueError:
            return "no valid depth"
        height = float(p[2]) - self.table_z
        if not self.min_height <= height <= self.max_height:
            return f"not above the table: height {round(1e3 * height, 1) + 0.0:.1f} mm"   # + 0.0: no "-0.0"
        if self.workspace is not None:
            lo, hi = self.workspace.min, self.workspace.max
            if not (lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]):
                return "outside the workspace"
        return None
