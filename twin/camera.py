"""The RealSense D435 camera model: pinhole projection, rendering in PyBullet, depth noise.

Conventions: pixel ``(u, v)`` = (column, row) with the origin at the centre of the top-left
pixel (OpenCV); the camera's optical frame has z forward, x right, y down; depth is the
z coordinate in that frame, in metres, and 0 marks an invalid pixel (as the RealSense does).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from twin import transforms as tf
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
# OpenGL matrices for PyBullet
# --------------------------------------------------------------------------------------
def projection_matrix(intr: Intrinsics, near: float | None = None, far: float | None = None,
                      raster_offset: tuple[float, float] = (0.5, 0.5)) -> list:
    """OpenGL projection matrix (column-major list of 16) reproducing the pinhole model.

    Derived so that the pixel centre convention matches OpenCV's: a point that the pinhole
    model puts at (u, v) is rendered in the pixel whose centre is (u, v).  ``raster_offset``
    says where within a pixel the renderer samples it (fractions of a pixel from its left and
    bottom raster edges): OpenGL samples the centre (0.5, 0.5); PyBullet's TinyRenderer samples
    the corner (0, 0), which with the centre formula shifts its images by half a pixel.
    """
    n = intr.depth_min if near is None else near
    f = intr.depth_max if far is None else far
    W, H = intr.width, intr.height
    ox, oy = raster_offset
    P = np.zeros((4, 4))
    P[0, 0] = 2 * intr.fx / W
    P[0, 2] = 1 - (2 * intr.cx + 2 * ox) / W
    P[1, 1] = 2 * intr.fy / H
    P[1, 2] = (2 * intr.cy + 2 - 2 * oy) / H - 1
    P[2, 2] = -(f + n) / (f - n)
    P[2, 3] = -2 * f * n / (f - n)
    P[3, 2] = -1.0
    return P.T.reshape(-1).tolist()


# Optical frame (z forward, y down) -> OpenGL eye frame (z backward, y up).
_T_OPTICAL_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def view_matrix(T_world_camera: np.ndarray) -> list:
    """OpenGL view matrix (column-major list of 16) for a camera pose in the optical convention."""
    T_world_gl = T_world_camera @ _T_OPTICAL_GL
    return tf.inv(T_world_gl).T.reshape(-1).tolist()


def linearise_depth(zbuffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL z-buffer values in [0, 1] -> metric depth (m) along the optical axis."""
    return far * near / (far - (far - near) * zbuffer)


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


# --------------------------------------------------------------------------------------
# The simulated camera
# --------------------------------------------------------------------------------------
class SimCamera:
    """A D435 rendered by PyBullet (TinyRenderer, works headless).

    Args:
        client: the world's ``BulletClient``.
        intrinsics: colour-stream intrinsics.
        T_world_base: pose of the robot base in the world (4x4, m).
        T_base_camera: pose of the optical frame in the robot base frame (4x4, m).
        noise: depth-noise parameters (``noise.enabled`` switches it).
        rng: the generator that draws the noise.
    """

    def __init__(self, client, intrinsics: Intrinsics, T_world_base: np.ndarray,
                 T_base_camera: np.ndarray, noise: DepthNoise | None = None,
                 rng: np.random.Generator | None = None, renderer: int | None = None):
        import pybullet as pb

        self.client = client
        self.intrinsics = intrinsics
        self.T_world_base = np.asarray(T_world_base, dtype=float)
        self.T_base_camera = np.asarray(T_base_camera, dtype=float)
        self.noise = DepthNoiseModel(noise or DepthNoise(enabled=False))
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.renderer = pb.ER_TINY_RENDERER if renderer is None else renderer
        self.light_direction = (0.5, -0.3, 1.0)
        self._proj = projection_matrix(intrinsics, raster_offset=(0.0, 0.0) if self.renderer == pb.ER_TINY_RENDERER
                                       else (0.5, 0.5))

    @property
    def T_world_camera(self) -> np.ndarray:
        return self.T_world_base @ self.T_base_camera

    def render(self, noise: bool = True, timestamp: float = 0.0) -> RGBDFrame:
        """Render one frame: RGB, depth in metres (noisy if ``noise`` and enabled), segmentation."""
        intr = self.intrinsics
        _, _, rgba, zbuf, seg = self.client.getCameraImage(
            intr.width, intr.height, viewMatrix=view_matrix(self.T_world_camera),
            projectionMatrix=self._proj, renderer=self.renderer,
            lightDirection=list(self.light_direction), shadow=1)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(intr.height, intr.width, 4)[..., :3].copy()
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(intr.height, intr.width)
        depth = linearise_depth(zbuf, intr.depth_min, intr.depth_max).astype(np.float32)
        depth[zbuf >= 1.0 - 1e-7] = 0.0  # nothing rendered: out of range
        seg = np.asarray(seg, dtype=np.int32).reshape(intr.height, intr.width)
        if noise:
            depth = self.noise.apply(depth, self.rng)
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=intr, T_base_camera=self.T_base_camera.copy(),
                         timestamp=timestamp, segmentation=seg)


def wall_clock() -> float:
    """Seconds since the epoch, for real cameras' timestamps."""
    return time.time()
