"""The twin as a Baxter on a ROS 1 master: a node that owns a PyBullet ``World``, steps it in
real time and serves Baxter's own topics (``python -m twin.emulate``), so the real-robot driver
runs hardware-in-the-loop against it.

Robot side (message types and md5sums of ``twin.ros.messages``):

* ``/robot/joint_states`` (all movable joints, head and fingers too) at ``rate_hz``;
* ``/robot/limb/<arm>/joint_command`` in position mode only, with ``joint_command_timeout`` and
  ``set_speed_ratio``; ``endpoint_state`` and ``collision_detection_state``;
* ``/robot/state`` and ``/robot/set_super_{enable,reset,stop}``, with the e-stop of the robot;
* ``/robot/end_effector/<arm>_gripper/{state,properties,command}`` (``twin.sim.emulator_gripper``);
* the torso D435 as ``realsense2_camera`` publishes it (``twin.sim.emulator_camera``).

Test and operator side, under ``/twin/emulator/`` (see ``EMULATOR_TOPICS``): the e-stop button,
fault injection, and placing the object set's objects on the table (seeded as the twin's trial
places them), with the ground truth an operator would see.

Joint position commands are followed the way Baxter's controller does, with lag: a reference
moves toward the command no faster than the joint velocity limits times the speed ratio, a
first-order filter (time constant ``lag``) smooths it, and PyBullet's position control, with
Baxter's efforts, drives the joints to the filtered reference.  When commands stop for longer
than the command timeout, or the robot is disabled or stopped, the arm holds where it is.
"""
from __future__ import annotations

import collections
import json
import logging
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from twin import transforms as tf
from twin.config import ArmConfig, SetupConfig
from twin.objects import ObjectSet
from twin.sim.emulator_gripper import GRIPPER_ID, ElectricGripper
from twin.sim.stage import attempt_rng
from twin.fidelity import ArmModel, Sag, WrenchSensor
from twin.sim.world import World

log = logging.getLogger(__name__)

POSITION_MODE = 1
MODE_NAMES = {1: "POSITION_MODE", 2: "VELOCITY_MODE", 3: "TORQUE_MODE", 4: "RAW_POSITION_MODE"}

# /robot/state's e-stop fields (baxter_core_msgs/AssemblyState constants).
ESTOP_UNPRESSED, ESTOP_PRESSED, ESTOP_RELEASED = 0, 1, 3
SOURCE_NONE, SOURCE_USER, SOURCE_BRAIN = 0, 1, 4

#: The emulator's own topics (not Baxter's): name -> (type, what it does).
EMULATOR_TOPICS = {
    "/twin/emulator/estop": ("std_msgs/Bool", "True presses the e-stop, False releases it"),
    "/twin/emulator/stall_joint_states": ("std_msgs/Bool", "True stops /robot/joint_states, False resumes"),
    "/twin/emulator/gripper_error": ("std_msgs/Bool", "True puts both grippers in error (reset clears it)"),
    "/twin/emulator/block_joint": ("std_msgs/String", "an arm joint's name: it stops where it is and follows "
                                                      "no command (something holds it back); '': free them all"),
    "/twin/emulator/ghost_objects": ("std_msgs/Bool", "True lets the robot pass through the objects, "
                                                      "so the gripper misses what the camera sees"),
    "/twin/emulator/place": ("std_msgs/String", "an object of the set: clear the table and place it; "
                                                "'next': the set's next object; '': clear the table; "
                                                "JSON {object, seed, trial}: at the pose of that attempt of "
                                                "the twin's trial with that seed"),
    "/twin/emulator/placed": ("std_msgs/String", "out, latched: JSON {object, placement, xy} once it settled"),
    "/twin/emulator/held": ("std_msgs/String", "out, 10 Hz: the object both fingers hold off the table, or ''"),
    "/twin/emulator/robot_error": ("std_msgs/Bool", "True sets /robot/state's non-fatal error (the robot stays "
                                                    "enabled); a reset clears it"),
    "/twin/emulator/collision": ("std_msgs/String", "an arm ('right', 'left'): an impact its collision detection "
                                                    "trips on (the 2 s pause, the flag held)"),
    "/twin/emulator/push": ("geometry_msgs/Vector3", "a hand pushing the grasping arm's finger tips: the force "
                                                     "(N, base frame) added to its wrench; zero lets go "
                                                     "(python -m twin.wrenchcheck --operator emulator)"),
    "/twin/emulator/cuff": ("std_msgs/String", "an arm: its lower cuff squeezed (zero-G, a hand moves it); "
                                               "'': released"),
    "/twin/emulator/avoidance": ("std_msgs/String", "an arm: collision avoidance deflects it from the other arm "
                                                    "(collision_avoidance_state); '': off"),
    "/twin/emulator/stall_endpoint_state": ("std_msgs/Bool", "True stops the arms' endpoint_state (joint states "
                                                             "go on), False resumes"),
    "/twin/emulator/gripper_ack": ("std_msgs/String", "how the grippers acknowledge: 'echo' (the sequence), 'zero' "
                                                      "(sequence 0), 'delay' (gripper_ack_delay s late), 'drop' "
                                                      "(the first copy of each command lost)"),
}

#: Keys read from the emulator's standard input (one a line).
KEYS = {"e": "press the e-stop", "r": "release the e-stop", "p NAME": "place NAME ('p' alone: the next)",
        "c": "clear the table", "q": "quit"}

FINGER_TABLE_FORCE = 10.0   # N: fingers pressing the table harder than this trip collision detection
#: rad: an arm whose s1 is at or below this is tucked (baxter_tools tuck_arms.py); enabled there, the
#: collision avoidance "force field" pushes it out by FORCE_FIELD_JUMP on s1 at once.
TUCKED_S1 = -1.6
FORCE_FIELD_JUMP = 0.35
#: rad and s: a squeezed cuff's zero-G, a person moving s0 this far over this long.
ZERO_G_MOVE, ZERO_G_TIME = 0.15, 0.5
#: rad on s0 and e0: the avoidance's deflection of an arm.
AVOIDANCE_DEFLECTION = 0.04
GRIPPER_ACKS = ("echo", "zero", "delay", "drop")


