"""A free-floating Baxter electric gripper that tries grasps: approach from above, close, lift,
shake, and judge whether the object is still between the fingers.

The gripper (``robots/baxter_electric_gripper.urdf``: the right gripper of the Baxter URDF with
its narrow fingers and half-round tips) is held by a fixed constraint whose target moves along
straight lines; its fingers are position-controlled with the robot's force limit and friction
(``robots/baxter.yaml``).  That is the motion of the real arm grasp (straight vertical descent,
close, lift) without the arm, which is out of the camera's view and costs most of the physics.
"""
from __future__ import annotations

import enum
import functools
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from twin import paths
from twin import transforms as tf
from twin.config import GripperConfig, RobotConfig
from twin.grasp_geometry import TableGrasp

GRIPPER_URDF = paths.ROBOTS_DIR / "baxter_electric_gripper.urdf"
TCP_LINK = "right_gripper"
FINGER_JOINTS = ("r_gripper_l_finger_joint", "r_gripper_r_finger_joint")
FINGER_LINKS = (("r_gripper_l_finger", "r_gripper_l_finger_tip"),
                ("r_gripper_r_finger", "r_gripper_r_finger_tip"))


class Outcome(str, enum.Enum):
    """Result of one grasp attempt (in the spirit of the BURG toolkit's codes)."""

    SUCCESS = "success"
    COLLISION_TABLE = "collision_table"      # fingers hit the table on the way down
    NO_CONTACT = "no_contact"                # closed on nothing
    SLIPPED = "slipped"                      # lost during the lift or the shake
    COLLISION_NEIGHBOUR = "collision_neighbour"  # clutter: the gripper hit another object on the way down
    TWO_OBJECTS = "two_objects"              # clutter: another object came up with the grasped one


@dataclass(frozen=True)
class AttemptConfig:
    """Motion of one attempt.  Metres, seconds, m/s."""

    approach_height: float = 0.06     # pre-grasp TCP height above max(object top, grasp height)
    descend_speed: float = 0.25
    close_time: float = 0.6           # longest wait for the fingers to stop
    lift_height: float = 0.18
    lift_speed: float = 0.30
    shake_amplitude: float = 0.02     # m, sideways moves after the lift
    shake_speed: float = 0.5
    shake_moves: int = 4
    success_lift: float = 0.10        # object must end this far above its rest height
    waypoint_period: float = 0.01     # s, setpoint period (100 Hz as the real robot)
    max_force: float = 500.0          # N, of the constraint that carries the gripper


@functools.lru_cache(maxsize=1)
def resolved_urdf() -> Path:
    """A copy of the gripper URDF with ``package://`` mesh paths made absolute.

    PyBullet resolves meshes relative to the URDF's own folders only, and the meshes live in the
    ``example-robot-data`` package; the copy is kept in the user's temporary folder under a name
    keyed by its text, so processes share it and none leaves a folder behind.
    """
    share = RobotConfig.from_yaml().mesh_search_path()
    text = GRIPPER_URDF.read_text().replace("package://", f"{share.as_posix()}/")
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    out = paths.user_temp_dir("gripper_urdf") / f"{GRIPPER_URDF.stem}-{digest}.urdf"
    if not out.is_file():
        paths.write_whole(out, lambda f: f.write(text.encode()))
    return out


