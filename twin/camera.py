"""The RealSense D435 camera model: frames, pinhole projection, depth noise.

Rendering the model in PyBullet is ``twin.sim.camera``.

Conventions: pixel ``(u, v)`` = (column, row) with the origin at the centre of the top-left
pixel (OpenCV); the camera's optical frame has z forward, x right, y down; depth is the
z coordinate in that frame, in metres, and 0 marks an invalid pixel (as the RealSense does).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from twin.config import DepthNoise, Intrinsics


@dataclass
class RGBDFrame:
    """One aligned colour + depth capture."""

    rgb: np.ndarray                 # (H, W, 3) uint8, RGB order
    depth: np.ndarray               # (H, W) float32, metres along the optical axis; 0 = invalid
    intrinsics: Intrinsics          # of the colour stream; depth is aligned to it
    T_base_camera: np.ndarray       # (4, 4) float64, optical frame -> robot base frame, metres
    timestamp: float                # s, time of capture (simulation time in the twin)
    segmentation: np.ndarray | None = None   # (H, W) int32 body ids, -1 = none; twin only
    metadata: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------
# Pinhole model
# --------------------------------------------------------------------------------------
def project(p_camera: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Project camera-frame points ((3,) or (N, 3), m) to pixels ((2,) or (N, 2): u, v)."""
    p = np.asarray(p_camera, dtype=float)
    z = p[..., 2]
    if np.any(z <= 0):
        raise ValueError("project: points must lie in front of the camera (z > 0)")
    u = intr.fx * p[..., 0] / z + intr.cx
    v = intr.fy * p[..., 1] / z + intr.cy
    return np.stack([u, v], axis=-1)


def deproject(uv: np.ndarray, depth: np.ndarray | float, intr: Intrinsics) -> np.ndarray:
    """Pixels ((2,) or (N, 2): u, v) with depth (m) -> camera-frame points ((3,) or (N, 3), m)."""
    uv = np.asarray(uv, dtype=float)
    z = np.asarray(depth, dtype=float)
    x = (uv[..., 0] - intr.cx) / intr.fx * z
    y = (uv[..., 1] - intr.cy) / intr.fy * z
    return np.stack([x, y, z * np.ones_like(x)], axis=-1)


def deproject_image(depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Depth image (H, W, m) -> point image (H, W, 3) in the camera frame; invalid -> NaN."""
    v, u = np.mgrid[0:depth.shape[0], 0:depth.shape[1]]
    pts = deproject(np.stack([u, v], axis=-1), depth, intr)
    pts[depth <= 0] = np.nan
    return pts


def robust_depth(depth: np.ndarray, u: float, v: float, radius: int = 3) -> float:
    """Median of the valid depths (m) in a (2r+1)^2 window around pixel (u, v).

    Raises:
        ValueError: no valid depth in the window.
    """
    h, w = depth.shape
    ui, vi = int(round(u)), int(round(v))
    patch = depth[max(vi - radius, 0):min(vi + radius + 1, h), max(ui - radius, 0):min(ui + radius + 1, w)]
    valid = patch[np.isfinite(patch) & (patch > 0)]
    if valid.size == 0:
        raise ValueError(f"no valid depth within {radius} px of pixel ({u:.1f}, {v:.1f})")
    return float(np.median(valid))


# --------------------------------------------------------------------------------------
# Depth noise
# --------------------------------------------------------------------------------------
class DepthNoiseModel:
    """D435-like depth errors: Gaussian noise whose RMS grows with Z^2, invalid pixels at
    depth discontinuities, and quantisation to the depth unit.

    RMS(Z) = Z^2 * subpixel / (focal_px * baseline)   (m), e.g. ~1.0 mm at 0.5 m, ~4.2 mm at 1 m.
    """

    def __init__(self, params: DepthNoise):
        self.params = params

    def rms(self, z: np.ndarray | float) -> np.ndarray | float:
        """Expected RMS depth error (m) at depth ``z`` (m), before quantisation."""
        p = self.params
        return np.asarray(z) ** 2 * p.subpixel / (p.focal_px * p.baseline)

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Return a noisy copy of ``depth`` (H, W, m; 0 = invalid).  No-op when disabled."""
        p = self.params
        out = depth.astype(np.float32, copy=True)
        if not p.enabled:
            return out
        valid = out > 0
        noise = rng.standard_normal(out.shape).astype(np.float32) * self.rms(out).astype(np.float32)
        out = np.where(valid, out + noise, 0.0).astype(np.float32)
        if p.edge_dropout > 0:
            d = depth.astype(np.float32)
            jump = np.zeros(d.shape, dtype=bool)
            dx = np.abs(np.diff(d, axis=1)) > p.edge_threshold
            dy = np.abs(np.diff(d, axis=0)) > p.edge_threshold
            jump[:, 1:] |= dx
            jump[:, :-1] |= dx
            jump[1:, :] |= dy
            jump[:-1, :] |= dy
            drop = jump & (rng.random(d.shape) < p.edge_dropout)
            out[drop] = 0.0
        if p.quantisation > 0:
            out = (np.round(out / p.quantisation) * p.quantisation).astype(np.float32)
        return out


def wall_clock() -> float:
    """Seconds since the epoch, for real cameras' timestamps."""
    return time.time()
