"""The PyBullet scene: floor, table, Baxter and the objects.  One ``World`` owns one physics
client, so several worlds can live in one process.

Frames: ``world`` (floor origin, z up) and ``base`` (Baxter's base link at the torso).  Poses
handed to and returned by this module are in the robot ``base`` frame unless named ``*_world``.

With ``SceneConfig.distractors`` the table also carries what a real one has (paper, a mat, tape,
a texture, an edge in view) under a varying light: ``World.lay_out_distractors``.
"""
from __future__ import annotations

import contextlib
import xml.etree.ElementTree as ET
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from twin import bullet
from twin.sim.camera import Lighting, set_scene_lighting
from twin.sim.merged_urdf import fixed_ancestors, merge_fixed_links, weld_joints
from twin import paths
from twin import transforms as tf
from twin.config import ConfigError, RobotConfig, SceneConfig
from twin.objects import ObjectSpec


@dataclass
class PlacedObject:
    """An object in the scene."""

    name: str
    body: int
    spec: ObjectSpec
    rest_z: float = 0.0        # m, base frame, height of its centre of mass after settling


@dataclass
class SceneState:
    """A saved physics state (``World.save``), the objects it holds, its table body and the
    joints frozen then (``World.freeze_joints``)."""

    state_id: int
    objects: dict = field(default_factory=dict)
    table_version: int = 0
    frozen: tuple = ()


#: The camera's housing on its torso mount (half sizes, m, in the camera's optical frame: x right,
#: y down, z forward): a D435, 90 x 25 x 25 mm, its front face at the optical centre (the
#: rendered view starts there, so the housing never shows in the camera's own frames).
CAMERA_BODY_HALF_EXTENTS = (0.045, 0.0125, 0.0125)

#: rad (or m): a welded joint (``World.welded``) asked to be this near where it is welded is
#: where it is; farther, the command is refused (``WeldedJointError``).
WELD_TOLERANCE = 1e-9


class WeldedJointError(RuntimeError):
    """A command asked a welded joint (``World.welded``: the parked arm and the head of a twin
    that commands one arm, ``SceneConfig.weld_parked``) to move."""


#: The plain table's colour (RGBA).
TABLE_RGBA = (0.72, 0.6, 0.45, 1.0)


# --------------------------------------------------------------------------------------
# Distractors: what a real table has besides the objects
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SheetKind:
    """A kind of flat sheet that lies on tables.  Metres."""

    length: tuple[float, float]       # m, range drawn from (the longer side)
    width: tuple[float, float]        # m, range drawn from
    thickness: float                  # m
    friction: float
    weight: float                     # relative chance of being drawn
    layer: int                        # stacking order: lower layers lie under higher ones


#: Paper (A4, 0.3 mm, white to off-white), a desk mat (dark, 2 mm) and tape strips (19-50 mm wide,
#: 0.2 mm, coloured).  Together they stay under ``MAX_SHEET_STACK``.
SHEET_KINDS = {
    "mat": SheetKind(length=(0.30, 0.45), width=(0.22, 0.35), thickness=0.002, friction=0.9,
                     weight=0.2, layer=0),
    "paper": SheetKind(length=(0.297, 0.297), width=(0.210, 0.210), thickness=0.0003, friction=0.45,
                       weight=0.4, layer=1),
    "tape": SheetKind(length=(0.10, 0.40), width=(0.019, 0.05), thickness=0.0002, friction=0.5,
                      weight=0.4, layer=2),
}
#: m, the most the sheets may rise above the table top, stacked: under the 4 mm above the table
#: where the executive starts to see an object (``twin.grasp_geometry.TABLE_TOLERANCE``).
MAX_SHEET_STACK = 0.0028
#: m, sheets are centred in the object region grown by this much on every side.
SHEET_REGION_MARGIN = 0.10
#: m, a table edge moved into view lies this far from the object region (range drawn from).
TABLE_EDGE_GAP = (0.04, 0.10)
#: Colours of tape (RGB).
TAPE_COLORS = ((0.20, 0.45, 0.85), (0.95, 0.85, 0.20), (0.80, 0.15, 0.15), (0.08, 0.08, 0.08),
               (0.95, 0.95, 0.92), (0.20, 0.60, 0.30), (0.60, 0.62, 0.65), (0.85, 0.78, 0.60))
#: Colours of mats (RGB, before a brightness factor).
MAT_COLORS = ((0.12, 0.32, 0.18), (0.12, 0.18, 0.38), (0.28, 0.28, 0.28), (0.10, 0.10, 0.10))
#: Table tops (RGB): wood, light wood, white laminate, grey, dark, a green lab bench.
TABLE_TOP_COLORS = ((0.72, 0.60, 0.45), (0.85, 0.75, 0.60), (0.90, 0.90, 0.88), (0.60, 0.60, 0.62),
                    (0.35, 0.33, 0.32), (0.45, 0.55, 0.50))
#: Table-top textures (``table_texture``): pattern ``k`` is ``TEXTURE_KINDS[k % 3]``.
TEXTURE_KINDS = ("noise", "wood", "checker")
#: How many texture patterns a world may load: TinyRenderer can neither free nor change a loaded
#: texture (3 MB each), so a world keeps each pattern it loads and draws one of these per placement.
TEXTURE_PATTERNS = 8
TEXTURE_TILE = 256                    # px, square: the table top's texels (the image is 4 x 4 of it)
#: The chance per placement that the table top is textured (else a plain colour).
TEXTURE_CHANCE = 0.75
_TEXTURE_SEED = 0x7E47                # patterns are made from (this, k): the same k, the same image


@dataclass(frozen=True)
class Sheet:
    """A flat sheet lying on the table.  It is a link of the table's body: a finger or an
    object touching it touches the table (``World.table``), and its pixels segment as the table.

    Attributes:
        kind: a ``SHEET_KINDS`` name.
        size: (length, width, thickness), m.
        xy: (2,) its centre, m, base frame.
        yaw: rad, of its length about z.
        z: m, height of its underside above the table top (0, or on a sheet below).
        rgba: its colour.
    """

    kind: str
    size: tuple[float, float, float]
    xy: tuple[float, float]
    yaw: float
    z: float
    rgba: tuple[float, float, float, float]

    @property
    def top(self) -> float:
        """m above the table top of its upper face."""
        return self.z + self.size[2]

    def corners(self) -> np.ndarray:
        """(4, 2) its corners, m, base frame."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * np.array(self.size[:2]) / 2
        return np.asarray(self.xy) + half @ np.array([[c, s], [-s, c]])

    def overlaps(self, other: "Sheet") -> bool:
        """Whether the two footprints overlap (separating axes of the two rectangles)."""
        a, b = self.corners(), other.corners()
        for yaw in (self.yaw, other.yaw):
            for axis in (np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])):
                pa, pb_ = a @ axis, b @ axis
                if pa.max() < pb_.min() or pb_.max() < pa.min():
                    return False
        return True


@dataclass(frozen=True)
class TableLayout:
    """The table of one placement with distractors on (``World.lay_out_distractors``).

    Attributes:
        x_range, y_range: m, base frame, the table top's extent (an edge moved into view shrinks it).
        edge: the edge moved into view: "near", "far", "right", "left", or None.
        sheets: the flat sheets on it, lower ones first.
        texture: the table top's texture pattern (``table_texture``), or None: plain.
        rgba: the table top's colour (it tints the texture).
        lighting: the scene's light.
    """

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    edge: str | None
    sheets: tuple[Sheet, ...]
    texture: int | None
    rgba: tuple[float, float, float, float]
    lighting: Lighting

    @property
    def top(self) -> float:
        """m, the highest sheet's upper face above the table top (0 without sheets)."""
        return max((sh.top for sh in self.sheets), default=0.0)


