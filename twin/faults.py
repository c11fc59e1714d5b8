"""Fault injection: how the robot stack reacts when things go wrong, measured, with a verdict.

    python -m twin.faults [--config FILE] [--json] [--where twin|ros|both]

In the twin (``configs/sim.yaml``, ``SimBaxter``) and, where ROS is installed, against the twin
acting as a ROS Baxter (``python -m twin.emulate``, driven by ``BaxterDriver`` over a private
``roscore``; both are started as child processes and ended).  Each line is one fault, what was
measured and its threshold, and ``pass``, ``fail``, ``not measured`` (the behaviour it needs is
not there: counts as a failure) or ``n/a`` (the fault cannot happen there, e.g. a gripper error
in the twin, whose gripper has none).  Exit code 1 when any line fails or was not measured, 2 on
bad input, 0 otherwise.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import xmlrpc.client
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import paths
from twin.config import ConfigError, SetupConfig
from twin.drivers.base import DriverError
from twin.ik import top_down_pose
from twin.objects import load_object_set
from twin.trajectory import plan_joint_motion, plan_path

PASS, FAIL, NOT_MEASURED, NA = "pass", "fail", "not measured", "n/a"

#: Thresholds of the checks.
ESTOP_REACTION_MS = 100.0          # the arm stops this soon after the press
ESTOP_DISTANCE_MM = 20.0           # ... having moved at most this far at the TCP
STOPPED_SPEED = 0.005              # m/s: the TCP is at rest below this
ESTOP_REST_MS = 500.0              # twin: the arm, stopped at full speed, is at rest this soon
STALL_STOP_MS = 600.0              # joint states stop: the motion is stopped this soon (Baxter's
                                   # driver allows 0.5 s of silence, plus 0.1 s to react)
TRACKING_STOP_MS = 1000.0          # a blocked joint: the motion is stopped this soon
MAX_BLOCKED_FORCE = 25.0           # N, a blocked descent's peak (and at most the guard + 10 N)
GUARD_OVERSHOOT = 10.0             # N
CAMERA_CLEARANCE_MM = 20.0         # the arm keeps this far from the camera's housing
CAMERA_CLEARANCE_YAWS = (0.0, np.pi / 2)   # rad, the grasp yaws tried at each of 3 x 3 points
COMMAND_TIMEOUT_REACT_MS = 250.0   # commands stop: the arm is at rest this soon after Baxter's
                                   # joint_command_timeout (the driver sets it at connect): the
                                   # joint controller's lag (50 ms) settles in ~3-4 time constants
SPICE_JAR_HEIGHT = 0.07            # m, set1's spice jar stands this tall (objects/set1.yaml)
REST_BLOCK = 5                     # joint-state readings (10 ms apart) averaged to tell rest from noise
REST_STEP = 1.5e-3                 # rad between two blocks' means: still moving (0.03 rad/s)
SDK_MOVING_FORCE = 40.0            # percent: baxter_interface gripper.py's default closing force
COLLISION_PAUSE = 2.0              # s Baxter stops after a detected collision (the emulator's too)
ZERO_G_MOVED = 0.1                 # rad: the emulated hand moves the squeezed arm 0.15 rad on s0
STALE_WRENCH_REACT_MS = 100.0      # a guarded move stops this soon after endpoint_state is too old


@dataclass
class Check:
    """One line of the report."""

    where: str                     # "twin" or "ros"
    fault: str
    status: str                    # PASS, FAIL, NOT_MEASURED, NA
    value: float | None = None
    unit: str = ""
    threshold: str = ""            # e.g. "<= 25 N"
    note: str = ""

    @property
    def failed(self) -> bool:
        return self.status in (FAIL, NOT_MEASURED)

    def line(self) -> str:
        v = "" if self.value is None else f"{self.value:.1f} {self.unit}".strip()
        parts = [f"[{self.where}] {self.fault}:", v, f"(threshold {self.threshold})" if self.threshold else "",
                 self.status.upper(), f"- {self.note}" if self.note else ""]
        return " ".join(p for p in parts if p)


def ik_line(kin, start, end, yaw: float, q_seed, n: int = 10) -> list[np.ndarray]:
    """Joints at ``n`` IK waypoints of the straight top-down line ``start`` -> ``end`` (m), each
    seeded from the one before.

    Raises:
        RuntimeError: no IK solution along the line.
    """
    W, q = [q_seed], q_seed
    for s in np.linspace(0, 1, n + 1)[1:]:
        r = kin.ik(top_down_pose(start + s * (end - start), yaw), seed=q, rest=q_seed)
        if not r.success:
            raise RuntimeError(f"no IK along the line to {np.round(end, 3).tolist()}")
        W.append(r.q)
        q = r.q
    return W


def verdict(ok: bool) -> str:
    return PASS if ok else FAIL


# ---------------------------------------------------------------------------------------- the twin
class TwinFaults:
    """The checks in the twin: a ``SimBaxter`` on a fresh ``World`` of ``setup``."""

    def __init__(self, setup: SetupConfig):
        from twin.drivers import create_driver
        from twin.sim.world import World

        self.setup = setup
        self.world = World(setup.robot, setup.scene)
        self.driver = create_driver(setup, world=self.world)
        self.driver.connect()
        self.side = setup.driver.arm
        self.arm = self.driver.arm_config(self.side)
        self.kin = self.driver.kinematics[self.side]

    def close(self) -> None:
        self.driver.disconnect()
        self.world.close()

    def _to_neutral(self) -> None:
        d = self.driver
        d.gripper_open(self.side)
        d.execute_trajectory(self.side, plan_joint_motion(self.arm, d.joint_positions(self.side), self.arm.neutral))

    def _line(self, start, end, yaw, q_seed, n=10):
        return ik_line(self.kin, start, end, yaw, q_seed, n)

    def estop(self) -> Check:
        """The twin's e-stop input (``SimBaxter.press_estop``) pressed halfway through a motion,
        at full speed."""
        d, w = self.driver, self.world
        goal = np.array(self.arm.neutral)
        goal[0] += 0.4
        goal[4] += 0.4
        traj = plan_joint_motion(self.arm, d.joint_positions(self.side), goal)
        d.press_estop(after=traj.duration / 2)
        result = d.execute_trajectory(self.side, traj)
        p0, t0 = d.tcp_pose(self.side)[:3, 3], w.time
        refused = None
        try:
            d.execute_trajectory(self.side, plan_joint_motion(self.arm, d.joint_positions(self.side), goal))
        except DriverError as exc:
            refused = str(exc)
        # At rest: the TCP moves less than STOPPED_SPEED over a 50 ms window (the held arm
        # jitters by hundredths of a mm from one physics step to the next).
        window = max(int(round(0.05 / w.scene.time_step)), 1)
        stopped_at, track = None, [(t0, p0)]
        for _ in range(int(1.0 / w.scene.time_step)):
            w.step()
            track.append((w.time, d.tcp_pose(self.side)[:3, 3]))
            if stopped_at is None and len(track) > window:
                (ta, pa), (tb, pb) = track[-1 - window], track[-1]
                if np.linalg.norm(pb - pa) / (tb - ta) < STOPPED_SPEED:
                    stopped_at = ta
        moved = 1e3 * max(float(np.linalg.norm(p - p0)) for _, p in track)    # the overshoot, not the net
        d.release_estop()
        self._to_neutral()
        if result.completed or refused is None:
            return Check("twin", "e-stop mid-trajectory: time to rest", FAIL, None, "", f"<= {ESTOP_REST_MS:g} ms",
                         "the motion ran on through the press" if result.completed
                         else "a trajectory was taken while the e-stop was pressed")
        if stopped_at is None:
            return Check("twin", "e-stop mid-trajectory: time to rest", FAIL, None, "", f"<= {ESTOP_REST_MS:g} ms",
                         "the arm did not come to rest within 1 s")
        ms = 1e3 * (stopped_at - t0)
        ok = ms <= ESTOP_REST_MS and moved <= ESTOP_DISTANCE_MM
        return Check("twin", "e-stop mid-trajectory: time to rest", verdict(ok), ms, "ms", f"<= {ESTOP_REST_MS:g} ms",
                     f"moved {moved:.1f} mm after the press (<= {ESTOP_DISTANCE_MM:g} mm); the twin's e-stop input "
                     "pressed halfway through a motion at full speed")

    def blocked_descent(self) -> Check:
        """Closed fingers lowered onto the spice jar's top, guarded as the executive guards."""
        from twin.executive import ExecutiveConfig
        from twin.executive.planner import plan_guarded

        d, w = self.driver, self.world
        guard = self.setup.executive.guard_force
        limit = MAX_BLOCKED_FORCE if guard is None else min(MAX_BLOCKED_FORCE, guard + GUARD_OVERSHOOT)
        jar = load_object_set("set1").get("spice_jar")
        w.remove_objects()
        w.add_object(jar, (0.68, -0.22), 0.0)
        w.settle()
        p = w.object_pose("spice_jar")[:3, 3]
        top = p[2] + 0.035
        target = np.array([p[0], p[1], top - 0.03])
        pre = self.kin.ik(top_down_pose(target + [0, 0, 0.05], 0.0))
        d.execute_trajectory(self.side, plan_joint_motion(self.arm, d.joint_positions(self.side), pre.q))
        d.gripper_close(self.side)
        W = self._line(target + [0, 0, 0.05], target, 0.0, pre.q, 5)
        r = d.execute_trajectory(self.side, plan_guarded(self.arm, W, target + [0, 0, 0.05], target, ExecutiveConfig()),
                                 stop_force=guard)
        self._to_neutral()
        w.remove_objects()
        note = ("stopped on contact" if r.stopped_by_contact else
                "guards off (executive.guard_force: null): pushed on" if guard is None else "did not stop")
        # the peak as the robot reads it: through the wrench's noise (3 sigma of it on top; none
        # in the ideal twin)
        slack = 3 * d.wrench_noise(self.side).force
        if slack:
            note += f"; as read, {slack:.1f} N (3 sigma of the wrench's noise) allowed on top"
        return Check("twin", "blocked descent: peak contact force", verdict(r.peak_force <= limit + slack),
                     r.peak_force, "N", f"<= {limit + slack:.4g} N", f"spice jar top; {note}")

    def camera_clearance(self) -> Check:
        """The closest the arm comes to the camera's housing over grasp motions across the
        object region (approach, descent, lift, as the executive moves), ``getClosestPoints``."""
        d, w = self.driver, self.world
        if w.camera_body is None:
            return Check("twin", "camera clearance", NOT_MEASURED, None, "", f">= {CAMERA_CLEARANCE_MM:g} mm",
                         "the world has no camera housing")
        s, z_grasp = w.scene, w.table_top_z + 0.02
        d.camera_clearance = np.inf
        n = 0
        for x in np.linspace(*s.object_x_range, 3):
            for y in np.linspace(*s.object_y_range, 3):
                for yaw in CAMERA_CLEARANCE_YAWS:
                    grasp = np.array([x, y, z_grasp])
                    pre = grasp + [0, 0, 0.10]
                    r = self.kin.ik(top_down_pose(pre, yaw), rest=np.array(self.arm.neutral))
                    if not r.success:
                        continue
                    d.execute_trajectory(self.side, plan_joint_motion(self.arm, d.joint_positions(self.side), r.q))
                    down = self._line(pre, grasp, yaw, d.joint_positions(self.side))
                    d.execute_trajectory(self.side, plan_path(self.arm, down))
                    up = self._line(grasp, grasp + [0, 0, 0.15], yaw, d.joint_positions(self.side))
                    d.execute_trajectory(self.side, plan_path(self.arm, up))
                    self._to_neutral()
                    n += 1
        mm = 1e3 * d.camera_clearance
        note = (f"{n} grasp motions over the object region; " +
                ("the housing is a collision body" if w.camera_body_collides else
                 "the housing is measured only (camera.housing: false); negative = the arm passes through it"))
        return Check("twin", "camera clearance", verdict(mm >= CAMERA_CLEARANCE_MM), mm, "mm",
                     f">= {CAMERA_CLEARANCE_MM:g} mm", note)

    def run(self) -> list[Check]:
        na = "the twin's driver has no such input (measured over ROS)"
        return [self.estop(), self.blocked_descent(),
                Check("twin", "gripper fault while holding", NA, note="the twin's gripper has no fault"),
                Check("twin", "joint-state stall", NA, note=na),
                Check("twin", "command timeout", NA, note=na),
                Check("twin", "tracking error", NA, note=na),
                self.camera_clearance()]


