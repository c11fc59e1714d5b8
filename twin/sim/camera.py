"""The D435 rendered by PyBullet: OpenGL matrices that reproduce the pinhole model of
``twin.camera`` exactly, and the simulated camera."""
from __future__ import annotations

import logging
import weakref
from dataclasses import dataclass

import numpy as np

from twin import transforms as tf
from twin.camera import DepthArtefacts, DepthNoiseModel, RGBDFrame
from twin.config import DepthNoise, Intrinsics

log = logging.getLogger(__name__)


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
#: The 12 edges of a box given by its 8 corners ordered x, then y, then z (bit 2, 1, 0 of the index).
_BOX_EDGES = np.array([(i, i | bit) for i in range(8) for bit in (1, 2, 4) if not i & bit])


def grown_boxes(bounds: dict, margin: float) -> dict[int, np.ndarray]:
    """Each link's box (8, 3), corners ordered as ``_BOX_EDGES`` has them, in its own frame: the
    bounding box of its points ``bounds[link]`` (n, 3, m) grown by ``margin`` (m)."""
    out = {}
    for link, pts in bounds.items():
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        out[link] = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return out


def link_boxes_world(client, body: int, boxes: dict[int, np.ndarray], links: list[int]) -> np.ndarray:
    """(L, 8, 3) the boxes of ``links`` (``grown_boxes``) where the last physics step (or joint
    reset) left the links, world frame, m."""
    from scipy.spatial.transform import Rotation

    states = client.getLinkStates(body, links)
    pos = np.array([s[4] for s in states])
    R = Rotation.from_quat(np.array([s[5] for s in states])).as_matrix()        # (L, 3, 3)
    corners = np.stack([boxes[l] for l in links])                                # (L, 8, 3)
    return np.einsum("lij,lkj->lki", R, corners) + pos[:, None, :]


def boxes_out_of_view(p: np.ndarray, intr: Intrinsics, margin_px: float) -> np.ndarray:
    """(L,) bool: which of the boxes ``p`` (L, 8, 3: corners as ``_BOX_EDGES`` orders them, in the
    camera's optical frame, m) put no pixel in the image.  A box is out when what of it lies
    beyond the near plane (nothing nearer is drawn) lies wholly beyond one image edge
    (``margin_px`` outside it), or nothing does."""
    # The part of each box beyond the near plane (convex): its corners there and where its
    # edges cross that plane.  (The far plane is not used: TinyRenderer draws beyond it what
    # crosses behind the lens.)
    near = intr.depth_min
    a, b = p[:, _BOX_EDGES[:, 0]], p[:, _BOX_EDGES[:, 1]]                            # (L, 12, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (near - a[..., 2]) / (b[..., 2] - a[..., 2])
        crossing = (t >= 0) & (t <= 1)
        cut = np.where(crossing[..., None], a + np.clip(np.nan_to_num(t), 0, 1)[..., None] * (b - a), np.nan)
    return _beyond_the_image(np.concatenate([p, cut], axis=1), intr, margin_px)      # (L, 20, 3)


def hull_out_of_view(p: np.ndarray, intr: Intrinsics, margin_px: float) -> bool:
    """Whether a convex hull, its vertices ``p`` (n, 3, camera optical frame, m), puts no pixel
    in the image because all of it lies beyond one image edge (``margin_px`` outside it): beyond
    the plane through the lens and that edge, which holds its part beyond the near plane too
    (``boxes_out_of_view``'s rule, without clipping it; a hull on both sides of every edge's
    plane is not called out)."""
    return bool(_beyond_the_image(p[None], intr, margin_px, ahead=np.ones((1, len(p)), bool))[0])


def _beyond_the_image(q: np.ndarray, intr: Intrinsics, margin_px: float, ahead: np.ndarray | None = None) -> np.ndarray:
    """(L,) bool: for each set of points ``q`` (L, n, 3; NaN rows ignored) bounding a convex
    shape's part beyond the near plane, whether none is beyond it, or all those that are lie
    beyond one image edge (``margin_px`` outside it).  ``ahead`` (L, n): the points to test
    (default: those beyond the near plane)."""
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    m = margin_px
    x_lo, x_hi = (-m - intr.cx) / intr.fx, (intr.width - 1 + m - intr.cx) / intr.fx
    y_lo, y_hi = (-m - intr.cy) / intr.fy, (intr.height - 1 + m - intr.cy) / intr.fy
    with np.errstate(invalid="ignore"):
        if ahead is None:
            ahead = z >= intr.depth_min - 1e-6         # NaN (no crossing) is not
        out = ~ahead.any(axis=1)
        for beyond in (x < x_lo * z, x > x_hi * z, y < y_lo * z, y > y_hi * z):
            out |= np.all(beyond | ~ahead, axis=1)
    return out


