"""Image preprocessing shared by training and the robot executive: RGB-D image -> network input.

Steps: fill invalid depth -> square crop (optionally rotated / zoomed / shifted by augmentation)
-> resize to ``out_size`` -> normalise -> stack as (4, S, S) float32 with channels
``[depth, R, G, B]``.

Units and shapes:
    rgb     (H, W, 3) uint8, R, G, B order
    depth   (H, W) float32, metres; NaN, 0 and negative values are invalid
    output  (4, S, S) float32, S = out_size (224 by default):
            channel 0: depth in metres minus its mean over the crop, clipped to [-1, 1];
            channels 1-3: R, G, B / 255 minus the mean of all three over the crop.

Pixel frames: "image" = pixels of the original image, "crop" = pixels of the square crop at the
image's resolution (side x side), "net" = pixels of the network input (S x S). Matrices are 3x3
affines named ``T_dst_src`` on (x=column, y=row, 1); pixel centres are at integer coordinates
(see :mod:`twin.grasp`). ``T_net_image`` maps a grasp found in the network input back with
:func:`twin.perception.decode.to_image_pixels`.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from twin.perception.decode import NET_SIZE

__all__ = [
    "CROP_CENTRES",
    "CropBox",
    "ObjectCrop",
    "Preprocessed",
    "fill_invalid_depth",
    "invalid_depth_mask",
    "object_crop",
    "T_crop_image_for",
    "T_net_crop_for",
    "T_net_image_for",
    "preprocess",
]


@dataclass(frozen=True)
class CropBox:
    """A square crop of an image: columns [x0, x0 + side), rows [y0, y0 + side), image pixels."""

    x0: int
    y0: int
    side: int

    def __post_init__(self) -> None:
        if self.side <= 0:
            raise ValueError(f"crop side must be positive, got {self.side}")

    @classmethod
    def centred(
        cls,
        height: int,
        width: int,
        side: int | None = None,
        center: tuple[float, float] | None = None,
    ) -> "CropBox":
        """A square box of ``side`` (default min(height, width)) centred on ``center`` (x, y)
        pixels (default: the image centre), moved to lie inside the image where it fits."""
        side = int(min(height, width) if side is None else side)
        cx, cy = ((width - 1) / 2.0, (height - 1) / 2.0) if center is None else center
        x0 = int(round(cx - (side - 1) / 2.0))
        y0 = int(round(cy - (side - 1) / 2.0))
        if side <= width:
            x0 = min(max(x0, 0), width - side)
        if side <= height:
            y0 = min(max(y0, 0), height - side)
        return cls(x0, y0, side)

    @property
    def center(self) -> tuple[float, float]:
        """Centre (x, y) in image pixels."""
        return self.x0 + (self.side - 1) / 2.0, self.y0 + (self.side - 1) / 2.0


@dataclass(frozen=True)
class Preprocessed:
    """Network input for one image and the transform back to the image.

    Attributes:
        x: (4, S, S) float32, channels [depth, R, G, B], normalised as in the module docstring.
        T_net_image: (3, 3) float64 affine from original-image pixels to network-input pixels.
        box: the square crop box in image pixels.
        depth_mean: metres, the mean depth subtracted from channel 0 (add it back for metres).
    """

    x: np.ndarray
    T_net_image: np.ndarray
    box: CropBox
    depth_mean: float


def invalid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: True where depth is NaN, infinite, zero or negative."""
    d = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(d) | (d <= 0)


def fill_invalid_depth(depth: np.ndarray, method: str = "nearest") -> np.ndarray:
    """Fill invalid depth pixels (NaN, inf, <= 0).

    Args:
        depth: (H, W) float depth, metres.
        method: "nearest" copies the nearest valid pixel (exact Euclidean distance transform; fast
            and never invents values outside the valid range); "inpaint" uses cv2.inpaint (Navier-
            Stokes, radius 1, as GR-ConvNet) which is smoother but slow on large holes.

    Returns:
        (H, W) float32 with no invalid pixel; all zeros if no pixel was valid.
    """
    d = np.asarray(depth, dtype=np.float32)
    bad = invalid_depth_mask(d)
    if not bad.any():
        return d.copy()
    if bad.all():
        return np.zeros_like(d)
    if method == "nearest":
        idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
        return d[idx[0], idx[1]]
    if method == "inpaint":
        # cv2.inpaint wants a bounded float image: scale to [-1, 1] and back.
        filled = np.where(bad, 0.0, d).astype(np.float32)
        scale = float(np.abs(filled).max())
        out = cv2.inpaint(filled / scale, bad.astype(np.uint8), 1, cv2.INPAINT_NS)
        return (out * scale).astype(np.float32)
    raise ValueError(f"unknown depth fill method {method!r} (use 'nearest' or 'inpaint')")