def twin_checks(setup: SetupConfig) -> list[Check]:
    t = TwinFaults(setup)
    try:
        return t.run()
    finally:
        t.close()


# ------------------------------------------------------------------------- over ROS, the emulator
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _end(proc: subprocess.Popen) -> None:
    """End ``proc`` and its process group (started with ``start_new_session``)."""
    if proc.poll() is not None:
        return
    for sig in (signal.SIGINT, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
            proc.wait(5.0)
            return
        except subprocess.TimeoutExpired:
            continue
        except ProcessLookupError:
            return


class EmulatedBaxter:
    """A private ``roscore`` and ``python -m twin.emulate`` as child processes; a context manager
    that sets this process's ROS environment to that master and ends both on exit."""

    def __init__(self, emulator_args: tuple[str, ...] = ("--camera-fps", "1"), start_timeout: float = 90.0):
        self.home = tempfile.TemporaryDirectory(prefix="twin-faults-")
        self.port = _free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "ROS_MASTER_URI": self.uri, "ROS_IP": "127.0.0.1", "ROS_HOME": self.home.name,
                    "ROS_LOG_DIR": os.path.join(self.home.name, "log"), "PYTHONUNBUFFERED": "1",
                    "PYTHONPATH": os.pathsep.join(p for p in (str(paths.ROOT), os.environ.get("PYTHONPATH"))
                                                  if p)}
        self.emulator_args, self.start_timeout = emulator_args, start_timeout
        self.procs: list[subprocess.Popen] = []

    def _spawn(self, cmd: list[str], name: str) -> subprocess.Popen:
        log = open(Path(self.home.name) / f"{name}.log", "wb")
        p = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True)
        log.close()
        self.procs.append(p)
        return p

    def _topics(self) -> set[str]:
        try:
            code, _, pairs = xmlrpc.client.ServerProxy(self.uri).getTopicTypes("/twin_faults")
        except (OSError, xmlrpc.client.Error):
            return set()
        return {t for t, _ in pairs} if code == 1 else set()

    def __enter__(self) -> "EmulatedBaxter":
        self._spawn(["roscore", "-p", str(self.port)], "roscore")
        emu = self._spawn([sys.executable, "-m", "twin.emulate", *self.emulator_args], "emulator")
        end = time.monotonic() + self.start_timeout
        while "/robot/state" not in self._topics():
            if emu.poll() is not None or time.monotonic() > end:
                self.__exit__()
                raise RuntimeError(f"the emulator did not come up on {self.uri}")
            time.sleep(0.2)
        for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME", "ROS_LOG_DIR"):
            os.environ[k] = self.env[k]
        return self

    def __exit__(self, *exc) -> None:
        for p in reversed(self.procs):
            _end(p)
        self.procs.clear()
        self.home.cleanup()


