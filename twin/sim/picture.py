"""The twin camera's frame rendered without the robot, whenever the robot can change no pixel of
it: the same frame to the bit, for about 0.6 of the time.

TinyRenderer's cost is in triangles, and Baxter has about 410,000.  The colour pass can leave a
link out (``SimCamera.hide_unseen``), but the shadow pass draws every shape of every body
whatever its colour, and PyBullet cannot leave a body out of it.  At the twin's mount the robot
shows in no pixel of the frame and casts no shadow the camera sees, yet it is over a third of the
frame's time.  A :class:`RobotlessPicture` keeps a copy of the world's scene without the robot
(``twin.sim.world.RobotlessWorld``, in a client of its own: the table as laid out, the floor, the
camera's housing, the objects where the world has them) and renders the frame there, with the
same light, when two conservative checks say that the robot can change none of it.

**No pixel of the robot.**  A link whose visual box (``World.visual_bounds``, grown by
``SimCamera.HIDE_MARGIN``) lies wholly out of view puts no pixel in the image
(``twin.sim.camera.boxes_out_of_view``).  The others' shapes are drawn alone, without shadows,
where the links are (the shapes one body each in a client of their own, the casters below) over
an image ``VIEW_MARGIN_PX`` wider on each side: they must draw nothing there, and what draws
nothing alone draws nothing beside the rest of the scene.  Links fixed to the base (the torso, the
pedestal: the camera is on the torso) are drawn so once per camera pose.

**No shadow of the robot that the camera sees.**  TinyRenderer's shadow map is the scene drawn
from the light (at ``direction`` made unit times ``distance``, looking at the world origin, z up)
through the camera's projection matrix, each pixel keeping the largest ``-z`` of the light's clip
space that any shape puts there (the nearest); a drawn point is lit where the map at its point
holds less than ``SHADOW_BIAS - (z + w) / 2`` of the point's own clip coordinates.  The robot can
change a point's shading only where its own largest value at that pixel reaches the point's
threshold.  So every point of the robotless frame (the robot draws none of its pixels) is looked
up against a conservative map of the robot's values, grown by ``SHADOW_MARGIN_PX``:

- a moving link's convex hull (its meshes' vertices as PyBullet loads them,
  ``twin.hulls.link_hulls``), projected into the map, is given the largest value of its vertices
  (the value is affine in the point); a link whose hull clears every threshold in its footprint
  cannot shade anything;
- the other moving links, and those that cannot move now (fixed to the base, or hanging from
  frozen joints alone: the parked arm, the head; once per light and frozen pose), are drawn
  themselves from the light, from both sides (the colour pass culls faces turned away, the
  shadow pass does not; a copy mirrored through a plane, seen through the mirrored view, shows
  exactly those faces), their shapes one body each in a client of their own, and their map is
  the largest value drawn.

**The floor from a layer.**  The floor (a plane 200 m across) fills every pixel of the camera's
that the table leaves, and drawing it is about a quarter of the copy's render.  It lies below
everything and shades nothing.  The copy draws the frame with the floor transparent (the colour
pass skips it; the shadow pass, which draws every shape whatever its alpha, still has it, as in
the frame) and takes the floor's pixels from a layer (``_FloorLayer``): the copy's table, floor
and housing drawn without the objects (they are taken out of the copy for it and put back), once
per camera pose, light and table, the second time a frame of them is asked for.  Where the layer
shows the floor and no object is nearer there, the floor is the frame's, as long as no object
shades it: each object's hull (as the links') must clear every floor point's threshold wherever
it falls in the shadow map.  Otherwise, and where an object and the floor tie in depth (which of
the two wins a tie depends on the order they are drawn in), the copy draws the floor with the rest.

Otherwise, or where the copy cannot follow the world (a body the world does not track, an
object with joints, a robot link without a visual box, the robot within ``FAR_CLEARANCE`` of
the light's far plane, a renderer other than TinyRenderer), the world renders the frame, robot
and all.  ``taken`` and ``declined`` count what the frames did (``layered``: of the taken, those
whose floor came from the layer); ``last`` says why.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as pb

from twin import bullet
from twin import transforms as tf
from twin.config import Intrinsics
from twin.hulls import link_hulls, primitive_bounds
from twin.sim.camera import (SimCamera, boxes_out_of_view, grown_boxes, hull_out_of_view, linearise_depth,
                             projection_matrix, view_matrix)
from twin.sim.world import PlacedObject, RobotlessWorld, World

__all__ = ["RobotlessPicture"]

#: px: the view check draws the links in view over an image this much wider on each side.
VIEW_MARGIN_PX = 2
#: px: the robot's values in the shadow map are grown by this much (the map's rasterising, the
#: light's view matrix computed here in double precision and there in single).
SHADOW_MARGIN_PX = 2
#: TinyRenderer's shadow test: lit where the map holds less than ``SHADOW_BIAS - (z + w) / 2``.
SHADOW_BIAS = 0.05
#: Of that test's units: the single-precision rounding of the map and of the points' depth.
SHADOW_SLACK = 1e-3
#: m: how far within the light's far plane the robot must stay (where its drawing from the light
#: tells a shape at the far plane from nothing drawn).
FAR_CLEARANCE = 0.01
#: The mirror through the plane x = 0 (world): the back faces' view (see the module docstring).
_MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])


def _hull_clears(pts: np.ndarray, clip_of: np.ndarray, lowest: np.ndarray) -> bool:
    """Whether a hull (its vertices ``pts``, world, m), wholly before the light, stays below
    ``lowest`` wherever it falls in the shadow map (given the largest value of its vertices:
    the value is affine in the point)."""
    H, W = lowest.shape
    cc = np.concatenate([pts, np.ones((len(pts), 1))], axis=1) @ clip_of.T
    if np.any(cc[:, 3] <= 1e-6):
        return False
    xy = np.stack([W / 2 * cc[:, 0] / cc[:, 3] + W / 2, H / 2 * cc[:, 1] / cc[:, 3] + H / 2], axis=1)
    if np.any(np.abs(xy) > 1e5):
        return False
    x0, y0 = np.maximum(np.floor(xy.min(axis=0)).astype(int) - 1, 0)
    x1, y1 = np.minimum(np.ceil(xy.max(axis=0)).astype(int) + 2, [W, H])
    if x0 >= x1 or y0 >= y1:
        return True                                             # wholly off the map
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, cv2.convexHull(np.round(xy - [x0, y0]).astype(np.int32)), 1)
    return not np.any(lowest[y0:y1, x0:x1][mask > 0] <= -cc[:, 2].min())


def _wholly_in_view(p: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(L,) bool: which of the boxes ``p`` (L, 8, 3 corners, the camera's optical frame, m) lie
    wholly in view, beyond the near plane and within the image: a link there is all but sure
    to show (and a frame sent back to the world on a wrong guess is still right)."""
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = intr.fx * p[..., 0] / z + intr.cx, intr.fy * p[..., 1] / z + intr.cy
        inside = (z > intr.depth_min) & (u >= 0) & (u <= intr.width - 1) & (v >= 0) & (v <= intr.height - 1)
    return inside.all(axis=1)


