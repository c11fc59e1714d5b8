"""Network maps <-> grasps: training targets from rectangles, and grasps from predicted maps.

The four maps, in this channel order everywhere (targets, network heads, decoding):

    0  pos    grasp quality Q in [0, 1]
    1  cos    cos(2 theta)
    2  sin    sin(2 theta)
    3  width  gripper opening / WIDTH_NORM, the opening in network-input pixels

``theta`` follows :mod:`twin.grasp` (radians, counter-clockwise as displayed). Doubling the angle
makes theta and theta + pi the same point on the (cos, sin) circle, as they are the same grasp.

Width unit: the width map holds the opening in *network-input pixels* divided by
:data:`WIDTH_NORM`. :func:`make_targets` divides by it and :func:`decode` multiplies by it, the same
constant in both directions. (The public GR-ConvNet divided by 112 in training and multiplied by 150
when decoding, so its widths came out ~1.34x too large.)
"""
from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np
from scipy import ndimage

from twin.grasp import GraspRectangle

__all__ = [
    "WIDTH_NORM",
    "NET_SIZE",
    "JAW_RATIO",
    "make_targets",
    "decode",
    "decode_maps",
    "find_peaks",
    "to_image_pixels",
    "rectangle_mask",
]

#: Network-input pixels per unit of the width map: width_map = opening_px / WIDTH_NORM.
WIDTH_NORM = 150.0
#: Side of the square network input, pixels.
NET_SIZE = 224
#: Decoded jaw width as a fraction of the decoded opening (the networks do not predict the jaw;
#: GR-ConvNet uses opening / 2 as well). It only affects the rectangle metric's IoU.
JAW_RATIO = 0.5


def rectangle_mask(
    rect: GraspRectangle, shape: tuple[int, int], opening_fraction: float = 1.0
) -> np.ndarray:
    """Boolean (H, W) mask of the pixels whose centres lie in a rectangle.

    Args:
        rect: rectangle in the pixel frame of the mask.
        shape: (H, W) of the mask.
        opening_fraction: keep only this central fraction of the rectangle along its opening
            (1/3 gives the GR-ConvNet "compact" area); the full jaw width is always kept.

    The rectangle is taken as centre, angle, opening and jaw (a hand-drawn Cornell quadrilateral is
    treated as its fitted rectangle). At least the pixel at the centre is set when the centre lies in
    the image, so that a tiny rectangle still leaves a mark.
    """
    h, w = shape
    mask = np.zeros((h, w), dtype=bool)
    cx, cy = rect.center
    th = rect.angle
    half_u = 0.5 * rect.opening * opening_fraction
    half_v = 0.5 * rect.jaw
    ux, uy = math.cos(th), -math.sin(th)  # opening direction in (x, y) pixels
    vx, vy = -uy, ux                      # jaw direction
    # Bounding box of the (possibly shrunk) rectangle, clipped to the image.
    ext_x = abs(ux) * half_u + abs(vx) * half_v
    ext_y = abs(uy) * half_u + abs(vy) * half_v
    x0, x1 = max(int(math.floor(cx - ext_x)), 0), min(int(math.ceil(cx + ext_x)), w - 1)
    y0, y1 = max(int(math.floor(cy - ext_y)), 0), min(int(math.ceil(cy + ext_y)), h - 1)
    if x0 <= x1 and y0 <= y1:
        xs = np.arange(x0, x1 + 1, dtype=np.float64) - cx
        ys = np.arange(y0, y1 + 1, dtype=np.float64)[:, None] - cy
        du = xs * ux + ys * uy
        dv = xs * vx + ys * vy
        # A small tolerance so that pixel centres exactly on an edge count as inside.
        mask[y0:y1 + 1, x0:x1 + 1] = (np.abs(du) <= half_u + 1e-9) & (np.abs(dv) <= half_v + 1e-9)
    ic, ir = int(round(cx)), int(round(cy))
    if 0 <= ir < h and 0 <= ic < w:
        mask[ir, ic] = True
    return mask