class RosFaults:
    """The checks against the emulator, through ``BaxterDriver`` (``configs/emulated.yaml``)."""

    def __init__(self, setup: SetupConfig):
        from twin.drivers import driver_class

        self.setup = setup
        self.side = setup.driver.arm
        self.arm = setup.robot.arm(self.side)
        self.driver = driver_class("baxter").from_setup(setup)
        self.driver.connect()
        try:
            self.driver.gripper_calibrate(self.side)
        except BaseException:
            self.driver.disconnect()
            raise
        import rospy
        from std_msgs.msg import Bool, Empty, String

        from sensor_msgs.msg import JointState

        self.rospy, self.Bool, self.Empty, self.String = rospy, Bool, Empty, String
        self._pubs: dict = {}
        self._joints = None
        rospy.Subscriber("/robot/joint_states", JointState, lambda m: setattr(self, "_joints", m), queue_size=1)
        self.kin = self.driver.kinematics[self.side]
        self.table_z = setup.scene.table_height - setup.robot.base_xyz[2]
        self._placed: dict = {}
        self._held = ""
        rospy.Subscriber("/twin/emulator/placed", String, lambda m: self._placed.update(json.loads(m.data)))
        rospy.Subscriber("/twin/emulator/held", String, lambda m: setattr(self, "_held", m.data))

    def _pub(self, topic, cls):
        if topic not in self._pubs:
            p = self.rospy.Publisher(topic, cls, queue_size=1, latch=True)
            end = time.monotonic() + 10
            while p.get_num_connections() == 0 and time.monotonic() < end:
                time.sleep(0.02)
            self._pubs[topic] = p
        return self._pubs[topic]

    def _motion(self, dq=0.6):
        q = self.driver.joint_positions(self.side)
        goal = q.copy()
        goal[0] += dq
        goal[4] += dq
        return plan_joint_motion(self.arm, q, goal, self.setup.driver.speed_scale)

    def _q(self) -> np.ndarray:
        """The arm's joints from this node's own subscription (also while the driver is not connected)."""
        m = self._joints
        return np.array([m.position[m.name.index(n)] for n in self.arm.joints])

    def _stream_to(self, goal: np.ndarray, timeout: float = 15.0) -> None:
        """Position commands straight to the emulated arm (no driver) until it is at ``goal``."""
        from twin.ros.messages import message_class

        JointCommand = message_class("JointCommand")
        cmd = self._pub(f"/robot/limb/{self.side}/joint_command", JointCommand)
        end = time.monotonic() + timeout
        while np.max(np.abs(self._q() - goal)) > 0.01 and time.monotonic() < end:
            cmd.publish(JointCommand(mode=1, command=[float(v) for v in goal], names=list(self.arm.joints)))
            time.sleep(0.01)
        time.sleep(0.3)

    def _inject(self, leaf: str, value) -> None:
        cls = self.Bool if isinstance(value, bool) else self.String
        self._pub("/twin/emulator/" + leaf, cls).publish(cls(value))

    def _recover(self) -> None:
        for leaf, v in (("cuff", ""), ("avoidance", ""), ("robot_error", False), ("stall_endpoint_state", False),
                        ("gripper_ack", "echo")):
            self._inject(leaf, v)
        self._pub("/twin/emulator/estop", self.Bool).publish(self.Bool(False))
        self._pub("/twin/emulator/stall_joint_states", self.Bool).publish(self.Bool(False))
        self._pub("/twin/emulator/block_joint", self.String).publish(self.String(""))
        time.sleep(0.3)
        self._pub("/robot/set_super_reset", self.Empty).publish(self.Empty())
        time.sleep(0.5)
        self._pub("/robot/set_super_enable", self.Bool).publish(self.Bool(True))
        time.sleep(0.5)
        resume = getattr(self.driver, "resume", None)
        if resume is not None:
            try:
                resume()
            except Exception:  # noqa: BLE001 - the next check says what fails
                pass

    def _fault_mid_motion(self, topic: str, cls, msg, after: float = 1.0,
                          stop_force: float | None = None) -> tuple[str | None, float, float]:
        """Inject ``msg`` on ``topic`` ``after`` s into a motion: (the driver's error or None, s
        from the injection until ``execute_trajectory`` returned, TCP mm moved after it)."""
        from twin.drivers import DriverError

        pub = self._pub(topic, cls)
        at: list[float] = []
        p_at: list[np.ndarray] = []

        def inject():
            time.sleep(after)
            p_at.append(self.driver.tcp_pose(self.side)[:3, 3])
            at.append(time.monotonic())
            pub.publish(msg)

        threading.Thread(target=inject, daemon=True).start()
        error = None
        try:
            self.driver.execute_trajectory(self.side, self._motion(), stop_force=stop_force)
        except (DriverError, RuntimeError) as exc:
            error = str(exc)
        returned = time.monotonic()
        time.sleep(0.5)
        if not at:
            return error, float("nan"), float("nan")
        moved = 1e3 * float(np.linalg.norm(self.driver.tcp_pose(self.side)[:3, 3] - p_at[0]))
        return error, returned - at[0], moved

    def estop(self) -> Check:
        error, dt, moved = self._fault_mid_motion("/twin/emulator/estop", self.Bool, self.Bool(True))
        self._recover()
        ms = 1e3 * dt
        if error is None:
            return Check("ros", "e-stop mid-trajectory", FAIL, ms, "ms", f"<= {ESTOP_REACTION_MS:g} ms",
                         f"the driver did not report the stop; moved {moved:.1f} mm after the press")
        ok = ms <= ESTOP_REACTION_MS and moved <= ESTOP_DISTANCE_MM
        return Check("ros", "e-stop mid-trajectory: reaction", verdict(ok), ms, "ms", f"<= {ESTOP_REACTION_MS:g} ms",
                     f"moved {moved:.1f} mm after the press (<= {ESTOP_DISTANCE_MM:g} mm)")

    def stall(self) -> Check:
        error, dt, _ = self._fault_mid_motion("/twin/emulator/stall_joint_states", self.Bool, self.Bool(True))
        self._recover()
        ms = 1e3 * dt
        if error is None:
            return Check("ros", "joint-state stall: time to stop", NOT_MEASURED, None, "", f"<= {STALL_STOP_MS:g} ms",
                         "the driver ran the motion to its end without joint states")
        return Check("ros", "joint-state stall: time to stop", verdict(ms <= STALL_STOP_MS), ms, "ms",
                     f"<= {STALL_STOP_MS:g} ms", error[:80])

    def tracking(self) -> Check:
        joint = self.arm.joints[0]
        error, dt, _ = self._fault_mid_motion("/twin/emulator/block_joint", self.String, self.String(joint))
        self._recover()
        ms = 1e3 * dt
        if error is None:
            return Check("ros", "tracking error: time to stop", NOT_MEASURED, None, "", f"<= {TRACKING_STOP_MS:g} ms",
                         f"{joint} blocked: the driver did not stop on the tracking error")
        return Check("ros", "tracking error: time to stop", verdict(ms <= TRACKING_STOP_MS), ms, "ms",
                     f"<= {TRACKING_STOP_MS:g} ms", error[:80])

    # -------------------------------------------------------------- with an object on the table
    def _place(self, name: str, timeout: float = 10.0) -> np.ndarray:
        """Have the emulator place ``name`` (of its ``--objects`` set): its (x, y), m, once it
        settled."""
        before = self._placed.get("placement", 0)
        self._pub("/twin/emulator/place", self.String).publish(self.String(name))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._placed.get("object") == name and self._placed.get("placement", 0) > before:
                return np.asarray(self._placed["xy"], dtype=float)
            time.sleep(0.05)
        raise RuntimeError(f"the emulator did not place {name!r} within {timeout:g} s")

    def _clear_table(self) -> None:
        self._pub("/twin/emulator/place", self.String).publish(self.String(""))

    def _line(self, start, end, yaw, q_seed, n=10):
        return ik_line(self.kin, start, end, yaw, q_seed, n)

    def _above(self, p: np.ndarray, yaw: float = 0.0) -> np.ndarray:
        """Move the TCP to ``p`` (m) from wherever the arm is; its joints there."""
        r = self.kin.ik(top_down_pose(p, yaw), rest=np.array(self.arm.neutral))
        if not r.success:
            raise RuntimeError(f"no IK for {np.round(p, 3).tolist()}")
        d = self.driver
        d.execute_trajectory(self.side, plan_joint_motion(self.arm, d.joint_positions(self.side), r.q,
                                                          self.setup.driver.speed_scale))
        return r.q

    def _back_to_neutral(self) -> None:
        d = self.driver
        q = d.joint_positions(self.side)
        up = self.kin.fk(q)[:3, 3]
        if up[2] < self.table_z + 0.15:
            d.execute_trajectory(self.side, plan_path(self.arm, self._line(up, up + [0, 0, 0.12], 0.0, q, 6),
                                                      self.setup.driver.speed_scale))
        d.gripper_open(self.side)
        d.execute_trajectory(self.side, plan_joint_motion(self.arm, d.joint_positions(self.side), self.arm.neutral,
                                                          self.setup.driver.speed_scale))

    def blocked_descent(self) -> Check:
        """Closed fingers lowered onto the spice jar's top, guarded as the executive guards: the
        force is the robot's endpoint wrench (the emulator's, from its contact forces)."""
        from twin.executive import ExecutiveConfig
        from twin.executive.planner import plan_guarded

        guard = self.setup.executive.guard_force
        limit = MAX_BLOCKED_FORCE if guard is None else min(MAX_BLOCKED_FORCE, guard + GUARD_OVERSHOOT)
        name = "blocked descent: peak contact force"
        try:
            xy = self._place("spice_jar")
            top = self.table_z + SPICE_JAR_HEIGHT
            start, end = np.array([*xy, top + 0.05]), np.array([*xy, top - 0.03])
            q = self._above(start)
            self.driver.gripper_close(self.side)
            W = self._line(start, end, 0.0, q, 8)
            r = self.driver.execute_trajectory(self.side, plan_guarded(self.arm, W, start, end, ExecutiveConfig()),
                                               stop_force=guard)
            self._back_to_neutral()
        except RuntimeError as exc:       # DriverError is one
            self._recover()
            return Check("ros", name, NOT_MEASURED, None, "", f"<= {limit:g} N", str(exc))
        finally:
            self._clear_table()
        note = ("stopped on contact" if r.stopped_by_contact else
                "guards off (executive.guard_force: null): pushed on" if guard is None else "did not stop")
        return Check("ros", name, verdict(r.stopped_by_contact and r.peak_force <= limit), r.peak_force, "N",
                     f"<= {limit:g} N", f"spice jar top, endpoint wrench; {note}")

    def gripper_fault_while_holding(self) -> Check:
        """Grasp the spice jar, lift it, put the gripper in error: the driver reports the fault,
        the arm holds, the object stays in the fingers and motor power stays on."""
        from twin.drivers import DriverError

        name = "gripper fault while holding: object still held"
        d = self.driver
        back_error = ""
        try:
            xy = self._place("spice_jar")
            mid = self.table_z + SPICE_JAR_HEIGHT / 2
            start, grasp = np.array([*xy, mid + 0.10]), np.array([*xy, mid])
            d.gripper_open(self.side)
            q = self._above(start)
            d.execute_trajectory(self.side, plan_path(self.arm, self._line(start, grasp, 0.0, q, 10),
                                                      self.setup.driver.speed_scale))
            d.gripper_close(self.side)
            q = d.joint_positions(self.side)
            d.execute_trajectory(self.side, plan_path(self.arm, self._line(grasp, start, 0.0, q, 10),
                                                      self.setup.driver.speed_scale))
            time.sleep(0.5)
            if self._held != "spice_jar":
                return Check("ros", name, NOT_MEASURED, None, "", "held",
                             f"the grasp before the fault did not hold the jar (held: {self._held!r})")
            self._pub("/twin/emulator/gripper_error", self.Bool).publish(self.Bool(True))
            time.sleep(0.3)
            reported = None
            try:
                d.gripper_is_holding(self.side)
            except DriverError as exc:
                reported = str(exc)
            time.sleep(1.0)
            held = self._held == "spice_jar"
            enabled = d.robot_status().enabled
        except (RuntimeError, DriverError) as exc:
            return Check("ros", name, NOT_MEASURED, None, "", "held", f"{type(exc).__name__}: {exc}")
        finally:
            self._pub("/twin/emulator/gripper_error", self.Bool).publish(self.Bool(False))
            time.sleep(0.2)
            self._recover()
            try:
                self._back_to_neutral()
            except Exception as exc:  # noqa: BLE001 - the next check recovers first (run)
                back_error = f"; back to neutral failed ({type(exc).__name__}: {exc})"
            self._clear_table()
        notes = ["the driver reported it" if reported else "the driver did not report the fault",
                 "motor power on" if enabled else "motor power off" if enabled is False else ""]
        return Check("ros", name, verdict(held and reported is not None and enabled is not False),
                     1.0 if held else 0.0, "(1 = yes)", "yes, 1 s after the fault",
                     "; ".join(n for n in notes if n) + back_error)

    def command_timeout(self) -> Check:
        """One joint command 0.6 rad away, then silence (a client that hangs): Baxter stops
        following after its joint_command_timeout (the driver sets it at connect)."""
        name = "command timeout: time to rest"
        opts = getattr(self.driver, "options", None)
        timeout = getattr(opts, "command_timeout", 0.2)
        limit_ms = 1e3 * timeout + COMMAND_TIMEOUT_REACT_MS
        d = self.driver
        q0 = d.joint_positions(self.side)
        goal = q0.copy()
        goal[0] += 0.6 if q0[0] + 0.6 < self.arm.upper[0] else -0.6
        t0 = time.monotonic()
        d.link.command_joints(self.side, list(self.arm.joints), goal.tolist())
        # Time from the command until the arm is at rest, once it has started to move (ROS and
        # the controller's lag delay the start; a rest before it started is no rest).
        # The encoders' noise (twin.fidelity: 0.4 mrad a reading) is averaged out over blocks of
        # REST_BLOCK readings: the arm moves while a block's mean differs from the last one's.
        last, started, last_move, rest_at, block = q0, False, t0, None, []
        while time.monotonic() - t0 < 2.0:
            time.sleep(0.01)
            block.append(d.joint_positions(self.side))
            if len(block) < REST_BLOCK:
                continue
            q, block = np.mean(block, axis=0), []
            if np.max(np.abs(q - last)) > REST_STEP:
                started, last_move = True, time.monotonic()
            elif started and time.monotonic() - last_move > 0.1:
                rest_at = last_move
                break
            last = q
        moved = float(abs(d.joint_positions(self.side)[0] - q0[0]))
        self._recover()
        d.execute_trajectory(self.side, plan_joint_motion(self.arm, d.joint_positions(self.side), q0,
                                                          self.setup.driver.speed_scale))
        if rest_at is None:
            return Check("ros", name, FAIL, None, "", f"<= {limit_ms:g} ms", "the arm did not come to rest within 2 s")
        ms = 1e3 * (rest_at - t0)
        if moved < 0.005:
            return Check("ros", name, NOT_MEASURED, None, "", f"<= {limit_ms:g} ms",
                         f"the arm did not follow the command (moved {moved:.3f} rad)")
        ok = ms <= limit_ms and moved < 0.6 - 1e-3
        return Check("ros", name, verdict(ok), ms, "ms", f"<= {limit_ms:g} ms",
                     f"moved {moved:.3f} of the commanded 0.6 rad (timeout {timeout:g} s)")

    # -------------------------------------------------------------- Baxter's SDK behaviours
    def gripper_force(self) -> Check:
        """A close configures baxter_interface's forces: 40 % moving, 30 % holding, under the cap."""
        d = self.driver
        name = "gripper force: holding force of a close"
        cap = d.options.holding_force_max
        d.gripper_open(self.side)
        d.gripper_close(self.side)
        settings = json.loads(d.link.gripper_state(self.side).msg.state or "{}")
        d.gripper_open(self.side)
        moving, holding = settings.get("moving_force"), settings.get("holding_force")
        if holding is None:
            return Check("ros", name, NOT_MEASURED, None, "", f"<= {cap:g} %", f"the gripper state says {settings}")
        ok = holding <= cap and moving is not None and moving <= SDK_MOVING_FORCE
        return Check("ros", name, verdict(ok), holding, "%", f"<= holding_force_max {cap:g} %",
                     f"moving force {moving:g} % (<= {SDK_MOVING_FORCE:g} %, gripper.py's default)")

    def tucked_enable(self) -> Check:
        """The arm tucked (s1 below tuck_arms.py's -1.6 rad) and the robot disabled: connect
        refuses to enable, naming the untuck command, and nothing moves."""
        from twin.drivers import DriverError
        from twin.drivers.baxter import TUCKED_S1

        name = "tucked enable: refused, arm moved"
        d = self.driver
        q0 = d.joint_positions(self.side)
        tucked = q0.copy()
        tucked[1] = TUCKED_S1 - 0.15
        d.disconnect()
        refused, moved = None, float("nan")
        try:
            self._stream_to(tucked)
            self._pub("/robot/set_super_enable", self.Bool).publish(self.Bool(False))
            time.sleep(0.5)
            before = self._q()
            try:
                d.connect()
            except DriverError as exc:
                refused = str(exc)
            time.sleep(0.5)
            moved = float(np.max(np.abs(self._q() - before)))
        finally:
            if d.is_connected:
                d.disconnect()
            # Enabled tucked, the emulator's force field jerks the arm: then home and reconnect.
            self._pub("/robot/set_super_enable", self.Bool).publish(self.Bool(True))
            time.sleep(1.5)
            self._stream_to(q0)
            d.connect()
            d.gripper_calibrate(self.side)
        ok = refused is not None and "tuck_arms.py -u" in refused and moved < 0.01
        return Check("ros", name, verdict(ok), 1e3 * moved, "mrad", "refused, < 10 mrad",
                     "refused naming the untuck command" if refused else "enabled tucked: the force field jerked it")

    def collision_retreat(self) -> Check:
        """A collision mid-motion (Baxter's 2 s pause, the flag held), then the retreat: it waits
        the pause out and completes instead of stopping at its first setpoint."""
        name = "collision pause and retreat: the retreat waited"
        d = self.driver
        q0 = d.joint_positions(self.side)
        pub = self._pub("/twin/emulator/collision", self.String)
        timer = threading.Timer(0.5, lambda: pub.publish(self.String(self.side)))
        timer.start()
        hit = d.execute_trajectory(self.side, self._motion(0.4))
        timer.join()
        t0 = time.monotonic()
        back = d.execute_trajectory(self.side, plan_joint_motion(self.arm, d.joint_positions(self.side), q0,
                                                                 self.setup.driver.speed_scale))
        waited = time.monotonic() - t0 - back.duration
        err = float(np.max(np.abs(d.joint_positions(self.side) - q0)))
        ok = bool(hit.collisions) and back.completed and err < 0.02 and waited >= COLLISION_PAUSE
        return Check("ros", name, verdict(ok), waited, "s", f">= {COLLISION_PAUSE:g} s, then completed",
                     f"stopped by the collision: {bool(hit.collisions)}; retreat completed: {back.completed}, "
                     f"{err * 1e3:.0f} mrad from its goal")

    def gripper_acks(self) -> Check:
        """Calibrate and open with each acknowledgement the emulator can give: the sequence lost
        once, echoed as 0, late."""
        from twin.drivers import DriverError

        name = "gripper acknowledgement variants: calibrate and open"
        d = self.driver
        failed = []
        for ack in ("drop", "zero", "delay"):
            self._inject("gripper_ack", ack)
            time.sleep(0.2)
            try:
                d.gripper_calibrate(self.side)
                d.gripper_open(self.side)
            except DriverError as exc:
                failed.append(f"{ack}: {exc}")
                self._recover()
        self._inject("gripper_ack", "echo")
        time.sleep(0.2)
        return Check("ros", name, verdict(not failed), 3.0 - len(failed), "of 3", "3 of 3",
                     "; ".join(failed) or "lost once, sequence 0, 0.3 s late")

    def cuff(self) -> Check:
        """The cuff squeezed during a hold (zero-G, the hand moves the arm), released: the driver
        faults and stops commanding, so the arm stays where the hand left it."""
        from twin.drivers import DriverError

        name = "cuff squeezed during a hold: arm left where released"
        d = self.driver
        d.execute_trajectory(self.side, self._motion(0.1))
        held = d.joint_positions(self.side)
        pub = self._pub("/twin/emulator/cuff", self.String)
        threading.Timer(0.3, lambda: pub.publish(self.String(self.side))).start()
        threading.Timer(1.1, lambda: pub.publish(self.String(""))).start()
        t0 = time.monotonic()
        error = None
        try:
            d.wait(2.0)
        except DriverError as exc:
            error = str(exc)
        time.sleep(max(0.0, 2.2 - (time.monotonic() - t0)))
        moved = float(np.max(np.abs(self._q() - held)))
        self._recover()
        ok = error is not None and "cuff" in error and moved > ZERO_G_MOVED
        return Check("ros", name, verdict(ok), 1e3 * moved, "mrad", f"> {1e3 * ZERO_G_MOVED:g} mrad (no spring-back)",
                     "faulted on the cuff" if error else "the driver held on and sprang the arm back")

    def stale_wrench(self) -> Check:
        """endpoint_state stops (joint states go on) during a guarded move: it stops on the stale wrench."""
        name = "stale wrench: guarded move stopped"
        limit_ms = 1e3 * self.driver.options.wrench_max_age + STALE_WRENCH_REACT_MS
        guard = self.setup.executive.guard_force or 15.0
        error, dt, _ = self._fault_mid_motion("/twin/emulator/stall_endpoint_state", self.Bool, self.Bool(True),
                                              after=0.5, stop_force=guard)
        self._recover()
        if error is None or "endpoint_state" not in error:
            return Check("ros", name, FAIL, None, "", f"<= {limit_ms:g} ms",
                         f"the guarded move went on without a fresh wrench ({error})")
        ms = 1e3 * dt
        return Check("ros", name, verdict(ms <= limit_ms), ms, "ms", f"<= {limit_ms:g} ms", error[:80])

    def run(self) -> list[Check]:
        from twin.drivers import DriverError

        out = []
        try:
            for check in (self.estop, self.blocked_descent, self.gripper_fault_while_holding, self.stall,
                          self.command_timeout, self.tracking, self.gripper_force, self.tucked_enable,
                          self.collision_retreat, self.gripper_acks, self.cuff, self.stale_wrench):
                # Each check starts from a running robot and a driver without a fault, whatever the
                # one before left; a check that breaks is not measured, and the next one goes on.
                try:
                    if self.driver.fault is not None:
                        self._recover()
                    out.append(check())
                except (RuntimeError, DriverError) as exc:
                    out.append(Check("ros", check.__name__.replace("_", " "), NOT_MEASURED,
                                     note=f"{type(exc).__name__}: {exc}"))
            out.append(Check("ros", "camera clearance", NA, note="the housing is the twin's (see the twin line)"))
        finally:
            self.driver.disconnect()
        return out