def _light_view(direction, distance: float) -> np.ndarray:
    """TinyRenderer's view matrix of the light (4x4): from ``direction`` made unit times
    ``distance``, looking at the world origin, z up (gluLookAt's, as its ``lookat`` makes it)."""
    eye = np.asarray(direction, dtype=float)
    eye = eye / np.linalg.norm(eye) * float(distance)
    f = -eye / np.linalg.norm(eye)
    s = np.cross(f, [0.0, 0.0, 1.0])
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    M = np.eye(4)
    M[0, :3], M[1, :3], M[2, :3] = s, u, -f
    M[:3, 3] = [-s @ eye, -u @ eye, f @ eye]
    return M


def _gl(M: np.ndarray) -> list:
    """A 4x4 matrix as PyBullet takes it (column-major, 16)."""
    return np.asarray(M, dtype=float).T.reshape(-1).tolist()


@dataclass
class _FloorLayer:
    """The copy's frame of the table, the floor and the housing without the objects, for one
    camera pose, light and table (``RobotlessPicture._floor_layer``).  ``floor``: its pixels
    that show the floor; ``lowest``: each shadow map pixel's lowest threshold over those floor
    points, lowered over the margin (None without shadows), against which the objects' hulls
    are held."""

    key: tuple
    rgba: np.ndarray            # (H, W, 4) uint8
    zbuf: np.ndarray            # (H, W) float32
    floor: np.ndarray           # (H, W) bool
    lowest: np.ndarray | None   # (H, W) float32


