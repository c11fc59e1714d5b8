"""One generation scene: the twin's table with one object on it, or several packed close together
or dropped in a pile (``twin.sim.clutter``'s builders, as the clutter trials lay them out), seen by
the trial's camera model with a jittered viewpoint and randomised light, plus the free gripper that
tries the grasps.
With ``SceneConfig.distractors`` the table carries the twin's distractors (paper, a mat, tape, a
texture, an edge in view) under a random light (``twin.sim.world.World.lay_out_distractors``).

The world is ``twin.sim.world.World`` (same table, object region, time step, solver) without the
Baxter: during a trial the arm waits at neutral outside the camera's view of the workspace, and
leaving it out makes each attempt several times cheaper.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from twin import transforms as tf
from twin.camera import DepthArtefacts, DepthNoiseModel
from twin.fidelity import Fidelity
from twin.sim.camera import SimCamera
from twin.config import DepthNoise, Intrinsics, RobotConfig, load_extrinsics, load_intrinsics
from twin import paths
from twin.datagen.gripper import AttemptConfig, FreeGripper, Outcome
from twin.datagen.objects import SceneObject
from twin.grasp_geometry import crop_intrinsics
from twin.perception.crop import workspace_crop
from twin.config import SceneConfig
from twin.sim.world import RobotlessWorld, World

DEFAULT_LIGHT = (0.5, -0.3, 1.0)       # twin.sim.camera.SimCamera's light direction


@dataclass(frozen=True)
class Randomisation:
    """Per-scene domain randomisation.  Metres, degrees."""

    camera_translation: float = 0.01     # m, std of the camera position jitter per axis
    camera_rotation_deg: float = 1.0     # deg, std of the camera orientation jitter per axis
    light_jitter: float = 0.4            # std added to each light-direction component
    brightness: tuple[float, float] = (0.85, 1.15)
    channel_gain: tuple[float, float] = (0.95, 1.05)
    pixel_noise: float = 2.0             # std of additive RGB noise, 0-255 units
    table_color_jitter: float = 0.04


class GenerationWorld(RobotlessWorld):
    """``World`` with the table and objects but without the robot (see the module docstring)."""


@dataclass
class View:
    """The rendered crop of one scene.

    Attributes:
        rgb: (S, S, 3) uint8.
        depth: (S, S) float32, m, perfect depth; 0 = nothing.
        stereo_depth: (S, S) float32, m, with the D435 noise model; 0 = invalid.
        mask: (S, S) bool, the objects' pixels.
        labels: (S, S) uint8, which object each pixel shows: 0 none, i + 1 the scene's object i.
        intrinsics: of the crop (S x S).
        T_base_camera: (4, 4) the jittered camera pose used, m.
        crop: (u0, v0, side) of the crop in the 640x480 frame.
    """

    rgb: np.ndarray
    depth: np.ndarray
    stereo_depth: np.ndarray
    mask: np.ndarray
    intrinsics: Intrinsics
    T_base_camera: np.ndarray
    crop: tuple[int, int, int]
    labels: np.ndarray | None = None
    light_direction: tuple[float, float, float] = DEFAULT_LIGHT
    meta: dict = field(default_factory=dict)


def load_camera() -> tuple[Intrinsics, DepthNoise, np.ndarray]:
    """The trial's camera: ``calibration/d435.yaml`` and ``calibration/T_base_camera.yaml``."""
    intr, noise = load_intrinsics(paths.CALIBRATION_DIR / "d435.yaml")
    ext = load_extrinsics(paths.CALIBRATION_DIR / "T_base_camera.yaml", parent="base")
    return intr, noise, ext.matrix


def jitter_pose(T: np.ndarray, rng: np.random.Generator, translation: float, rotation_deg: float) -> np.ndarray:
    """``T`` moved by Gaussian noise: ``translation`` (m) per axis, ``rotation_deg`` per axis."""
    dR = Rotation.from_rotvec(np.radians(rng.normal(0.0, rotation_deg, 3))).as_matrix()
    out = T.copy()
    out[:3, :3] = dR @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + rng.normal(0.0, translation, 3)
    return out


