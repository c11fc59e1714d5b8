"""The PyBullet scene: floor, table, Baxter and the objects.  One ``World`` owns one physics
client, so several worlds can live in one process.

Frames: ``world`` (floor origin, z up) and ``base`` (Baxter's base link at the torso).  Poses
handed to and returned by this module are in the robot ``base`` frame unless named ``*_world``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from twin.sim import bullet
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
    """A saved physics state (``World.save``) and the objects it holds."""

    state_id: int
    objects: dict = field(default_factory=dict)


#: The camera's housing on its torso mount (half sizes, m, in the camera's optical frame: x right,
#: y down, z forward): a D435, 90 x 25 x 25 mm, its front face at the optical centre (the
#: rendered view starts there, so the housing never shows in the camera's own frames).
CAMERA_BODY_HALF_EXTENTS = (0.045, 0.0125, 0.0125)


class World:
    """The twin's physics world.

    Args:
        robot: the robot description.
        scene: table and workspace geometry, time step.
        gui: open the PyBullet GUI instead of the headless DIRECT mode.
        rng: the scene's generator, which the simulated sensors draw their noise from (default
            seeded 0); whoever stages the scene may replace it (``rng`` attribute) per attempt.
    """

    def __init__(self, robot: RobotConfig | None = None, scene: SceneConfig | None = None,
                 gui: bool = False, rng: np.random.Generator | None = None):
        self.robot_config = robot or RobotConfig.from_yaml()
        self.scene = scene or SceneConfig()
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
        self.objects: dict[str, PlacedObject] = {}
        self.T_world_base = tf.from_xyz_rpy(self.robot_config.base_xyz, self.robot_config.base_rpy)
        self.floor = c.loadURDF("plane.urdf")
        self.camera_body: int | None = None     # the camera's housing (``add_camera_body``)
        self.camera_body_collides = False
        self._build_table()
        self._load_robot()

    # ------------------------------------------------------------------ construction
    @property
    def table_top_z(self) -> float:
        """Height of the table top in the base frame (m)."""
        return self.scene.table_height - self.T_world_base[2, 3]

    def _build_table(self):
        s, c = self.scene, self.client
        half = np.array([(s.table_x_max - s.table_x_min) / 2, s.table_y_half, s.table_height / 2])
        centre_base = np.array([(s.table_x_min + s.table_x_max) / 2, 0.0, self.table_top_z - half[2]])
        col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist())
        vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=[0.72, 0.6, 0.45, 1])
        self.table = c.createMultiBody(0, col, vis, basePosition=tf.apply(self.T_world_base, centre_base).tolist())
        c.changeDynamics(self.table, -1, lateralFriction=s.table_friction)

    def _load_robot(self):
        rc, c = self.robot_config, self.client
        c.setAdditionalSearchPath(str(rc.mesh_search_path()))
        pos, quat = tf.to_pos_quat(self.T_world_base)
        self.robot = c.loadURDF(str(rc.urdf_file()), pos.tolist(), quat.tolist(), useFixedBase=True,
                                flags=pb.URDF_USE_INERTIA_FROM_FILE)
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

    def add_camera_body(self, T_base_camera: np.ndarray, collide: bool = True) -> int:
        """Put the camera's housing (``CAMERA_BODY_HALF_EXTENTS``) at ``T_base_camera`` (4x4, m:
        the camera's true mount), a fixed body on the torso.  With ``collide`` the arms hit it
        (contacts, the preview); without, they pass through it and only its clearance is
        measured (``getClosestPoints``).  Returns its body id (``camera_body``); once per world."""
        if self.camera_body is not None:
            raise ValueError("the world already has its camera body")
        c = self.client
        half = list(CAMERA_BODY_HALF_EXTENTS)
        col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.15, 0.15, 0.15, 1])
        T_camera_housing = tf.make(np.eye(3), [0.0, 0.0, -half[2]])
        pos, quat = tf.to_pos_quat(self.T_world_base @ np.asarray(T_base_camera, dtype=float) @ T_camera_housing)
        self.camera_body = c.createMultiBody(0, col, vis, basePosition=pos.tolist(), baseOrientation=quat.tolist())
        self.camera_body_collides = bool(collide)
        if not collide:
            for link in range(-1, c.getNumJoints(self.robot)):
                c.setCollisionFilterPair(self.robot, self.camera_body, link, -1, 0)
        return self.camera_body

    # ------------------------------------------------------------------ joints
    def reset_joints(self, names, positions):
        """Teleport joints (no dynamics); for set-up only."""
        for n, q in zip(names, positions):
            self.client.resetJointState(self.robot, self.joint_index[n], float(q), 0.0)

    def hold_joints(self, names, positions, forces, velocities=None):
        """Command position control on joints (rad or m) with maximal forces (N m or N)."""
        idx = [self.joint_index[n] for n in names]
        kwargs = {}
        if velocities is not None:
            kwargs["targetVelocities"] = [float(v) for v in velocities]
        self.client.setJointMotorControlArray(
            self.robot, idx, pb.POSITION_CONTROL, targetPositions=[float(q) for q in positions],
            forces=[float(f) for f in forces], **kwargs)

    def joint_states(self, names) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the named joints."""
        states = self.client.getJointStates(self.robot, [self.joint_index[n] for n in names])
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def link_pose(self, link: str) -> np.ndarray:
        """``T_base_link`` of a robot link (4x4, m)."""
        if link == "base":
            return np.eye(4)
        s = self.client.getLinkState(self.robot, self.link_index[link], computeForwardKinematics=True)
        return tf.inv(self.T_world_base) @ tf.from_pos_quat(s[4], s[5])

    # ------------------------------------------------------------------ time
    def step(self, n: int = 1):
        """Advance the physics by ``n`` fixed time steps."""
        for _ in range(n):
            self.client.stepSimulation()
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

        The object is dropped from 2 mm above the table; call ``settle`` afterwards.
        """
        c = self.client
        name = name or spec.name
        if name in self.objects:
            raise ValueError(f"an object named {name!r} is already in the scene")
        body = c.loadURDF(str(spec.urdf), [0, 0, 2.0], globalScaling=spec.scale)
        dyn = {"lateralFriction": spec.friction, "rollingFriction": 2e-3, "spinningFriction": 2e-3}
        if spec.mass is not None:
            dyn["mass"] = spec.mass
        c.changeDynamics(body, -1, **dyn)
        if spec.color is not None:
            c.changeVisualShape(body, -1, rgbaColor=list(spec.color))


        R = Rotation.from_euler("z", yaw).as_matrix()
        T_world = self.T_world_base @ tf.make(R, [xy[0], xy[1], 0.0])
        pos, quat = tf.to_pos_quat(T_world)
        c.resetBasePositionAndOrientation(body, [pos[0], pos[1], 2.0], quat.tolist())
        lo, hi = c.getAABB(body)
        com_z = c.getBasePositionAndOrientation(body)[0][2]
        table_world = self.scene.table_height
        z = table_world + 0.002 + (com_z - lo[2])
        c.resetBasePositionAndOrientation(body, [pos[0], pos[1], z], quat.tolist())
        placed = PlacedObject(name=name, body=body, spec=spec)
        self.objects[name] = placed
        return placed

    def place_objects(self, specs, rng: np.random.Generator, min_separation: float = 0.10,
                      settle: bool = True) -> list[PlacedObject]:
        """Place ``specs`` at random poses in the object region, at least ``min_separation``
        (m) apart, drawn from ``rng`` alone; let them settle.

        Raises:
            RuntimeError: the objects do not fit in the region at that separation.
        """
        s = self.scene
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
        """Remove every object from the scene."""
        for o in self.objects.values():
            self.client.removeBody(o.body)
        self.objects.clear()

    def object_pose(self, name: str) -> np.ndarray:
        """``T_base_object`` (4x4, m) of the named object's base (centre of mass frame)."""
        pos, quat = self.client.getBasePositionAndOrientation(self.objects[name].body)
        return tf.inv(self.T_world_base) @ tf.from_pos_quat(pos, quat)

    def object_name(self, body: int) -> str | None:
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

    # ------------------------------------------------------------------ state
    def save(self) -> SceneState:
        """Snapshot the physics state (positions, velocities, contacts) in memory."""
        return SceneState(self.client.saveState(), dict(self.objects))

    def restore(self, state: SceneState):
        """Return to a snapshot taken by ``save`` in this world, with the same objects loaded.

        Raises:
            ValueError: objects were added or removed since the snapshot.
        """
        if set(state.objects) != set(self.objects):
            raise ValueError("restore: the scene's objects changed since the snapshot "
                             f"({sorted(state.objects)} then, {sorted(self.objects)} now)")
        self.client.restoreState(stateId=state.state_id)

    def close(self):
        """Disconnect the physics client."""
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
