"""``python -m twin.emulate`` over the wire: a real roscore, the emulator in a child process and
plain rospy in other children (one ``init_node`` per process).  Then the real-robot driver
hardware-in-the-loop against it: the trial, the mirror, and faults."""
from __future__ import annotations

import json
import queue
import subprocess
import sys
import textwrap
import threading
import time
import warnings

import pytest

from rosmaster import REPO, end_process, requires_ros

pytestmark = requires_ros

# Imports and helpers every ROS child starts with: a node, ``Latest`` and ``pub``.
NODE = """
import json, time
import numpy as np
import rospy
from std_msgs.msg import Bool, Empty, Float64, String
from sensor_msgs.msg import JointState, Image, CameraInfo
from twin.ros.messages import message_class
JointCommand = message_class("JointCommand")
AssemblyState = message_class("AssemblyState")
EndEffectorCommand = message_class("EndEffectorCommand")
EndEffectorState = message_class("EndEffectorState")
rospy.init_node("probe", anonymous=True, disable_signals=True)

class Latest:
    def __init__(self, topic, cls):
        self.msg, self.stamps = None, []
        self.sub = rospy.Subscriber(topic, cls, self._cb, queue_size=10, tcp_nodelay=True)
    def _cb(self, m):
        self.msg = m
        self.stamps.append(time.monotonic())
    def wait(self, test=lambda m: True, timeout=10.0, what="a message"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.msg
            if m is not None and test(m):
                return m
            time.sleep(0.01)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}; last: {self.msg}")

def pub(topic, cls, latch=False):
    p = rospy.Publisher(topic, cls, queue_size=1, latch=latch, tcp_nodelay=True)
    end = time.monotonic() + 10
    while p.get_num_connections() == 0 and time.monotonic() < end:
        time.sleep(0.02)
    return p
"""

# ... and the robot's state, once joint states flow.
PRELUDE = NODE + """
joints = Latest("/robot/joint_states", JointState)
state = Latest("/robot/state", AssemblyState)
joints.wait(what="joint states")

def q(names):
    m = joints.msg
    return np.array([m.position[m.name.index(n)] for n in names])

RIGHT = ["right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2"]
"""