class GenerationScene:
    """A fresh world holding one settled object, or several (``place_clutter``).

    Args:
        obj: the object, or the objects of a cluttered scene (distinct names).
        rng: the scene's generator (placement, camera, light, noise).
        robot: the robot description (gripper geometry, base pose).
        scene: table and object region.
    """

    def __init__(self, obj: SceneObject | list[SceneObject], rng: np.random.Generator, robot: RobotConfig | None = None,
                 scene: SceneConfig | None = None, attempt: AttemptConfig | None = None,
                 fidelity: Fidelity | None = None):
        self.objs = list(obj) if isinstance(obj, (list, tuple)) else [obj]
        if len({o.name for o in self.objs}) != len(self.objs):
            raise ValueError(f"a scene's objects need distinct names, got {[o.name for o in self.objs]}")
        self.obj = self.objs[0]
        self.rng = rng
        self.robot = robot or RobotConfig.from_yaml()
        self.world = GenerationWorld(self.robot, scene)
        self.attempt_config = attempt
        #: Baxter as it is (``twin.fidelity``): the free gripper's coupled fingers and rubber pads,
        #: the D435's artefacts in the stereo depth; default ideal (the data sets made before it)
        self.fidelity = fidelity if fidelity is not None else Fidelity.ideal()
        self.body: int | None = None       # the (first) object's body
        self.bodies: dict[str, int] = {}   # every object's body, by name
        self.rest_zs: dict[str, float] = {}
        self.gripper: FreeGripper | None = None
        self.rest_z = 0.0
        self._state = None

    @property
    def client(self):
        return self.world.client

    @property
    def table_z(self) -> float:
        return self.world.table_top_z

    def close(self):
        self.world.close()

    # ------------------------------------------------------------------ object
    def place(self, max_tries: int = 5) -> bool:
        """Drop the object at a random pose in the object region and let it settle.  Retries
        (new pose) when it rolls out of the region; returns False if it never stays.  With
        distractors on, they are laid out first (once: the retries keep them)."""
        w, s = self.world, self.world.scene
        if s.distractors and w.layout is None:
            w.lay_out_distractors(self.rng)
        for _ in range(max_tries):
            if self.body is not None:
                self.client.removeBody(self.body)
            xy = (self.rng.uniform(*s.object_x_range), self.rng.uniform(*s.object_y_range))
            q = self.obj.initial_orientation(self.rng)
            T_world = w.T_world_base @ tf.make(Rotation.from_quat(q).as_matrix(), [xy[0], xy[1], 0.0])
            pos, quat = tf.to_pos_quat(T_world)
            self.body = self.obj.create(self.client, [pos[0], pos[1], 2.0], quat)
            lo, _ = self.client.getAABB(self.body)
            z = s.table_height + w.drop_clearance + (2.0 - lo[2])
            self.client.resetBasePositionAndOrientation(self.body, [pos[0], pos[1], z], quat.tolist())
            w.objects = {self.obj.name: _Placed(self.obj.name, self.body)}
            w.settle(max_time=2.0)
            T = self.object_pose()
            if self._in_object_region(T[:3, 3]) and T[2, 3] > self.table_z:
                # Attempts start from the pose the image shows, at rest (as set_object_pose does).
                self.client.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
                self.rest_z = float(T[2, 3])
                self.bodies, self.rest_zs = {self.obj.name: self.body}, {self.obj.name: self.rest_z}
                return True
        return False

    def _in_object_region(self, p, margin: float = 0.03) -> bool:
        """Whether a point (m, base frame) lies within ``margin`` of the object region."""
        s = self.world.scene
        return bool(s.object_x_range[0] - margin <= p[0] <= s.object_x_range[1] + margin
                    and s.object_y_range[0] - margin <= p[1] <= s.object_y_range[1] + margin)

    def place_clutter(self, kind: str) -> list[str]:
        """Lay the scene's objects out as a ``kind`` ("packed" or "pile") scene of the clutter
        trials (``twin.sim.clutter.BUILDERS``: packed upright close together, or dropped from a
        box that is then removed), drawn from the scene's generator; objects that leave the
        object region (by more than 3 cm) or the table are taken out.  Returns the names of
        those left, in the scene's order.

        Raises:
            RuntimeError: the builder found no layout (``twin.sim.clutter.pack``).
        """
        from twin.sim import clutter

        w = self.world
        for o in clutter.BUILDERS[kind](w, self.objs, self.rng):
            if not self._in_object_region(w.object_pose(o.name)[:3, 3]) or clutter.off_table(w, o.name):
                clutter.remove_object(w, o.name)
        for o in w.objects.values():
            self.client.resetBaseVelocity(o.body, [0, 0, 0], [0, 0, 0])
        self.objs = [o for o in self.objs if o.name in w.objects]
        self.bodies = {o.name: w.objects[o.name].body for o in self.objs}
        self.rest_zs = {o.name: float(w.object_pose(o.name)[2, 3]) for o in self.objs}
        if self.objs:
            self.obj, self.body = self.objs[0], self.bodies[self.objs[0].name]
            self.rest_z = self.rest_zs[self.obj.name]
        return [o.name for o in self.objs]

    def set_object_pose(self, T_base_object: np.ndarray, settle_time: float = 0.0):
        """Create the object at rest at a recorded pose (4x4, m, base frame), optionally letting
        it settle for ``settle_time`` (s).  A recorded pose is already at rest: settling again
        lets objects that rock or creep move away from where the image shows them."""
        self.set_object_poses({self.obj.name: T_base_object}, settle_time)

    def set_object_poses(self, poses: dict[str, np.ndarray], settle_time: float = 0.0):
        """Every object (by name) created at rest at its recorded pose (4x4, m, base frame; the
        centre of mass, as ``object_pose`` gives it), optionally settled for ``settle_time`` (s):
        a written scene rebuilt from its record."""
        w = self.world
        w.objects, self.bodies = {}, {}
        for o in self.objs:
            pos, quat = tf.to_pos_quat(w.T_world_base @ poses[o.name])
            body = o.create(self.client, pos, quat)
            # The recorded pose is the base's centre of mass (object_pose), while loadURDF places
            # the link frame: set the centre of mass itself, or an object whose URDF has an
            # off-centre inertial origin would be rebuilt that offset away from where the image
            # shows it.
            self.client.resetBasePositionAndOrientation(body, pos, quat)
            w.objects[o.name] = _Placed(o.name, body)
            self.bodies[o.name] = body
        if settle_time > 0:
            w.settle(max_time=settle_time)
        for body in self.bodies.values():
            self.client.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        self.rest_zs = {n: float(self.object_pose(n)[2, 3]) for n in self.bodies}
        self.body, self.rest_z = self.bodies[self.obj.name], self.rest_zs[self.obj.name]

    def object_pose(self, name: str | None = None) -> np.ndarray:
        """``T_base_object`` (4x4, m) of the object ``name`` (default: the first)."""
        body = self.body if name is None else self.bodies[name]
        pos, quat = self.client.getBasePositionAndOrientation(body)
        return tf.inv(self.world.T_world_base) @ tf.from_pos_quat(pos, quat)

    # ------------------------------------------------------------------ camera
    def render(self, rand: Randomisation | None = None) -> View:
        """Render the workspace crop with a jittered camera, randomised light and colours.

        The full 640x480 frame is rendered and cropped, as the trial does: TinyRenderer's shading
        and shadows depend on the projection, so rendering only the crop would look different.
        Without randomisation the crop equals a ``twin.sim.driver`` capture of the same scene
        with the robot present (the robot is out of view and casts no shadow on the workspace).
        """
        rand = rand or Randomisation()
        rng, c = self.rng, self.client
        intr, noise, T_base_camera = load_camera()
        T_bc = jitter_pose(T_base_camera, rng, rand.camera_translation, rand.camera_rotation_deg)
        s = self.world.scene
        crop = workspace_crop(intr, T_bc, s.object_x_range, s.object_y_range, self.table_z)
        u0, v0, side = crop
        # The table's own colour jittered: the plain table's, or the distractors' table top.
        table_rgba = list(np.clip(np.array(self.world.table_rgba[:3]) + rng.normal(0, rand.table_color_jitter, 3),
                                  0, 1)) + [1.0]
        c.changeVisualShape(self.world.table, -1, rgbaColor=table_rgba)
        light = np.array(DEFAULT_LIGHT) + rng.normal(0, rand.light_jitter, 3)
        light[2] = max(light[2], 0.3)      # keep the light above the table
        cam = SimCamera(c, intr, self.world.T_world_base, T_bc)
        cam.light_direction = tuple(float(v) for v in light)     # unless distractors light the scene
        frame = cam.render(noise=False)
        box = (slice(v0, v0 + side), slice(u0, u0 + side))
        depth = frame.depth[box].copy()
        if self.fidelity.camera_artefacts:
            # the D435's invalid pixels (edges, IR shadow) and 1 mm steps, from the noiseless geometry
            noise = dataclasses.replace(noise, edge_dropout=0.0, quantisation=0.0)
            stereo = DepthNoiseModel(noise).apply(depth, rng)
            stereo = DepthArtefacts.d435().apply(stereo, crop_intrinsics(intr, *crop), rng, geometry=depth)
        else:
            stereo = DepthNoiseModel(noise).apply(depth, rng)
        rgb = frame.rgb[box].astype(np.float32)
        rgb *= rng.uniform(*rand.brightness) * rng.uniform(*rand.channel_gain, 3)
        rgb += rng.normal(0, rand.pixel_noise, rgb.shape)
        rgb = np.clip(np.round(rgb), 0, 255).astype(np.uint8)
        # The objects' pixels only: the table's sheets segment as the table.
        seg = frame.segmentation[box]
        labels = np.zeros(seg.shape, np.uint8)
        for i, o in enumerate(self.objs):
            labels[seg == self.bodies[o.name]] = i + 1
        mask = labels > 0
        meta = {"table_rgba": table_rgba}
        lighting = cam.lighting
        if lighting is not None:
            meta["distractors"] = distractor_meta(self.world)
        return View(rgb=rgb, depth=depth, stereo_depth=stereo, mask=mask,
                    intrinsics=crop_intrinsics(intr, *crop), T_base_camera=T_bc, crop=crop, labels=labels,
                    light_direction=lighting.direction if lighting is not None else cam.light_direction,
                    meta=meta)

    # ------------------------------------------------------------------ gripper
    def add_gripper(self):
        """Load the free gripper, parked out of view, and snapshot the scene for the attempts."""
        g = self.robot.arm().gripper
        self.gripper = FreeGripper(self.client, g, self.world.T_world_base, self.world.scene.time_step,
                                   self.attempt_config, fidelity=self.fidelity)
        self._state = self.client.saveState()

    def try_grasp(self, grasp, target: str | None = None) -> Outcome:
        """Run one attempt on the object ``target`` (default: the first) from the snapshot taken
        by ``add_gripper``; the scene's other objects are its neighbours."""
        self.client.restoreState(stateId=self._state)
        name = self.obj.name if target is None else target
        neighbours = {b: self.rest_zs[n] for n, b in self.bodies.items() if n != name}
        return self.gripper.attempt(grasp, self.bodies[name], self.world.table, self.rest_zs[name], neighbours)