@dataclass(frozen=True)
class EmulatorOptions:
    """How the emulator runs and which faults it starts with.

    Rates in Hz, times in seconds.
    """

    seed: int = 0                      # object placement (as the twin's trial) and depth noise
    real_time_factor: float = 1.0      # simulated seconds per wall-clock second
    lag: float | None = None           # s, time constant of the joint position controller (None:
                                       # the setup's arm model's, ``fidelity.arm.lag``; 0.05 without one)
    rate_hz: float = 100.0             # joint states, robot, endpoint, collision and gripper states
    camera: bool = True                # publish the torso camera
    camera_fps: float = 2.0            # most frames rendered per second
    camera_noise: bool = True          # the D435 depth noise of the calibration file
    start_disabled: bool = False       # the robot starts disabled (Baxter after boot)
    gripper_calibrated: bool = False   # the grippers start calibrated (Baxter's do not)
    gripper_error: bool = False        # the grippers start in error
    stall_joint_states: bool = False   # start with /robot/joint_states silent
    # Baxter's own behaviours (docs/real_robot.md, "What the driver does as Rethink's SDK does"):
    homing_time: float = 0.5           # s /robot/state's ready stays false after an enable (homing)
    collision_pause: float = 2.0       # s the arm stops after its collision detection trips, the flag held
    robot_error: bool = False          # start with /robot/state's non-fatal error set (enabled all the same)
    gripper_ack: str = "echo"          # GRIPPER_ACKS: how gripper commands are acknowledged
    gripper_ack_delay: float = 0.3     # s, the 'delay' acknowledgement's
    stall_endpoint_state: bool = False  # start with endpoint_state silent (joint states go on)
    command_latency: float = 0.0       # s every joint and gripper command takes to take effect
    command_jitter: float = 0.0        # s, up to this much more, uniformly (order kept)
    software_version: str = "1.2.0"    # the rosparam /rethink/software_version

    def __post_init__(self):
        for k in ("real_time_factor", "rate_hz", "camera_fps"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k} must be positive, got {getattr(self, k)}")
        if self.lag is not None and self.lag < 0:
            raise ValueError(f"lag must be >= 0 s, got {self.lag}")
        for k in ("homing_time", "collision_pause", "gripper_ack_delay", "command_latency", "command_jitter"):
            if getattr(self, k) < 0:
                raise ValueError(f"{k} must be >= 0 s, got {getattr(self, k)}")
        if self.gripper_ack not in GRIPPER_ACKS:
            raise ValueError(f"gripper_ack must be one of {GRIPPER_ACKS}, got {self.gripper_ack!r}")


class _Throttle:
    """Log a warning at most once per ``period`` s per key."""

    def __init__(self, period: float = 2.0):
        self.period, self.last = period, {}

    def warn(self, key: str, msg: str, *args) -> None:
        now = time.monotonic()
        if now - self.last.get(key, -math.inf) >= self.period:
            self.last[key] = now
            log.warning(msg, *args)


