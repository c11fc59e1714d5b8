"""What Rethink's SDK does on top of Baxter's topics, and the real-robot driver with it: one test
a behaviour, each through a real ROS master against ``python -m twin.emulate`` (the twin acting
as Baxter, with the robot's own behaviours: the 2 s collision pause, homing, the tucked pose's
force field, the cuff's zero-G, collision avoidance, the gripper's acknowledgement variants).

One emulator and one driver process serve the whole module: the driver child takes each test's
body on its standard input, runs it after ``prepare()`` (every injection off, the robot enabled and
the arm home) and answers with the JSON the body leaves in ``out``.  A few checks need no ROS.
"""
from __future__ import annotations

import json
import queue
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from rosmaster import REPO, end_process, requires_ros

CONFIG = str(REPO / "configs" / "emulated.yaml")

# The driver child: a node, publishers for the emulator's injections, ``prepare()`` and ``make()``.
SERVER = f"""
import dataclasses, json, sys, threading, time, traceback
import numpy as np
import rospy
from std_msgs.msg import Bool, Empty, Float64, String
from sensor_msgs.msg import JointState
from twin.config import SetupConfig
from twin.drivers import DriverError, driver_class
from twin.ros.messages import message_class
from twin.ros.node import init_node
from twin.trajectory import plan_joint_motion

init_node("sdk_behaviours")
AssemblyState, EndEffectorState = message_class("AssemblyState"), message_class("EndEffectorState")
JointCommand = message_class("JointCommand")
base = SetupConfig.from_yaml({CONFIG!r})
base = dataclasses.replace(base, camera=dataclasses.replace(base.camera, type="none"))
arm = base.robot.arm("right")
RIGHT = list(arm.joints)
SPEED = base.driver.speed_scale

class Latest:
    def __init__(self, topic, cls):
        self.msg = None
        rospy.Subscriber(topic, cls, lambda m: setattr(self, "msg", m), queue_size=1, tcp_nodelay=True)
    def wait(self, test, what, timeout=10.0):
        end = time.monotonic() + timeout
        while not (self.msg is not None and test(self.msg)):
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {{timeout}} s waiting for {{what}}; last: {{self.msg}}")
            time.sleep(0.01)
        return self.msg

joints = Latest("/robot/joint_states", JointState)
state = Latest("/robot/state", AssemblyState)
grip = Latest("/robot/end_effector/right_gripper/state", EndEffectorState)
joints.wait(lambda m: True, "joint states")
state.wait(lambda m: True, "the robot state")
P = {{}}
def pub(topic, cls):
    if topic not in P:
        p = P[topic] = rospy.Publisher(topic, cls, queue_size=10, latch=True, tcp_nodelay=True)
        end = time.monotonic() + 10
        while p.get_num_connections() == 0 and time.monotonic() < end:
            time.sleep(0.02)
    return P[topic]
def inject(leaf, value):
    cls = {{bool: Bool, str: String}}[type(value)]
    pub("/twin/emulator/" + leaf, cls).publish(cls(value))

def q(names=RIGHT):
    m = joints.msg
    return np.array([m.position[m.name.index(n)] for n in names])

HOME = q()
driver = None
from twin.ik import Kinematics
KIN = {{side: Kinematics(base.robot, side) for side in base.robot.arms}}   # built once, not every connect
pub("/twin/emulator/collision", String)

def make(**options):
    \"\"\"A fresh driver on the emulated setup, with these driver options (the wrench's noise not
    measured at connect unless asked).\"\"\"
    global driver
    options = {{"noise_window": 0, **options}}
    setup = dataclasses.replace(base, driver=dataclasses.replace(base.driver,
                                                                 options={{**base.driver.options, **options}}))
    driver = driver_class("baxter").from_setup(setup, kinematics=KIN)
    return driver

def motion(dq=0.3, joints=(0, 4)):
    q0 = driver.joint_positions("right")
    goal = q0.copy()
    goal[list(joints)] += dq
    return plan_joint_motion(arm, q0, goal, SPEED)

def later(seconds, fn):
    t = threading.Timer(seconds, fn); t.daemon = True; t.start()

def move_to(goal, tolerance=0.01, timeout=15.0):
    \"\"\"Stream position commands to the right arm until it is at ``goal`` (no driver).\"\"\"
    cmd = pub("/robot/limb/right/joint_command", JointCommand)
    pub("/robot/limb/right/set_speed_ratio", Float64).publish(Float64(1.0))
    end = time.monotonic() + timeout
    while np.max(np.abs(q() - goal)) > tolerance:
        if time.monotonic() > end:
            raise AssertionError(f"the arm did not reach {{goal}} within {{timeout}} s: at {{q()}}")
        cmd.publish(JointCommand(mode=1, command=list(map(float, goal)), names=RIGHT))
        time.sleep(0.01)
    time.sleep(0.3)                                  # the command times out: the arm holds

def prepare():
    \"\"\"Every injection off, no driver, the robot enabled and ready, the arm home.\"\"\"
    global driver
    if driver is not None:
        try:
            driver.disconnect()
        except Exception:
            pass
        driver = None
    for leaf, v in (("robot_error", False), ("cuff", ""), ("avoidance", ""), ("stall_endpoint_state", False),
                    ("gripper_ack", "echo"), ("gripper_error", False), ("estop", False), ("block_joint", "")):
        inject(leaf, v)
    rospy.set_param("/rethink/software_version", "1.2.0")
    time.sleep(0.1)
    if state.msg.stopped or state.msg.error:
        pub("/robot/set_super_reset", Empty).publish(Empty())
        state.wait(lambda m: not m.stopped and not m.error, "the reset")
    if not state.msg.enabled:
        pub("/robot/set_super_enable", Bool).publish(Bool(True))
    state.wait(lambda m: m.enabled and m.ready, "enabled and ready")
    if np.max(np.abs(q() - HOME)) > 0.01:
        move_to(HOME)

print("RESULT " + json.dumps({{"ready": True}}), flush=True)
for line in sys.stdin:
    out = {{}}
    try:
        prepare()
        exec(json.loads(line)["body"], globals())
    except BaseException:
        out["exception"] = traceback.format_exc()
    print("RESULT " + json.dumps(out, default=str), flush=True)
"""


