"""Image grasps <-> top-down grasps on the table: the one rule shared by data generation, the
label check and the trial executive, so a rectangle means the same gripper motion everywhere.

An image grasp is a :class:`twin.grasp.GraspRectangle` in the pixels of a pinhole image with
intrinsics ``intr`` (a crop is a pinhole image too: see :func:`crop_intrinsics`) and a depth image
in metres.  A table grasp is a :class:`TableGrasp`: the TCP position in the robot base frame, the
closing direction as a yaw about base z, and the finger opening (pad gap, m).

Rules:

* Centre: the surface point seen at the rectangle's centre pixel (median depth of a small window),
  so the gripper goes where the network saw the object, not along the oblique camera ray.
* Closing direction and opening: the rays through the two ends of the opening edge meet the
  horizontal plane through that surface point; the segment between them, projected on the table,
  gives the yaw and the opening in metres.
* Height (:func:`grasp_height`): the TCP (between the finger tips) descends to the object's
  mid-height, measured as the 90th percentile of the heights seen inside the rectangle, but never
  lower than ``MIN_TCP_CLEARANCE`` above the table (the finger pads reach 5 mm below the TCP).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin import transforms as tf
from twin.camera import deproject, project, robust_depth
from twin.config import Intrinsics
from twin.grasp import GraspRectangle

#: Width of the contact of Baxter's half-round finger tips (cylinders of 8 mm radius), m: the jaw
#: size of the rectangles the twin writes.
JAW_WIDTH = 0.016
#: Lowest TCP height above the table top, m: the narrow finger pads end 5.3 mm below the TCP.
MIN_TCP_CLEARANCE = 0.010
#: Fraction of the object's height (above the table) at which the TCP stops.
GRASP_DEPTH_FRACTION = 0.5
#: Heights below this above the table count as table, not object, m.
TABLE_TOLERANCE = 0.004


@dataclass(frozen=True)
class TableGrasp:
    """A top-down grasp, robot base frame.

    Attributes:
        position: (3,) float64, TCP position at the grasp, m.
        yaw: direction the fingers close along, rad about base z (the TCP y axis).
        opening: pad gap to open to before the descent, m.
        top_z: highest object point seen in the grasp's rectangle, m (base frame z).
    """

    position: np.ndarray
    yaw: float
    opening: float
    top_z: float

    def T_base_tcp(self) -> np.ndarray:
        """TCP pose (4x4, m): approach (TCP z) down, fingers closing along ``yaw``."""
        y = np.array([math.cos(self.yaw), math.sin(self.yaw), 0.0])
        z = np.array([0.0, 0.0, -1.0])
        return tf.make(np.stack([np.cross(y, z), y, z], axis=1), self.position)


def grasp_height(top_z: float, table_z: float, clearance: float = MIN_TCP_CLEARANCE,
                 fraction: float = GRASP_DEPTH_FRACTION) -> float:
    """TCP height (m, base frame) for an object whose top is at ``top_z`` over a table top at
    ``table_z``: ``fraction`` of the object's height, at least ``clearance`` above the table."""
    return float(table_z + max(clearance, fraction * (top_z - table_z)))


def crop_intrinsics(intr: Intrinsics, u0: int, v0: int, side: int) -> Intrinsics:
    """Intrinsics of the square crop ``(u0, v0, side)`` of an image (pixels): the same camera
    with the principal point shifted."""
    return Intrinsics(width=side, height=side, fx=intr.fx, fy=intr.fy, cx=intr.cx - u0,
                      cy=intr.cy - v0, depth_min=intr.depth_min, depth_max=intr.depth_max)


def _ray_plane(uv: np.ndarray, z: float, intr: Intrinsics, T_base_camera: np.ndarray) -> np.ndarray:
    """Base-frame points where the rays through pixels ``uv`` ((N, 2)) meet the plane ``z``."""
    d_camera = deproject(np.atleast_2d(uv), 1.0, intr)
    origin = T_base_camera[:3, 3]
    d_base = d_camera @ T_base_camera[:3, :3].T
    if np.any(np.abs(d_base[:, 2]) < 1e-9):
        raise ValueError("a pixel ray is parallel to the table plane")
    s = (z - origin[2]) / d_base[:, 2]
    return origin + s[:, None] * d_base