class EmulatorProcess:
    """``python -m twin.emulate`` on ``master``; ended by ``stop``."""

    def __init__(self, master, *args: str):
        self.master = master
        self.log = open(master.log_path.with_name(f"emulator-{time.monotonic_ns()}.log"), "w+")
        self.proc = master.popen([sys.executable, "-m", "twin.emulate", *args], stdout=self.log,
                                 stderr=subprocess.STDOUT, stdin=subprocess.PIPE)
        end = time.monotonic() + 90
        while "/robot/state" not in master.topics():
            if self.proc.poll() is not None or time.monotonic() > end:
                self.stop()
                raise AssertionError(f"the emulator did not come up: {self.output()}")
            time.sleep(0.2)

    def output(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def stop(self) -> str:
        end_process(self.proc)
        out = self.output()
        self.log.close()
        return out


# The state a fresh ``python -m twin.emulate`` starts in, restored in place: a ROS child that lives
# as long as its emulator, records the pose the emulator started in and, on each ``reset`` line of
# its stdin, undoes what a test may have left (e-stop, stop, faults, objects, arm poses, gripper
# calibration, speed ratio and command timeout), then prints the state it reached as JSON.
RESETTER = NODE + """
import sys
ARMS = {s: [f"{s}_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")] for s in ("left", "right")}
GRIPPER_DEFAULTS = {"velocity": 50.0, "moving_force": 40.0, "holding_force": 30.0, "dead_zone": 5.0}
BAXTER_SPEED_RATIO, BAXTER_COMMAND_TIMEOUT = 0.3, 0.2       # what a fresh emulator's arms run with

P = {}
def mk(topic, cls):
    P[topic] = rospy.Publisher(topic, cls, queue_size=10, tcp_nodelay=True)
for t, cls in (("/twin/emulator/stall_joint_states", Bool), ("/twin/emulator/block_joint", String),
               ("/twin/emulator/ghost_objects", Bool), ("/twin/emulator/place", String),
               ("/twin/emulator/gripper_error", Bool), ("/twin/emulator/estop", Bool),
               ("/robot/set_super_reset", Empty), ("/robot/set_super_enable", Bool)):
    mk(t, cls)
for s in ARMS:
    mk(f"/robot/limb/{s}/joint_command", JointCommand)
    mk(f"/robot/limb/{s}/set_speed_ratio", Float64)
    mk(f"/robot/limb/{s}/joint_command_timeout", Float64)
    mk(f"/robot/end_effector/{s}_gripper/command", EndEffectorCommand)
joints = Latest("/robot/joint_states", JointState)
state = Latest("/robot/state", AssemblyState)
grip = {s: Latest(f"/robot/end_effector/{s}_gripper/state", EndEffectorState) for s in ARMS}

def until(cond, what, timeout=10.0):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"reset: timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)

until(lambda: all(p.get_num_connections() for p in P.values()), "the emulator's subscribers", 30)
joints.wait(what="joint states"); state.wait(what="robot state")
for g in grip.values():
    g.wait(what="gripper state")

def q(side):
    m = joints.msg
    return np.array([m.position[m.name.index(n)] for n in ARMS[side]])

HOME = {s: q(s) for s in ARMS}                            # the pose the emulator started in
HOME_GRIP = {s: g.msg.position for s, g in grip.items()}   # % open
seq = [0]

def gripper(side, command, args=None):
    seq[0] += 1
    n = seq[0]
    P[f"/robot/end_effector/{side}_gripper/command"].publish(EndEffectorCommand(
        id=grip[side].msg.id, command=command, args=json.dumps(args) if args else "", sender="reset", sequence=n))
    until(lambda: grip[side].msg.command_sender == "reset" and grip[side].msg.command_sequence == n,
          f"the {side} gripper to take {command}")

def arm_error():
    return max(float(np.max(np.abs(q(s) - HOME[s]))) for s in ARMS)

# rad: home, as the arm reaches it (its joints sag a few mrad under their load, as Baxter's do in
# position mode: twin.fidelity.Sag)
HOME_TOLERANCE = 8e-3

def reset(start_disabled=False, gripper_error=False, tolerance=HOME_TOLERANCE):
    t0 = time.monotonic()
    for t, m in (("stall_joint_states", Bool(False)), ("block_joint", String("")), ("ghost_objects", Bool(False)),
                 ("place", String("")), ("gripper_error", Bool(False))):
        P["/twin/emulator/" + t].publish(m)
    n = len(joints.stamps)
    until(lambda: len(joints.stamps) > n + 5, "joint states")
    if state.msg.estop_button == 1:
        P["/twin/emulator/estop"].publish(Bool(False))
        until(lambda: state.msg.estop_button != 1, "the e-stop released")
    if state.msg.stopped or state.msg.error:
        P["/robot/set_super_reset"].publish(Empty())
        until(lambda: not state.msg.stopped and not state.msg.error, "the robot reset")
    if not state.msg.enabled:
        P["/robot/set_super_enable"].publish(Bool(True))
        until(lambda: state.msg.enabled, "the robot enabled")
    moved = arm_error()
    for s in ARMS:
        P[f"/robot/limb/{s}/set_speed_ratio"].publish(Float64(1.0))
        P[f"/robot/limb/{s}/joint_command_timeout"].publish(Float64(BAXTER_COMMAND_TIMEOUT))
    if moved > tolerance:
        end, since = time.monotonic() + 20, None
        while since is None or time.monotonic() - since < 0.3:   # there for 0.3 s
            if time.monotonic() > end:
                raise AssertionError(f"reset: the arms did not come home within 20 s: {arm_error():.4f} rad off")
            since = (since or time.monotonic()) if arm_error() < tolerance else None
            for s in ARMS:
                P[f"/robot/limb/{s}/joint_command"].publish(JointCommand(mode=1, command=HOME[s].tolist(),
                                                                        names=ARMS[s]))
            time.sleep(0.01)
        time.sleep(3 * BAXTER_COMMAND_TIMEOUT)                # the command times out: the arms hold
    for s in ARMS:
        P[f"/robot/limb/{s}/set_speed_ratio"].publish(Float64(BAXTER_SPEED_RATIO))
    for s, g in grip.items():
        until(lambda: g.msg.error == 0, f"the {s} gripper's error cleared")
        if g.msg.moving or g.msg.position < HOME_GRIP[s] - 3.0:
            gripper(s, "calibrate")                          # opens the fingers
            until(lambda: g.msg.calibrated == 1 and g.msg.moving == 0, f"the {s} gripper calibrated")
        if g.msg.calibrated:
            gripper(s, "clear_calibration")
            until(lambda: g.msg.calibrated == 0, f"the {s} gripper uncalibrated")
        if json.loads(g.msg.state) != GRIPPER_DEFAULTS:
            gripper(s, "configure", GRIPPER_DEFAULTS)
    if gripper_error:
        P["/twin/emulator/gripper_error"].publish(Bool(True))
        until(lambda: all(g.msg.error == 1 for g in grip.values()), "the grippers in error")
    if start_disabled:
        P["/robot/set_super_enable"].publish(Bool(False))
        until(lambda: not state.msg.enabled, "the robot disabled")
    time.sleep(0.1)
    s = state.msg
    return {"moved": moved, "error": arm_error(), "seconds": time.monotonic() - t0,
            "state": [s.ready, s.enabled, s.stopped, s.estop_button],
            "grippers": {k: [g.msg.calibrated, g.msg.error, g.msg.moving, round(g.msg.position, 1)]
                         for k, g in grip.items()}}

print(json.dumps({"ready": True}), flush=True)
for line in sys.stdin:
    try:
        print(json.dumps(reset(**json.loads(line))), flush=True)
    except AssertionError as exc:
        print(json.dumps({"failed": str(exc)}), flush=True)
"""


class Resetter:
    """The ``RESETTER`` child of one emulator."""

    def __init__(self, master, timeout: float = 60.0):
        self.proc = master.popen([sys.executable, "-c", textwrap.dedent(RESETTER)], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.lines: queue.SimpleQueue = queue.SimpleQueue()
        self.err: list[str] = []
        threading.Thread(target=self._read, args=(self.proc.stdout, self.lines.put), daemon=True).start()
        threading.Thread(target=self._read, args=(self.proc.stderr, self.err.append), daemon=True).start()
        try:
            self._answer(timeout)
        except BaseException:
            self.stop()
            raise

    @staticmethod
    def _read(stream, put) -> None:
        for line in stream:
            put(line)

    def _answer(self, timeout: float) -> dict:
        try:
            return json.loads(self.lines.get(timeout=timeout))
        except queue.Empty:
            raise AssertionError(f"the resetter did not answer within {timeout} s:\n{''.join(self.err)[-3000:]}")

    def reset(self, timeout: float = 60.0, **start) -> dict:
        """Bring the emulator back to how it started (with ``start``: start_disabled,
        gripper_error, as its flags); what the resetter saw."""
        self.proc.stdin.write(json.dumps(start) + "\n")
        self.proc.stdin.flush()
        out = self._answer(timeout)
        if "failed" in out:
            raise AssertionError(out["failed"] + "\n" + "".join(self.err)[-3000:])
        return out

    def stop(self) -> None:
        end_process(self.proc)


class Emulators:
    """At most one ``twin.emulate`` at a time on ``master``, kept between the tests that ask for
    the same flags and reset in place before each (an emulator takes seconds to start; a reset, a
    fraction of one, unless the arms must come home).  Another set of flags, an emulator that
    died or one that would not reset, is replaced by a fresh one.

    Not reset: the count of placements of each object, which seeds where the next one lands.  A
    test that depends on it (the trial's) takes a fresh emulator (``stop``, then its own).
    """

    def __init__(self, master):
        self.master = master
        self.flags: tuple[str, ...] | None = None
        self.emulator: EmulatorProcess | None = None
        self.resetter: Resetter | None = None
        self.resets: list[dict] = []

    def get(self, *flags: str, start_disabled: bool = False, gripper_error: bool = False) -> EmulatorProcess:
        """An emulator run with ``flags``, in the state it starts in (disabled, grippers in
        error: as ``--start-disabled``, ``--gripper-error``)."""
        start = {"start_disabled": start_disabled, "gripper_error": gripper_error}
        if self.emulator is not None and self.flags == flags and self.emulator.proc.poll() is None:
            try:
                self.resets.append(self.resetter.reset(**start))
                return self.emulator
            except AssertionError as exc:
                warnings.warn(f"the emulator did not reset, a fresh one replaces it: {exc}")
        self.stop()
        emulator, resetter = EmulatorProcess(self.master, *flags), None
        try:
            resetter = Resetter(self.master)
            self.resets.append(resetter.reset(**start))
        except AssertionError as exc:
            if resetter is not None:
                resetter.stop()
            log = emulator.stop()
            raise AssertionError(f"a fresh emulator did not reset: {exc}\n--- emulator\n{log[-3000:]}")
        self.emulator, self.resetter, self.flags = emulator, resetter, flags
        return emulator

    def stop(self) -> None:
        """End the emulator (and its resetter), if one runs."""
        if self.resetter is not None:
            self.resetter.stop()
            self.resetter = None
        if self.emulator is not None:
            self.emulator.stop()
            self.emulator = None
        self.flags = None


@pytest.fixture(scope="module")
def emulators(ros_master):
    pool = Emulators(ros_master)
    try:
        yield pool
    finally:
        pool.stop()


#: The emulator most tests share: the robot and set1's objects, no camera.
ROBOT = ("--objects", "set1", "--no-camera")
#: ... and the one the driver's tests share: with the camera (``configs/emulated.yaml`` reads it).
CAMERA = ("--camera-fps", "1")


@pytest.fixture
def emulator(emulators):
    return emulators.get(*ROBOT)


@pytest.fixture
def camera_emulator(emulators):
    return emulators.get(*CAMERA)


@pytest.fixture
def no_emulator(emulators):
    """No shared emulator runs (a test that starts its own, or none)."""
    emulators.stop()


def run(master, body: str, timeout: float = 60.0) -> dict:
    """Run ``body`` after the prelude in a ROS child; the JSON it prints last (``print(json.dumps(...))``)."""
    out = master.python(PRELUDE + body, timeout=timeout).stdout.strip().splitlines()
    return json.loads(out[-1]) if out else {}


# --------------------------------------------------------------------------------------
# The start flags, in process (the shared emulators above reach these states by topic)
# --------------------------------------------------------------------------------------
def test_start_flags_reach_the_emulators_options(monkeypatch):
    import logging

    import twin.sim.emulator
    from twin import emulate

    built = []

    class Recorder:
        def __init__(self, setup, options, objects):
            built.append((options, objects))

        def start_ros(self, node_name):
            pass

        def run(self, duration):
            pass

        def close(self):
            pass

    monkeypatch.setattr(twin.sim.emulator, "Emulator", Recorder)
    twin_log = logging.getLogger("twin")          # main() gives the twin's logger its own handler
    handlers, level, propagate = list(twin_log.handlers), twin_log.level, twin_log.propagate
    try:
        assert emulate.main(["--start-disabled", "--gripper-error", "--gripper-calibrated", "--stall-joint-states",
                             "--no-camera", "--camera-fps", "1.5", "--objects", "set1", "--seed", "3"]) == 0
        assert emulate.main([]) == 0
    finally:
        twin_log.handlers[:] = handlers
        twin_log.setLevel(level)
        twin_log.propagate = propagate
    (flagged, objects), (default, none) = built
    assert (flagged.start_disabled, flagged.gripper_error, flagged.gripper_calibrated, flagged.stall_joint_states,
            flagged.camera, flagged.camera_fps, flagged.seed) == (True, True, True, True, False, 1.5, 3)
    assert objects.name == "set1" and none is None
    assert not (default.start_disabled or default.gripper_error or default.gripper_calibrated
                or default.stall_joint_states) and default.camera


def test_start_options_set_the_state_the_emulator_starts_in():
    from twin.config import SetupConfig
    from twin.sim.emulator import Emulator, EmulatorOptions

    setup = SetupConfig.from_yaml()
    emu = Emulator(setup, EmulatorOptions(start_disabled=True, gripper_error=True, gripper_calibrated=True,
                                          stall_joint_states=True, camera=False))
    try:
        g = emu.grippers["right"].s
        assert (emu.assembly.enabled, emu.stall, g.error, g.calibrated, g.ready) == (False, True, 1, 1, 0)
    finally:
        emu.close()
    emu = Emulator(setup, EmulatorOptions(camera=False))
    try:
        g = emu.grippers["left"].s
        assert (emu.assembly.enabled, emu.stall, g.error, g.calibrated) == (True, False, 0, 0)
    finally:
        emu.close()


# --------------------------------------------------------------------------------------
# The robot over the wire
# --------------------------------------------------------------------------------------
def test_joint_states_at_100_hz_with_every_joint(ros_master, emulator):
    r = run(ros_master, """
t0 = len(joints.stamps); time.sleep(2.0); n = len(joints.stamps) - t0
m = joints.msg
print(json.dumps({"rate": n / 2.0, "names": list(m.name), "lens": [len(m.position), len(m.velocity), len(m.effort)],
                  "md5": JointState._md5sum, "state": [state.wait().enabled, state.msg.ready]}))
""")
    assert 80 <= r["rate"] <= 120, r["rate"]
    for n in ("head_pan", "right_s0", "left_w2", "r_gripper_l_finger_joint", "l_gripper_r_finger_joint"):
        assert n in r["names"]
    assert r["lens"] == [len(r["names"])] * 3
    assert r["state"] == [True, True]


def test_position_command_is_tracked_with_lag_and_held_after_the_timeout(ros_master, emulator):
    r = run(ros_master, """
cmd = pub("/robot/limb/right/joint_command", JointCommand)
pub("/robot/limb/right/set_speed_ratio", Float64, latch=True).publish(Float64(0.5))
pub("/robot/limb/right/joint_command_timeout", Float64, latch=True).publish(Float64(0.2))
time.sleep(0.3)
q0 = q(RIGHT)
err, t0 = [], time.monotonic()
# A ramp of w0 and e0 at 0.3 rad/s for 1 s, streamed at 100 Hz.
while (t := time.monotonic() - t0) < 1.0:
    target = q0 + np.array([0, 0, 0.3, 0, 0.3, 0, 0]) * t
    cmd.publish(JointCommand(mode=1, command=target.tolist(), names=RIGHT))
    err.append(float(np.max(np.abs(q(RIGHT) - target))))
    time.sleep(0.01)
final = target
for _ in range(100):                     # hold the last setpoint 1 s
    cmd.publish(JointCommand(mode=1, command=final.tolist(), names=RIGHT)); time.sleep(0.01)
settled = float(np.max(np.abs(q(RIGHT) - final)))
# Commands toward a far target, then silence: the arm stops short and holds.
far = final + np.array([0, 0, 0.8, 0, 0, 0, 0])
for _ in range(20):
    cmd.publish(JointCommand(mode=1, command=far.tolist(), names=RIGHT)); time.sleep(0.01)
time.sleep(0.4)
a = q(RIGHT); time.sleep(0.5); b = q(RIGHT)
# Other modes are ignored.
for _ in range(50):
    cmd.publish(JointCommand(mode=4, command=(b + 0.3).tolist(), names=RIGHT)); time.sleep(0.01)
for _ in range(50):
    cmd.publish(JointCommand(mode=2, command=[0.5] * 7, names=RIGHT)); time.sleep(0.01)
c = q(RIGHT)
print(json.dumps({"max_err": max(err[20:]), "settled": settled, "short": float(far[2] - a[2]),
                  "drift": float(np.max(np.abs(b - a))), "other_modes": float(np.max(np.abs(c - b)))}))
""")
    assert r["max_err"] > 0.005, "no tracking lag"
    assert r["max_err"] < 0.1, "tracking far off"
    assert r["settled"] < 0.01
    assert r["short"] > 0.3, "the arm kept going after the commands stopped"
    assert r["drift"] < 0.005, "the arm does not hold after the command timeout"
    assert r["other_modes"] < 0.005, "a non-position mode moved the arm"


def test_enable_disable_estop_and_reset_as_on_baxter(ros_master, emulator):
    r = run(ros_master, """
enable = pub("/robot/set_super_enable", Bool); reset = pub("/robot/set_super_reset", Empty)
stop = pub("/robot/set_super_stop", Empty); estop = pub("/twin/emulator/estop", Bool)
cmd = pub("/robot/limb/right/joint_command", JointCommand)
S = lambda m: [m.ready, m.enabled, m.stopped, m.estop_button, m.estop_source]
out = {}
enable.publish(Bool(False)); out["disabled"] = S(state.wait(lambda m: not m.enabled))
q0 = q(RIGHT)
for _ in range(50):
    cmd.publish(JointCommand(mode=1, command=(q0 + 0.2).tolist(), names=RIGHT)); time.sleep(0.01)
out["moved_disabled"] = float(np.max(np.abs(q(RIGHT) - q0)))
enable.publish(Bool(True)); out["enabled"] = S(state.wait(lambda m: m.enabled))
out["homed"] = S(state.wait(lambda m: m.ready))
estop.publish(Bool(True)); out["pressed"] = S(state.wait(lambda m: m.estop_button == 1))
enable.publish(Bool(True)); time.sleep(0.3); out["enable_pressed"] = S(state.msg)
reset.publish(Empty()); time.sleep(0.3); out["reset_pressed"] = S(state.msg)
estop.publish(Bool(False)); out["released"] = S(state.wait(lambda m: m.estop_button == 3))
enable.publish(Bool(True)); time.sleep(0.3); out["enable_released"] = S(state.msg)
reset.publish(Empty()); out["reset"] = S(state.wait(lambda m: not m.stopped))
enable.publish(Bool(True)); out["again"] = S(state.wait(lambda m: m.enabled))
stop.publish(Empty()); out["stopped"] = S(state.wait(lambda m: m.stopped))
reset.publish(Empty()); state.wait(lambda m: not m.stopped)
enable.publish(Bool(True)); out["final"] = S(state.wait(lambda m: m.enabled and m.ready))
print(json.dumps(out))
""")
    assert r["disabled"][:3] == [True, False, False]
    assert r["moved_disabled"] < 0.005
    assert r["enabled"] == [False, True, False, 0, 0], "ready (homing) false just after an enable"
    assert r["homed"] == [True, True, False, 0, 0]
    assert r["pressed"] == [False, False, True, 1, 1]
    assert r["enable_pressed"][1] is False and r["reset_pressed"][2] is True
    assert r["released"] == [False, False, True, 3, 1]
    assert r["enable_released"][1] is False, "enabled while stopped, before a reset"
    assert r["reset"] == [True, False, False, 0, 0], "a reset must leave the robot disabled"
    assert r["again"][1] is True
    assert r["stopped"][1:3] == [False, True]
    assert r["final"] == [True, True, False, 0, 0]


def test_gripper_state_machine_acknowledges_every_command(ros_master, emulator):
    r = run(ros_master, """
g = Latest("/robot/end_effector/right_gripper/state", EndEffectorState)
props = Latest("/robot/end_effector/right_gripper/properties", message_class("EndEffectorProperties"))
send = pub("/robot/end_effector/right_gripper/command", EndEffectorCommand)
gid = g.wait().id
seq = [0]
def do(command, args=None, until=lambda m: True, timeout=5.0, gid=gid):
    seq[0] += 1
    send.publish(EndEffectorCommand(id=gid, command=command, args=json.dumps(args) if args else "",
                                    sender="probe", sequence=seq[0]))
    return g.wait(lambda m: m.command_sender == "probe" and m.command_sequence == seq[0] and until(m),
                  timeout=timeout, what=f"{command} acknowledged")
F = lambda m: {"calibrated": m.calibrated, "ready": m.ready, "moving": m.moving, "gripping": m.gripping,
               "missed": m.missed, "error": m.error, "position": round(m.position, 1), "command": m.command}
out = {"ui_type": props.wait().ui_type, "start": F(g.msg)}
out["go_uncalibrated"] = F(do("go", {"position": 0}))
time.sleep(0.5); out["after_go_uncalibrated"] = F(g.msg)
do("calibrate"); out["calibrated"] = F(g.wait(lambda m: m.calibrated == 1 and m.moving == 0, what="calibrated"))
do("configure", {"dead_zone": 3.0, "velocity": 80.0})
out["configured"] = json.loads(g.msg.state)
do("go", {"position": 50}); out["half"] = F(g.wait(lambda m: m.moving == 0 and m.command_sequence == seq[0], what="go 50 done"))
do("go", {"position": 0}); out["closed"] = F(g.wait(lambda m: m.moving == 0 and m.command_sequence == seq[0], what="go 0 done"))
do("go", {"position": 100}); out["open"] = F(g.wait(lambda m: m.moving == 0 and m.command_sequence == seq[0], what="open"))
do("go", {"position": 0}); time.sleep(0.1); do("stop"); time.sleep(0.3)
out["stopped"] = F(g.msg)
seq[0] += 1
send.publish(EndEffectorCommand(id=gid + 1, command="go", args='{"position": 100}', sender="probe", sequence=seq[0]))
time.sleep(0.5); out["wrong_id_seq"] = g.msg.command_sequence == seq[0]
err = pub("/twin/emulator/gripper_error", Bool); err.publish(Bool(True))
out["error"] = F(g.wait(lambda m: m.error == 1, what="error"))
out["go_in_error"] = F(do("go", {"position": 100})); time.sleep(0.3); out["after_go_in_error"] = F(g.msg)
do("reset", until=lambda m: m.error == 0); out["reset"] = F(g.msg)
do("go", {"position": 100}, until=lambda m: m.moving == 0 and m.position > 95)
print(json.dumps(out))
""")
    assert r["ui_type"] == 2
    s = r["start"]
    assert (s["calibrated"], s["ready"], s["error"]) == (0, 0, 0)
    assert r["go_uncalibrated"]["command"] == "go" and r["after_go_uncalibrated"]["position"] > 95
    assert r["calibrated"]["ready"] == 1
    assert r["configured"]["dead_zone"] == 3.0 and r["configured"]["velocity"] == 80.0
    # a go is done once the fingers are within the dead zone (3 %) of its target; F rounds the
    # position to 0.1 %, so 2.96 reads 3.0
    assert abs(r["half"]["position"] - 50) <= 3.0
    assert r["closed"]["position"] <= 3.0 and r["closed"]["missed"] == 1 and r["closed"]["gripping"] == 0
    assert r["open"]["position"] >= 97 and r["open"]["missed"] == 0
    assert r["stopped"]["moving"] == 0 and 10 < r["stopped"]["position"] < 97
    assert not r["wrong_id_seq"], "a command for another gripper id was taken"
    assert r["error"]["ready"] == 0
    assert r["after_go_in_error"]["position"] == r["error"]["position"]
    assert r["reset"]["error"] == 0 and r["reset"]["ready"] == 1


def test_objects_are_placed_on_request_and_seeded(ros_master, emulator):
    r = run(ros_master, """
placed = Latest("/twin/emulator/placed", String); held = Latest("/twin/emulator/held", String)
place = pub("/twin/emulator/place", String)
n0 = json.loads(placed.wait().data)["placement"]
place.publish(String("next"))
a = json.loads(placed.wait(lambda m: json.loads(m.data)["placement"] == n0 + 1, what="placed").data)
place.publish(String("no such object")); time.sleep(0.3)
place.publish(String(a["object"]))
b = json.loads(placed.wait(lambda m: json.loads(m.data)["placement"] == n0 + 2, what="placed again").data)
place.publish(String(""))
c = json.loads(placed.wait(lambda m: json.loads(m.data)["object"] == "", what="cleared").data)
print(json.dumps({"a": a, "b": b, "c": c, "held": held.wait().data}))
""")
    from twin.objects import load_object_set

    names = [o.name for o in load_object_set("set1")]
    assert r["a"]["object"] in names and r["b"]["object"] == r["a"]["object"]
    assert r["a"]["xy"] != r["b"]["xy"], "a second placement of an object must draw a new pose"
    assert r["held"] == ""
    assert r["c"]["xy"] is None


def test_camera_topics_as_realsense2_camera(ros_master, camera_emulator):
    r = run(ros_master, """
t0 = time.monotonic()
color = rospy.wait_for_message("/camera/color/image_raw", Image, timeout=60)
depth = rospy.wait_for_message("/camera/aligned_depth_to_color/image_raw", Image, timeout=30)
info = rospy.wait_for_message("/camera/color/camera_info", CameraInfo, timeout=10)
dinfo = rospy.wait_for_message("/camera/aligned_depth_to_color/camera_info", CameraInfo, timeout=10)
d = np.frombuffer(depth.data, dtype=np.uint16).reshape(depth.height, depth.width)
print(json.dumps({"enc": [color.encoding, depth.encoding], "size": [color.width, color.height, depth.width, depth.height],
                  "frames": [color.header.frame_id, depth.header.frame_id, info.header.frame_id, dinfo.header.frame_id],
                  "K": list(info.K), "P": list(info.P), "D": list(info.D), "dK": list(dinfo.K),
                  "median_mm": float(np.median(d[d > 0])), "valid": float(np.mean(d > 0)), "first_s": time.monotonic() - t0}))
""", timeout=120)
    assert r["enc"] == ["rgb8", "16UC1"]
    assert r["size"] == [640, 480, 640, 480]
    assert set(r["frames"]) == {"camera_color_optical_frame"}
    assert r["K"][0] == pytest.approx(614.0) and r["K"][2] == pytest.approx(317.0) and r["K"] == r["dK"]
    assert r["P"][3] == 0 and r["D"] == [0.0] * 5
    assert 500 < r["median_mm"] < 2500 and r["valid"] > 0.5


# --------------------------------------------------------------------------------------
# Hardware in the loop: the real-robot driver against the emulator
# --------------------------------------------------------------------------------------
CONFIG = str(REPO / "configs" / "emulated.yaml")

# A ROS child that does what the trial's operator does: place on request, say what is held.
OPERATOR = """
placed = Latest("/twin/emulator/placed", String); held = Latest("/twin/emulator/held", String)
place = pub("/twin/emulator/place", String)
import sys
for line in sys.stdin:
    word, _, arg = line.strip().partition(" ")
    if word == "place":
        n = json.loads(placed.wait().data)["placement"]
        place.publish(String(arg))
        print(placed.wait(lambda m: json.loads(m.data)["placement"] > n, timeout=30, what="placed").data, flush=True)
    elif word == "held":
        print(json.dumps({"held": held.wait().data}), flush=True)
"""


class Operator:
    """Answers a trial's prompts on its stdin: places the object it asks for through the
    emulator, and says whether the object is held from the emulator's ground truth."""

    def __init__(self, master):
        self.proc = master.popen([sys.executable, "-c", PRELUDE + OPERATOR], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        self.placed: list[dict] = []
        self.answers: list[str] = []

    def ask(self, line: str) -> dict:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        out = self.proc.stdout.readline()
        if not out:
            raise AssertionError(f"the operator's ROS child ended (asked {line!r})")
        return json.loads(out)

    def serve(self, trial: subprocess.Popen, transcript: list[str]) -> None:
        """Read ``trial``'s stdout until it ends, answering its prompts."""
        buf = ""
        while True:
            ch = trial.stdout.read(1)
            if not ch:
                break
            buf += ch
            if ch == "\n":
                transcript.append(buf)
                buf = ""
            elif buf.endswith("press Enter "):
                name = buf.split("Place the ", 1)[1].split(" in the workspace")[0]
                self.placed.append(self.ask(f"place {name}"))
                transcript.append(buf)
                buf = ""
                trial.stdin.write("\n")
                trial.stdin.flush()
            elif buf.endswith("[y/n] "):
                held = self.ask("held")["held"]
                answer = "y" if held else "n"
                self.answers.append(answer)
                transcript.append(buf + answer)
                buf = ""
                trial.stdin.write(answer + "\n")
                trial.stdin.flush()
        transcript.append(buf)

    def stop(self) -> None:
        end_process(self.proc)


def run_trial(master, tmp_path, objects: str, trials: int = 1, timeout: float = 600.0) -> tuple[dict, list[str]]:
    """``python -m twin.trial --config configs/emulated.yaml`` with ``Operator`` at its prompts;
    the report and the transcript."""
    operator = Operator(master)
    trial = master.popen([sys.executable, "-m", "twin.trial", "--config", CONFIG, "--objects", objects,
                          "--trials-per-object", str(trials), "--out", str(tmp_path / "trial"), "--no-overlays"],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    transcript: list[str] = []
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.append(trial.stderr.read()), daemon=True)
    reader.start()
    try:
        serving = threading.Thread(target=operator.serve, args=(trial, transcript), daemon=True)
        serving.start()
        serving.join(timeout)
        if serving.is_alive():
            raise AssertionError(f"the trial ran past {timeout} s:\n{''.join(transcript)[-3000:]}")
        trial.wait(30)
    finally:
        end_process(trial)
        operator.stop()
    reader.join(5)
    assert trial.returncode == 0, f"trial failed ({trial.returncode}):\n{''.join(transcript)}\n{''.join(err)[-4000:]}"
    return json.loads((tmp_path / "trial" / "report.json").read_text()), transcript


def one_object_set(tmp_path, name: str = "toy_cube") -> str:
    """A set of one object of set1, as a file."""
    from twin.objects import set_path
    from twin.config import load_yaml
    import yaml

    d = load_yaml(set_path("set1"))
    d["objects"] = [o for o in d["objects"] if o["name"] == name]
    for o in d["objects"]:
        if not o["urdf"].startswith("pybullet_data/") and not o["urdf"].startswith("/"):
            o["urdf"] = str((set_path("set1").parent / o["urdf"]).resolve())
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(d))
    return str(path)


# The driver in a ROS child (it initialises the node; test publishers join it).
DRIVER = f"""
import json, threading, time
import numpy as np
import rospy
from std_msgs.msg import Bool, Empty, String
from twin.config import SetupConfig
from twin.drivers import DriverError, driver_class
from twin.ros.messages import message_class
from twin.trajectory import plan_joint_motion
setup = SetupConfig.from_yaml({CONFIG!r})
arm = setup.robot.arm("right")
driver = driver_class("baxter").from_setup(setup)
out = {{}}
def pub(topic, cls):
    p = rospy.Publisher(topic, cls, queue_size=1, latch=True)
    end = time.monotonic() + 10
    while p.get_num_connections() == 0 and time.monotonic() < end:
        time.sleep(0.02)
    return p
def motion(dq=0.6):
    q = driver.joint_positions("right")
    goal = q.copy(); goal[0] += dq; goal[4] += dq
    return plan_joint_motion(arm, q, goal, setup.driver.speed_scale)
"""


def driver_child(master, body: str, timeout: float = 90.0) -> dict:
    out = master.python(DRIVER + body, timeout=timeout).stdout.strip().splitlines()
    return json.loads(out[-1])


def test_estop_mid_trajectory_stops_streaming_and_nothing_resumes(ros_master, camera_emulator):
    r = driver_child(ros_master, """
driver.connect()
sent = []
rospy.Subscriber("/robot/limb/right/joint_command", message_class("JointCommand"),
                 lambda m: sent.append(time.monotonic()), tcp_nodelay=True)
estop = pub("/twin/emulator/estop", Bool)
pressed = []
def press():
    time.sleep(1.0); pressed.append(time.monotonic()); estop.publish(Bool(True))
threading.Thread(target=press).start()
try:
    driver.execute_trajectory("right", motion())
    out["error"] = None
except DriverError as exc:
    out["error"] = str(exc)
out["raised_after"] = time.monotonic() - pressed[0]
time.sleep(0.3)
out["last_after_press"] = max(sent) - pressed[0]
estop.publish(Bool(False)); time.sleep(0.3)
pub("/robot/set_super_reset", Empty).publish(Empty()); time.sleep(0.5)
pub("/robot/set_super_enable", Bool).publish(Bool(True)); time.sleep(0.5)
n, q0 = len(sent), driver.joint_positions("right")
time.sleep(1.5)
out["sent_after_enable"] = len(sent) - n
out["moved_after_enable"] = float(np.max(np.abs(driver.joint_positions("right") - q0)))
try:
    driver.execute_trajectory("right", motion(0.1)); out["refused"] = False
except DriverError as exc:
    out["refused"] = str(exc)
driver.resume()
out["resumed"] = driver.execute_trajectory("right", motion(0.1)).completed
print(json.dumps(out))
""")
    assert r["error"] and "stop" in r["error"].lower(), r
    assert r["last_after_press"] < 0.1, r
    assert r["sent_after_enable"] == 0 and r["moved_after_enable"] < 0.005, r
    assert r["refused"] and "resume()" in r["refused"], "the driver carried on after an e-stop without resume"
    assert r["resumed"], r


@pytest.mark.slow       # minutes of the default run's 8: python -m pytest -m slow
def test_robot_disabled_at_start_is_enabled_by_connect(ros_master, emulators):
    emulators.get(*CAMERA, start_disabled=True)
    r = driver_child(ros_master, """
driver.connect()
st = rospy.wait_for_message("/robot/state", message_class("AssemblyState"), timeout=10)
print(json.dumps({"enabled": st.enabled}))
""")
    assert r["enabled"] is True


def test_stalled_joint_states_stop_the_motion(ros_master, camera_emulator):
    r = driver_child(ros_master, """
driver.connect()
stall = pub("/twin/emulator/stall_joint_states", Bool)
t = []
def go():
    time.sleep(0.8); t.append(time.monotonic()); stall.publish(Bool(True))
threading.Thread(target=go).start()
try:
    driver.execute_trajectory("right", motion()); out["error"] = None
except DriverError as exc:
    out["error"] = str(exc)
out["after"] = time.monotonic() - t[0]
stall.publish(Bool(False))
print(json.dumps(out))
""")
    assert r["error"] and "joint_states" in r["error"], r
    assert r["after"] < 1.5, r


@pytest.mark.parametrize("start, expect", [({}, "calibrate"),
                                           pytest.param({"gripper_error": True}, "error", marks=pytest.mark.slow)])
def test_gripper_faults_are_reported(ros_master, emulators, start, expect):
    emulators.get(*CAMERA, **start)
    r = driver_child(ros_master, """
driver.connect()
try:
    driver.gripper_close("right"); out["close"] = None
except DriverError as exc:
    out["close"] = str(exc)
driver.disconnect(); driver.connect()    # a gripper fault disables the robot: reconnect
try:
    driver.gripper_calibrate("right"); driver.gripper_close("right"); out["calibrated"] = None
    out["holding"] = driver.gripper_is_holding("right"); out["gap"] = driver.gripper_opening("right")
except DriverError as exc:
    out["calibrated"] = str(exc)
print(json.dumps(out))
""")
    if expect == "calibrate":
        assert r["close"] and "calibrat" in r["close"].lower(), r
        assert r["calibrated"] is None and r["holding"] is False, "closed on nothing but holding"
    else:
        assert r["calibrated"] and "error" in r["calibrated"].lower(), r


# Slow (~1.5 min, and the emulator falls behind real time on a loaded machine): the default run
# covers its parts, the trial's attempt in the twin (test_trial.py), the driver against the
# emulator (the tests below) and the camera over ROS (test_camera_topics_as_realsense2_camera,
# test_real_drivers.py's RosCamera test); this is where they run together.
@pytest.mark.slow
def test_trial_one_attempt_through_the_ros_driver(ros_master, no_emulator, tmp_path):
    emu = EmulatorProcess(ros_master, "--objects", "set1")
    try:
        t0 = time.monotonic()
        report, transcript = run_trial(ros_master, tmp_path, one_object_set(tmp_path))
        wall = time.monotonic() - t0
    finally:
        log = emu.stop()
    a = report["attempts"]
    assert len(a) == 1, transcript
    assert a[0]["outcome"] == "success", (a[0], "".join(transcript), log[-3000:])
    assert "retreat_error" not in a[0]["details"], a[0]["details"]
    assert wall < 180


def test_a_topic_of_another_md5_is_named(ros_master, no_emulator):
    # No emulator: a node publishes joint states and /robot/state with a type of the same name and
    # another definition.
    fake = ros_master.popen([sys.executable, "-c", '''
import time, rospy
from genpy import dynamic
cls = dynamic.generate_dynamic("baxter_core_msgs/AssemblyState", "bool ready\\nbool enabled\\n")["baxter_core_msgs/AssemblyState"]
from sensor_msgs.msg import JointState
rospy.init_node("fake_baxter", disable_signals=True)
p = rospy.Publisher("/robot/state", cls, queue_size=1, latch=True); p.publish(cls(True, True))
js = rospy.Publisher("/robot/joint_states", JointState, queue_size=1)
names = ["right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2"]
for _ in range(12000):
    js.publish(JointState(name=names, position=[0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0]))
    time.sleep(0.01)
'''], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 30
        while "/robot/state" not in ros_master.topics() and time.monotonic() < end:
            time.sleep(0.2)
        r = driver_child(ros_master, """
try:
    driver.connect(); out["error"] = None
except Exception as exc:
    out["error"] = f"{type(exc).__name__}: {exc}"
print(json.dumps(out))
""", timeout=60)
    finally:
        end_process(fake)
    assert r["error"] and "/robot/state" in r["error"] and "md5" in r["error"].lower(), r


@pytest.mark.slow       # minutes of the default run's 8: python -m pytest -m slow
def test_mirror_follows_the_emulated_arm(ros_master, emulator):
    mirror = ros_master.popen([sys.executable, "-m", "twin.mirror", "--config", CONFIG, "--duration", "4"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        r = run(ros_master, """
cmd = pub("/robot/limb/right/joint_command", JointCommand)
q0 = q(RIGHT)
for i in range(300):
    cmd.publish(JointCommand(mode=1, command=(q0 + np.array([0.3, 0, 0, 0, 0.3, 0, 0]) * min(i / 100, 1)).tolist(),
                             names=RIGHT)); time.sleep(0.01)
print(json.dumps({"moved": float(np.max(np.abs(q(RIGHT) - q0)))}))
""")
        out, _ = mirror.communicate(timeout=60)
    finally:
        end_process(mirror)
    assert mirror.returncode == 0, out
    assert r["moved"] > 0.25
    updates = int(out.split("mirrored ")[1].split()[0])
    assert updates >= 60, out


@pytest.mark.slow
def test_trial_set1_through_the_ros_driver(ros_master, no_emulator, tmp_path):
    emu = EmulatorProcess(ros_master, "--objects", "set1")
    try:
        report, transcript = run_trial(ros_master, tmp_path, "set1", timeout=1500)
    finally:
        log = emu.stop()
    outcomes = [a["outcome"] for a in report["attempts"]]
    assert len(outcomes) == 11
    assert outcomes.count("success") >= 10, (outcomes, [a["message"] for a in report["attempts"]], log[-2000:])
    assert not [a for a in report["attempts"] if "retreat_error" in a["details"]], report["attempts"]


# The driver without the camera, against an emulator that runs none (a faster start).
DRIVER_NO_CAMERA = DRIVER.replace('driver = driver_class("baxter").from_setup(setup)', """import dataclasses
setup = dataclasses.replace(setup, camera=dataclasses.replace(setup.camera, type="none"))
driver = driver_class("baxter").from_setup(setup)
state_msgs = []
def connect():
    # The driver's link checks each topic's first message; this test's own subscribers come after.
    driver.connect()
    rospy.Subscriber("/robot/state", message_class("AssemblyState"), lambda m: state_msgs.append(m))""")


def driver_alone(master, body: str, timeout: float = 60.0) -> dict:
    """``body`` in a driver child (no camera), against the ``emulator`` fixture's (no camera)."""
    out = master.python(DRIVER_NO_CAMERA + body, timeout=timeout).stdout.strip().splitlines()
    return json.loads(out[-1])


@pytest.mark.slow
def test_a_blocked_joint_is_a_tracking_fault_that_holds_the_enabled_arm(ros_master, emulator):
    t0 = time.monotonic()
    r = driver_alone(ros_master, """
connect()
out["tcp_mismatch"] = driver.tcp_mismatch["right"]
block = pub("/twin/emulator/block_joint", String)
t = []
def go():
    time.sleep(0.5); t.append(time.monotonic()); block.publish(String("right_s0"))
threading.Thread(target=go).start()
try:
    driver.execute_trajectory("right", motion()); out["error"] = None
except DriverError as exc:
    out["error"] = str(exc)
out["after"] = time.monotonic() - t[0]
q0 = driver.joint_positions("right"); time.sleep(0.5)
out["drift"] = float(np.max(np.abs(driver.joint_positions("right") - q0)))
out["enabled"] = bool(state_msgs[-1].enabled) and not state_msgs[-1].stopped
block.publish(String("")); time.sleep(0.3)
driver.resume()
out["resumed"] = driver.execute_trajectory("right", motion(-0.1)).completed
print(json.dumps(out))
""")
    assert r["error"] and "tracking error on right_s0" in r["error"], r
    assert r["after"] < 1.0 and r["drift"] < 0.01, r
    assert r["enabled"] and r["resumed"], r
    assert r["tcp_mismatch"] < 0.005, r              # the twin's FK is the emulator's endpoint
    assert time.monotonic() - t0 < 40


@pytest.mark.slow
def test_a_start_off_the_lagging_arm_is_led_in(ros_master, emulator):
    r = driver_alone(ros_master, """
connect()
cmds = []
rospy.Subscriber("/robot/limb/right/joint_command", message_class("JointCommand"),
                 lambda m: cmds.append(list(m.command)), tcp_nodelay=True)
first = motion(0.3)
driver.execute_trajectory("right", first)
# Planned from where the first motion ended, not from the lagging arm, and 0.03 rad off on w0.
start = first.positions[-1].copy(); start[4] += 0.03
goal = start.copy(); goal[0] -= 0.3
out["gap"] = float(np.max(np.abs(driver.joint_positions("right") - start)))
n = len(cmds)
r = driver.execute_trajectory("right", plan_joint_motion(arm, start, goal, setup.driver.speed_scale))
time.sleep(0.2)
q = np.array(cmds[n:])
out.update(completed=r.completed, fault=driver.fault,
           speed=(np.abs(np.diff(q, axis=0)) / 0.01 / (arm.max_velocity * setup.driver.speed_scale)).max(axis=0).tolist())
print(json.dumps(out))
""")
    assert 0.02 < r["gap"] < 0.05, r
    assert r["completed"] and r["fault"] is None, r
    # No step faster than the velocity limits (a dropped command doubles one step: 2.1x).
    assert max(r["speed"]) < 2.1, r


def test_a_gripper_fault_keeps_the_gripper_and_the_robot_enabled(ros_master, emulator):
    r = driver_alone(ros_master, """
connect()
driver.gripper_calibrate("right"); driver.gripper_open("right"); driver.gripper_close("right")
ee = []
rospy.Subscriber("/robot/end_effector/right_gripper/command", message_class("EndEffectorCommand"),
                 lambda m: ee.append(m.command))
time.sleep(0.5)                        # done within the dead zone: let the fingers come to rest
gap = driver.gripper_opening("right")
pub("/twin/emulator/gripper_error", Bool).publish(Bool(True)); time.sleep(0.3)
try:
    driver.gripper_is_holding("right"); out["error"] = None
except DriverError as exc:
    out["error"] = str(exc)
time.sleep(0.5)
out.update(commands=ee, gap_change=abs(driver.gripper_opening("right") - gap),
           enabled=bool(state_msgs[-1].enabled) and not state_msgs[-1].stopped, fault=driver.fault)
print(json.dumps(out))
""")
    assert r["error"] and "gripper reports an error" in r["error"], r
    assert r["commands"] == [] and r["gap_change"] < 0.001, r      # the gripper is left as it is
    assert r["enabled"] and r["fault"], r


def test_touch_off_writes_the_measured_table_height(ros_master, emulator, tmp_path):
    import numpy as np

    from twin.config import SetupConfig
    from twin.ik import Kinematics
    from twin.touchoff import FINGER_TIP_BELOW_TCP

    cfg = tmp_path / "emulated.yaml"
    cfg.write_text((REPO / "configs" / "emulated.yaml").read_text().replace("../", str(REPO) + "/"))
    proc = ros_master.popen([sys.executable, "-m", "twin.touchoff", "--config", str(cfg), "--samples", "2"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate("\n\n", timeout=60)
    finally:
        end_process(proc)
    assert proc.returncode == 0, out + err
    setup = SetupConfig.from_yaml(cfg)
    arm = setup.robot.arm("right")
    kin = Kinematics(setup.robot, "right")
    # the emulated arm waits at neutral, sagging under its weight (twin.fidelity.Sag): where its
    # joint states say it stands, as the touch-off reads them
    r = run(ros_master, 'print(json.dumps({"q": q(RIGHT).tolist()}))')
    assert np.max(np.abs(np.array(r["q"]) - np.array(arm.neutral))) < 0.02, r
    try:
        tcp_z = kin.fk(np.array(r["q"]))[2, 3]
    finally:
        kin.close()
    expect = tcp_z - FINGER_TIP_BELOW_TCP + setup.robot.base_xyz[2]
    assert setup.scene.table_height == pytest.approx(expect, abs=0.002), out
    assert "wrote scene.table_height" in out