def table_texture(k: int, size: tuple[float, float]) -> np.ndarray:
    """Texture pattern ``k`` (0 <= k < ``TEXTURE_PATTERNS``) for a table top of ``size`` (x, y
    extent, m): (4 T, 4 T, 3) uint8 grey levels in about [140, 255] that the table's colour tints,
    ``T = TEXTURE_TILE``.

    PyBullet maps one quarter of a texture, per axis, onto a box's face whatever the box's size,
    so the image is one T x T tile (rows along +y, columns along +x, scaled to ``size`` so that
    the pattern is not stretched) repeated 4 x 4.  A pattern depends on ``k`` and ``size`` alone,
    so an attempt gets the same table whichever attempts its world ran before.  Kinds
    (``TEXTURE_KINDS``): mottled noise (a worn laminate), wood grain, a checker.
    """
    if not 0 <= k < TEXTURE_PATTERNS:
        raise ValueError(f"texture pattern {k!r} is not in [0, {TEXTURE_PATTERNS})")
    if not (size[0] > 0 and size[1] > 0):
        raise ValueError(f"a table top's size must be two positive lengths (m), got {size!r}")
    rng = np.random.default_rng(np.random.SeedSequence([_TEXTURE_SEED, k]))
    n, (lx, ly) = TEXTURE_TILE, size
    y, x = np.meshgrid(np.arange(n) * ly / n, np.arange(n) * lx / n, indexing="ij")   # m

    def noise(scale: float, beta: float) -> np.ndarray:
        # Gaussian noise whose features are about ``scale`` (m) and larger, zero mean, unit std.
        fy, fx = np.meshgrid(np.fft.fftfreq(n, ly / n), np.fft.fftfreq(n, lx / n), indexing="ij")  # 1/m
        img = np.fft.ifft2(np.fft.fft2(rng.normal(size=(n, n))) / (1.0 + np.hypot(fx, fy) * scale) ** beta).real
        return (img - img.mean()) / img.std()

    kind = TEXTURE_KINDS[k % len(TEXTURE_KINDS)]
    if kind == "noise":
        lum = 0.8 + 0.07 * noise(rng.uniform(0.05, 0.3), 2.0) + 0.03 * noise(0.01, 1.0)
    elif kind == "wood":
        spacing = rng.uniform(0.006, 0.02)                  # m between growth rings
        grain = 2 * np.pi * (x / spacing + 2.0 * noise(0.3, 2.5))
        lum = 0.8 + 0.1 * np.sin(grain) ** 3 + 0.04 * noise(0.1, 2.0) + 0.015 * noise(0.005, 1.0)
    else:
        cell = rng.uniform(0.02, 0.06)                      # m
        parity = (np.floor(x / cell) + np.floor(y / cell)) % 2
        lum = np.where(parity == 0, 0.95, rng.uniform(0.6, 0.85)) + 0.015 * noise(0.01, 1.0)
    grey = np.clip(np.round(255 * lum), 0, 255).astype(np.uint8)
    return np.tile(grey[..., None], (4, 4, 3))


def draw_lighting(rng: np.random.Generator) -> Lighting:
    """A light of a room: from above at 35-85 degrees elevation, any azimuth, white to slightly
    warm or cool, dimmer or brighter ambient than TinyRenderer's default."""
    az, el = rng.uniform(-np.pi, np.pi), np.radians(rng.uniform(35.0, 85.0))
    direction = (np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el))
    warm = rng.uniform(-1.0, 1.0)
    color = np.array([1.0 + 0.08 * warm, 1.0, 1.0 - 0.08 * warm])
    color /= color.max()
    return Lighting(direction=tuple(float(v) for v in direction), color=tuple(float(v) for v in color),
                    distance=float(rng.uniform(2.0, 4.0)), ambient=float(rng.uniform(0.4, 0.75)),
                    diffuse=float(rng.uniform(0.2, 0.55)), specular=float(rng.uniform(0.0, 0.2)))


def _sheet_color(kind: str, rng: np.random.Generator) -> tuple[float, float, float, float]:
    if kind == "paper":
        g = rng.uniform(0.88, 1.0)
        rgb = (g, g, g * rng.uniform(0.9, 1.0))
    elif kind == "mat":
        rgb = np.array(MAT_COLORS[int(rng.integers(len(MAT_COLORS)))]) * rng.uniform(0.8, 1.2)
    else:
        rgb = np.array(TAPE_COLORS[int(rng.integers(len(TAPE_COLORS)))]) * rng.uniform(0.9, 1.05)
    return tuple(float(v) for v in np.clip(rgb, 0.0, 1.0)) + (1.0,)


def draw_table_layout(scene: SceneConfig, rng: np.random.Generator) -> TableLayout:
    """Draw one placement's table from ``rng`` alone: an edge in view (``scene.table_edge_chance``),
    0 to ``scene.max_distractors`` sheets in and around the object region (each whole on the
    table; one that would stack above ``MAX_SHEET_STACK`` is left out), the top's texture and
    colour, and the light.  The object region itself stays on the table."""
    s = scene
    (ox0, ox1), (oy0, oy1) = s.object_x_range, s.object_y_range
    x_range, y_range, edge = [s.table_x_min, s.table_x_max], [-s.table_y_half, s.table_y_half], None
    if rng.random() < s.table_edge_chance:
        edge = ("near", "far", "right", "left")[int(rng.integers(4))]
        gap = rng.uniform(*TABLE_EDGE_GAP)
        if edge == "near":
            x_range[0] = max(x_range[0], ox0 - gap)
        elif edge == "far":
            x_range[1] = min(x_range[1], ox1 + gap)
        elif edge == "right":
            y_range[0] = max(y_range[0], oy0 - gap)
        else:
            y_range[1] = min(y_range[1], oy1 + gap)
    names = list(SHEET_KINDS)
    weights = np.array([SHEET_KINDS[n].weight for n in names])
    drawn = []
    for _ in range(int(rng.integers(0, s.max_distractors + 1))):
        kind = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        k = SHEET_KINDS[kind]
        size = (float(rng.uniform(*k.length)), float(rng.uniform(*k.width)), k.thickness)
        rgba = _sheet_color(kind, rng)
        m = SHEET_REGION_MARGIN
        for _ in range(10):
            sheet = Sheet(kind, size, (float(rng.uniform(ox0 - m, ox1 + m)), float(rng.uniform(oy0 - m, oy1 + m))),
                          float(rng.uniform(-np.pi, np.pi)), 0.0, rgba)
            c = sheet.corners()
            if (c[:, 0].min() >= x_range[0] and c[:, 0].max() <= x_range[1]
                    and c[:, 1].min() >= y_range[0] and c[:, 1].max() <= y_range[1]):
                drawn.append(sheet)
                break
    sheets = []
    for sheet in sorted(drawn, key=lambda sh: SHEET_KINDS[sh.kind].layer):
        z = max((below.top for below in sheets if below.overlaps(sheet)), default=0.0)
        if z + sheet.size[2] <= MAX_SHEET_STACK:
            sheets.append(Sheet(sheet.kind, sheet.size, sheet.xy, sheet.yaw, z, sheet.rgba))
    texture = int(rng.integers(TEXTURE_PATTERNS)) if rng.random() < TEXTURE_CHANCE else None
    top = np.array(TABLE_TOP_COLORS[int(rng.integers(len(TABLE_TOP_COLORS)))]) * rng.uniform(0.9, 1.1)
    rgba = tuple(float(v) for v in np.clip(top, 0.0, 1.0)) + (1.0,)
    return TableLayout(tuple(x_range), tuple(y_range), edge, tuple(sheets), texture, rgba, draw_lighting(rng))