def T_crop_image_for(box: CropBox) -> np.ndarray:
    """(3, 3) affine from image pixels to the pixels of ``box`` (a pure translation)."""
    return np.array([[1.0, 0.0, -box.x0], [0.0, 1.0, -box.y0], [0.0, 0.0, 1.0]])


def T_net_crop_for(side: int, out_size: int = NET_SIZE) -> np.ndarray:
    """(3, 3) affine from crop pixels (side x side) to net pixels (out_size x out_size) for
    cv2.resize, whose pixel centres map as x_net = (x_crop + 0.5) * out_size / side - 0.5."""
    s = out_size / float(side)
    return np.array([[s, 0.0, 0.5 * s - 0.5], [0.0, s, 0.5 * s - 0.5], [0.0, 0.0, 1.0]])


def T_net_image_for(box: CropBox, out_size: int = NET_SIZE) -> np.ndarray:
    """(3, 3) affine from image pixels to net pixels for the plain (un-augmented) crop of ``box``."""
    return T_net_crop_for(box.side, out_size) @ T_crop_image_for(box)


def _warp(img: np.ndarray, T_crop_image: np.ndarray, side: int) -> np.ndarray:
    """Resample ``img`` into the side x side crop frame."""
    h, w = img.shape[:2]
    A = T_crop_image[:2]
    tx, ty = -A[0, 2], -A[1, 2]
    is_shift = np.allclose(A[:, :2], np.eye(2)) and float(tx).is_integer() and float(ty).is_integer()
    if is_shift and 0 <= tx and 0 <= ty and tx + side <= w and ty + side <= h:
        # A crop inside the image: slice, exact and cheaper than resampling.
        return img[int(ty):int(ty) + side, int(tx):int(tx) + side].copy()
    # Reflection keeps the table texture going where a rotated / shifted crop leaves the image.
    return cv2.warpAffine(img, A, (side, side), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT_101)


def preprocess(
    rgb: np.ndarray,
    depth: np.ndarray,
    box: CropBox | None = None,
    *,
    out_size: int = NET_SIZE,
    T_crop_image: np.ndarray | None = None,
    fill: str = "nearest",
) -> Preprocessed:
    """RGB-D image -> network input.

    Args:
        rgb: (H, W, 3) uint8, R, G, B.
        depth: (H, W) float, metres; NaN / 0 / negative = invalid (filled, see fill_invalid_depth).
        box: square crop in image pixels; default the centre square of side min(H, W).
        out_size: side S of the network input, pixels.
        T_crop_image: optional (3, 3) affine from image pixels to the box's side x side crop frame,
            replacing the plain crop; augmentation passes a rotated / zoomed / shifted one
            (see :mod:`twin.datasets.augment`).
        fill: depth fill method, "nearest" or "inpaint".

    Returns:
        :class:`Preprocessed` with x (4, S, S) float32 [depth, R, G, B] and T_net_image.

    Raises:
        ValueError: on wrong shapes or dtypes.
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth shape {depth.shape} differs from rgb shape {rgb.shape[:2]}")
    h, w = depth.shape
    if box is None:
        box = CropBox.centred(h, w)
    T_ci = T_crop_image_for(box) if T_crop_image is None else np.asarray(T_crop_image, np.float64)
    if T_ci.shape == (2, 3):
        T_ci = np.vstack([T_ci, [0.0, 0.0, 1.0]])

    d = fill_invalid_depth(depth, fill)
    d_crop = _warp(d, T_ci, box.side)
    rgb_crop = _warp(rgb, T_ci, box.side)
    interp = cv2.INTER_AREA if box.side > out_size else cv2.INTER_LINEAR
    if box.side != out_size:
        d_crop = cv2.resize(d_crop, (out_size, out_size), interpolation=interp)
        rgb_crop = cv2.resize(rgb_crop, (out_size, out_size), interpolation=interp)

    depth_mean = float(d_crop.mean())
    x = np.empty((4, out_size, out_size), dtype=np.float32)
    x[0] = np.clip(d_crop - depth_mean, -1.0, 1.0)
    col = rgb_crop.astype(np.float32) / 255.0
    col -= col.mean()
    x[1:] = col.transpose(2, 0, 1)
    T_net_image = T_net_crop_for(box.side, out_size) @ T_ci
    return Preprocessed(x=x, T_net_image=T_net_image, box=box, depth_mean=depth_mean)


# ----------------------------------------------------------------------------- object-centred crop

#: Crop centring modes of :class:`twin.datasets.dataset.GraspDataset` and the grasp detector.
CROP_CENTRES = ("image", "grasps", "object")


@dataclass(frozen=True)
class ObjectCrop:
    """Where :func:`object_crop` put its box and why.

    Attributes:
        box: the square crop, image pixels.
        found: True when something stood on the table; False when the box is the search region's
            centre (an empty or unreadable table).
        area: pixels of the object region (0 when not found).
        bbox: (x0, y0, x1, y1) of the object region, image pixels, inclusive; None when not found.
    """

    box: CropBox
    found: bool
    area: int = 0
    bbox: tuple[int, int, int, int] | None = None


def _plane_inverse_depth(u: np.ndarray, v: np.ndarray, z: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Robust fit of ``1 / z = a u + b v + c`` (the inverse depth of any plane seen by a pinhole
    camera is affine in the pixel coordinates), ignoring what stands out of the plane."""
    A = np.stack([u, v, np.ones_like(u)], axis=1)
    keep = np.ones(len(z), dtype=bool)
    coef = np.zeros(3)
    for _ in range(iterations):
        if keep.sum() < 3:
            break
        coef, *_ = np.linalg.lstsq(A[keep], 1.0 / z[keep], rcond=None)
        gap = 1.0 / np.maximum(A @ coef, 1e-6) - z          # metres the point lies in front of the plane
        mad = float(np.median(np.abs(gap[keep] - np.median(gap[keep]))))
        keep = np.abs(gap) < max(0.004, 3.0 * 1.4826 * mad)
    return coef


