"""The D435 rendered by PyBullet: OpenGL matrices that reproduce the pinhole model of
``twin.camera`` exactly, and the simulated camera."""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from twin import transforms as tf
from twin.camera import DepthNoiseModel, RGBDFrame
from twin.config import DepthNoise, Intrinsics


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
# The scene's light
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Lighting:
    """TinyRenderer's one light, as ``getCameraImage`` takes it.

    Attributes:
        direction: (3,) towards the light, world frame (z up), any length.
        color: (3,) RGB in [0, 1].
        distance: m, of the light from the scene (its shadow map).
        ambient, diffuse, specular: the shading coefficients (TinyRenderer's defaults are
            0.6, 0.35 and 0.05).
        shadow: cast shadows.
    """

    direction: tuple[float, float, float]
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    distance: float = 2.0
    ambient: float = 0.6
    diffuse: float = 0.35
    specular: float = 0.05
    shadow: bool = True

    def render_kwargs(self) -> dict:
        """The keyword arguments of ``getCameraImage`` that set this light."""
        return {"lightDirection": list(self.direction), "lightColor": list(self.color),
                "lightDistance": self.distance, "lightAmbientCoeff": self.ambient,
                "lightDiffuseCoeff": self.diffuse, "lightSpecularCoeff": self.specular,
                "shadow": int(self.shadow)}


# The light belongs to the scene, not to one camera: a world that varies it
# (``SceneConfig.distractors``) sets it on its physics client, and every ``SimCamera`` rendering
# that client (the driver's, the data generator's) sees it.  Keyed weakly by the client, so it
# goes with it and two worlds in one process keep their own.
_SCENE_LIGHTING: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def set_scene_lighting(client, lighting: Lighting | None) -> None:
    """Light the scene of ``client`` with ``lighting``; None: each camera's own fixed light."""
    if lighting is None:
        _SCENE_LIGHTING.pop(client, None)
    else:
        _SCENE_LIGHTING[client] = lighting


def scene_lighting(client) -> Lighting | None:
    """The light set on ``client``'s scene by ``set_scene_lighting``, or None."""
    try:
        return _SCENE_LIGHTING.get(client)
    except TypeError:       # a client that cannot be referenced weakly never had one set
        return None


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

    It renders with the scene's light where the world set one (``set_scene_lighting``), else
    with its own ``light_direction`` and TinyRenderer's default light.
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

    @property
    def lighting(self) -> Lighting | None:
        """The scene's light this camera renders with, or None: its own ``light_direction``."""
        return scene_lighting(self.client)

    def render(self, noise: bool = True, timestamp: float = 0.0,
               rng: np.random.Generator | None = None) -> RGBDFrame:
        """Render one frame: RGB, depth in metres (noisy if ``noise`` and enabled, drawn from
        ``rng``, default the camera's own), segmentation."""
        intr = self.intrinsics
        lighting = self.lighting
        light = (lighting.render_kwargs() if lighting is not None
                 else {"lightDirection": list(self.light_direction), "shadow": 1})
        _, _, rgba, zbuf, seg = self.client.getCameraImage(
            intr.width, intr.height, viewMatrix=view_matrix(self.T_world_camera),
            projectionMatrix=self._proj, renderer=self.renderer, **light)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(intr.height, intr.width, 4)[..., :3].copy()
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(intr.height, intr.width)
        depth = linearise_depth(zbuf, intr.depth_min, intr.depth_max).astype(np.float32)
        depth[zbuf >= 1.0 - 1e-7] = 0.0  # nothing rendered: out of range
        seg = np.asarray(seg, dtype=np.int32).reshape(intr.height, intr.width)
        if noise:
            depth = self.noise.apply(depth, self.rng if rng is None else rng)
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=intr, T_base_camera=self.T_base_camera.copy(),
                         timestamp=timestamp, segmentation=seg)