class SimCamera:
    """A D435 rendered by PyBullet (TinyRenderer, works headless).

    Args:
        client: the world's ``BulletClient``.
        intrinsics: colour-stream intrinsics.
        T_world_base: pose of the robot base in the world (4x4, m).
        T_base_camera: pose of the optical frame in the robot base frame (4x4, m).
        noise: depth-noise parameters (``noise.enabled`` switches it).
        rng: the generator that draws the noise.
        artefacts: the D435's invalid pixels and depth unit (``DepthArtefacts``), added to noisy
            frames after the noise; None: none added, the frames as without it.  Also the
            attribute ``artefacts``, which may be set at any time.

    It renders with the scene's light where the world set one (``set_scene_lighting``), else
    with its own ``light_direction`` and TinyRenderer's default light.
    """

    def __init__(self, client, intrinsics: Intrinsics, T_world_base: np.ndarray,
                 T_base_camera: np.ndarray, noise: DepthNoise | None = None,
                 rng: np.random.Generator | None = None, renderer: int | None = None,
                 artefacts: DepthArtefacts | None = None):
        import pybullet as pb

        self.client = client
        self.intrinsics = intrinsics
        self.T_world_base = np.asarray(T_world_base, dtype=float)
        self.T_base_camera = np.asarray(T_base_camera, dtype=float)
        self.noise = DepthNoiseModel(noise or DepthNoise(enabled=False))
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.artefacts = artefacts
        self.renderer = pb.ER_TINY_RENDERER if renderer is None else renderer
        self.light_direction = (0.5, -0.3, 1.0)
        self._proj = projection_matrix(intrinsics, raster_offset=(0.0, 0.0) if self.renderer == pb.ER_TINY_RENDERER
                                       else (0.5, 0.5))
        self._unseen: tuple | None = None       # ``hide_unseen``: (body, {link: bound corners}, colours)
        self.picture = None                     # ``use_picture``

    #: m, the margin beyond a link's visual bounds, and px beyond the image's edges, within which
    #: ``hide_unseen`` still draws it.
    HIDE_MARGIN = 0.02
    HIDE_MARGIN_PX = 4.0

    def hide_unseen(self, body: int, bounds) -> None:
        """Skip drawing, in every render, the links of ``body`` that lie wholly outside the view.

        ``bounds``: link index -> (n, 3) points in its own frame whose bounding box holds its
        visual shapes (``twin.sim.world.World.visual_bounds``), or a function
        returning that, called at the first render; links without one, the base link, and links
        whose shapes differ in colour, are always drawn.  A link is left out when what of its box,
        grown by ``HIDE_MARGIN``, lies beyond the near plane (nothing nearer is drawn) lies wholly
        beyond one image edge (``HIDE_MARGIN_PX`` outside it), or nothing does: such a link puts
        no pixel in the image.  It is left out of TinyRenderer's colour pass only (made fully
        transparent for the render alone, its colour put back at once): the shadow pass draws
        every shape whatever its alpha, so its shadow stays.  The frames are the same as with
        every link drawn, only cheaper (at the twin's mount 37 of Baxter's 44 drawn links are
        out of view, a seventh of a frame's time).  Only for TinyRenderer."""
        import pybullet as pb

        if self.renderer != pb.ER_TINY_RENDERER:
            return
        self._unseen = (body, bounds, None)

    def _unseen_setup(self) -> None:
        body, bounds, _ = self._unseen
        if callable(bounds):
            bounds = bounds()
        # Each link's colour.  A link whose shapes differ in colour (one folded with others,
        # ``twin.sim.merged_urdf``) is always drawn: PyBullet recolours one shape of a link in the
        # picture but records the colour for all of them, so it could not be put back as it was.
        shades: dict[int, list] = {}
        for v in self.client.getVisualShapeData(body):
            shades.setdefault(v[1], []).append(list(v[7]))
        colours = {link: c[0] for link, c in shades.items() if all(x == c[0] for x in c)}
        grown = grown_boxes({l: b for l, b in bounds.items() if l in colours and l >= 0}, self.HIDE_MARGIN)
        self._unseen = (body, grown, colours)

    def _unseen_links(self) -> list[int]:
        """The links ``hide_unseen`` leaves out of this render (see there)."""
        if self._unseen[2] is None:
            self._unseen_setup()
        body, boxes, _ = self._unseen
        links = sorted(boxes)
        if not links:
            return []
        out = boxes_out_of_view(tf.apply(tf.inv(self.T_world_camera), link_boxes_world(self.client, body, boxes, links)),
                                self.intrinsics, self.HIDE_MARGIN_PX)
        return [l for l, o in zip(links, out) if o]

    def _render_here(self, light: dict) -> tuple:
        """``getCameraImage``'s rgba, z-buffer and segmentation of the world's own scene (the
        links ``hide_unseen`` leaves out made transparent for it)."""
        intr = self.intrinsics
        hidden = self._unseen_links() if self._unseen is not None else []
        if hidden:
            body, _, colours = self._unseen
            for link in hidden:
                self.client.changeVisualShape(body, link, rgbaColor=colours[link][:3] + [0.0])
        try:
            _, _, rgba, zbuf, seg = self.client.getCameraImage(
                intr.width, intr.height, viewMatrix=view_matrix(self.T_world_camera),
                projectionMatrix=self._proj, renderer=self.renderer, **light)
        finally:
            for link in hidden:
                self.client.changeVisualShape(body, link, rgbaColor=colours[link])
        return rgba, zbuf, seg

    def _render_in_picture(self, light: dict):
        """The frame drawn by ``picture``, or None where it declines it.  The picture only saves
        time: if it fails, it is dropped (a warning says why) and every frame from then on is
        drawn here, with the robot."""
        try:
            return self.picture.render(self, light)
        except Exception as e:                  # noqa: BLE001 (any failure of it: draw the frame here)
            log.warning("the robotless picture failed (%s: %s); frames are drawn with the robot from now on",
                        type(e).__name__, e)
            self.picture = None
            return None

    def use_picture(self, picture) -> None:
        """Render in ``picture`` (``twin.sim.picture.RobotlessPicture``: the scene without the
        robot) whenever it takes the frame, the same frame to the bit; None: always here."""
        self.picture = picture

    def light(self) -> Lighting:
        """The light of the next render: the scene's (``set_scene_lighting``), else this
        camera's ``light_direction`` with TinyRenderer's defaults.  Every setting is passed to
        each render: PyBullet keeps in a client the settings a render did not pass from the
        last one that did (a frame after a distractor layout's light would keep its colour and
        coefficients)."""
        return self.lighting or Lighting(direction=tuple(self.light_direction))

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
        ``rng``, default the camera's own), segmentation.

        With ``noise``, the camera's ``artefacts`` (if any) follow the noise: the edges, the IR
        shadow and the speckle are found in the noiseless render and invalidate the noisy depth,
        which is then quantised; the speckle is drawn from the same generator as the noise."""
        intr = self.intrinsics
        light = self.light().render_kwargs()
        image = self._render_in_picture(light) if self.picture is not None else None
        if image is None:
            image = self._render_here(light)
        rgba, zbuf, seg = image
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(intr.height, intr.width, 4)[..., :3].copy()
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(intr.height, intr.width)
        depth = linearise_depth(zbuf, intr.depth_min, intr.depth_max).astype(np.float32)
        depth[zbuf >= 1.0 - 1e-7] = 0.0  # nothing rendered: out of range
        seg = np.asarray(seg, dtype=np.int32).reshape(intr.height, intr.width)
        if noise:
            rng = self.rng if rng is None else rng
            clean = depth
            depth = self.noise.apply(clean, rng)
            if self.artefacts is not None:
                depth = self.artefacts.apply(depth, intr, rng, geometry=clean)
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=intr, T_base_camera=self.T_base_camera.copy(),
                         timestamp=timestamp, segmentation=seg)
