"""Grasp candidates for one rendered scene, as image rectangles.

* Antipodal candidates: from the object's visible points (depth + segmentation, in the base
  frame), a line through a random object point along a yaw (the footprint's narrow axis with
  noise, or any yaw); the object's extent along the line within the jaw's width gives the width
  to span; the grasp is centred on that extent, opened to the width plus a margin (if the
  gripper opens that far), on the surface point at its centre.
* Random candidates: a random pixel on the object, any angle, any opening.

Only rectangles inside the image with their centre on the object's mask are kept (``labelable``).

Each becomes a :class:`twin.grasp.GraspRectangle` in the crop's pixels via
:func:`twin.grasp_geometry.table_to_image_grasp`; the attempt then executes that rectangle the way
the trial executive would (:func:`twin.grasp_geometry.image_to_table_grasp` on the noisy depth).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin import transforms as tf
from twin.camera import deproject
from twin.config import GripperConfig
from twin.grasp import GraspRectangle
from twin.grasp_geometry import JAW_WIDTH, TABLE_TOLERANCE, table_to_image_grasp


@dataclass(frozen=True)
class CandidateConfig:
    """How many candidates of each kind, and their openings.  Metres, degrees."""

    antipodal: int = 16
    random: int = 4
    narrow_axis_fraction: float = 0.5      # share of antipodal candidates near the narrow axis
    yaw_noise_deg: float = 15.0
    margin: tuple[float, float] = (0.008, 0.018)   # opening = width + margin
    min_clearance: float = 0.003           # the width must leave this much of the full opening


@dataclass(frozen=True)
class Candidate:
    """An image grasp to try; ``source`` is "antipodal" or "random"."""

    rect: GraspRectangle
    source: str


def object_points(depth: np.ndarray, mask: np.ndarray, intr, T_base_camera: np.ndarray) -> np.ndarray:
    """Base-frame points (N, 3, m) of the valid object pixels."""
    rows, cols = np.nonzero(mask & (depth > 0))
    pts = deproject(np.stack([cols, rows], axis=1).astype(float), depth[rows, cols], intr)
    return tf.apply(T_base_camera, pts)


def narrow_axis_yaw(points: np.ndarray) -> float:
    """Yaw (rad) of the footprint's narrowest horizontal direction (smallest PCA axis)."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    w, v = np.linalg.eigh(np.cov(xy.T) + 1e-12 * np.eye(2))
    return float(math.atan2(v[1, 0], v[0, 0]))


def sample_candidates(depth: np.ndarray, mask: np.ndarray, intr, T_base_camera: np.ndarray,
                      table_z: float, gripper: GripperConfig, rng: np.random.Generator,
                      config: CandidateConfig | None = None) -> list[Candidate]:
    """Candidates for one view (see the module docstring).

    Args:
        depth: (S, S) float32 perfect depth of the crop, m.
        mask: (S, S) bool object pixels.
        intr: the crop's intrinsics; T_base_camera: (4, 4) its pose, m.
        table_z: table top, m, base frame.
        gripper: the gripper's opening range.
        rng: the scene's generator.
    """
    cfg = config or CandidateConfig()
    pts = object_points(depth, mask, intr, T_base_camera)
    pts = pts[pts[:, 2] > table_z + TABLE_TOLERANCE] if len(pts) else pts
    out: list[Candidate] = []
    if len(pts) < 10:
        return out
    narrow = narrow_axis_yaw(pts)
    max_width = gripper.gap_open - cfg.min_clearance - cfg.margin[0]
    tries = 0
    while len([c for c in out if c.source == "antipodal"]) < cfg.antipodal and tries < 4 * cfg.antipodal:
        tries += 1
        if rng.random() < cfg.narrow_axis_fraction:
            yaw = narrow + math.radians(rng.normal(0.0, cfg.yaw_noise_deg))
        else:
            yaw = rng.uniform(-math.pi, math.pi)
        a = np.array([math.cos(yaw), math.sin(yaw)])
        b = np.array([-a[1], a[0]])
        seed = pts[int(rng.integers(len(pts))), :2]
        rel = pts[:, :2] - seed
        band = np.abs(rel @ b) <= JAW_WIDTH / 2
        if band.sum() < 3:
            continue
        along = rel[band] @ a
        lo, hi = float(along.min()), float(along.max())
        width = hi - lo
        if width > max_width:
            continue
        mid = seed + a * (lo + hi) / 2
        near = band.copy()
        near[band] = np.abs(along - (lo + hi) / 2) <= 0.004
        z = float(np.max(pts[near, 2])) if near.any() else float(np.max(pts[band, 2]))
        opening = min(width + rng.uniform(*cfg.margin), gripper.gap_open)
        rect = table_to_image_grasp(np.array([mid[0], mid[1], z]), yaw, opening, intr, T_base_camera)
        if labelable(rect, mask):
            out.append(Candidate(rect, "antipodal"))
    rows, cols = np.nonzero(mask)
    px_per_m = intr.fx / float(np.median(depth[mask & (depth > 0)]))
    for _ in range(cfg.random):
        k = int(rng.integers(len(rows)))
        opening_px = rng.uniform(gripper.gap_closed + 0.01, gripper.gap_open) * px_per_m
        jaw_px = JAW_WIDTH * px_per_m
        rect = GraspRectangle.from_params(float(cols[k]), float(rows[k]), rng.uniform(-math.pi / 2, math.pi / 2),
                                          opening_px, jaw_px)
        if labelable(rect, mask):
            out.append(Candidate(rect, "random"))
    return out


def labelable(rect: GraspRectangle, mask: np.ndarray) -> bool:
    """Whether a rectangle can be a label of this image: all corners inside the image and the
    centre pixel on the object's mask."""
    h, w = mask.shape
    c = rect.corners
    if c[:, 0].min() < 0 or c[:, 1].min() < 0 or c[:, 0].max() > w - 1 or c[:, 1].max() > h - 1:
        return False
    x, y = (int(round(v)) for v in rect.center)
    return bool(mask[y, x])