def object_crop(
    depth: np.ndarray,
    side: int,
    region: CropBox | None = None,
    *,
    min_height: float = 0.005,
    min_area: int = 20,
    fit_margin: float = 1.15,
) -> ObjectCrop:
    """A square crop of ``side`` pixels centred on the object standing on the table.

    Uses only the depth image, so the robot finds the same box at run time as the data set did:
    the table plane is fitted robustly inside ``region`` (its inverse depth is affine in the
    pixels), everything more than ``min_height`` metres in front of it is the object, and the box
    is centred on the bounding box of the largest such blob. An object larger than the box grows
    it to ``fit_margin`` times its extent (within the image) so that it stays whole.

    Args:
        depth: (H, W) metres; NaN / 0 / negative = invalid.
        side: crop side in image pixels.
        region: where the table and the object may be (default: the whole image).
        min_height: metres in front of the table plane that count as the object.
        min_area: smallest blob in pixels that counts as an object (smaller ones are noise).
        fit_margin: the box side is at least this times the object's extent.

    Returns:
        :class:`ObjectCrop`; when nothing stands on the table, the box is centred on ``region``.
    """
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {d.shape}")
    h, w = d.shape
    side = int(side)
    if side <= 0:
        raise ValueError(f"crop side must be positive, got {side}")
    x0, y0 = (0, 0) if region is None else (max(region.x0, 0), max(region.y0, 0))
    x1, y1 = (w, h) if region is None else (min(region.x0 + region.side, w), min(region.y0 + region.side, h))
    centre = ((x0 + x1 - 1) / 2.0, (y0 + y1 - 1) / 2.0)
    fallback = ObjectCrop(CropBox.centred(h, w, min(side, h, w), centre), False)
    sub = d[y0:y1, x0:x1]
    valid = ~invalid_depth_mask(sub)
    if valid.sum() < 50:
        return fallback
    vv, uu = np.nonzero(valid)
    step = max(1, int(np.sqrt(len(uu) / 4000)))               # a few thousand points fit the plane
    pick = slice(None, None, step * step)
    coef = _plane_inverse_depth(uu[pick].astype(np.float64), vv[pick].astype(np.float64),
                                sub[vv[pick], uu[pick]])
    gu, gv = np.meshgrid(np.arange(x1 - x0, dtype=np.float64), np.arange(y1 - y0, dtype=np.float64))
    plane = 1.0 / np.maximum(coef[0] * gu + coef[1] * gv + coef[2], 1e-6)
    with np.errstate(invalid="ignore"):
        above = valid & (plane - sub > min_height)
    above = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, _, stats, _ = cv2.connectedComponentsWithStats(above, connectivity=8)
    if n <= 1:
        return fallback
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    area = int(stats[k, cv2.CC_STAT_AREA])
    if area < min_area:
        return fallback
    bx, by, bw, bh = (int(s) for s in stats[k, :4])
    bbox = (x0 + bx, y0 + by, x0 + bx + bw - 1, y0 + by + bh - 1)
    grown = int(np.ceil(fit_margin * max(bw, bh)))
    box_side = min(max(side, grown), h, w)
    centre = ((bbox[0] + bbox[2]) / 2.0, (bbox[1] + bbox[3]) / 2.0)
    return ObjectCrop(CropBox.centred(h, w, box_side, centre), True, area, bbox)
