"""A small procedural RGB-D grasp dataset for fast tests and overfitting checks.

Each image shows one or a few elongated boxes lying on a flat table, seen from straight above:
depth = table distance minus the box height on the box footprint; RGB = a table colour with a
little noise and a flat colour per box. Ground truth: rectangles across each box's short axis
(opening = box width + 2 x margin, so the fingers clear the box) at several positions along its
long axis. Image ``i`` is generated from ``numpy.random.default_rng([seed, i])``: any image can be
produced alone, in any order, with the same result; nothing is cached or written.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.datasets.base import RawSample, SampleSource
from twin.perception.decode import rectangle_mask
from twin.grasp import GraspRectangle, clip_convex_polygon, polygon_area

__all__ = ["SyntheticConfig", "SyntheticSource"]


@dataclass(frozen=True)
class SyntheticConfig:
    """Scene parameters (pixels unless stated).

    Attributes:
        n_images: number of images.
        image_size: (H, W) of each image.
        n_boxes: (min, max) boxes per image, inclusive.
        box_length: (min, max) long side.
        box_width: (min, max) short side.
        box_height_m: (min, max) box height, metres.
        table_depth_m: camera-to-table distance, metres.
        grasps_per_box: ground-truth rectangles per box, spread along its long axis.
        margin: finger clearance on each side of the box, so opening = width + 2 margin.
        jaw_fraction: jaw width as a fraction of the box width.
        depth_noise_m: std of Gaussian depth noise, metres (0 = noise-free).
    """

    n_images: int = 64
    image_size: tuple[int, int] = (224, 224)
    n_boxes: tuple[int, int] = (1, 1)
    box_length: tuple[float, float] = (70.0, 120.0)
    box_width: tuple[float, float] = (16.0, 28.0)
    box_height_m: tuple[float, float] = (0.03, 0.08)
    table_depth_m: float = 0.75
    grasps_per_box: int = 3
    margin: float = 8.0
    jaw_fraction: float = 0.6
    depth_noise_m: float = 0.0

    def __post_init__(self) -> None:
        if self.n_images < 1 or self.n_boxes[0] < 1 or self.n_boxes[1] < self.n_boxes[0]:
            raise ValueError("need n_images >= 1 and 1 <= n_boxes[0] <= n_boxes[1]")
        if self.grasps_per_box < 1:
            raise ValueError("grasps_per_box must be >= 1")


class SyntheticSource(SampleSource):
    """Procedural scenes; every image is its own object ("scene00012")."""

    kind = "synthetic"

    def __init__(self, config: SyntheticConfig = SyntheticConfig(), seed: int = 0):
        self.config = config
        self.seed = int(seed)
        self._names = [f"scene{i:05d}" for i in range(config.n_images)]

    @property
    def names(self) -> list[str]:
        return self._names

    def object_id(self, i: int) -> str:
        return self._names[i]

    def image_shape(self, i: int) -> tuple[int, int]:
        return tuple(self.config.image_size)

    def load_rectangles(self, i: int) -> list[GraspRectangle]:
        return self.load(i).rectangles

    def load(self, i: int) -> RawSample:
        if not 0 <= i < len(self._names):
            raise IndexError(f"synthetic image {i} out of range 0..{len(self._names) - 1}")
        cfg = self.config
        rng = np.random.default_rng([self.seed, i])
        h, w = cfg.image_size
        table = rng.uniform(120, 200) + rng.uniform(-25, 25, size=3)
        rgb = np.clip(table + rng.normal(0.0, 4.0, size=(h, w, 3)), 0, 255)
        depth = np.full((h, w), cfg.table_depth_m, dtype=np.float64)
        rects: list[GraspRectangle] = []
        footprints: list[np.ndarray] = []
        n_boxes = int(rng.integers(cfg.n_boxes[0], cfg.n_boxes[1] + 1))
        for _ in range(n_boxes):
            for _attempt in range(50):
                length = rng.uniform(*cfg.box_length)
                width = rng.uniform(*cfg.box_width)
                theta = rng.uniform(-math.pi / 2, math.pi / 2)  # long-axis direction
                reach = 0.5 * math.hypot(length, width + 2 * cfg.margin) + 2
                if 2 * reach >= min(h, w):
                    raise ValueError(f"boxes up to {cfg.box_length[1]} px do not fit a {h}x{w} image")
                cx = rng.uniform(reach, w - reach)
                cy = rng.uniform(reach, h - reach)
                box = GraspRectangle.from_params(cx, cy, theta, length, width)
                # Keep boxes apart by the finger margin so every grasp is collision-free.
                keep_out = GraspRectangle.from_params(cx, cy, theta, length + 2 * cfg.margin,
                                                      width + 2 * cfg.margin)
                if all(abs(polygon_area(clip_convex_polygon(keep_out.corners, f))) == 0.0
                       for f in footprints):
                    break
            else:
                continue  # no room left for this box; the image gets fewer boxes
            footprints.append(keep_out.corners)
            m = rectangle_mask(box, (h, w))
            depth[m] = cfg.table_depth_m - rng.uniform(*cfg.box_height_m)
            rgb[m] = rng.uniform(20, 235, size=3)
            k = cfg.grasps_per_box
            offsets = np.linspace(-0.3, 0.3, k) * length if k > 1 else np.zeros(1)
            for t in offsets:
                gx = cx + t * math.cos(theta)
                gy = cy - t * math.sin(theta)
                rects.append(GraspRectangle.from_params(
                    gx, gy, theta + math.pi / 2, width + 2 * cfg.margin, cfg.jaw_fraction * width))
        if cfg.depth_noise_m > 0:
            depth += rng.normal(0.0, cfg.depth_noise_m, size=depth.shape)
        return RawSample(rgb.astype(np.uint8), depth.astype(np.float32), rects, self._names[i],
                         self.object_id(i))