class FreeGripper:
    """The gripper in a physics client.

    Args:
        client: a ``BulletClient`` (the scene's).
        gripper: finger geometry, force and friction of the robot's gripper.
        T_world_base: robot base in the world (4x4, m); poses given to this class are in ``base``.
        time_step: the client's physics time step (s).
        park_world: where the gripper waits, out of the camera's view (m, world frame).
    """

    def __init__(self, client, gripper: GripperConfig, T_world_base: np.ndarray, time_step: float,
                 config: AttemptConfig | None = None, park_world=(0.0, 0.0, 3.0), fidelity=None):
        self.client = client
        self.gripper = gripper
        self.T_world_base = np.asarray(T_world_base, dtype=float)
        self.time_step = time_step
        self.config = config or AttemptConfig()
        c = client
        self.body = c.loadURDF(str(resolved_urdf()), list(park_world), [0, 0, 0, 1],
                               flags=pb.URDF_USE_INERTIA_FROM_FILE)
        self.joint = {}
        self.link = {}
        for j in range(c.getNumJoints(self.body)):
            info = c.getJointInfo(self.body, j)
            self.joint[info[1].decode()] = j
            self.link[info[12].decode()] = j
        self.finger_links = tuple({self.link[n] for n in names} for names in FINGER_LINKS)
        # Baxter as it is (``twin.fidelity``): rubber pads whose contacts take each object's own
        # coefficient (the pads 1.0 in PyBullet's product), one motor for both fingers.
        contact = fidelity.contact if fidelity is not None else None
        model = fidelity.gripper if fidelity is not None else None
        self.coupled = model is not None and model.coupled
        pad = 1.0 if contact is not None else gripper.finger_friction
        for names in FINGER_LINKS:
            for n in names:
                c.changeDynamics(self.body, self.link[n], lateralFriction=pad,
                                 spinningFriction=0.002, frictionAnchor=True)
        if self.coupled:
            driven, mimic = (self.joint[j] for j in FINGER_JOINTS)
            gear = c.createConstraint(self.body, driven, self.body, mimic, jointType=pb.JOINT_GEAR,
                                      jointAxis=[1, 0, 0], parentFramePosition=[0, 0, 0],
                                      childFramePosition=[0, 0, 0])
            c.changeConstraint(gear, gearRatio=-1.0 / gripper.mimic.multiplier, maxForce=model.coupling_force,
                               erp=0.2)
            c.setJointMotorControl2(self.body, mimic, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0)
        # T_root_tcp: the TCP in the root link (right_hand_link) frame, from the URDF.
        s = c.getLinkState(self.body, self.link[TCP_LINK], computeForwardKinematics=True)
        T_world_root = tf.from_pos_quat(*c.getBasePositionAndOrientation(self.body))
        self.T_root_tcp = tf.inv(T_world_root) @ tf.from_pos_quat(s[4], s[5])
        self.constraint = c.createConstraint(self.body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0],
                                             [0, 0, 0], list(park_world))
        c.changeConstraint(self.constraint, list(park_world), [0, 0, 0, 1], maxForce=self.config.max_force)
        self.set_opening(gripper.gap_open, teleport=True)

    # ------------------------------------------------------------------ state
    def _root_world(self, T_base_tcp: np.ndarray) -> tuple[list, list]:
        pos, quat = tf.to_pos_quat(self.T_world_base @ T_base_tcp @ tf.inv(self.T_root_tcp))
        return pos.tolist(), quat.tolist()

    def teleport(self, T_base_tcp: np.ndarray):
        """Put the TCP at ``T_base_tcp`` (4x4, m) at once, at rest, and hold it there."""
        pos, quat = self._root_world(T_base_tcp)
        self.client.resetBasePositionAndOrientation(self.body, pos, quat)
        self.client.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        self.client.changeConstraint(self.constraint, pos, quat, maxForce=self.config.max_force)

    def tcp_pose(self) -> np.ndarray:
        """``T_base_tcp`` now (4x4, m)."""
        s = self.client.getLinkState(self.body, self.link[TCP_LINK], computeForwardKinematics=True)
        return tf.inv(self.T_world_base) @ tf.from_pos_quat(s[4], s[5])

    def set_opening(self, gap: float, teleport: bool = False):
        """Drive (or, with ``teleport``, reset) the fingers to a pad gap ``gap`` (m)."""
        g = self.gripper
        travel = g.travel_from_gap(gap)
        targets = [travel, g.mimic.multiplier * travel]
        idx = [self.joint[j] for j in FINGER_JOINTS]
        if teleport:
            for i, q in zip(idx, targets):
                self.client.resetJointState(self.body, i, q, 0.0)
        self.client.setJointMotorControlArray(self.body, idx, pb.POSITION_CONTROL, targetPositions=targets,
                                              forces=[g.force_limit, 0.0 if self.coupled else g.force_limit])

    def finger_travel(self) -> float:
        """Mean travel of the two fingers (m, 0 = closed)."""
        s = self.client.getJointStates(self.body, [self.joint[j] for j in FINGER_JOINTS])
        return float((s[0][0] - s[1][0]) / 2.0)

    def opening(self) -> float:
        """Pad gap now (m)."""
        return self.gripper.gap_from_travel(self.finger_travel())

    def touching(self, body: int) -> tuple[bool, bool]:
        """Whether each finger (with its tip) touches ``body``."""
        out = []
        for links in self.finger_links:
            cps = self.client.getContactPoints(bodyA=self.body, bodyB=body)
            out.append(any(cp[3] in links for cp in cps))
        return out[0], out[1]

    # ------------------------------------------------------------------ motion
    def _step(self, n: int):
        for _ in range(n):
            self.client.stepSimulation()

    def move_line(self, T_base_goal: np.ndarray, speed: float, stop_on=None) -> bool:
        """Move the TCP along a straight line to ``T_base_goal`` at ``speed`` (m/s), same
        orientation, streaming setpoints every ``waypoint_period``.  ``stop_on()`` is checked after
        each setpoint; returns False if it stopped the motion."""
        cfg = self.config
        start = self.tcp_pose()
        dist = float(np.linalg.norm(T_base_goal[:3, 3] - start[:3, 3]))
        n = max(int(math.ceil(dist / (speed * cfg.waypoint_period))), 1)
        sub = max(int(round(cfg.waypoint_period / self.time_step)), 1)
        for k in range(1, n + 1):
            T = T_base_goal.copy()
            T[:3, 3] = start[:3, 3] + (T_base_goal[:3, 3] - start[:3, 3]) * k / n
            pos, quat = self._root_world(T)
            self.client.changeConstraint(self.constraint, pos, quat, maxForce=cfg.max_force)
            self._step(sub)
            if stop_on is not None and stop_on():
                return False
        return True

    def close(self):
        """Close with the force limit until the fingers stop (or ``close_time`` passes)."""
        self.set_opening(0.0)
        steps = int(self.config.close_time / self.time_step)
        last = self.finger_travel()
        for i in range(steps):
            self.client.stepSimulation()
            if i % 10 == 9:
                now = self.finger_travel()
                if i > 30 and abs(now - last) < 2e-5:
                    break
                last = now

    def attempt(self, grasp: TableGrasp, body: int, table: int, rest_z: float,
                neighbours: dict[int, float] | None = None) -> Outcome:
        """Try ``grasp`` on ``body`` resting with its centre of mass at ``rest_z`` (m, base z).

        The gripper starts open to ``grasp.opening`` above the object, descends vertically, closes,
        lifts, shakes sideways; success when the object ends ``success_lift`` above its rest
        height with both fingers touching it.  In clutter, ``neighbours`` (body -> its rest
        height) are the other objects: touching one on the way down ends the attempt
        (``COLLISION_NEIGHBOUR``), and one lifted with the object spoils it (``TWO_OBJECTS``).
        """
        cfg, c = self.config, self.client
        neighbours = neighbours or {}
        T_grasp = grasp.T_base_tcp()
        T_pre = T_grasp.copy()
        T_pre[2, 3] = max(grasp.top_z, grasp.position[2]) + cfg.approach_height
        self.teleport(T_pre)
        self.set_opening(grasp.opening, teleport=True)
        hit = []

        def hit_something():
            if c.getContactPoints(bodyA=self.body, bodyB=table):
                hit.append(Outcome.COLLISION_TABLE)
            elif any(c.getContactPoints(bodyA=self.body, bodyB=b) for b in neighbours):
                hit.append(Outcome.COLLISION_NEIGHBOUR)
            return bool(hit)

        if not self.move_line(T_grasp, cfg.descend_speed, stop_on=hit_something):
            return hit[0]
        self.close()
        if not any(self.touching(body)):
            return Outcome.NO_CONTACT
        T_up = T_grasp.copy()
        T_up[2, 3] += cfg.lift_height
        self.move_line(T_up, cfg.lift_speed)
        for k in range(cfg.shake_moves):
            T_s = T_up.copy()
            d = cfg.shake_amplitude * (1 if k % 2 == 0 else -1)
            T_s[:3, 3] += (T_up[:3, 1] if k < cfg.shake_moves // 2 else T_up[:3, 0]) * d
            self.move_line(T_s, cfg.shake_speed)
        self.move_line(T_up, cfg.shake_speed)
        self._step(int(0.1 / self.time_step))
        if not (self._base_z(body) > rest_z + cfg.success_lift and all(self.touching(body))):
            return Outcome.SLIPPED
        if any(self._base_z(b) > z + cfg.success_lift for b, z in neighbours.items()):
            return Outcome.TWO_OBJECTS
        return Outcome.SUCCESS

    def _base_z(self, body: int) -> float:
        """Height of ``body``'s centre of mass (m, base frame)."""
        pos, quat = self.client.getBasePositionAndOrientation(body)
        return float((tf.inv(self.T_world_base) @ tf.from_pos_quat(pos, quat))[2, 3])