class DriverServer:
    """The ``SERVER`` child: ``run(body)`` executes ``body`` in it and returns its ``out``."""

    def __init__(self, master, timeout: float = 60.0):
        self.proc = master.popen([sys.executable, "-c", textwrap.dedent(SERVER)], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.lines: queue.SimpleQueue = queue.SimpleQueue()
        self.err: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=lambda: [self.err.append(x) for x in self.proc.stderr], daemon=True).start()
        try:
            self._answer(timeout)
        except BaseException:
            self.stop()
            raise

    def _read(self) -> None:
        for line in self.proc.stdout:
            if line.startswith("RESULT "):
                self.lines.put(line[len("RESULT "):])

    def _answer(self, timeout: float) -> dict:
        try:
            return json.loads(self.lines.get(timeout=timeout))
        except queue.Empty:
            raise AssertionError(f"the driver child did not answer within {timeout} s:\n{''.join(self.err)[-4000:]}")

    def run(self, body: str, timeout: float = 60.0) -> dict:
        self.proc.stdin.write(json.dumps({"body": textwrap.dedent(body)}) + "\n")
        self.proc.stdin.flush()
        out = self._answer(timeout)
        if "exception" in out:
            raise AssertionError(out["exception"] + "\n--- driver log\n" + "".join(self.err)[-3000:])
        return out

    def stop(self) -> None:
        end_process(self.proc)


@pytest.fixture(scope="module")
def baxter(ros_master):
    """One emulator (no camera; the 1 s homing makes the driver's wait for ready tell) and one
    driver child for the module."""
    from test_emulate import EmulatorProcess

    emu = EmulatorProcess(ros_master, "--no-camera", "--homing-time", "1.0")
    server = None
    try:
        server = DriverServer(ros_master)
        yield server
    finally:
        if server is not None:
            server.stop()
        log = emu.stop()
        if server is not None and "Traceback" in log:
            print(log[-3000:])


# ------------------------------------------------------------------------------------ without ROS
def test_the_sdks_gripper_forces_are_the_defaults_and_the_holding_force_is_capped():
    from twin.config import ConfigError, SetupConfig
    from twin.drivers.baxter import BaxterOptions

    o = BaxterOptions()
    assert (o.moving_force, o.holding_force) == (40.0, 30.0)          # baxter_interface gripper.py's
    for config in ("real.yaml", "emulated.yaml"):
        opts = BaxterOptions.from_mapping(SetupConfig.from_yaml(REPO / "configs" / config).driver.options)
        assert (opts.moving_force, opts.holding_force) == (40.0, 30.0), config
        assert opts.holding_force <= opts.holding_force_max <= 50.0, config
    with pytest.raises(ConfigError, match="holding_force 80 % is above holding_force_max 50 %"):
        BaxterOptions.from_mapping({"holding_force": 80})


def _driver_on_the_fake_link(monkeypatch):
    """A BaxterDriver of ``configs/real.yaml`` on the in-process fake link and its clock."""
    import fakes
    from fakes import shared
    from twin.drivers.baxter import BaxterDriver

    setup = shared.real_setup()
    hw = fakes.install(monkeypatch, setup.robot, fk=shared.fake_fk)
    return hw, BaxterDriver(setup.robot, hw.link, speed_scale=setup.driver.speed_scale, workspace=setup.workspace,
                            kinematics=shared.kinematics(), clock=hw.clock, sleep=hw.clock.sleep)