class _RobotCopies:
    """What the checks need of one robot (its URDF, at one ``T_world_base``), shared by every
    picture of a process: its links' visual shapes, boxes, hulls and the movable joints each
    hangs from, the shapes one body each (and mirrored) in a client of their own, and the
    checks' results that depend on nothing else (``_RobotCopies.of``)."""

    _made: dict[tuple, "_RobotCopies"] = {}

    @classmethod
    def of(cls, world: World) -> "_RobotCopies":
        key = (world.robot_urdf, world.T_world_base.tobytes())
        if key not in cls._made:
            cls._made[key] = cls(world)
        return cls._made[key]

    def __init__(self, world: World):
        c, body = world.client, world.robot
        self.shapes: dict[int, list] = {}                       # link -> its visual shapes' rows
        for v in c.getVisualShapeData(body):
            self.shapes.setdefault(v[1], []).append(v)
        # A link with no visual shape is drawn by its collision shapes: none is known here.
        self.unknown = [j for j in range(-1, c.getNumJoints(body))
                        if j not in self.shapes and c.getCollisionShapeData(body, j)]
        bounds = world.visual_bounds()
        for link, rows in self.shapes.items():
            if link not in bounds and all(r[2] != pb.GEOM_MESH for r in rows):
                bounds[link] = primitive_bounds(rows)
        self.boxes = grown_boxes(bounds, SimCamera.HIDE_MARGIN)  # link -> grown box (8, 3), own frame
        self.hulls = link_hulls(world.robot_urdf, self.shapes)
        joint = {j: c.getJointInfo(body, j) for j in range(c.getNumJoints(body))}
        self.chain: dict[int, tuple[str, ...]] = {}             # link -> the movable joints it hangs from
        for link in joint:
            chain, j = [], link
            while j != -1:
                if joint[j][2] != pb.JOINT_FIXED:
                    chain.append(joint[j][1].decode())
                j = joint[j][16]
            self.chain[link] = tuple(chain)
        self.fixed = frozenset(j for j in joint if not self.chain[j])     # fixed to the base
        self.search_path = str(world.robot_config.mesh_search_path())
        self.fixed_seen: dict[tuple, bool] = {}                 # (camera, links) -> drew a pixel
        self.still_reach: dict[tuple, np.ndarray] = {}          # ``still_map``'s, by light and pose
        self._casters_client = None
        self._casters: dict[int, list[tuple[int, int, np.ndarray]]] = {}  # link -> (body, mirrored, T_link_shape)
        self._shown: dict[int, bool] = {}                       # caster body -> drawn now

    # ------------------------------------------------------------------ from the camera
    def draws_a_pixel(self, camera: SimCamera, links: list[int], poses: dict) -> bool:
        """Whether ``links``' shapes alone, at ``poses`` (link -> ``T_world_link``), draw any
        pixel of ``camera``'s image grown by ``VIEW_MARGIN_PX`` on each side (the colour pass,
        no shadows: what the world's render draws of them)."""
        c = self._place(links, poses)
        intr, m = camera.intrinsics, VIEW_MARGIN_PX
        wide = Intrinsics(width=intr.width + 2 * m, height=intr.height + 2 * m, fx=intr.fx, fy=intr.fy,
                          cx=intr.cx + m, cy=intr.cy + m, depth_min=intr.depth_min, depth_max=intr.depth_max)
        self._show_only(links, 0)
        _, _, _, _, seg = c.getCameraImage(
            wide.width, wide.height, viewMatrix=view_matrix(camera.T_world_camera),
            projectionMatrix=projection_matrix(wide, raster_offset=(0.0, 0.0)), renderer=camera.renderer, shadow=0)
        return bool(np.any(np.asarray(seg) >= 0))

    # ------------------------------------------------------------------ from the light
    def still_map(self, camera: SimCamera, V: np.ndarray, still: list[int], frozen: dict, poses: dict) -> np.ndarray:
        """``draw_from_light`` of the links that cannot move now (fixed to the base, or hanging
        from frozen joints alone: the parked arm, the head; ``World.freeze_joints``): once per
        light, projection and frozen pose."""
        held = tuple(sorted({(j, frozen[j]) for l in still for j in self.chain[l]}))
        key = (V.tobytes(), tuple(camera._proj), camera.intrinsics, tuple(still), held)
        if key not in self.still_reach:
            if len(self.still_reach) >= 8:                            # a few lights and poses kept
                self.still_reach.pop(next(iter(self.still_reach)))
            self.still_reach[key] = self.draw_from_light(camera, V, still, poses)
        return self.still_reach[key]

    def draw_from_light(self, camera: SimCamera, V: np.ndarray, links: list[int], poses: dict) -> np.ndarray:
        """(H, W) float32, indexed as TinyRenderer's shadow map: the largest value (``-z`` of
        the light's clip space) that ``links``' shapes, at ``poses`` (link -> ``T_world_link``),
        put in each pixel; -inf where none.  Drawn from both sides: the shapes seen from the
        light (the faces turned to it), and their mirror images through the mirrored view (the
        faces turned away)."""
        self._place(links, poses)
        return np.maximum(self.draw_side(camera, V, links, 0), self.draw_side(camera, V, links, 1))

    def draw_side(self, camera: SimCamera, V: np.ndarray, links: list[int], side: int) -> np.ndarray:
        """One side of ``draw_from_light`` (the shapes placed already): 0 the faces turned to
        the light, 1 those turned away (the mirror images through the mirrored view)."""
        intr = camera.intrinsics
        W, H, n, f = intr.width, intr.height, intr.depth_min, intr.depth_max
        self._show_only(links, side)
        view = V if side == 0 else V @ _MIRROR
        _, _, _, zb, _ = self._casters_client.getCameraImage(
            W, H, viewMatrix=_gl(view), projectionMatrix=camera._proj, renderer=camera.renderer, shadow=0,
            flags=pb.ER_NO_SEGMENTATION_MASK)
        zb = np.asarray(zb, dtype=np.float64).reshape(H, W)[::-1]         # the image's rows run the other way
        d = linearise_depth(zb, n, f)
        value = -((f + n) * d - 2 * f * n) / (f - n)                       # -z of the clip space at depth d
        # nothing drawn: the z-buffer within 1e-6 of 1 (the robot is kept 1 cm within the far
        # plane, ``_robot_shadow_seen``, far nearer than that)
        return np.where(zb < 1.0 - 1e-6, value, -np.inf).astype(np.float32)

    def _casting(self, links: list[int]):
        """The client of the robot's shapes, each a body of its own twice (as it is and mirrored
        in x), made on first use; a primitive shape is drawn as a cube about its origin, the
        dimensions' sum its half-side (a loose bound of the shape, turned with it)."""
        if self._casters_client is None:
            self._casters_client = bullet.connect(False)
            self._casters_client.setAdditionalSearchPath(self.search_path)
        c = self._casters_client
        for l in links:
            if l in self._casters:
                continue
            self._casters[l] = []
            for v in self.shapes[l]:
                if v[2] == pb.GEOM_MESH:
                    scale, mesh = np.asarray(v[3], dtype=float), v[4].decode()
                    vis, mir = (c.createVisualShape(pb.GEOM_MESH, fileName=mesh, meshScale=(scale * s).tolist())
                                for s in ([1, 1, 1], [-1, 1, 1]))
                else:
                    half = [float(sum(v[3]))] * 3
                    vis, mir = (c.createVisualShape(pb.GEOM_BOX, halfExtents=half) for _ in range(2))
                self._casters[l].append((c.createMultiBody(0, -1, vis), c.createMultiBody(0, -1, mir),
                                         tf.from_pos_quat(v[5], v[6])))
        return c

    def _place(self, links: list[int], poses: dict):
        """``links``' shapes (and their mirror images: mirrored meshes, mirrored places) put at
        ``poses`` (link -> ``T_world_link``); the casters' client."""
        c = self._casting(links)
        for l in links:
            for body, mirrored, T_link_shape in self._casters[l]:
                T = poses[l] @ T_link_shape
                for b, T_b in ((body, T), (mirrored, _MIRROR @ T @ _MIRROR)):
                    pos, quat = tf.to_pos_quat(T_b)
                    c.resetBasePositionAndOrientation(b, pos.tolist(), quat.tolist())
        return c

    def _show_only(self, links: list[int], side: int) -> None:
        """Only ``links``' shapes drawn, as they are (``side`` 0) or their mirror images (1)."""
        shown = set(links)
        for l, shapes in self._casters.items():
            for shape in shapes:
                for k in (0, 1):
                    self._show(shape[k], l in shown and k == side)

    def _show(self, body: int, shown: bool) -> None:
        """A caster body drawn (opaque) or not (transparent: the colour pass skips it)."""
        if self._shown.get(body) != shown:
            self._casters_client.changeVisualShape(body, -1, rgbaColor=[1.0, 1.0, 1.0, 1.0 if shown else 0.0])
            self._shown[body] = shown


