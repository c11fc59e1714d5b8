"""Training augmentation as in the paper for Cornell: random rotation, zoom and crop shift.

One random similarity transform per sample maps the image into the crop frame; the same matrix
warps RGB and depth (in :func:`twin.perception.preprocess.preprocess`) and maps the rectangles, so
they stay consistent by construction. Randomness comes only from the ``numpy.random.Generator``
passed in.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.perception.preprocess import CropBox
from twin.grasp import rotation_about

__all__ = ["AugmentConfig", "sample_T_crop_image"]


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the random transform.

    Attributes:
        max_rotation_deg: rotation uniform in [-max, +max] degrees (180 = any orientation).
        zoom_range: (min, max) fraction of the crop side that is kept, uniform; < 1 zooms in
            (GR-ConvNet used 0.5 .. 1.0).
        max_shift: crop centre shift, uniform in [-max, +max] x crop side, independently in x and y.
    """

    max_rotation_deg: float = 180.0
    zoom_range: tuple[float, float] = (0.5, 1.0)
    max_shift: float = 0.1

    def __post_init__(self) -> None:
        lo, hi = self.zoom_range
        if not (0 < lo <= hi):
            raise ValueError(f"zoom_range must satisfy 0 < min <= max, got {self.zoom_range}")
        if self.max_rotation_deg < 0 or self.max_shift < 0:
            raise ValueError("max_rotation_deg and max_shift must be >= 0")


def sample_T_crop_image(rng: np.random.Generator, box: CropBox, config: AugmentConfig) -> np.ndarray:
    """Draw one augmentation: a (3, 3) affine from image pixels to the box's side x side crop frame.

    The crop frame shows the image rotated by phi (counter-clockwise as displayed) about the shifted
    crop centre and magnified by 1 / zoom, so rectangle angles grow by phi and sizes by 1 / zoom.

    Args:
        rng: the generator all randomness is drawn from (3 draws per call, in a fixed order).
        box: the un-augmented crop box, image pixels.
        config: the ranges.
    """
    phi = math.radians(rng.uniform(-config.max_rotation_deg, config.max_rotation_deg))
    zoom = rng.uniform(*config.zoom_range)
    shift = rng.uniform(-config.max_shift, config.max_shift, size=2) * box.side
    cx, cy = box.center
    src_c = np.array([cx + shift[0], cy + shift[1]])
    dst_c = (box.side - 1) / 2.0
    # image -> rotate about the (shifted) crop centre -> scale about it -> move it to the frame centre
    T_rot = rotation_about(phi, src_c)
    T_zoom = np.array([[1 / zoom, 0, (1 - 1 / zoom) * src_c[0]],
                       [0, 1 / zoom, (1 - 1 / zoom) * src_c[1]],
                       [0, 0, 1.0]])
    T_move = np.array([[1, 0, dst_c - src_c[0]], [0, 1, dst_c - src_c[1]], [0, 0, 1.0]])
    return T_move @ T_zoom @ T_rot