def test_wait_checks_that_the_held_arm_tracks(monkeypatch):
    from twin.drivers import DriverError
    from twin.trajectory import plan_joint_motion

    hw, d = _driver_on_the_fake_link(monkeypatch)
    with d:
        q = d.joint_positions("right")
        goal = q.copy()
        goal[0] += 0.05
        d.execute_trajectory("right", plan_joint_motion(d.arm_config("right"), q, goal, d.speed_scale))
        hw.link.joints["right_s0"] += 0.3                # something pushes the held arm away
        with pytest.raises(DriverError, match="tracking error on right_s0.*holding"):
            d.wait(0.05)


def test_a_collision_flag_raised_before_the_motion_is_waited_out_then_ignored(monkeypatch):
    from twin.trajectory import plan_joint_motion

    hw, d = _driver_on_the_fake_link(monkeypatch)
    with d:
        hw.link.collision["right"] = True                # Baxter holds the flag through its pause
        hw.link.collision_state("right")
        q = d.joint_positions("right")
        goal = q.copy()
        goal[0] += 0.05
        t0 = hw.clock()
        r = d.execute_trajectory("right", plan_joint_motion(d.arm_config("right"), q, goal, d.speed_scale))
        assert r.completed and not r.collisions, r.message
        assert hw.clock() - t0 >= d.options.collision_wait          # it waited, at most collision_wait


def test_the_touch_off_does_not_ask_a_read_only_driver_for_closed_fingers():
    from twin.touchoff import touch_off

    class ReadOnly:
        read_only = True

        def tcp_pose(self, arm):
            return np.eye(4)

        def gripper_close(self, *a, **k):
            raise AssertionError("the touch-off asked a read-only driver to close the gripper")

    prompts = []
    touch_off(ReadOnly(), "right", 2, ask=prompts.append)
    assert prompts and not any("closed" in p for p in prompts), prompts


# ------------------------------------------------------------------------------------ over ROS
@requires_ros
def test_a_close_configures_the_sdks_40_and_30_percent(baxter):
    r = baxter.run("""
    d = make(); d.connect()
    d.gripper_calibrate("right"); d.gripper_close("right")
    out["settings"] = json.loads(grip.wait(lambda m: m.command == "go", "the close").state)
    """)
    assert r["settings"]["moving_force"] == 40.0 and r["settings"]["holding_force"] == 30.0, r


@requires_ros
def test_connect_refuses_to_enable_the_tucked_arms(baxter):
    r = baxter.run("""
    tucked = HOME.copy(); tucked[1] = -1.75                # right_s1 below tuck_arms.py's -1.6 rad
    move_to(tucked)
    pub("/robot/set_super_enable", Bool).publish(Bool(False))
    state.wait(lambda m: not m.enabled, "disabled")
    q0 = q()
    d = make()
    try:
        d.connect(); out["error"] = None
    except DriverError as exc:
        out["error"] = str(exc)
    time.sleep(0.5)
    out.update(moved=float(np.max(np.abs(q() - q0))), enabled=bool(state.msg.enabled))
    """)
    assert r["error"] and "tuck_arms.py -u" in r["error"] and "right_s1" in r["error"], r
    assert r["moved"] < 0.01 and not r["enabled"], r           # the force field never pushed the arm


@requires_ros
def test_a_non_fatal_error_is_neither_reset_nor_a_fault(baxter):
    r = baxter.run("""
    resets = []
    rospy.Subscriber("/robot/set_super_reset", Empty, lambda m: resets.append(1))
    inject("robot_error", True); state.wait(lambda m: m.error, "the error")
    d = make(); d.connect()
    out["first"] = d.execute_trajectory("right", motion(0.15)).completed
    inject("robot_error", True); state.wait(lambda m: m.error, "the error")
    try:
        out["second"] = d.execute_trajectory("right", motion(-0.15)).completed
    except DriverError as exc:
        out["second"] = str(exc)
    out.update(resets=len(resets), error=bool(state.msg.error), enabled=bool(state.msg.enabled))
    """)
    assert r["resets"] == 0, "robot_enable.py resets only a stopped robot (a reset disables it)"
    assert r["first"] is True and r["second"] is True and r["error"] and r["enabled"], r