class RobotlessPicture:
    """The scene of ``world`` without its robot, where ``SimCamera``\\ s render each frame that
    the robot could change no pixel of (see the module docstring).  ``close`` ends its copy's
    client."""

    def __init__(self, world: World):
        self.world = world
        self._copy: RobotlessWorld | None = None                # made at the first frame (``copy``)
        self._source: dict[str, tuple[int, object]] = {}       # copy's object -> (world body, spec)
        self._table_version = 0
        self._robot: _RobotCopies | None = None                 # made at the first frame
        self._link_pose: dict[int, np.ndarray] = {}             # link -> T_world_link now
        self._rays_key: tuple | None = None                     # ``_seen_points``' pixel rays
        self._rays: tuple = ()
        self._seen: tuple = ()                                  # ``_seen_points``' lookups, per pixel
        self._layer: _FloorLayer | None = None                  # ``_floor_layer``'s, for its key
        self._layer_asked: tuple | None = None                  # the key of the last frame without one
        self._floor_shown: tuple = (None, True)                 # (the copy's floor body, drawn)
        self._floor_rgb: tuple = (None, [])                     # (the copy's floor body, its colour)
        self._object_hulls: dict[str, np.ndarray] = {}          # copy's object -> hull (link frame)
        self.taken = 0
        self.layered = 0                                        # of those, the floor from the layer
        self._from_layer = False                                # the last copy's frame's floor came from it
        self.declined: Counter = Counter()
        self.last = ""

    @property
    def copy(self) -> RobotlessWorld:
        """The scene without the robot (made on first use)."""
        if self._copy is None:
            self._copy = RobotlessWorld(self.world.robot_config, self.world.scene)
        return self._copy

    # ------------------------------------------------------------------ the frame
    def render(self, camera: SimCamera, light: dict) -> tuple | None:
        """``getCameraImage``'s rgba, z-buffer and segmentation (the world's body ids) of the
        frame ``camera`` renders with ``light`` (``Lighting.render_kwargs``), drawn without the
        robot; None where the robot might change it or the copy cannot follow the world
        (``last`` says which)."""
        why = None if camera.renderer == pb.ER_TINY_RENDERER else "a renderer other than TinyRenderer"
        why = why or self._sync()
        image = None
        if why is None:
            why = self._robot_in_view(camera)
        if why is None:
            image = self._render_copy(camera, light)
            why = self._robot_shadow_seen(camera, light, image[1])
        self.last = why or "taken"
        if why is not None:
            self.declined[why] += 1
            return None
        self.taken += 1
        self.layered += self._from_layer
        return image

    def _render_copy(self, camera: SimCamera, light: dict) -> tuple:
        """The copy's frame (rgba, z-buffer, segmentation in the world's ids): drawn without the
        floor and its floor pixels taken from the layer where that gives the same frame (see the
        module docstring), else drawn whole."""
        cp = self.copy
        layer, from_layer = self._floor_layer(camera, light), False
        if layer is not None and self._objects_clear_floor(camera, light, layer):
            rgba, zbuf, seg = self._draw(camera, light, floor=False)
            # the floor's pixels, but where an object is nearer; a tie is left to the renderer
            on = layer.floor & np.isin(seg, [o.body for o in cp.objects.values()])
            from_layer = not np.any(zbuf[on] == layer.zbuf[on])
            if from_layer:
                use = layer.floor & ~(on & (zbuf < layer.zbuf))
                rgba = np.where(use[..., None], layer.rgba, rgba)
                zbuf, seg = np.where(use, layer.zbuf, zbuf), np.where(use, cp.floor, seg)
        if not from_layer:
            rgba, zbuf, seg = self._draw(camera, light, floor=True)
        self._from_layer = from_layer
        ids = {cp.table: self.world.table, cp.floor: self.world.floor}
        if cp.camera_body is not None:
            ids[cp.camera_body] = self.world.camera_body
        for name, o in cp.objects.items():
            ids[o.body] = self.world.objects[name].body
        lookup = np.full(max(ids) + 2, -1, dtype=np.int32)        # the last entry: nothing drawn (-1)
        for mine, theirs in ids.items():
            lookup[mine] = theirs
        return rgba, zbuf, lookup[seg]

    def _draw(self, camera: SimCamera, light: dict, floor: bool = True) -> tuple:
        """The copy's frame as ``getCameraImage`` draws it, with the floor or without it:
        (rgba (H, W, 4) uint8, z-buffer (H, W) float32, segmentation (H, W) int32, the copy's ids)."""
        intr, c, body = camera.intrinsics, self.copy.client, self.copy.floor
        if self._floor_shown != (body, floor):
            if self._floor_rgb[0] != body:
                self._floor_rgb = (body, [float(x) for x in c.getVisualShapeData(body)[0][7][:3]])
            # transparent: the colour pass skips it (the shadow pass draws it all the same)
            c.changeVisualShape(body, -1, rgbaColor=self._floor_rgb[1] + [1.0 if floor else 0.0])
            self._floor_shown = (body, floor)
        _, _, rgba, zbuf, seg = c.getCameraImage(
            intr.width, intr.height, viewMatrix=view_matrix(camera.T_world_camera),
            projectionMatrix=camera._proj, renderer=camera.renderer, **light)
        H, W = intr.height, intr.width
        return (np.asarray(rgba, dtype=np.uint8).reshape(H, W, 4), np.asarray(zbuf, dtype=np.float32).reshape(H, W),
                np.asarray(seg, dtype=np.int32).reshape(H, W))

    # ------------------------------------------------------------------ the floor
    def _floor_layer(self, camera: SimCamera, light: dict) -> _FloorLayer | None:
        """The layer for this camera pose, light and table: drawn the second time a frame of
        them is asked for (a layout's light that lasts one frame costs no extra render); None
        till then."""
        cp = self.copy
        key = (camera.T_world_camera.tobytes(), camera.intrinsics, tuple(camera._proj), self._table_version,
               cp.camera_body, tuple((k, tuple(v) if isinstance(v, (list, tuple)) else v)
                                     for k, v in sorted(light.items())))
        if self._layer is not None and self._layer.key == key:
            return self._layer
        if self._layer_asked != key:
            self._layer_asked = key
            return None
        # The objects out of the copy (last first: they are the last bodies it draws, and the
        # others keep their order), the layer drawn, the objects put back as the world has them.
        for name in reversed(list(cp.objects)):
            self._remove(name)
        try:
            rgba, zbuf, seg = self._draw(camera, light, floor=True)
        finally:
            self._sync()
        floor = seg == cp.floor
        lowest = None
        if light.get("shadow"):
            clip_of = self._light_clip(camera, light)
            ix, iy, threshold = self._seen_points(camera, clip_of, np.where(floor, zbuf, 1.0))
            lowest = self._lowest_thresholds(camera, ix, iy, threshold)
        self._layer = _FloorLayer(key, rgba, zbuf, floor, lowest)
        return self._layer

    def _objects_clear_floor(self, camera: SimCamera, light: dict, layer: _FloorLayer) -> bool:
        """Whether no object can shade a floor point of ``layer`` (its hull clears them all);
        always without shadows."""
        if layer.lowest is None or not layer.floor.any():
            return True
        clip_of = self._light_clip(camera, light)
        return all(_hull_clears(self._object_hull(name), clip_of, layer.lowest) for name in self.copy.objects)

    def _object_hull(self, name: str) -> np.ndarray:
        """The copy's object ``name``'s hull where it is now (vertices, world, m): its visual
        shapes' (``link_hulls``, measured once per object)."""
        c, body = self.copy.client, self.copy.objects[name].body
        if name not in self._object_hulls:
            rows = list(c.getVisualShapeData(body))
            key = "object " + repr([(v[2], v[3], v[4], v[5], v[6]) for v in rows])
            self._object_hulls[name] = link_hulls(key, {-1: rows})[-1]
        # the visual shapes' frames are the URDF link's; the base's pose is its inertia's
        pos, quat = c.getBasePositionAndOrientation(body)
        inertial = c.getDynamicsInfo(body, -1)
        T = tf.from_pos_quat(pos, quat) @ tf.inv(tf.from_pos_quat(inertial[3], inertial[4]))
        return tf.apply(T, self._object_hulls[name])

    def _light_clip(self, camera: SimCamera, light: dict) -> np.ndarray:
        """World -> the light's clip space (TinyRenderer's shadow map: the camera's projection
        from the light's view)."""
        V = _light_view(light["lightDirection"], light["lightDistance"])
        return np.asarray(camera._proj, dtype=float).reshape(4, 4).T @ V

    @staticmethod
    def _lowest_thresholds(camera: SimCamera, ix, iy, threshold) -> np.ndarray:
        """Each shadow map pixel's lowest threshold of the points (``_seen_points``) that look
        it up, lowered over ``SHADOW_MARGIN_PX`` and ``SHADOW_SLACK``: a value below it there
        shades none of them."""
        H, W = camera.intrinsics.height, camera.intrinsics.width
        lowest = np.full(H * W, np.inf, dtype=np.float32)
        np.minimum.at(lowest, iy * W + ix, threshold.astype(np.float32))
        k = np.ones((2 * SHADOW_MARGIN_PX + 1,) * 2, np.uint8)
        return cv2.erode(lowest.reshape(H, W), k) - SHADOW_SLACK

    # ------------------------------------------------------------------ the copy
    def _sync(self) -> str | None:
        """The copy made the world's scene now (its table, housing, objects and their poses; the
        light is each render's own); why it cannot be, or None."""
        w, cp = self.world, self.copy
        known = {w.table, w.robot, w.floor} | {o.body for o in w.objects.values()}
        if w.camera_body is not None:
            known.add(w.camera_body)
        if {w.client.getBodyUniqueId(i) for i in range(w.client.getNumBodies())} != known:
            return "a body the world does not track is in the scene"
        if any(w.client.getNumJoints(o.body) for o in w.objects.values()):
            return "an object with joints"
        if self._table_version != w._table_version:
            for name in list(cp.objects):
                self._remove(name)
            if w.layout is not None:
                cp.lay_out_table(w.layout)
            else:
                cp.clear_distractors()
            self._table_version = w._table_version
            self._floor_shown = (None, True)            # the copy's floor loaded anew, drawn
        if w.camera_body is not None and cp.camera_body is None:
            cp.camera_body = cp._make_camera_housing(w.camera_mount)
        for name in list(cp.objects):
            o = w.objects.get(name)
            if o is None or self._source[name] != (o.body, o.spec):
                self._remove(name)
        for name, o in w.objects.items():
            if name not in cp.objects:
                body = o.spec.create(cp.client, [0, 0, 2.0], [0, 0, 0, 1])
                cp.objects[name] = PlacedObject(name=name, body=body, spec=o.spec)
                self._source[name] = (o.body, o.spec)
            pos, quat = w.client.getBasePositionAndOrientation(o.body)
            cp.client.resetBasePositionAndOrientation(cp.objects[name].body, pos, quat)
        return None

    def _remove(self, name: str) -> None:
        self.copy.client.removeBody(self.copy.objects.pop(name).body)
        self._source.pop(name, None)
        self._object_hulls.pop(name, None)

    # ------------------------------------------------------------------ the robot's pixels
    def _robot_in_view(self, camera: SimCamera) -> str | None:
        """Why the robot might show in ``camera``'s frame now, or None: it cannot."""
        w = self.world
        if self._robot is None:
            self._robot = _RobotCopies.of(w)
        r = self._robot
        if set(r.shapes) - set(r.boxes) or -1 in r.shapes or r.unknown:
            return "a link of the robot has no visual box"
        links = sorted(r.shapes)
        states = w.client.getLinkStates(w.robot, links)
        self._link_pose = {l: tf.from_pos_quat(s[4], s[5]) for l, s in zip(links, states)}
        T_camera_world = tf.inv(camera.T_world_camera)
        p = np.stack([tf.apply(T_camera_world @ self._link_pose[l], r.boxes[l]) for l in links])
        out = boxes_out_of_view(p, camera.intrinsics, SimCamera.HIDE_MARGIN_PX)
        if np.any(_wholly_in_view(p, camera.intrinsics)):       # no need to draw it to know
            return "an arm or the head is in view"
        near = [l for l, o in zip(links, out) if not o]
        fixed = frozenset(l for l in near if l in r.fixed)
        key = (camera.T_world_camera.tobytes(), camera.intrinsics, fixed)
        if fixed and key not in r.fixed_seen:
            r.fixed_seen[key] = r.draws_a_pixel(camera, sorted(fixed), self._link_pose)
        if fixed and r.fixed_seen[key]:
            return "the robot's torso or pedestal is in view"
        # a moving link whose box is near the view but whose hull is not (a shoulder beside
        # the camera): nothing to draw
        moving = [l for l in near if l not in fixed and not hull_out_of_view(
            tf.apply(T_camera_world @ self._link_pose[l], r.hulls[l]), camera.intrinsics, SimCamera.HIDE_MARGIN_PX)]
        if moving and r.draws_a_pixel(camera, moving, self._link_pose):
            return "an arm or the head is in view"
        return None

    # ------------------------------------------------------------------ the robot's shadow
    def _robot_shadow_seen(self, camera: SimCamera, light: dict, zbuf) -> str | None:
        """Why the robot might shade a point of the robotless frame (its z-buffer ``zbuf``), or
        None: it cannot (see the module docstring)."""
        if not light.get("shadow"):
            return None
        intr = camera.intrinsics
        V = _light_view(light["lightDirection"], light["lightDistance"])
        clip_of = self._light_clip(camera, light)
        ix, iy, threshold = self._seen_points(camera, clip_of, zbuf)
        if not len(ix):
            return None
        lowest = self._lowest_thresholds(camera, ix, iy, threshold)
        k = np.ones((2 * SHADOW_MARGIN_PX + 1,) * 2, np.uint8)
        r, frozen = self._robot, self.world.frozen_joints()
        reach_w = max(float((tf.apply(self._link_pose[l], r.hulls[l]) @ clip_of[3, :3] + clip_of[3, 3]).max())
                      for l in r.shapes)
        if reach_w > intr.depth_max - FAR_CLEARANCE:
            return "the robot reaches the light's far plane"
        still = [l for l in sorted(r.shapes) if all(j in frozen for j in r.chain[l])]
        drawn = [l for l in sorted(r.shapes) if l not in still
                 and not _hull_clears(tf.apply(self._link_pose[l], r.hulls[l]), clip_of, lowest)]
        reach = r.still_map(camera, V, still, frozen, self._link_pose)
        if drawn:
            reach = np.maximum(reach, r.draw_from_light(camera, V, drawn, self._link_pose))
        if np.any(cv2.dilate(reach, k)[iy, ix] >= threshold - SHADOW_SLACK):
            return "the robot may cast a shadow the camera sees"
        return None

    def _seen_points(self, camera: SimCamera, clip_of: np.ndarray, zbuf) -> tuple:
        """The frame's drawn points (z-buffer ``zbuf`` below 1): the shadow map's pixel each
        looks up (column, row, as TinyRenderer clamps them) and its threshold there.  For one
        camera pose and light a pixel's lookup depends on its depth alone: each pixel's is kept
        from the frames before (``_seen``) and worked out again only where its depth changed
        (the objects' pixels, mostly)."""
        intr = camera.intrinsics
        W, H, n, f = intr.width, intr.height, intr.depth_min, intr.depth_max
        key = (camera.T_world_camera.tobytes(), clip_of.tobytes(), intr)
        if self._rays_key != key:
            # each pixel's ray (depth 1) in the light's clip space, and the camera's origin there
            v, u = np.mgrid[0:H, 0:W]
            ray = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones((H, W))], axis=-1).reshape(-1, 3)
            M = clip_of @ camera.T_world_camera
            self._rays = (ray @ M[:, :3].T).astype(np.float32), M[:, 3].astype(np.float32)
            self._rays_key = key
            # per pixel: the depth its lookup is for (NaN: none yet), the lookup's column, row and threshold
            self._seen = (np.full(H * W, np.nan, np.float32), np.zeros(H * W, np.int64), np.zeros(H * W, np.int64),
                          np.zeros(H * W, np.float32))
        zbuf = np.asarray(zbuf, dtype=np.float32).reshape(-1)
        depth, IX, IY, TH = self._seen
        todo = np.flatnonzero((zbuf != depth) & (zbuf < 1.0))
        z = linearise_depth(zbuf[todo], n, f)
        pc = self._rays[0][todo] * z[:, None] + self._rays[1]
        w = pc[:, 3]
        IX[todo] = np.clip(W / 2 * pc[:, 0] / w + W / 2, 0, W - 1).astype(np.int64)
        IY[todo] = np.clip(H / 2 * pc[:, 1] / w + H / 2, 0, H - 1).astype(np.int64)
        TH[todo] = SHADOW_BIAS - (pc[:, 2] + w) / 2
        depth[todo] = zbuf[todo]
        drawn = np.flatnonzero(zbuf < 1.0)
        return IX[drawn], IY[drawn], TH[drawn]

    # ------------------------------------------------------------------ end
    def close(self) -> None:
        """End the copy's client (the robot's copies stay for the process's other pictures)."""
        if self._copy is not None:
            self._copy.close()