def ros_checks(config: Path | None) -> list[Check]:
    from twin.ros import RosError, import_ros

    try:
        import_ros()
        if shutil.which("roscore") is None:
            raise RosError("no roscore on PATH")
    except RosError as exc:
        return [Check("ros", "all ROS checks", NA, note=f"ROS is not installed: {exc}")]
    from twin.drivers import DriverError

    setup = SetupConfig.from_yaml(config or paths.CONFIGS_DIR / "emulated.yaml")
    try:
        # The emulator with set1 to place from and compliant finger pads (a real contact force).
        with EmulatedBaxter(("--camera-fps", "1", "--objects", "set1",
                             "--config", str(paths.CONFIGS_DIR / "sim.yaml"))):
            return RosFaults(setup).run()
    except (RuntimeError, DriverError, RosError) as exc:     # the emulator or the driver did not come up
        return [Check("ros", "all ROS checks", NOT_MEASURED, note=f"{type(exc).__name__}: {exc}")]


# ---------------------------------------------------------------------------------------- command line
def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.faults", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="the twin's setup file (default configs/sim.yaml)")
    p.add_argument("--ros-config", default=None, help="the driver's setup over ROS (default configs/emulated.yaml)")
    p.add_argument("--where", choices=("twin", "ros", "both"), default="both", help="where to inject (default both)")
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        setup = SetupConfig.from_yaml(args.config or paths.CONFIGS_DIR / "sim.yaml")
        checks = twin_checks(setup) if args.where in ("twin", "both") else []
        if args.where in ("ros", "both"):
            checks += ros_checks(Path(args.ros_config) if args.ros_config else None)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps([dataclasses.asdict(c) for c in checks], indent=2))
    else:
        for c in checks:
            print(c.line())
    return 1 if any(c.failed for c in checks) else 0


if __name__ == "__main__":
    sys.exit(main())