class World:
    """The twin's physics world.

    Args:
        robot: the robot description.
        scene: table and workspace geometry, time step.
        gui: open the PyBullet GUI instead of the headless DIRECT mode.
        rng: the scene's generator, which the simulated sensors draw their noise from (default
            seeded 0); whoever stages the scene may replace it (``rng`` attribute) per attempt.
        one_arm: the one arm whoever uses the world commands (the trial's stage: the setup's
            ``driver.arm``).  Where it is the robot's default arm (the one at neutral) and the
            scene asks (``SceneConfig.weld_parked``), the other arm, its gripper and the head are
            welded where they are parked (``welded``).  None (the emulator, the mirror, the real
            robot's preview: they move both arms): every joint can move.
    """

    def __init__(self, robot: RobotConfig | None = None, scene: SceneConfig | None = None,
                 gui: bool = False, rng: np.random.Generator | None = None, one_arm: str | None = None):
        self.robot_config = robot or RobotConfig.from_yaml()
        self.scene = scene or SceneConfig()
        self.one_arm = one_arm
        self.gui = gui
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.client = bullet.connect(gui)
        c = self.client
        if gui:
            c.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0)
        c.setGravity(0, 0, -9.81)
        c.setTimeStep(self.scene.time_step)
        c.setPhysicsEngineParameter(numSolverIterations=self.scene.solver_iterations)
        c.setAdditionalSearchPath(str(paths.pybullet_data_dir()))
        self.time = 0.0
        self._frozen: dict[str, float] = {}        # ``freeze_joints``: joint -> position held
        #: joint -> the position (rad or m) it is welded at (``one_arm``, ``SceneConfig.weld_parked``)
        self.welded: dict[str, float] = {}
        self._unwelded = None           # (client, body, joint -> index) of the robot unwelded, once asked
        self._frozen_rows: tuple = ([], [], [])
        self.objects: dict[str, PlacedObject] = {}
        #: The table's distractors, light and texture of this placement (``lay_out_distractors``);
        #: None: the plain table under the camera's fixed light.
        self.layout: TableLayout | None = None
        self.table_rgba = TABLE_RGBA        # the table top's colour now
        self._textures: dict[int, int] = {}      # texture pattern -> PyBullet texture id
        self._table_version = 0                  # counts table rebuilds (``restore`` checks it)
        self.T_world_base = tf.from_xyz_rpy(self.robot_config.base_xyz, self.robot_config.base_rpy)
        self.floor: int | None = None           # loaded after the table and the robot (``_load_floor``)
        self.camera_body: int | None = None     # the camera's housing (``add_camera_body``)
        self.camera_mount: np.ndarray | None = None     # the ``T_base_camera`` it was put at
        self.camera_body_collides = False
        #: the finger pads' friction per material (``set_contact_model``); None: each object's own
        self.contact = None
        self._build_table()
        self._load_robot()
        self._load_floor()

    # ------------------------------------------------------------------ construction
    @property
    def table_top_z(self) -> float:
        """Height of the table top in the base frame (m)."""
        return self.scene.table_height - self.T_world_base[2, 3]

    def _load_floor(self) -> None:
        """(Re)load the floor (pybullet's ``plane.urdf``, 200 m across) after the table and the
        robot: at the start and after each table rebuild (``lay_out_table``,
        ``clear_distractors``).  TinyRenderer draws bodies in the order they were loaded and
        shades every pixel nearer than what was drawn before: a floor drawn first was shaded
        across the whole frame and then hidden under the table, one drawn last only where it
        shows.  The same frame to the bit, for less of its time; PyBullet pairs the bodies for
        its collision checks in their load order, so the physics' last digits differ from a
        floor loaded first."""
        c = self.client
        if self.floor is not None:
            c.removeBody(self.floor)
        self.floor = c.loadURDF(str(paths.pybullet_data_dir() / "plane.urdf"))

    def _build_table(self):
        s, c = self.scene, self.client
        half = np.array([(s.table_x_max - s.table_x_min) / 2, s.table_y_half, s.table_height / 2])
        centre_base = np.array([(s.table_x_min + s.table_x_max) / 2, 0.0, self.table_top_z - half[2]])
        col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist())
        vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=list(TABLE_RGBA))
        self.table = c.createMultiBody(0, col, vis, basePosition=tf.apply(self.T_world_base, centre_base).tolist())
        c.changeDynamics(self.table, -1, lateralFriction=s.table_friction)
        self.table_rgba = TABLE_RGBA

    def _build_table_with(self, layout: TableLayout):
        """Replace the table body by one of ``layout``'s extent carrying its sheets as fixed
        links, textured and coloured as it says."""
        s, c = self.scene, self.client
        (x0, x1), (y0, y1) = layout.x_range, layout.y_range
        half = np.array([(x1 - x0) / 2, (y1 - y0) / 2, s.table_height / 2])
        centre_base = np.array([(x0 + x1) / 2, (y0 + y1) / 2, self.table_top_z - half[2]])
        links = {"linkMasses": [], "linkCollisionShapeIndices": [], "linkVisualShapeIndices": [],
                 "linkPositions": [], "linkOrientations": [], "linkInertialFramePositions": [],
                 "linkInertialFrameOrientations": [], "linkParentIndices": [], "linkJointTypes": [],
                 "linkJointAxis": []}
        for sh in layout.sheets:
            sheet_half = [sh.size[0] / 2, sh.size[1] / 2, sh.size[2] / 2]
            links["linkMasses"].append(0.0)
            links["linkCollisionShapeIndices"].append(c.createCollisionShape(pb.GEOM_BOX, halfExtents=sheet_half))
            links["linkVisualShapeIndices"].append(
                c.createVisualShape(pb.GEOM_BOX, halfExtents=sheet_half, rgbaColor=list(sh.rgba)))
            # In the table body's frame (its centre): on the top, or on the sheet below.
            links["linkPositions"].append([sh.xy[0] - centre_base[0], sh.xy[1] - centre_base[1],
                                           half[2] + sh.z + sh.size[2] / 2])
            links["linkOrientations"].append(Rotation.from_euler("z", sh.yaw).as_quat().tolist())
            links["linkInertialFramePositions"].append([0.0, 0.0, 0.0])
            links["linkInertialFrameOrientations"].append([0.0, 0.0, 0.0, 1.0])
            links["linkParentIndices"].append(0)
            links["linkJointTypes"].append(pb.JOINT_FIXED)
            links["linkJointAxis"].append([0.0, 0.0, 1.0])
        col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist())
        vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=list(layout.rgba))
        c.removeBody(self.table)
        pos, quat = tf.to_pos_quat(self.T_world_base @ tf.make(np.eye(3), centre_base))
        self.table = c.createMultiBody(0, col, vis, basePosition=pos.tolist(), baseOrientation=quat.tolist(),
                                       **links)
        c.changeDynamics(self.table, -1, lateralFriction=s.table_friction)
        for i, sh in enumerate(layout.sheets):
            c.changeDynamics(self.table, i, lateralFriction=SHEET_KINDS[sh.kind].friction)
        if layout.texture is not None:
            c.changeVisualShape(self.table, -1, textureUniqueId=self._texture(layout.texture))
        self.table_rgba = layout.rgba

    def _texture(self, k: int) -> int:
        """The PyBullet texture of pattern ``k``, loaded on first use (through a temporary PNG,
        removed at once: PyBullet loads textures only from files).  It is scaled to the full
        table; on a table shrunk by an edge in view it shows up to a third finer."""
        if k not in self._textures:
            import cv2

            with tempfile.TemporaryDirectory(prefix="twin_texture_") as tmp:
                path = Path(tmp) / f"table_{k}.png"
                s = self.scene
                image = table_texture(k, (s.table_x_max - s.table_x_min, 2 * s.table_y_half))
                if not cv2.imwrite(str(path), image[..., ::-1]):
                    raise RuntimeError(f"could not write the table texture {path}")
                tex = self.client.loadTexture(str(path))
            if tex < 0:
                raise RuntimeError(f"PyBullet could not load the table texture pattern {k}")
            self._textures[k] = tex
        return self._textures[k]

    def _load_robot(self):
        rc, c = self.robot_config, self.client
        urdf = rc.urdf_file()
        #: link name -> (the link of the loaded robot that carries it, ``T_carrier_link``) for the
        #: links folded into another (``SceneConfig.merge_fixed_links``); empty when none was.
        self.link_frames: dict[str, tuple[str, np.ndarray]] = {}
        self._folded_drawn: frozenset = frozenset()      # folded links with a visual shape
        root = ET.parse(urdf).getroot()
        if self.scene.merge_fixed_links:
            merged = merge_fixed_links(urdf, self._links_kept(root))
            urdf, self.link_frames, self._folded_drawn = merged.path, merged.frames, merged.drawn
        if self.one_arm == rc.default_arm and self.scene.weld_parked:
            self.welded = self._parked_pose({j.get("name") for j in root.findall("joint")})
            self._unwelded_urdf = str(urdf)
            urdf = weld_joints(urdf, self.welded)
        self.robot_urdf = str(urdf)             # the file loaded (folded, welded, where they are)
        self.robot = self.load_robot_into(c)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {"base": -1}
        self.movable_joints: list[str] = []
        for j in range(c.getNumJoints(self.robot)):
            info = c.getJointInfo(self.robot, j)
            name, jtype, link = info[1].decode(), info[2], info[12].decode()
            self.joint_index[name] = j
            self.link_index[link] = j
            if jtype != pb.JOINT_FIXED:
                self.movable_joints.append(name)
        for side, arm in rc.arms.items():
            for n in arm.joints + arm.gripper.joints + (arm.tcp_link,):
                if n not in self.joint_index and n not in self.link_index:
                    raise ConfigError(f"{rc.source}: {n!r} is not in the URDF {rc.urdf_file()}")
            for n in arm.gripper.joints:
                link = self.joint_index[n]
                tip = self.link_index.get(c.getJointInfo(self.robot, link)[12].decode() + "_tip")
                # Compliant finger contacts only where the scene asks (``SceneConfig.finger_stiffness``).
                compliance = ({} if self.scene.finger_stiffness is None else
                              {"contactStiffness": self.scene.finger_stiffness,
                               "contactDamping": self.scene.finger_damping})
                for li in (link, tip):
                    if li is not None:
                        c.changeDynamics(self.robot, li, lateralFriction=arm.gripper.finger_friction,
                                         spinningFriction=0.002, frictionAnchor=True, **compliance)
        # Arms: the grasping arm at neutral, the other parked out of the camera's view.
        for side, arm in rc.arms.items():
            pose = arm.neutral if side == rc.default_arm else arm.parked
            self.reset_joints(arm.joints, pose)
            self.hold_joints(arm.joints, pose, arm.max_effort)
            travel = arm.gripper.finger_travel
            self.reset_joints(arm.gripper.joints, [travel, -travel])
            self.hold_joints(arm.gripper.joints, [travel, -travel], [arm.gripper.force_limit] * 2)
        if "head_pan" in self.joint_index:
            self.reset_joints(["head_pan"], [0.0])
            self.hold_joints(["head_pan"], [0.0], [10.0])
        if self.scene.freeze_parked:            # (welded ones are not frozen: ``freeze_joints``)
            self.freeze_joints(list(self._parked_pose(self.joint_index)))

    def _parked_pose(self, joints) -> dict[str, float]:
        """What stands still where ``_load_robot`` puts it (what ``one_arm`` welds, else what
        ``freeze_parked`` freezes): the joints of the arm that is not grasping (parked), of its
        gripper (open) and the head's (ahead); joint -> rad or m.  ``joints``: the URDF's joint
        names."""
        rc, out = self.robot_config, {}
        for side, arm in rc.arms.items():
            if side != rc.default_arm:
                travel = arm.gripper.finger_travel
                out.update(zip(arm.joints, arm.parked))
                out.update(zip(arm.gripper.joints, (travel, -travel)))
        if "head_pan" in joints:
            out["head_pan"] = 0.0
        return {n: float(q) for n, q in out.items()}

    def _refuse_welded(self, names, positions) -> None:
        """Raise ``WeldedJointError`` if any welded joint of ``names`` is asked to be elsewhere."""
        for n, q in zip(names, positions):
            if n in self.welded and abs(float(q) - self.welded[n]) > WELD_TOLERANCE:
                raise WeldedJointError(
                    f"joint {n!r} is welded at {self.welded[n]:.4f} (the parked arm and the head of a twin "
                    f"that commands the {self.robot_config.default_arm} arm alone, scene.weld_parked): "
                    f"it cannot go to {float(q):.4f}; set scene.weld_parked: false in the setup file to "
                    "command it")

    def load_robot_into(self, client, urdf: str | None = None) -> int:
        """Load this world's robot (``robot_urdf``, or ``urdf``, at ``T_world_base``, as the world
        loads it) into ``client``; returns its body id.  Also for a copy of it elsewhere (a test
        compares ``twin.sim.picture``'s shapes with one): the same links, shapes and frames."""
        client.setAdditionalSearchPath(str(self.robot_config.mesh_search_path()))
        pos, quat = tf.to_pos_quat(self.T_world_base)
        return client.loadURDF(urdf or self.robot_urdf, pos.tolist(), quat.tolist(), useFixedBase=True,
                               flags=pb.URDF_USE_INERTIA_FROM_FILE)

    def _links_kept(self, root: ET.Element) -> set[str]:
        """The fixed-joint links ``merge_fixed_links`` leaves links of their own: each arm's hand
        from the wrist to the TCP (frames the executive and the wrench model read), the finger
        tips (contact surfaces told apart from the fingers) and, off the arms, every link with a
        collision shape (the torso, the pedestal, the head's covers: the surfaces a refusal
        names).  An arm's other fixed links (covers, sensor mounts) join the link that moves them.
        ``root``: the parsed URDF."""
        links = {l.get("name"): l for l in root.findall("link")}
        joints = {j.get("name"): j for j in root.findall("joint")}
        children: dict[str, list[str]] = {}
        for j in joints.values():
            children.setdefault(j.find("parent").get("link"), []).append(j.find("child").get("link"))
        on_arm: set[str] = set()
        keep: set[str] = set()
        for arm in self.robot_config.arms.values():
            todo = [joints[arm.joints[0]].find("child").get("link")] if arm.joints[0] in joints else []
            while todo:
                n = todo.pop()
                on_arm.add(n)
                todo += children.get(n, [])
            if arm.tcp_link in links:
                keep.update(fixed_ancestors(root, arm.tcp_link))
            # a finger's tip is the link named after the finger's link with ``_tip`` (as ``_load_robot``)
            keep.update(joints[j].find("child").get("link") + "_tip" for j in arm.gripper.joints
                        if j in joints and joints[j].find("child").get("link") + "_tip" in links)
        keep.update(n for n, l in links.items() if n not in on_arm and l.find("collision") is not None)
        return keep

    def carrier_index(self, link: str) -> int:
        """The index of the loaded robot's link that is ``link`` or carries it (``link_frames``)."""
        return self.link_index[self.link_frames[link][0] if link in self.link_frames else link]

    def visual_bounds(self) -> dict[int, np.ndarray]:
        """Corners (n, 3, m) bounding each link's visual shapes in its own frame, by link index of
        the loaded robot (``twin.selfmask.link_visual_bounds`` of the URDF, a folded link's boxes
        carried into the link that holds it): for ``SimCamera.hide_unseen``."""
        from twin.selfmask import link_visual_bounds

        bounds = link_visual_bounds(self.robot_config, by_name=True)
        out: dict[int, np.ndarray] = {}
        for name, corners in bounds.items():
            T = self.link_frames[name][1] if name in self.link_frames else np.eye(4)
            idx = self.carrier_index(name)
            pts = corners @ T[:3, :3].T + T[:3, 3]
            out[idx] = pts if idx not in out else np.vstack([out[idx], pts])
        # A link drawn with no measured box is always drawn, and so is whatever carries it.
        for name in self._folded_drawn - set(bounds):
            out.pop(self.carrier_index(name), None)
        return out

    def couple_fingers(self, side: str, force: float) -> None:
        """Couple ``side``'s two fingers as Baxter's linkage does (a gear constraint of up to
        ``force`` N, the mimic finger at ``mimic.multiplier`` times the driven one), with the
        mimic finger's own motor off: one motor and one force limit for the pair.  A welded
        gripper (``welded``) has nothing to couple."""
        g = self.robot_config.arm(side).gripper
        if all(j in self.welded for j in g.joints):
            return
        driven, mimic = (self.joint_index[j] for j in g.joints)
        c = self.client
        if getattr(self, "_couplings", {}).get(side) is not None:
            return
        cid = c.createConstraint(self.robot, driven, self.robot, mimic, jointType=pb.JOINT_GEAR,
                                 jointAxis=[1, 0, 0], parentFramePosition=[0, 0, 0], childFramePosition=[0, 0, 0])
        c.changeConstraint(cid, gearRatio=-1.0 / g.mimic.multiplier, maxForce=float(force), erp=0.2)
        c.setJointMotorControl2(self.robot, mimic, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0)
        c.setJointMotorControl2(self.robot, mimic, pb.POSITION_CONTROL, force=0.0)
        self._couplings = {**getattr(self, "_couplings", {}), side: cid}

    def set_contact_model(self, contact) -> None:
        """Finger pads and objects with the friction of their materials (``twin.fidelity.ContactModel``):
        the pads 1.0, each object placed from now on its material's coefficient against rubber,
        which PyBullet's product then makes the coefficient of every pad contact."""
        self.contact = contact
        for side, arm in self.robot_config.arms.items():
            for n in arm.gripper.joints:
                link = self.joint_index[n]
                tip = self.link_index.get(self.client.getJointInfo(self.robot, link)[12].decode() + "_tip")
                for li in (link, tip):
                    if li is not None:
                        self.client.changeDynamics(self.robot, li, lateralFriction=1.0)

    def add_camera_body(self, T_base_camera: np.ndarray, collide: bool = True) -> int:
        """Put the camera's housing (``CAMERA_BODY_HALF_EXTENTS``) at ``T_base_camera`` (4x4, m:
        the camera's true mount), a fixed body on the torso.  With ``collide`` the arms hit it
        (contacts, the preview); without, they pass through it and only its clearance is
        measured (``getClosestPoints``).  Returns its body id (``camera_body``); once per world."""
        if self.camera_body is not None:
            raise ValueError("the world already has its camera body")
        c = self.client
        self.camera_mount = np.asarray(T_base_camera, dtype=float).copy()
        self.camera_body = self._make_camera_housing(self.camera_mount)
        self.camera_body_collides = bool(collide)
        # It is bolted to the torso: only the arms can run into it (a mount moved back into the
        # torso's outline must not read as the torso hitting the camera).
        arms = self.arm_links()
        for link in range(-1, c.getNumJoints(self.robot)):
            if not collide or link not in arms:
                c.setCollisionFilterPair(self.robot, self.camera_body, link, -1, 0)
        return self.camera_body

    def _make_camera_housing(self, T_base_camera: np.ndarray) -> int:
        """The housing's body at ``T_base_camera`` (``add_camera_body``; a robotless copy of the
        scene makes its own with it)."""
        c = self.client
        half = list(CAMERA_BODY_HALF_EXTENTS)
        col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.15, 0.15, 0.15, 1])
        T_camera_housing = tf.make(np.eye(3), [0.0, 0.0, -half[2]])
        pos, quat = tf.to_pos_quat(self.T_world_base @ T_base_camera @ T_camera_housing)
        return c.createMultiBody(0, col, vis, basePosition=pos.tolist(), baseOrientation=quat.tolist())

    def arm_links(self) -> frozenset[int]:
        """The robot's links that its arms' joints move (every arm, from its first joint down to
        the finger tips)."""
        c = self.client
        parent = {j: c.getJointInfo(self.robot, j)[16] for j in range(c.getNumJoints(self.robot))}
        roots = {self.joint_index[self.robot_config.arm(side).joints[0]] for side in self.robot_config.arms}
        out = set()
        for j in parent:
            k = j
            while k != -1 and k not in roots:
                k = parent[k]
            if k != -1:
                out.add(j)
        return frozenset(out)

    # ------------------------------------------------------------------ joints
    def reset_joints(self, names, positions):
        """Teleport joints (no dynamics); for set-up only.  A frozen joint stays frozen, there; a
        welded one (``welded``) may only be put where it is welded.

        Raises:
            WeldedJointError: a welded joint asked to go elsewhere (nothing moved).
        """
        if self.welded and not self.welded.keys().isdisjoint(names):
            names, positions = list(names), list(positions)
            self._refuse_welded(names, positions)
            kept = [(n, q) for n, q in zip(names, positions) if n not in self.welded]
            names, positions = [n for n, _ in kept], [q for _, q in kept]
        for n, q in zip(names, positions):
            self.client.resetJointState(self.robot, self.joint_index[n], float(q), 0.0)
            if n in self._frozen:
                self._frozen[n] = float(q)
        if self._frozen and any(n in self._frozen for n in names):
            self._frozen_changed()

    # ------------------------------------------------------------------ frozen joints
    def freeze_joints(self, names) -> None:
        """Hold the named joints exactly where they are, kinematically, until a command moves them.

        Their motors leave the solver (each held joint's motor is a constraint row that the
        solver's 50 iterations go over; the parked arm's and the head's ten are 40 % of a physics
        step) and after every step their positions are put back and their velocities zeroed.
        The rest of the robot moves as it would beside motor-held joints: with the base fixed,
        one arm's joints do not act on the other's (only where the solver stops early, below
        its residual threshold, do the last digits differ).  ``hold_joints`` at the frozen
        positions keeps them frozen; any other command on a frozen joint thaws it first, its
        motor taking over from there; ``reset_joints`` moves a frozen joint and keeps it frozen.
        ``joint_efforts`` reports, for a frozen joint, the torque that holds it against gravity.
        A welded joint (``welded``) stands still as it is and is not frozen."""
        names = [n for n in names if n not in self._frozen and n not in self.welded]
        if not names:
            return
        idx = [self.joint_index[n] for n in names]
        for n, st in zip(names, self.client.getJointStates(self.robot, idx)):
            self._frozen[n] = float(st[0])
        self.client.setJointMotorControlArray(self.robot, idx, pb.POSITION_CONTROL, forces=[0.0] * len(idx))
        self._frozen_changed()

    def frozen_joints(self) -> dict[str, float]:
        """The frozen joints (``freeze_joints``) and the positions (rad or m) they are held at."""
        return dict(self._frozen)

    def _thaw(self, names) -> None:
        for n in names:
            self._frozen.pop(n, None)
        self._frozen_changed()

    def _frozen_changed(self) -> None:
        names = list(self._frozen)
        self._frozen_rows = ([self.joint_index[n] for n in names], [[self._frozen[n]] for n in names],
                             [[0.0] for _ in names])

    def _keep_frozen(self) -> None:
        idx, q, v = self._frozen_rows
        if idx:
            self.client.resetJointStatesMultiDof(self.robot, idx, q, v)

    def joint_efforts(self, names) -> np.ndarray:
        """N m (or N) on the named joints: their motors' last torque, or for a frozen or welded
        joint the torque that holds it where it is against gravity (what its motor would apply)."""
        idx = [self.joint_index[n] for n in names]
        efforts = np.array([s[3] for s in self.client.getJointStates(self.robot, idx)], dtype=float)
        still = {n: self.welded.get(n, self._frozen.get(n)) for n in names
                 if n in self.welded or n in self._frozen}
        if still:                   # at the whole robot's pose now (a thawed arm beside may move)
            holding = dict(zip(still, self.gravity_torques(list(still), list(still.values()))))
            efforts = np.array([holding.get(n, e) for n, e in zip(names, efforts)])
        return efforts

    def hold_joints(self, names, positions, forces, velocities=None):
        """Command position control on joints (rad or m) with maximal forces (N m or N).  A
        frozen joint held at its frozen position (zero velocity, not every force 0) stays frozen;
        one commanded elsewhere, or let go, thaws.  A welded joint (``welded``) held where it is
        welded is left as it is.

        Raises:
            WeldedJointError: a welded joint commanded elsewhere, given a velocity or let go
                (nothing commanded).
        """
        if self.welded and not self.welded.keys().isdisjoint(names):
            names, positions, forces, velocities = self._without_welded(names, positions, forces, velocities)
            if not names:
                return
        if self._frozen and not self._frozen.keys().isdisjoint(names):
            frozen = [n for n in names if n in self._frozen]
            still = (len(frozen) == len(names)
                     and all(float(q) == self._frozen[n] for n, q in zip(names, positions))
                     and (velocities is None or not np.any(np.asarray(velocities, dtype=float)))
                     and bool(np.any(np.asarray(forces, dtype=float) > 0)))     # not let go limp
            # (a coupled gripper's mimic finger has no motor of its own: force 0 beside the driven one)
            if still:
                return
            self._thaw(frozen)
        idx = self._indices(names)
        kwargs = {}
        if velocities is not None:
            kwargs["targetVelocities"] = np.asarray(velocities, dtype=float).tolist()
        self.client.setJointMotorControlArray(
            self.robot, idx, pb.POSITION_CONTROL, targetPositions=np.asarray(positions, dtype=float).tolist(),
            forces=np.asarray(forces, dtype=float).tolist(), **kwargs)

    def _without_welded(self, names, positions, forces, velocities) -> tuple:
        """``hold_joints``' arguments with the welded joints taken out, once they are found to
        be held where they are welded, still and not let go."""
        names, positions = list(names), np.asarray(positions, dtype=float).tolist()
        forces = np.broadcast_to(np.asarray(forces, dtype=float), (len(names),)).tolist()
        v = [0.0] * len(names) if velocities is None else np.asarray(velocities, dtype=float).tolist()
        self._refuse_welded(names, positions)
        for n, f, vel in zip(names, forces, v):
            if n in self.welded and (vel != 0.0 or f <= 0.0):
                raise WeldedJointError(f"joint {n!r} is welded at {self.welded[n]:.4f} (scene.weld_parked): it "
                                       "cannot be given a velocity or let go; set scene.weld_parked: false "
                                       "in the setup file to command it")
        keep = [i for i, n in enumerate(names) if n not in self.welded]
        return ([names[i] for i in keep], [positions[i] for i in keep], [forces[i] for i in keep],
                None if velocities is None else [v[i] for i in keep])

    def gravity_torques(self, names, positions) -> np.ndarray:
        """N m (or N) the named joints need to hold the robot still against gravity with those
        joints at ``positions`` and every other joint where it is (PyBullet's inverse dynamics).
        A welded joint's (``welded``) is the torque that would hold it where it is welded."""
        if self.welded and not self.welded.keys().isdisjoint(names):
            return self._gravity_torques_welded(list(names), list(positions))
        idx = {n: i for i, n in enumerate(self.movable_joints)}
        q = [s[0] for s in self.client.getJointStates(self.robot, self._indices(self.movable_joints))]
        for n, v in zip(names, positions):
            q[idx[n]] = float(v)
        zero = [0.0] * len(q)
        tau = self.client.calculateInverseDynamics(self.robot, q, zero, zero)
        return np.array([tau[idx[n]] for n in names])

    def _gravity_torques_welded(self, names: list, positions: list) -> np.ndarray:
        # A welded joint has no degree of freedom to ask PyBullet about: its torque comes from a
        # copy of the robot without the welds, in a client of its own (made on first use), at
        # the pose here.  With the base fixed, the torque at a joint depends on the links below
        # it alone: the welded arm's and head's do not depend on where the other arm is.
        if self._unwelded is None:
            client = bullet.connect(False)
            body = self.load_robot_into(client, self._unwelded_urdf)
            infos = [client.getJointInfo(body, j) for j in range(client.getNumJoints(body))]
            client.setGravity(0, 0, -9.81)
            order = {i[1].decode(): k for k, i in enumerate(i for i in infos if i[2] != pb.JOINT_FIXED)}
            self._unwelded = (client, body, order)
        client, body, order = self._unwelded
        q = [0.0] * len(order)
        here = dict(zip(self.movable_joints, (s[0] for s in self.client.getJointStates(
            self.robot, self._indices(self.movable_joints)))))
        for n, k in order.items():
            q[k] = here.get(n, self.welded.get(n, 0.0))
        for n, v in zip(names, positions):
            q[order[n]] = float(v)
        zero = [0.0] * len(q)
        tau = client.calculateInverseDynamics(body, q, zero, zero)
        return np.array([tau[order[n]] for n in names])

    def _indices(self, names) -> list[int]:
        """The joint indices of ``names``, looked up once per tuple of names (the physics loop
        reads and commands the same arm's joints at every step)."""
        cache = self.__dict__.setdefault("_indices_of", {})
        key = names if isinstance(names, tuple) else tuple(names)
        idx = cache.get(key)
        if idx is None:
            idx = cache[key] = [self.joint_index[n] for n in key]
        return idx

    def joint_states(self, names) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the named joints (a welded one's, ``welded``: where it is
        welded, and 0)."""
        states = self.client.getJointStates(self.robot, self._indices(names))
        q, v = np.array([s[0] for s in states]), np.array([s[1] for s in states])
        if self.welded and not self.welded.keys().isdisjoint(names):
            for i, n in enumerate(names):
                if n in self.welded:
                    q[i], v[i] = self.welded[n], 0.0
        return q, v

    def link_pose(self, link: str) -> np.ndarray:
        """``T_base_link`` of a robot link (4x4, m); a link folded into another
        (``link_frames``) at its place on that one."""
        if link in self.link_frames:
            carrier, T = self.link_frames[link]
            return self.link_pose(carrier) @ T
        if link == "base":
            return np.eye(4)
        s = self.client.getLinkState(self.robot, self.link_index[link], computeForwardKinematics=True)
        return tf.inv(self.T_world_base) @ tf.from_pos_quat(s[4], s[5])

    def _base_from_world(self) -> np.ndarray:
        """The inverse of ``T_world_base``, computed again only where that was replaced."""
        T = self.__dict__.get("_T_base_world")
        if T is None or self.__dict__.get("_T_base_world_of") is not self.T_world_base:
            T = self.__dict__["_T_base_world"] = tf.inv(self.T_world_base)
            self.__dict__["_T_base_world_of"] = self.T_world_base
        return T

    def link_position(self, link: str) -> np.ndarray:
        """The origin of a robot link's frame (3, m, base frame) as the last physics step left it
        (no forward kinematics: what that step's contacts were found at; after a joint reset, use
        ``link_pose``).  The cheap read of the wrench model's 100 Hz readings (a link folded into
        another, ``link_frames``, is found by ``link_pose``: forward kinematics of now)."""
        if link in self.link_frames:
            return self.link_pose(link)[:3, 3]
        s = self.client.getLinkState(self.robot, self.link_index[link])
        T = self._base_from_world()
        return T[:3, :3] @ np.asarray(s[4], dtype=float) + T[:3, 3]

    # ------------------------------------------------------------------ time
    def step(self, n: int = 1):
        """Advance the physics by ``n`` fixed time steps."""
        c, frozen = self.client, bool(self._frozen)
        for _ in range(n):
            c.stepSimulation()
            if frozen:
                self._keep_frozen()
        self.time += n * self.scene.time_step

    def settle(self, max_time: float | None = None) -> bool:
        """Step until every object is at rest or ``max_time`` (s) passes; True if at rest."""
        max_time = self.scene.settle_time if max_time is None else max_time
        steps = int(round(max_time / self.scene.time_step))
        for i in range(steps):
            self.step()
            if i % 10 == 9 and self.objects_at_rest():
                return True
        return self.objects_at_rest()

    def objects_at_rest(self) -> bool:
        tol = self.scene.settle_speed
        for o in self.objects.values():
            v, w = self.client.getBaseVelocity(o.body)
            if np.linalg.norm(v) > tol or np.linalg.norm(w) > 10 * tol:
                return False
        return True

    # ------------------------------------------------------------------ objects
    def add_object(self, spec: ObjectSpec, xy: tuple[float, float], yaw: float,
                   name: str | None = None) -> PlacedObject:
        """Load ``spec`` and put it on the table at ``xy`` (m, base frame) turned by ``yaw`` (rad).
        ``spec`` is a ``twin.objects.ObjectSpec`` or anything else that makes its body with
        ``create(client, position, quaternion)`` (``twin.datagen.objects.SceneObject``).

        The object is dropped from ``drop_clearance`` above the table; call ``settle`` afterwards.
        """
        c = self.client
        name = name or spec.name
        if name in self.objects:
            raise ValueError(f"an object named {name!r} is already in the scene")
        body = spec.create(c, [0, 0, 2.0], [0, 0, 0, 1])
        if self.contact is not None:
            c.changeDynamics(body, -1, lateralFriction=self.contact.friction(getattr(spec, "material", "plastic")))
        R = Rotation.from_euler("z", yaw).as_matrix()
        T_world = self.T_world_base @ tf.make(R, [xy[0], xy[1], 0.0])
        pos, quat = tf.to_pos_quat(T_world)
        c.resetBasePositionAndOrientation(body, [pos[0], pos[1], 2.0], quat.tolist())
        lo, hi = c.getAABB(body)
        com_z = c.getBasePositionAndOrientation(body)[0][2]
        table_world = self.scene.table_height
        z = table_world + self.drop_clearance + (com_z - lo[2])
        c.resetBasePositionAndOrientation(body, [pos[0], pos[1], z], quat.tolist())
        placed = PlacedObject(name=name, body=body, spec=spec)
        self.objects[name] = placed
        return placed

    @property
    def drop_clearance(self) -> float:
        """m, how far above the table top (and above any sheet on it) objects are dropped."""
        return 0.002 + (self.layout.top if self.layout is not None else 0.0)

    def place_objects(self, specs, rng: np.random.Generator, min_separation: float = 0.10,
                      settle: bool = True) -> list[PlacedObject]:
        """Place ``specs`` at random poses in the object region, at least ``min_separation``
        (m) apart, drawn from ``rng`` alone; let them settle.  With ``scene.distractors`` and
        an empty table, the distractors are laid out first, from ``rng`` too.

        Raises:
            RuntimeError: the objects do not fit in the region at that separation.
        """
        s = self.scene
        if s.distractors and not self.objects:
            self.lay_out_distractors(rng)
        placed, centres = [], []
        for spec in specs:
            for _ in range(200):
                xy = (rng.uniform(*s.object_x_range), rng.uniform(*s.object_y_range))
                if all(np.hypot(xy[0] - a, xy[1] - b) >= min_separation for a, b in centres):
                    break
            else:
                raise RuntimeError(f"could not place {spec.name}: the object region "
                                   f"{s.object_x_range} x {s.object_y_range} is too full")
            centres.append(xy)
            placed.append(self.add_object(spec, xy, float(rng.uniform(-np.pi, np.pi))))
        if settle:
            self.settle()
        for o in placed:
            o.rest_z = float(self.object_pose(o.name)[2, 3])
        return placed

    def remove_objects(self):
        """Remove every object from the scene, and the distractors with them."""
        for o in self.objects.values():
            self.client.removeBody(o.body)
        self.objects.clear()
        if self.layout is not None:
            self.clear_distractors()

    # ------------------------------------------------------------------ distractors
    def lay_out_distractors(self, rng: np.random.Generator) -> TableLayout:
        """Lay out a table drawn from ``rng`` (``draw_table_layout``) with ``lay_out_table``."""
        return self.lay_out_table(draw_table_layout(self.scene, rng))

    def lay_out_table(self, layout: TableLayout) -> TableLayout:
        """Make the table ``layout``'s: its extent, sheets, texture and colour, and light the
        scene with its light (every ``SimCamera`` of this client renders with it).  The table's
        body is rebuilt (``table`` changes); do it on an empty table.

        Raises:
            ValueError: objects are on the table (they would be left in or under the new sheets),
                or a sheet rises above ``MAX_SHEET_STACK``.
        """
        if self.objects:
            raise ValueError(f"lay out distractors on an empty table: {sorted(self.objects)} are on it")
        for sh in layout.sheets:
            if sh.top > MAX_SHEET_STACK + 1e-9:
                raise ValueError(f"a {sh.kind} sheet's top is {sh.top * 1000:.2f} mm above the table, above "
                                 f"MAX_SHEET_STACK = {MAX_SHEET_STACK * 1000:.1f} mm: it would pass for an object")
        self._build_table_with(layout)
        self._load_floor()
        self._table_version += 1
        self.layout = layout
        set_scene_lighting(self.client, layout.lighting)
        return layout

    def clear_distractors(self):
        """Back to the plain table under the camera's fixed light."""
        if self.layout is None:
            return
        self.client.removeBody(self.table)
        self._build_table()
        self._load_floor()
        self._table_version += 1
        self.layout = None
        set_scene_lighting(self.client, None)

    @property
    def distractors(self) -> tuple[Sheet, ...]:
        """The sheets on the table now (empty on the plain table)."""
        return self.layout.sheets if self.layout is not None else ()

    def object_pose(self, name: str) -> np.ndarray:
        """``T_base_object`` (4x4, m) of the named object's base (centre of mass frame)."""
        pos, quat = self.client.getBasePositionAndOrientation(self.objects[name].body)
        return tf.inv(self.T_world_base) @ tf.from_pos_quat(pos, quat)

    def object_name(self, body: int) -> str | None:
        """The name of the object ``body``, or None (the table and its sheets, the robot, ...)."""
        for o in self.objects.values():
            if o.body == body:
                return o.name
        return None

    def contacts(self, body_a: int, body_b: int | None = None, link_a: int | None = None) -> list:
        """PyBullet contact points between two bodies (or of ``body_a`` with anything)."""
        kwargs = {"bodyA": body_a}
        if body_b is not None:
            kwargs["bodyB"] = body_b
        if link_a is not None:
            kwargs["linkIndexA"] = link_a
        return list(self.client.getContactPoints(**kwargs))

    def arm_contacts(self, links) -> list:
        """The contact points of the robot's ``links`` with the scene (not itself, not the floor)."""
        return [cp for cp in self.client.getContactPoints(bodyA=self.robot)
                if cp[3] in links and cp[2] not in (self.robot, self.floor)]

    def contact_wrench(self, links, about: np.ndarray, contacts: list | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The force (N) and the torque about the point ``about`` (N m, base frame) that the
        scene (the table, its objects, the camera) exerts on the robot's ``links`` (link
        indices), base frame: normal and friction forces of every contact, summed.  What a
        wrist force-torque sensor at ``about`` feels (the fingers' squeeze on a held object,
        equal and opposite, cancels).  ``contacts``: ``arm_contacts(links)``, if read already."""
        cps = self.arm_contacts(links) if contacts is None else contacts
        if not cps:
            return np.zeros(3), np.zeros(3)
        T_base_world = self._base_from_world()
        R, t = T_base_world[:3, :3], T_base_world[:3, 3]
        # every contact's normal and two friction forces (world frame), then into the base frame;
        # read in one pass (the wrench model reads it 100 times a second)
        rows = np.array([(cp[9], cp[10], cp[12], *cp[7], *cp[11], *cp[13], *cp[5]) for cp in cps])
        f = (rows[:, 0:1] * rows[:, 3:6] + rows[:, 1:2] * rows[:, 6:9] + rows[:, 2:3] * rows[:, 9:12]) @ R.T
        r = rows[:, 12:15] @ R.T + t - about
        torque = np.stack([r[:, 1] * f[:, 2] - r[:, 2] * f[:, 1], r[:, 2] * f[:, 0] - r[:, 0] * f[:, 2],
                           r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]], axis=1)     # r x f, as np.cross
        return f.sum(axis=0), torque.sum(axis=0)

    # ------------------------------------------------------------------ state
    def save(self) -> SceneState:
        """Snapshot the physics state (positions, velocities, contacts) in memory."""
        return SceneState(self.client.saveState(), dict(self.objects), self._table_version, tuple(self._frozen))

    @contextlib.contextmanager
    def scratch(self):
        """Try poses out and come back: inside, ``reset_joints`` and queries as wanted; at the end
        the physics state and the frozen joints' positions are as they were (a joint thawed
        inside is frozen again).  For kinematic checks on the live twin (``twin.sim.preview``)."""
        c, frozen = self.client, dict(self._frozen)
        state = c.saveState()
        try:
            yield self
        finally:
            c.restoreState(stateId=state)
            c.removeState(state)
            if self._frozen != frozen:
                self._freeze_again([*frozen, *self._frozen])

    def restore(self, state: SceneState):
        """Return to a snapshot taken by ``save`` in this world, with the same objects loaded.
        The joints frozen then are frozen again, and every frozen joint is held where the
        snapshot has it; one frozen now that was not then stays frozen (its motor is off: the
        snapshot holds no motor commands).

        Raises:
            ValueError: objects were added or removed, or the table rebuilt (distractors laid out
                or cleared), since the snapshot.
        """
        if set(state.objects) != set(self.objects):
            raise ValueError("restore: the scene's objects changed since the snapshot "
                             f"({sorted(state.objects)} then, {sorted(self.objects)} now)")
        if state.table_version != self._table_version:
            raise ValueError("restore: the table was rebuilt since the snapshot (distractors laid out "
                             "or cleared)")
        self.client.restoreState(stateId=state.state_id)
        self._freeze_again([*self._frozen, *state.frozen])

    def _freeze_again(self, names) -> None:
        """After a physics state was put back: ``names`` frozen where that state has them."""
        self._frozen.clear()
        self.freeze_joints(list(dict.fromkeys(names)))

    def close(self):
        """Disconnect the physics client."""
        if getattr(self, "_unwelded", None) is not None:       # (``__del__`` after a failed ``__init__``)
            try:
                self._unwelded[0].disconnect()
            except pb.error:
                pass
            self._unwelded = None
        if getattr(self, "client", None) is not None:
            try:
                self.client.disconnect()
            except pb.error:
                pass
            self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


class RobotlessWorld(World):
    """``World`` with the table, the floor and the objects but without the robot: the data
    generator's world (``twin.datagen.scene``) and the scene the twin's camera renders when the
    robot puts nothing into the frame (``twin.sim.picture``)."""

    def _load_robot(self):
        self.robot = None
        self.joint_index, self.link_index, self.movable_joints = {}, {"base": -1}, []