# --------------------------------------------------------------------------------------
# The robot's joint position controller and its assembly state
# --------------------------------------------------------------------------------------
class ArmServo:
    """One arm's joint position controller, as Baxter's looks from outside.

    Args:
        world: the twin (joints are driven through its PyBullet position control).
        arm: the arm's description (joints, velocity limits, efforts).
        lag: s, the first-order filter's time constant.
        model: Baxter's position mode as the twin's driver has it (``twin.fidelity.ArmModel``):
            the series-elastic joints sag under the arm's weight away from what is commanded
            (None: they do not).
    """

    def __init__(self, world: World, arm: ArmConfig, lag: float, model: ArmModel | None = None):
        self.world, self.arm, self.lag = world, arm, lag
        self.names = list(arm.joints)
        self.sag = Sag(model, lambda q: world.gravity_torques(self.names, q))
        self.lower, self.upper = arm.lower, arm.upper
        self.v_max = arm.max_velocity
        self.speed_ratio = 0.3             # Baxter's default position speed ratio
        self.timeout = 0.2                 # s, Baxter's default command timeout
        self.q_cmd: np.ndarray | None = None
        self.last_command = -math.inf      # monotonic s
        self.blocked: dict[int, float] = {}  # joint index -> angle (rad) it is held at (fault injection)
        self.pause_until = -math.inf       # monotonic s: the collision pause lasts until then
        self.zero_g: float | None = None   # monotonic s the cuff was squeezed, None: not squeezed
        self.deflected = False             # the collision avoidance pushes the arm off
        self._stop_at: np.ndarray | None = None   # rad, where a pause or zero-G found the arm
        self.hold()

    def paused(self, now: float) -> bool:
        return now < self.pause_until

    def pause(self, now: float, seconds: float) -> None:
        """Baxter's collision pause: the arm stops ``seconds`` where it is, commands are kept (the
        latest one resumes afterwards, if it is still fresh)."""
        if not self.paused(now):
            self._stop_at = self.held_here()
        self.pause_until = now + seconds

    def squeeze(self, on: bool, now: float) -> None:
        """The cuff squeezed (zero-G: a person moves the arm) or released."""
        if on and self.zero_g is None:
            self._stop_at, self.zero_g = self.held_here(), now
        elif not on:
            self.zero_g = None

    def jump(self, ds1: float) -> None:
        """The avoidance's force field: hold at once ``ds1`` rad further out on s1."""
        self.hold()
        self.q_hold = self.q_hold.copy()
        self.q_hold[1] += ds1
        self.ref, self.filt = self.q_hold.copy(), self.q_hold.copy()

    def block(self, name: str | None) -> None:
        """Hold joint ``name`` where it is whatever is commanded (None: free every joint)."""
        if name is None:
            self.blocked.clear()
            self.hold()
        else:
            k = self.names.index(name)
            self.blocked[k] = float(self.measured()[k])

    def measured(self) -> np.ndarray:
        return self.world.joint_states(self.names)[0]

    def held_here(self) -> np.ndarray:
        """The command that holds the arm where it is now (less its sag: commanded there, it
        would settle lower)."""
        q = self.measured()
        return q - self.sag(q)

    def hold(self) -> None:
        """Forget the command and hold where the arm is now."""
        q = self.held_here()
        self.q_cmd, self.q_hold = None, q
        self.ref, self.filt = q.copy(), q.copy()

    def command(self, names, positions, now: float) -> str | None:
        """Take a position command (a subset of the arm's joints may be given); the reason it
        was refused, or None."""
        if len(names) != len(positions):
            return f"{len(names)} names but {len(positions)} positions"
        unknown = [n for n in names if n not in self.names]
        if unknown:
            return f"joints {unknown} are not this arm's ({self.names})"
        values = np.asarray(positions, dtype=float)
        if not np.all(np.isfinite(values)):
            return f"non-finite positions {values.tolist()}"
        q = (self.q_cmd if self.q_cmd is not None else self.ref).copy()
        for n, v in zip(names, values):
            q[self.names.index(n)] = v
        self.q_cmd = np.clip(q, self.lower, self.upper)
        self.last_command = now
        return None

    def update(self, dt: float, now: float, enabled: bool) -> None:
        """Set the joints' targets for the next physics step of ``dt`` s (``now``: monotonic s)."""
        if self.q_cmd is not None and (not enabled or now - self.last_command > self.timeout):
            self.hold()
        if self._stop_at is not None and (self.paused(now) or self.zero_g is not None):
            # The collision pause or zero-G: commands are taken but not followed.
            target, velocity = self._stop_at.copy(), np.zeros(len(self.names))
            if self.zero_g is not None:
                side = -1.0 if target[0] > 0 else 1.0
                target[0] += side * ZERO_G_MOVE * min(1.0, (now - self.zero_g) / ZERO_G_TIME)
            self.ref, self.filt = target.copy(), target.copy()
        elif self._stop_at is not None:
            # Over: the arm stays where it was left, or resumes toward the latest (fresh) command.
            self._stop_at = None
            q = self.held_here()
            self.ref, self.filt = q.copy(), q.copy()
            if self.q_cmd is None:
                self.q_hold = q
            target, velocity = (q, np.zeros(len(self.names)))
        elif self.q_cmd is None:
            target, velocity = self.q_hold, np.zeros(len(self.names))
        else:
            step = self.v_max * np.clip(self.speed_ratio, 0.0, 1.0) * dt
            self.ref = self.ref + np.clip(self.q_cmd - self.ref, -step, step)
            a = dt / (self.lag + dt)
            new = self.filt + a * (self.ref - self.filt)
            velocity, self.filt = (new - self.filt) / dt, new
            target = self.filt
        target = target + self.sag(target)
        if self.deflected:
            target = target.copy()
            target[[0, 2]] += AVOIDANCE_DEFLECTION
        if self.blocked:
            target, velocity = target.copy(), velocity.copy()
            for k, v in self.blocked.items():
                target[k], velocity[k] = v, 0.0
        self.world.hold_joints(self.names, target, self.arm.max_effort, velocities=velocity)


@dataclass
class Assembly:
    """``/robot/state``: motor power, the stop and the e-stop, as Baxter's assembly runs them."""

    enabled: bool = True
    stopped: bool = False
    error: bool = False
    estop_button: int = ESTOP_UNPRESSED
    estop_source: int = SOURCE_NONE
    homing_time: float = 0.0           # s ``ready`` stays false after an enable
    homed_at: float = -math.inf        # monotonic s the homing ends

    @property
    def ready(self) -> bool:
        """Not stopped and not homing; a non-fatal ``error`` leaves it ready (robot_enable.py)."""
        return not self.stopped and time.monotonic() >= self.homed_at

    def enable(self, on: bool) -> str | None:
        """Power on (or off); why it was refused, or None."""
        if on and self.estop_button == ESTOP_PRESSED:
            return "the e-stop is pressed"
        if on and self.stopped:
            return "the robot is stopped: reset it first (/robot/set_super_reset)"
        if on and not self.enabled:
            self.homed_at = time.monotonic() + self.homing_time
        self.enabled = on
        return None

    def stop(self) -> None:
        self.enabled, self.stopped, self.estop_source = False, True, SOURCE_BRAIN

    def reset(self) -> str | None:
        if self.estop_button == ESTOP_PRESSED:
            return "the e-stop is still pressed: release it first"
        self.stopped = self.error = False
        self.estop_button, self.estop_source = ESTOP_UNPRESSED, SOURCE_NONE
        return None

    def estop(self, pressed: bool) -> None:
        """Press (power off, stopped) or release (stays stopped and disabled until reset)."""
        if pressed:
            self.enabled, self.stopped = False, True
            self.estop_button, self.estop_source = ESTOP_PRESSED, SOURCE_USER
        elif self.estop_button == ESTOP_PRESSED:
            self.estop_button = ESTOP_RELEASED