def rebuild_scene(meta: dict, rng: np.random.Generator, attempt: AttemptConfig | None = None,
                  fidelity: Fidelity | None = None) -> GenerationScene:
    """A written scene rebuilt from its meta file in a fresh world: its object, or every object of
    a cluttered scene, at the recorded pose (for the label check and the densify pass), with the
    physics it was generated with (``fidelity``)."""
    if "objects" in meta:
        objs = meta["objects"]
        scene = GenerationScene([SceneObject.from_dict(o["object_spec"]) for o in objs], rng, attempt=attempt,
                                fidelity=fidelity)
        scene.set_object_poses({o["name"]: np.array(o["T_base_object"]["matrix"]) for o in objs})
    else:
        scene = GenerationScene(SceneObject.from_dict(meta["object_spec"]), rng, attempt=attempt, fidelity=fidelity)
        scene.set_object_pose(np.array(meta["T_base_object"]["matrix"]))
    return scene


def object_labels(base: str, meta: dict) -> np.ndarray | None:
    """The ``_objects.png`` of a cluttered scene written under ``base`` (which object each pixel
    shows: 0 none, i + 1 ``meta["objects"][i]``), or None for a scene of one object."""
    if "objects" not in meta:
        return None
    import cv2

    path = f"{base}_objects.png"
    labels = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if labels is None:
        raise FileNotFoundError(f"{path}: the object labels of a cluttered scene are missing or unreadable")
    return labels


def distractor_meta(world: World) -> dict:
    """What a scene's meta file records of its distractors: the table's extent and edge in view,
    the sheets (kind, size m, centre m, yaw rad, height m), texture pattern and light."""
    lay = world.layout
    if lay is None:
        return {}
    return {"table_x_range": list(lay.x_range), "table_y_range": list(lay.y_range), "edge": lay.edge,
            "texture": lay.texture,
            "sheets": [{"kind": sh.kind, "size": list(sh.size), "xy": list(sh.xy), "yaw": sh.yaw, "z": sh.z,
                        "rgba": list(sh.rgba)} for sh in lay.sheets],
            "lighting": dataclasses.asdict(lay.lighting)}


@dataclass
class _Placed:
    """The part of ``twin.sim.world.PlacedObject`` that ``World.settle`` uses."""

    name: str
    body: int