@requires_ros
def test_connect_waits_for_ready_after_enabling(baxter):
    r = baxter.run("""
    pub("/robot/set_super_enable", Bool).publish(Bool(False)); state.wait(lambda m: not m.enabled, "disabled")
    d = make()
    d.connect()
    out["ready"] = bool(state.msg.ready)
    try:
        out["completed"] = d.execute_trajectory("right", motion(0.5)).completed
    except DriverError as exc:
        out["completed"] = str(exc)
    """)
    assert r["ready"] and r["completed"] is True, r


@requires_ros
def test_the_retreat_after_a_collision_waits_out_baxters_pause(baxter):
    r = baxter.run("""
    d = make(); d.connect()
    later(0.4, lambda: inject("collision", "right"))
    hit = d.execute_trajectory("right", motion(0.4))
    t0 = time.monotonic()
    back = d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), HOME, SPEED))
    out.update(hit=[str(c) for c in hit.collisions], completed=back.completed, message=back.message,
               seconds=time.monotonic() - t0, error=float(np.max(np.abs(q() - HOME))))
    """)
    assert r["hit"] == ["right_arm->unknown"], r
    assert r["completed"] and r["error"] < 0.02, r              # not aborted at its first setpoint
    assert r["seconds"] > 2.0, r                                # it waited for the 2 s pause


@requires_ros
def test_the_gripper_protocol_is_the_sdks(baxter):
    r = baxter.run("""
    d = make(gripper_timeout=1.5); d.connect()
    for ack in ("drop", "zero"):
        inject("gripper_ack", ack); time.sleep(0.2)
        try:
            d.gripper_calibrate("right"); d.gripper_open("right"); out[ack] = None
        except DriverError as exc:
            out[ack] = str(exc); d.resume()
    inject("gripper_ack", "echo")
    inject("gripper_error", True); grip.wait(lambda m: m.error == 1, "the gripper error")
    try:
        d.gripper_calibrate("right"); out["calibrate_in_error"] = None     # reset first, as gripper.py
    except DriverError as exc:
        out["calibrate_in_error"] = str(exc); d.resume()
    inject("gripper_error", True); grip.wait(lambda m: m.error == 1, "the gripper error")
    try:
        d.gripper_is_holding("right")
    except DriverError:
        pass
    d.resume(); time.sleep(0.2)
    out["error_after_resume"] = int(grip.msg.error)
    """)
    assert r["zero"] is None, f"sequence 0 is an acknowledgement (gripper.py): {r}"
    assert r["drop"] is None, f"a lost command is re-published until acknowledged: {r}"
    assert r["calibrate_in_error"] is None, r
    assert r["error_after_resume"] == 0, "resume() resets a gripper error"


@requires_ros
def test_a_squeezed_cuff_during_a_hold_faults_and_the_arm_stays_where_it_is_left(baxter):
    r = baxter.run("""
    d = make(); d.connect()
    d.execute_trajectory("right", motion(0.1))
    held = d.joint_positions("right")
    later(0.3, lambda: inject("cuff", "right"))
    later(1.1, lambda: inject("cuff", ""))
    t0 = time.monotonic()
    try:
        d.wait(2.0); out["error"] = None
    except DriverError as exc:
        out["error"] = str(exc)
    time.sleep(max(0.0, 2.2 - (time.monotonic() - t0)))
    out["from_held"] = float(np.max(np.abs(q() - held)))
    """)
    assert r["error"] and "right_lower_cuff" in r["error"], r
    assert r["from_held"] > 0.1, f"the arm sprang back to the held position on release: {r}"


@requires_ros
def test_collision_avoidance_during_a_motion_faults(baxter):
    r = baxter.run("""
    d = make(); d.connect()
    later(0.4, lambda: inject("avoidance", "right"))
    try:
        d.execute_trajectory("right", motion(0.4)); out["error"] = None
    except DriverError as exc:
        out["error"] = str(exc)
    out["fault"] = d.fault
    """)
    assert r["error"] and "collision_avoidance_state" in r["error"] and r["fault"], r


@requires_ros
def test_another_software_version_is_refused(baxter):
    r = baxter.run("""
    rospy.set_param("/rethink/software_version", "2.1.0")
    try:
        make().connect(); out["error"] = None
    except DriverError as exc:
        out["error"] = str(exc)
    """)
    assert r["error"] and "2.1.0" in r["error"] and "/rethink/software_version" in r["error"], r


@requires_ros
def test_disconnect_leaves_baxters_own_speed_ratio(baxter):
    r = baxter.run("""
    ratios = []
    rospy.Subscriber("/robot/limb/right/set_speed_ratio", Float64, lambda m: ratios.append(m.data))
    d = make(); d.connect(); time.sleep(0.2)
    d.disconnect(); time.sleep(0.3)
    out["ratios"] = ratios
    """)
    assert r["ratios"] and r["ratios"][-1] == pytest.approx(0.3), r    # limb.py's default, not the driver's 0.45