# --------------------------------------------------------------------------------------
# The emulator
# --------------------------------------------------------------------------------------
class Emulator:
    """The twin serving Baxter's ROS interface.  Build, ``run`` (blocks until ROS shuts down,
    ``q`` is typed or ``duration`` s pass), ``close``.

    Args:
        setup: the twin's setup (robot, scene, camera calibration): ``configs/sim.yaml``.
        options: rates, lag, faults at start.
        objects: the set ``/twin/emulator/place`` places from, or None.
    """

    def __init__(self, setup: SetupConfig, options: EmulatorOptions = EmulatorOptions(),
                 objects: ObjectSet | None = None):
        self.setup, self.opts, self.objects = setup, options, objects
        self.world = World(setup.robot, setup.scene, rng=np.random.default_rng(options.seed))
        self.dt = setup.scene.time_step
        arm_model = setup.fidelity.arm
        lag = options.lag if options.lag is not None else arm_model.lag if arm_model is not None else 0.05
        self.servos = {side: ArmServo(self.world, arm, lag, arm_model) for side, arm in setup.robot.arms.items()}
        self.grippers = {side: ElectricGripper(self.world, arm, options.gripper_calibrated, options.gripper_error)
                         for side, arm in setup.robot.arms.items()}
        # Baxter as it is (``setup.fidelity``): the wrench it publishes, its coupled gripper, the
        # pads' friction, as the twin's own driver has them.
        fid = setup.fidelity
        self.sensors = ({side: WrenchSensor(fid.wrench, lambda: self.world.rng) for side in setup.robot.arms}
                        if fid.wrench is not None else {})
        if fid.gripper is not None:
            for side, g in self.grippers.items():
                g.model = fid.gripper
                if fid.gripper.coupled:
                    self.world.couple_fingers(side, fid.gripper.coupling_force)
        if fid.contact is not None:
            self.world.set_contact_model(fid.contact)
        self.assembly = Assembly(enabled=not options.start_disabled, error=options.robot_error,
                                 homing_time=options.homing_time)
        self.stall = options.stall_joint_states
        self.stall_endpoint = options.stall_endpoint_state
        self.gripper_ack = options.gripper_ack
        self.cuffs = {side: False for side in setup.robot.arms}
        #: a hand's push on the grasping arm's finger tips (N, base frame; /twin/emulator/push)
        self.push = np.zeros(3)
        self._in_contact = {side: False for side in setup.robot.arms}
        self._delayed: collections.deque = collections.deque()     # (due monotonic s, kind, payload)
        self._dropped: set = set()        # gripper commands whose first copy was lost ('drop')
        self._last_gripper: dict[str, tuple] = {}                  # side -> (sender, sequence) taken
        for g in self.grippers.values():
            g.ack_zero = options.gripper_ack == "zero"
        self.ghost = False
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.throttle = _Throttle()
        self._arm_links, self._finger_links = self._link_sets()
        self._placements: dict[str, int] = {}
        self._next_object = 0
        self._settling: tuple[str, float] | None = None    # (object, sim time it was placed)
        self._placed_count = 0
        self._tables_set = 0          # times the table was cleared or set (the camera's frames tell)
        self.camera = None
        self.sim_time = 0.0
        self.overruns = 0
        self._quit = False

    # ------------------------------------------------------------------ geometry
    def _link_sets(self) -> tuple[dict[str, set[int]], dict[str, set[int]]]:
        """Per arm: every link from the shoulder out, and the finger links."""
        w, c = self.world, self.world.client
        parent = {i: c.getJointInfo(w.robot, i)[16] for i in range(c.getNumJoints(w.robot))}

        def below(root: int) -> set[int]:
            out, grew = {root}, True
            while grew:
                more = {i for i, p in parent.items() if p in out and i not in out}
                out |= more
                grew = bool(more)
            return out

        arms = {side: below(w.joint_index[arm.joints[0]]) for side, arm in self.setup.robot.arms.items()}
        fingers = {side: set().union(*(below(w.joint_index[j]) for j in arm.gripper.joints))
                   for side, arm in self.setup.robot.arms.items()}
        return arms, fingers

    def contacts_of(self, side: str) -> tuple[bool, np.ndarray, np.ndarray]:
        """The arm's contacts now: whether collision detection trips, and the force (N) and
        torque about the TCP (N m) the world exerts on the arm, in the base frame.

        The force is the vector sum over every contact of the arm's links and fingers with the
        table and objects: what a wrist force sensor feels, so the fingers' squeeze
        on a held object (equal and opposite) cancels while pressing down on a top adds up; it
        is ``endpoint_state``'s wrench, the force a guarded move stops on."""
        w = self.world
        arm_links, fingers = self._arm_links[side], self._finger_links[side]
        force, torque = w.contact_wrench(arm_links, w.link_pose(self.setup.robot.arm(side).tcp_link)[:3, 3])
        if side == self.setup.driver.arm:
            force = force + self.push
        collision = False
        for cp in w.client.getContactPoints(bodyA=w.robot):
            other, link = cp[2], cp[3]
            if link not in arm_links or other in (w.robot, w.floor):
                continue
            if link in fingers:
                collision |= other == w.table and cp[9] > FINGER_TABLE_FORCE
            else:
                collision |= other == w.table or w.object_name(other) is not None
        return collision, force, torque

    def held_object(self, side: str) -> str:
        """The object both fingers of ``side`` touch while it is off the table, or ''."""
        body, _ = self.grippers[side].touching()
        name = self.world.object_name(body) if body is not None else None
        if name is None or self.world.contacts(self.world.objects[name].body, self.world.table):
            return ""
        return name

    # ------------------------------------------------------------------ objects
    def place(self, request: str) -> None:
        """Clear the table and place the named object of the set ('next': the set's next one;
        '': nothing), at the pose the twin's trial draws for that object's next attempt; or, for
        a JSON request ``{"object": NAME, "seed": S, "trial": T}`` (``twin.trial --operator
        emulator``), at the pose the twin's trial with ``--seed S`` draws for attempt T of it."""
        self.world.remove_objects()
        self._tables_set += 1
        self._settling = None
        request = request.strip()
        seed, trial = self.opts.seed, None
        if request.startswith("{"):
            try:
                doc = json.loads(request)
                request, seed, trial = str(doc["object"]), int(doc.get("seed", seed)), int(doc["trial"])
            except (ValueError, KeyError, TypeError) as exc:
                self.throttle.warn("place", "place %r: not a request {object, seed, trial} (%s)", request, exc)
                return
        if not request:
            log.info("table cleared")
            self._publish_placed(None)
            return
        if self.objects is None:
            self.throttle.warn("place", "place %r: no object set (start with --objects)", request)
            return
        names = [o.name for o in self.objects]
        if request == "next":
            request = names[self._next_object % len(names)]
        if request not in names:
            self.throttle.warn("place", "place %r: not in the object set %s (%s)", request, self.objects.name, names)
            return
        index = names.index(request)
        self._next_object = index + 1
        n = self._placements.get(request, 0) if trial is None else trial
        self._placements[request] = n + 1
        rng = attempt_rng(seed, index, n)
        self.world.rng = rng
        self.world.place_objects([self.objects.objects[index]], rng, settle=False)
        if self.ghost:
            self._set_ghost(True)
        self._settling = (request, self.sim_time)

    def _check_settled(self) -> None:
        if self._settling is None:
            return
        name, t0 = self._settling
        elapsed = self.sim_time - t0
        if elapsed >= self.setup.scene.settle_time or (elapsed > 0.1 and self.world.objects_at_rest()):
            self._settling = None
            o = self.world.objects[name]
            pose = self.world.object_pose(name)
            o.rest_z = float(pose[2, 3])
            self._publish_placed(name, pose[:2, 3])

    def _set_ghost(self, on: bool) -> None:
        self.ghost = on
        c, w = self.world.client, self.world
        for o in w.objects.values():
            for link in range(-1, c.getNumJoints(w.robot)):
                c.setCollisionFilterPair(w.robot, o.body, link, -1, 0 if on else 1)

    # ------------------------------------------------------------------ ROS
    def start_ros(self, node_name: str = "baxter_emulator") -> None:
        """Start the camera's process, then this node's publishers and subscribers.

        Raises:
            RosNotInstalledError: rospy is missing.
        """
        from twin.ros import import_ros
        from twin.ros.messages import message_class

        ros = import_ros()
        if self.opts.camera:
            from twin.sim.emulator_camera import CameraProcess

            self.camera = CameraProcess(self.setup.source, self.opts.camera_fps, self.opts.camera_noise,
                                        self.opts.seed)
        rospy, std, sensor = ros.rospy, ros.std_msgs, ros.sensor_msgs
        self.rospy = rospy
        rospy.init_node(node_name, anonymous=False)
        M = {n: message_class(n) for n in ("JointCommand", "AssemblyState", "EndEffectorCommand", "EndEffectorState",
                                           "EndEffectorProperties", "EndpointState", "CollisionDetectionState",
                                           "CollisionAvoidanceState", "DigitalIOState")}
        self.M, self.ros = M, ros
        put = self.inbox.put
        self.pub = {"joint_states": rospy.Publisher("/robot/joint_states", sensor.JointState, queue_size=1, tcp_nodelay=True),
                    "state": rospy.Publisher("/robot/state", M["AssemblyState"], queue_size=1, latch=True),
                    "placed": rospy.Publisher("/twin/emulator/placed", std.String, queue_size=1, latch=True),
                    "held": rospy.Publisher("/twin/emulator/held", std.String, queue_size=1, latch=True)}
        self.subs = [
            rospy.Subscriber("/robot/set_super_enable", std.Bool, lambda m: put(("enable", m.data))),
            rospy.Subscriber("/robot/set_super_reset", std.Empty, lambda m: put(("reset", None))),
            rospy.Subscriber("/robot/set_super_stop", std.Empty, lambda m: put(("stop", None))),
            rospy.Subscriber("/twin/emulator/estop", std.Bool, lambda m: put(("estop", m.data))),
            rospy.Subscriber("/twin/emulator/stall_joint_states", std.Bool, lambda m: put(("stall", m.data))),
            rospy.Subscriber("/twin/emulator/gripper_error", std.Bool, lambda m: put(("gripper_error", m.data))),
            rospy.Subscriber("/twin/emulator/ghost_objects", std.Bool, lambda m: put(("ghost", m.data))),
            rospy.Subscriber("/twin/emulator/block_joint", std.String, lambda m: put(("block", m.data))),
            rospy.Subscriber("/twin/emulator/place", std.String, lambda m: put(("place", m.data))),
            rospy.Subscriber("/twin/emulator/robot_error", std.Bool, lambda m: put(("robot_error", m.data))),
            rospy.Subscriber("/twin/emulator/collision", std.String, lambda m: put(("collision", m.data))),
            rospy.Subscriber("/twin/emulator/cuff", std.String, lambda m: put(("cuff", m.data))),
            rospy.Subscriber("/twin/emulator/push", self.ros.geometry_msgs.Vector3,
                             lambda m: put(("push", np.array([m.x, m.y, m.z], dtype=float)))),
            rospy.Subscriber("/twin/emulator/avoidance", std.String, lambda m: put(("avoidance", m.data))),
            rospy.Subscriber("/twin/emulator/stall_endpoint_state", std.Bool,
                             lambda m: put(("stall_endpoint", m.data))),
            rospy.Subscriber("/twin/emulator/gripper_ack", std.String, lambda m: put(("gripper_ack", m.data))),
        ]
        # What robot_enable.py's version_check reads.
        rospy.set_param("/rethink/software_version", self.opts.software_version)
        for side in self.setup.robot.arms:
            limb = f"/robot/limb/{side}"
            ee = f"/robot/end_effector/{side}_gripper"
            self.pub[f"{side}/endpoint"] = rospy.Publisher(f"{limb}/endpoint_state", M["EndpointState"], queue_size=1)
            self.pub[f"{side}/collision"] = rospy.Publisher(f"{limb}/collision_detection_state",
                                                            M["CollisionDetectionState"], queue_size=1)
            self.pub[f"{side}/gripper"] = rospy.Publisher(f"{ee}/state", M["EndEffectorState"], queue_size=1)
            self.pub[f"{side}/avoidance"] = rospy.Publisher(f"{limb}/collision_avoidance_state",
                                                            M["CollisionAvoidanceState"], queue_size=1)
            self.pub[f"{side}/cuff"] = rospy.Publisher(f"/robot/digital_io/{side}_lower_cuff/state",
                                                       M["DigitalIOState"], queue_size=1)
            props = rospy.Publisher(f"{ee}/properties", M["EndEffectorProperties"], queue_size=1, latch=True)
            props.publish(M["EndEffectorProperties"](
                id=GRIPPER_ID, ui_type=2, manufacturer="Rethink Research Robot", product="Electric Gripper",
                serial_number=f"twin-{side}", hardware_rev="twin", firmware_rev="twin", firmware_date="",
                has_calibration=True, controls_grip=True, senses_grip=True, reverses_grip=False,
                controls_force=True, senses_force=True, controls_position=True, senses_position=True,
                properties=""))
            self.pub[f"{side}/properties"] = props
            self.subs += [
                rospy.Subscriber(f"{limb}/joint_command", M["JointCommand"],
                                 lambda m, s=side: put(("command", (s, m, time.monotonic()))),
                                 queue_size=1, tcp_nodelay=True),
                rospy.Subscriber(f"{limb}/joint_command_timeout", std.Float64,
                                 lambda m, s=side: put(("timeout", (s, m.data)))),
                rospy.Subscriber(f"{limb}/set_speed_ratio", std.Float64,
                                 lambda m, s=side: put(("speed", (s, m.data)))),
                rospy.Subscriber(f"{ee}/command", M["EndEffectorCommand"], lambda m, s=side: put(("gripper", (s, m)))),
            ]
        self._publish_placed(None)

    def _publish_placed(self, name: str | None, xy=None) -> None:
        if getattr(self, "pub", None) is None:
            return
        self._placed_count += name is not None
        info = {"object": name or "", "placement": self._placed_count,
                "xy": [round(float(v), 4) for v in xy] if xy is not None else None}
        self.pub["placed"].publish(self.ros.std_msgs.String(json.dumps(info)))
        if name:
            log.info("placed %s at (%.3f, %.3f) m", name, *xy)

    # ------------------------------------------------------------------ the inbox
    def _take(self, kind: str, payload) -> None:
        """An inbox item, handled now or, for commands, after the latency, jitter and the gripper's
        acknowledgement variant ('delay', 'drop')."""
        if kind in ("command", "gripper"):
            now = time.monotonic()
            o = self.opts
            late = o.command_latency + (self.world.rng.uniform(0.0, o.command_jitter) if o.command_jitter else 0.0)
            if kind == "gripper":
                side, msg = payload
                key = (side, msg.sender, msg.sequence)
                if self.gripper_ack == "drop" and key not in self._dropped:
                    self._dropped.add(key)        # lost on the way: only a re-publication gets through
                    return
                if self.gripper_ack == "delay":
                    late += o.gripper_ack_delay
            if late > 0:
                due = max(now + late, self._delayed[-1][0] if self._delayed else now)   # TCP keeps the order
                self._delayed.append((due, kind, payload))
                return
        self._handle(kind, payload)

    def _due(self) -> None:
        now = time.monotonic()
        while self._delayed and self._delayed[0][0] <= now:
            due, kind, payload = self._delayed.popleft()
            if kind == "command":
                side, msg, _ = payload
                payload = (side, msg, due)
            self._handle(kind, payload)

    def _handle(self, kind: str, payload) -> None:
        a = self.assembly
        if kind == "command":
            side, msg, received = payload
            if msg.mode != POSITION_MODE:
                self.throttle.warn(f"mode{side}", "%s joint_command in %s (%d) ignored: the emulator runs "
                                   "position mode (1) only", side, MODE_NAMES.get(msg.mode, "unknown mode"), msg.mode)
            elif not a.enabled:
                self.throttle.warn(f"off{side}", "%s joint_command ignored: the robot is disabled%s", side,
                                   " (stopped)" if a.stopped else "")
            elif not a.ready:
                self.throttle.warn(f"homing{side}", "%s joint_command ignored: the robot is homing (/robot/state "
                                   "ready false)", side)
            else:
                why = self.servos[side].command(list(msg.names), list(msg.command), received)
                if why:
                    self.throttle.warn(f"bad{side}", "%s joint_command ignored: %s", side, why)
        elif kind == "enable":
            was = a.enabled
            why = a.enable(bool(payload))
            if why:
                log.warning("enable refused: %s", why)
            else:
                log.info("robot %s", "enabled" if payload else "disabled")
            if not a.enabled:
                self._halt()
            for s in self.servos.values():
                s.hold()              # nothing resumes on enable: the arm holds where it is
            if a.enabled and not was:
                for side, s in self.servos.items():
                    q1 = float(s.measured()[1])
                    if q1 <= TUCKED_S1:
                        # tuck_arms.py suppresses avoidance before enabling tucked; nobody did here.
                        log.warning("%s arm enabled tucked (s1 = %.2f rad): the collision avoidance force field "
                                    "jerks it out", side, q1)
                        s.jump(FORCE_FIELD_JUMP)
        elif kind == "stop":
            a.stop()
            self._halt()
            log.info("robot stopped (/robot/set_super_stop)")
        elif kind == "reset":
            why = a.reset()
            if why:
                log.warning("reset refused: %s", why)
            else:
                a.enabled = False
                self._halt()
                log.info("robot reset (disabled until enabled)")
        elif kind == "estop":
            a.estop(bool(payload))
            if payload:
                self._halt()
            log.warning("e-stop %s", "PRESSED" if payload else "released (reset, then enable)")
        elif kind == "stall":
            self.stall = bool(payload)
            log.warning("joint states %s", "stalled" if self.stall else "resumed")
        elif kind == "gripper_error":
            for g in self.grippers.values():
                g.fault(bool(payload))
        elif kind == "ghost":
            self._set_ghost(bool(payload))
        elif kind == "robot_error":
            a.error = bool(payload)
            log.warning("/robot/state error %s (non-fatal: the robot stays %s)", "set" if a.error else "cleared",
                        "enabled" if a.enabled else "disabled")
        elif kind == "collision":
            if payload in self.servos:
                self._impact(payload, time.monotonic())
            else:
                log.warning("collision %r ignored: no such arm", payload)
        elif kind == "push":
            if np.linalg.norm(payload) > 0 or np.linalg.norm(self.push) > 0:
                log.info("a hand pushes the %s finger tips with %s N", self.setup.driver.arm, np.round(payload, 1).tolist())
            self.push = payload
        elif kind == "cuff":
            for side, s in self.servos.items():
                on = side == payload
                if on != self.cuffs[side]:
                    log.warning("%s cuff %s", side, "squeezed (zero-G)" if on else "released")
                self.cuffs[side] = on
                s.squeeze(on, time.monotonic())
        elif kind == "avoidance":
            for side, s in self.servos.items():
                s.deflected = side == payload
            log.warning("collision avoidance %s", f"deflects the {payload} arm" if payload else "off")
        elif kind == "stall_endpoint":
            self.stall_endpoint = bool(payload)
            log.warning("endpoint_state %s", "stalled" if self.stall_endpoint else "resumed")
        elif kind == "gripper_ack":
            if payload not in GRIPPER_ACKS:
                log.warning("gripper_ack %r ignored: one of %s", payload, GRIPPER_ACKS)
            else:
                self.gripper_ack = payload
                for g in self.grippers.values():
                    g.ack_zero = payload == "zero"
                log.warning("gripper acknowledgements: %s", payload)
        elif kind == "block":
            servo = next((s for s in self.servos.values() if payload in s.names), None)
            if not payload:
                for s in self.servos.values():
                    s.block(None)
                log.warning("every joint freed")
            elif servo is None:
                log.warning("block_joint %r ignored: no arm has that joint", payload)
            else:
                servo.block(payload)
                log.warning("joint %s blocked where it is", payload)
        elif kind == "place":
            self.place(payload)
        elif kind == "timeout":
            side, value = payload
            if value > 0:
                self.servos[side].timeout = float(value)
        elif kind == "speed":
            side, value = payload
            self.servos[side].speed_ratio = float(np.clip(value, 0.0, 1.0))
        elif kind == "gripper":
            side, msg = payload
            if msg.id != GRIPPER_ID:
                self.throttle.warn(f"gid{side}", "%s gripper command %r for id %d ignored: this gripper's id is %d",
                                   side, msg.command, msg.id, GRIPPER_ID)
            elif self._last_gripper.get(side) == (msg.sender, msg.sequence) and msg.sequence:
                pass                  # a re-publication of the command taken last: acknowledged already
            else:
                self._last_gripper[side] = (msg.sender, msg.sequence)
                self.grippers[side].command(msg.command, msg.args, msg.sender, msg.sequence, a.enabled)
        elif kind == "key":
            self._key(payload)

    def _impact(self, side: str, now: float) -> None:
        """Collision detection tripped on ``side``: Baxter's pause (``collision_pause`` s)."""
        if not self.servos[side].paused(now):
            log.warning("%s arm: collision detected, pausing %.1f s", side, self.opts.collision_pause)
        self.servos[side].pause(now, self.opts.collision_pause)

    def _halt(self) -> None:
        for s in self.servos.values():
            s.hold()
        for g in self.grippers.values():
            g.halt()

    def _key(self, line: str) -> None:
        word, _, rest = line.strip().partition(" ")
        if word == "e":
            self._handle("estop", True)
        elif word == "r":
            self._handle("estop", False)
        elif word == "p":
            self.place(rest or "next")
        elif word == "c":
            self.place("")
        elif word == "q":
            self._quit = True
        elif word:
            print("keys: " + "; ".join(f"{k}: {v}" for k, v in KEYS.items()), file=sys.stderr)

    def _read_keys(self) -> None:
        try:
            for line in sys.stdin:
                self.inbox.put(("key", line))
        except (OSError, ValueError):
            pass

    # ------------------------------------------------------------------ publishing
    def _publish(self) -> None:
        rospy, M, w = self.rospy, self.M, self.world
        now = rospy.Time.now()
        if not self.stall:
            states = w.client.getJointStates(w.robot, [w.joint_index[n] for n in w.movable_joints])
            positions = np.array([s[0] for s in states])
            arm_model = self.setup.fidelity.arm
            if arm_model is not None and arm_model.joint_noise > 0:     # the encoders' noise
                positions = positions + w.rng.normal(0.0, arm_model.joint_noise, positions.shape)
            js = self.ros.sensor_msgs.JointState(name=list(w.movable_joints), position=positions.tolist(),
                                                 velocity=[s[1] for s in states],
                                                 effort=w.joint_efforts(w.movable_joints).tolist())
            js.header.stamp = now
            self.pub["joint_states"].publish(js)
        a = self.assembly
        self.pub["state"].publish(M["AssemblyState"](ready=a.ready, enabled=a.enabled, stopped=a.stopped, error=a.error,
                                                     estop_button=a.estop_button, estop_source=a.estop_source))
        R_base_world = tf.inv(w.T_world_base)[:3, :3]
        for side, arm in self.setup.robot.arms.items():
            T = w.link_pose(arm.tcp_link)
            pos, quat = tf.to_pos_quat(T)
            ls = w.client.getLinkState(w.robot, w.link_index[arm.tcp_link], computeLinkVelocity=1)
            v, om = R_base_world @ np.asarray(ls[6]), R_base_world @ np.asarray(ls[7])
            collision, force, torque = self.contacts_of(side)
            wall = time.monotonic()
            servo = self.servos[side]
            # Baxter's detection trips on an impact (a contact that begins) and holds the flag
            # through its pause; a contact that goes on trips nothing more.
            if collision and not self._in_contact[side] and not servo.paused(wall):
                self._impact(side, wall)
            self._in_contact[side] = collision
            collision = servo.paused(wall)
            reading = self.sensors[side].latest if side in self.sensors else None
            if reading is not None:         # the wrench as Baxter estimates and publishes it
                force, torque = reading.wrench[:3], reading.wrench[3:]
            ep = M["EndpointState"]()
            ep.header.stamp, ep.header.frame_id = now, "base"
            P = ep.pose
            P.position.x, P.position.y, P.position.z = map(float, pos)
            P.orientation.x, P.orientation.y, P.orientation.z, P.orientation.w = map(float, quat)
            for vec, src in ((ep.twist.linear, v), (ep.twist.angular, om), (ep.wrench.force, force),
                             (ep.wrench.torque, torque)):
                vec.x, vec.y, vec.z = map(float, src)
            if not self.stall_endpoint:
                self.pub[f"{side}/endpoint"].publish(ep)
            av = M["CollisionAvoidanceState"](other_arm=servo.deflected,
                                              collision_object=[f"{'left' if side == 'right' else 'right'}_arm"]
                                              if servo.deflected else [])
            av.header.stamp, av.header.frame_id = now, "base"
            self.pub[f"{side}/avoidance"].publish(av)
            self.pub[f"{side}/cuff"].publish(M["DigitalIOState"](state=int(self.cuffs[side]), isInputOnly=True))
            cd = M["CollisionDetectionState"](collision_state=bool(collision))
            cd.header.stamp, cd.header.frame_id = now, "base"
            self.pub[f"{side}/collision"].publish(cd)
            g = self.grippers[side].s
            gs = M["EndEffectorState"](
                id=GRIPPER_ID, enabled=g.enabled, calibrated=g.calibrated, ready=g.ready, moving=g.moving,
                gripping=g.gripping, missed=g.missed, error=g.error, reverse=g.reverse, position=g.position,
                force=g.force, state=g.state, command=g.command, command_sender=g.command_sender,
                command_sequence=g.command_sequence)
            gs.timestamp = now
            self.pub[f"{side}/gripper"].publish(gs)

    def _publish_held(self) -> None:
        held = next((h for h in (self.held_object(s) for s in self.setup.robot.arms) if h), "")
        self.pub["held"].publish(self.ros.std_msgs.String(held))

    # ------------------------------------------------------------------ the loop
    def step(self, now: float) -> None:
        """One physics step: commands in, controllers, grippers, physics."""
        enabled = self.assembly.enabled
        for s in self.servos.values():
            s.update(self.dt, now, enabled)
        for g in self.grippers.values():
            g.update(self.dt)
        self.world.step()
        self.sim_time += self.dt
        for side, sensor in self.sensors.items():
            if sensor.due(self.sim_time):
                w, arm = self.world, self.setup.robot.arm(side)
                force, torque = w.contact_wrench(self._arm_links[side], w.link_pose(arm.tcp_link)[:3, 3])
                if side == self.setup.driver.arm:
                    force = force + self.push          # at the TCP: no torque about it
                R_base_tool = (tf.inv(w.T_world_base) @ w.link_pose(arm.tcp_link))[:3, :3]
                sensor.update(self.sim_time, np.concatenate([force, torque]), w.joint_states(arm.joints)[0],
                              R_base_tool)
        self._check_settled()

    def run(self, duration: float | None = None) -> None:
        """Step the physics in real time (times ``real_time_factor``) and serve the topics
        until ROS shuts down, ``q`` is typed, or ``duration`` s pass."""
        rospy = self.rospy
        threading.Thread(target=self._read_keys, name="emulator-keys", daemon=True).start()
        rtf, period = self.opts.real_time_factor, 1.0 / self.opts.rate_hz
        t0 = time.monotonic()
        next_pub = next_held = t0
        log.info("Baxter emulator running (%s); keys: %s", self.setup.source,
                 "; ".join(f"{k}: {v}" for k, v in KEYS.items()))
        while not rospy.is_shutdown() and not self._quit:
            wall = time.monotonic()
            if duration is not None and wall - t0 > duration:
                break
            while True:
                try:
                    self._take(*self.inbox.get_nowait())
                except queue.Empty:
                    break
            self._due()
            behind = (wall - t0) * rtf - self.sim_time
            if behind > 0.25:
                # Fell behind (a loaded machine): drop the backlog rather than race through it.
                self.overruns += 1
                self.throttle.warn("behind", "physics %.2f s behind real time: skipped ahead (%d times)",
                                   behind, self.overruns)
                t0 += behind / rtf
            for _ in range(4):
                if self.sim_time + self.dt > (time.monotonic() - t0) * rtf:
                    break
                self.step(time.monotonic())
            if wall >= next_pub:
                if wall - next_pub > 0.1:
                    self.throttle.warn("gap", "the robot's topics were %.0f ms late (a busy CPU)",
                                       1e3 * (wall - next_pub))
                self._publish()
                next_pub = max(next_pub + period, wall - period)
            if wall >= next_held:
                self._publish_held()
                next_held = wall + 0.1
            if self.camera is not None:
                self.camera.serve(self.world, rospy.Time.now().to_sec(), self._tables_set)
            wake = min(next_pub, t0 + (self.sim_time + self.dt) / rtf)
            time.sleep(max(wake - time.monotonic(), 0.0))

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()
            self.camera = None
        self.world.close()