def rectangle_pixels(rect: GraspRectangle, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Integer pixel coordinates (rows, cols) inside ``rect``, clipped to an image of ``shape``."""
    c = rect.corners
    x0, x1 = int(max(math.floor(c[:, 0].min()), 0)), int(min(math.ceil(c[:, 0].max()), shape[1] - 1))
    y0, y1 = int(max(math.floor(c[:, 1].min()), 0)), int(min(math.ceil(c[:, 1].max()), shape[0] - 1))
    if x1 < x0 or y1 < y0:
        return np.zeros(0, int), np.zeros(0, int)
    yy, xx = np.mgrid[y0:y1 + 1, x0:x1 + 1]
    p = np.stack([xx.ravel(), yy.ravel()], axis=1).astype(float) - np.array(rect.center)
    u = np.array([math.cos(rect.angle), -math.sin(rect.angle)])
    v = np.array([math.sin(rect.angle), math.cos(rect.angle)])
    inside = (np.abs(p @ u) <= rect.opening / 2) & (np.abs(p @ v) <= rect.jaw / 2)
    return yy.ravel()[inside], xx.ravel()[inside]


def object_top_z(rect: GraspRectangle, depth: np.ndarray, intr: Intrinsics, T_base_camera: np.ndarray,
                 table_z: float) -> float:
    """Height (m, base z) of the object under ``rect``: the 90th percentile of the heights of
    valid depth pixels inside it that stand above the table; ``table_z`` if none does."""
    rows, cols = rectangle_pixels(rect, depth.shape)
    d = depth[rows, cols]
    ok = np.isfinite(d) & (d > 0)
    if not ok.any():
        return float(table_z)
    p_base = tf.apply(T_base_camera, deproject(np.stack([cols[ok], rows[ok]], axis=1), d[ok], intr))
    z = p_base[:, 2]
    z = z[z > table_z + TABLE_TOLERANCE]
    return float(np.percentile(z, 90)) if z.size else float(table_z)


def image_to_table_grasp(rect: GraspRectangle, depth: np.ndarray, intr: Intrinsics,
                         T_base_camera: np.ndarray, table_z: float) -> TableGrasp:
    """The top-down grasp that an image rectangle stands for (rules in the module docstring).

    Args:
        rect: the grasp in the pixels of the image ``depth`` belongs to.
        depth: (H, W) float32 depth, m; 0, negative or NaN = invalid.
        intr: that image's intrinsics.
        T_base_camera: (4, 4) camera optical frame -> base, m.
        table_z: table top height, m, base frame.

    Raises:
        ValueError: no valid depth around the rectangle's centre.
    """
    x, y = rect.center
    d = np.where(np.isfinite(depth), depth, 0.0)
    z_c = robust_depth(d, x, y, radius=3)
    p_surface = tf.apply(T_base_camera, deproject(np.array([x, y]), z_c, intr))
    u = np.array([math.cos(rect.angle), -math.sin(rect.angle)])
    ends = np.array([x, y]) + np.outer([-0.5, 0.5], rect.opening * u)
    q = _ray_plane(ends, float(p_surface[2]), intr, T_base_camera)
    axis = q[1, :2] - q[0, :2]
    top = object_top_z(rect, d, intr, T_base_camera, table_z)
    top = max(top, float(p_surface[2])) if p_surface[2] > table_z + TABLE_TOLERANCE else top
    position = np.array([p_surface[0], p_surface[1], grasp_height(top, table_z)])
    return TableGrasp(position=position, yaw=float(math.atan2(axis[1], axis[0])),
                      opening=float(np.linalg.norm(axis)), top_z=top)


def table_to_image_grasp(centre_base: np.ndarray, yaw: float, opening: float, intr: Intrinsics,
                         T_base_camera: np.ndarray, jaw: float = JAW_WIDTH) -> GraspRectangle:
    """The image rectangle of a grasp centred on the surface point ``centre_base`` (m, base frame)
    closing along ``yaw`` (rad) with an ``opening`` and a ``jaw`` (m): its centre is the pixel of
    that point, its opening edge the image of the opening segment, its jaw the image length of
    the jaw segment (the inverse of :func:`image_to_table_grasp` up to perspective)."""
    c = np.asarray(centre_base, dtype=float)
    a = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    pts = np.stack([c, c - 0.5 * opening * a, c + 0.5 * opening * a, c - 0.5 * jaw * b, c + 0.5 * jaw * b])
    uv = project(tf.apply(tf.inv(T_base_camera), pts), intr)
    e = uv[2] - uv[1]
    angle = math.atan2(-e[1], e[0])
    return GraspRectangle.from_params(uv[0, 0], uv[0, 1], angle, float(np.linalg.norm(e)),
                                      float(np.linalg.norm(uv[4] - uv[3])))