def make_targets(
    rects: Iterable[GraspRectangle], shape: tuple[int, int] = (NET_SIZE, NET_SIZE)
) -> np.ndarray:
    """Training targets for one image.

    Args:
        rects: ground-truth rectangles in network-input pixels.
        shape: (H, W) of the maps.

    Returns:
        (4, H, W) float32: pos = 1 in the central third (along the opening, full jaw width) of each
        rectangle, 0 elsewhere; cos(2 theta), sin(2 theta) and opening / WIDTH_NORM inside those
        areas and 0 elsewhere. Where areas overlap the later rectangle wins (as in GR-ConvNet).
        The angle maps are 0, not cos(0) = 1, outside grasps, so that Gaussian smoothing while
        decoding shrinks (cos, sin) towards the origin without turning its direction.
    """
    h, w = shape
    out = np.zeros((4, h, w), dtype=np.float32)
    for r in rects:
        m = rectangle_mask(r, (h, w), opening_fraction=1.0 / 3.0)
        out[0][m] = 1.0
        out[1][m] = math.cos(2.0 * r.angle)
        out[2][m] = math.sin(2.0 * r.angle)
        out[3][m] = r.opening / WIDTH_NORM
    return out


def _as_map(a, name: str) -> np.ndarray:
    """A 2-D float64 numpy view of a map given as numpy array or torch tensor ((H,W), (1,H,W), ...)."""
    if hasattr(a, "detach"):  # torch tensor, without importing torch here
        a = a.detach().float().cpu().numpy()
    a = np.asarray(a, dtype=np.float64)
    a = np.squeeze(a)
    if a.ndim != 2:
        raise ValueError(f"{name} map must be 2-D after squeezing, got shape {a.shape}")
    return a


def find_peaks(
    q: np.ndarray,
    n: int = 5,
    min_distance: int = 20,
    threshold: float = 0.2,
    rel_tol: float = 0.05,
) -> list[tuple[float, float, float]]:
    """Peaks of a 2-D quality map, best first.

    A candidate is a pixel that is the maximum of the (2 min_distance + 1)^2 window around it and
    strictly above ``threshold``. A wide grasp area gives a flat-topped (or ridge-shaped) Q after
    smoothing, and its maximum pixel is then an arbitrary point of that top, possibly far from the
    grasp centre. So a peak is the connected *top* around a candidate -- the pixels within
    ``rel_tol`` (relative) of the candidate's value -- and it is placed at the top's centroid
    (snapped onto the top's nearest pixel if the top is not convex). Candidates lying on an already
    found top are skipped, and peaks closer than ``min_distance`` (Chebyshev) to a better one are
    dropped. Peaks at the image border are allowed (skimage's ``peak_local_max`` excludes them by
    default; a grasp near the crop edge is still a grasp).

    Returns:
        Up to ``n`` tuples (row, column, value): sub-pixel position in pixels and the map value at
        the candidate pixel.
    """
    q = np.asarray(q, dtype=np.float64)
    size = 2 * int(min_distance) + 1
    mx = ndimage.maximum_filter(q, size=size, mode="constant", cval=-np.inf)
    cand = np.argwhere((q == mx) & (q > threshold))
    if len(cand) == 0:
        return []
    vals = q[cand[:, 0], cand[:, 1]]
    order = np.lexsort((cand[:, 1], cand[:, 0], -vals))
    consumed = np.zeros(q.shape, dtype=bool)
    peaks: list[tuple[float, float, float]] = []
    for k in order:
        r, c = int(cand[k, 0]), int(cand[k, 1])
        if consumed[r, c]:
            continue
        v = float(q[r, c])
        labels, _ = ndimage.label(q >= v - rel_tol * abs(v))
        top = labels == labels[r, c]
        consumed |= top
        ys, xs = np.nonzero(top)
        pr, pc = float(ys.mean()), float(xs.mean())
        ir, ic = int(round(pr)), int(round(pc))
        if not top[ir, ic]:
            j = int(np.argmin((ys - pr) ** 2 + (xs - pc) ** 2))
            pr, pc = float(ys[j]), float(xs[j])
        if all(max(abs(pr - a), abs(pc - b)) >= min_distance for a, b, _ in peaks):
            peaks.append((pr, pc, v))
            if len(peaks) >= n:
                break
    return peaks


