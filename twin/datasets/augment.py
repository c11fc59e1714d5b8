"""Training augmentation as in the paper for Cornell: random rotation, zoom and crop shift; and
the native-scale training window.

One random similarity transform per sample maps the image into the crop frame; the same matrix
warps RGB and depth (in :func:`twin.perception.preprocess.preprocess`) and maps the rectangles, so
they stay consistent by construction. :func:`sample_train_window` then picks, for training only,
a smaller square of the network input (pixels keep their size) that holds the grasps. Randomness
comes only from the ``numpy.random.Generator`` passed in.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.perception.preprocess import CropBox
from twin.grasp import rotation_about

__all__ = ["AugmentConfig", "sample_T_crop_image", "sample_train_window"]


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


def sample_train_window(rng: np.random.Generator, centres: np.ndarray, size: int,
                        side: int) -> tuple[int, int]:
    """Draw the top-left corner of a ``side`` x ``side`` training window of a ``size`` x ``size``
    network input, one that holds the grasp centres where it can.

    A centre counts as held when its nearest pixel is inside the window. One centre on the input
    (the anchor) is drawn uniformly; of the windows that hold it, those holding the most centres
    are kept and one of them is drawn uniformly. So when every centre fits in one window, the
    window holds all of them, at a uniformly random place among the ones that do; when the grasps
    span more than the window (two objects far apart), it holds the anchor's neighbourhood, and
    each object is seen in proportion to its labels. Without a centre on the input, any window.

    Args:
        rng: the generator (2 draws per call, in a fixed order).
        centres: (N, 2) grasp centres (x, y), network-input pixels; N may be 0.
        size: side of the network input, pixels.
        side: side of the window, pixels, 1 <= side <= size.

    Returns:
        (x0, y0): column and row of the window's top-left pixel; the window is
        ``[y0:y0 + side, x0:x0 + side]``.

    Raises:
        ValueError: ``side`` outside [1, size].
    """
    if not 1 <= side <= size:
        raise ValueError(f"the training window side must be in [1, {size}], got {side}")
    n_off = size - side + 1
    px = np.rint(np.asarray(centres, dtype=np.float64).reshape(-1, 2)).astype(np.int64)
    px = px[(px >= 0).all(axis=1) & (px < size).all(axis=1)]
    anchor = rng.integers(len(px)) if len(px) else None
    pick = rng.random()
    if anchor is None:
        best = np.arange(n_off * n_off)
    else:
        hist = np.zeros((size, size), dtype=np.int64)
        np.add.at(hist, (px[:, 1], px[:, 0]), 1)
        integral = np.zeros((size + 1, size + 1), dtype=np.int64)
        integral[1:, 1:] = hist.cumsum(0).cumsum(1)
        # counts[y0, x0]: centres inside the window whose top-left pixel is (x0, y0).
        counts = (integral[side:, side:] - integral[:-side, side:] - integral[side:, :-side]
                  + integral[:-side, :-side])
        ax, ay = px[anchor]
        offs = np.arange(n_off)
        holds_x = (offs <= ax) & (ax < offs + side)
        holds_y = (offs <= ay) & (ay < offs + side)
        counts = np.where(holds_y[:, None] & holds_x[None, :], counts, -1)
        best = np.flatnonzero(counts == counts.max())
    y0, x0 = divmod(int(best[min(int(pick * len(best)), len(best) - 1)]), n_off)
    return x0, y0