def decode(
    pos,
    cos,
    sin,
    width,
    n: int = 5,
    min_distance: int = 20,
    threshold: float = 0.2,
    smooth: bool = True,
    jaw_ratio: float = JAW_RATIO,
    peak_tolerance: float = 0.05,
    mask: np.ndarray | None = None,
) -> list[GraspRectangle]:
    """Grasps from the four predicted maps of one image.

    Args:
        pos, cos, sin, width: (H, W) maps (numpy or torch; singleton dims are squeezed), in the
            units of :func:`make_targets`.
        n: at most this many grasps.
        min_distance: minimum distance between two grasps, network-input pixels.
        threshold: a peak's smoothed Q must exceed this.
        smooth: Gaussian smoothing before the peak search: sigma 2 px on Q, sigma 2 px on cos and
            sin separately (smoothing the two components and then taking atan2 averages the
            direction correctly; smoothing the angle itself would blur across the +-90 degree wrap),
            sigma 1 px on width.
        jaw_ratio: jaw width = jaw_ratio * opening (the networks do not predict it).
        peak_tolerance: relative tolerance defining a peak's flat top (see :func:`find_peaks`).
        mask: (H, W) bool: peaks only where true (searched in the smoothed Q map, so that Q
            outside does not suppress the peaks inside); None: anywhere.

    Returns:
        Rectangles in network-input pixels, best Q first, each with ``quality`` = smoothed Q at its
        peak; centre at the peak (sub-pixel, see :func:`find_peaks`), angle = atan2(sin, cos) / 2,
        opening = width * WIDTH_NORM.
    """
    q, c, s, w = (_as_map(m, k) for m, k in ((pos, "pos"), (cos, "cos"), (sin, "sin"), (width, "width")))
    if not (q.shape == c.shape == s.shape == w.shape):
        raise ValueError(f"map shapes differ: {q.shape}, {c.shape}, {s.shape}, {w.shape}")
    if smooth:
        q = ndimage.gaussian_filter(q, 2.0)
        c = ndimage.gaussian_filter(c, 2.0)
        s = ndimage.gaussian_filter(s, 2.0)
        w = ndimage.gaussian_filter(w, 1.0)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != q.shape:
            raise ValueError(f"mask shape {mask.shape} differs from the maps' {q.shape}")
        q = np.where(mask, q, -np.inf)
    grasps = []
    for y, x, value in find_peaks(q, n=n, min_distance=min_distance, threshold=threshold,
                                  rel_tol=peak_tolerance):
        # Angle and width at the pixel nearest the peak position (it lies on the peak's top).
        rr, cc = int(round(y)), int(round(x))
        angle = 0.5 * math.atan2(s[rr, cc], c[rr, cc])
        opening = max(float(w[rr, cc]) * WIDTH_NORM, 0.0)
        grasps.append(
            GraspRectangle.from_params(x, y, angle, opening, jaw_ratio * opening, quality=value)
        )
    return grasps


def decode_maps(maps, **kwargs) -> list[GraspRectangle]:
    """:func:`decode` on stacked maps (4, H, W) (or (1, 4, H, W)) in the order pos, cos, sin, width."""
    if hasattr(maps, "detach"):
        maps = maps.detach().float().cpu().numpy()
    maps = np.asarray(maps)
    if maps.ndim == 4 and maps.shape[0] == 1:
        maps = maps[0]
    if maps.ndim != 3 or maps.shape[0] != 4:
        raise ValueError(f"expected maps of shape (4, H, W), got {maps.shape}")
    return decode(maps[0], maps[1], maps[2], maps[3], **kwargs)


def to_image_pixels(rects: Sequence[GraspRectangle], T_net_image: np.ndarray) -> list[GraspRectangle]:
    """Map grasps from network-input pixels back to the original image's pixels.

    Args:
        rects: rectangles in network-input pixels (from :func:`decode`).
        T_net_image: (3, 3) or (2, 3) affine from original-image pixels to network-input pixels, as
            returned by :func:`twin.perception.preprocess.preprocess` (``Preprocessed.T_net_image``).

    Returns:
        The same rectangles (qualities kept) in original-image pixels: centre, angle and sizes map
        through the inverse crop / resize (and rotation, if any).
    """
    T = np.asarray(T_net_image, dtype=np.float64)
    if T.shape == (2, 3):
        T = np.vstack([T, [0.0, 0.0, 1.0]])
    T_image_net = np.linalg.inv(T)
    return [r.transformed(T_image_net) for r in rects]
