"""The real-robot side: the Baxter driver over ROS topics, the RealSense and ROS cameras, the
options, and the command lines' answers when ROS is missing or the master unreachable.

Tests on the wire run a real ``roscore`` (``tests/rosmaster.py``), a small Baxter at the topic
level (``tests/fakes/ros_baxter.py``) and the driver, each in its own process (rospy allows one
node per process); they skip where ROS is not installed.  The rest runs everywhere.
"""
import contextlib
import json
import math
import re
import subprocess
import sys
import time
import types

import fakes
import numpy as np
import pytest
from fakes import shared
from rosmaster import end_process, free_port, requires_ros

from twin.config import ConfigError, SetupConfig
from twin.drivers.baxter import BaxterDriver, BaxterOptions
from twin.drivers.realsense import CameraError, RealSenseCamera, RealSenseNotInstalledError
from twin.drivers.ros_camera import RosCamera, RosCameraOptions, image_array
from twin.paths import ROOT
from twin.watchdog import Watchdog

ARM = "right"
FAKE_ROBOT = ROOT / "tests" / "fakes" / "ros_baxter.py"
RIGHT_JOINTS = list(shared.robot_config().arm("right").joints)


#: Timing limits of the wire tests: roomier than the robot's, as the machine running the tests
#: is shared (a 150 ms stall of a child process has been seen), which the real robot's is not.
WIRE = {"command_timeout": 0.5, "watchdog_timeout": 0.4, "state_timeout": 1.0}


def setup_file(tmp_path, camera: str = "none", **options) -> str:
    """``configs/real.yaml`` with absolute paths, the given camera type and driver options."""
    text = (ROOT / "configs" / "real.yaml").read_text().replace("../", str(ROOT) + "/")
    text = re.sub(r"^  type: realsense$", f"  type: {camera}", text, flags=re.M)
    for k, v in options.items():
        text, n = re.subn(rf"^  #? ?{k}: .*$", f"  {k}: {v}", text, flags=re.M)
        assert n == 1, k
    if camera == "ros":
        text = "\n".join(l for l in text.splitlines() if not re.match(r"  (serial|width|height|fps):", l))
    f = tmp_path / f"real_{len(list(tmp_path.glob('real_*.yaml')))}.yaml"
    f.write_text(text)
    return str(f)


# --------------------------------------------------------------------------------------
# Without ROS
# --------------------------------------------------------------------------------------
def test_modules_import_without_ros_or_realsense():
    code = ("import sys\n"
            "for m in ('rospy', 'genpy', 'rosgraph', 'pyrealsense2'): sys.modules[m] = None\n"
            "import twin.drivers.baxter, twin.drivers.ros_camera, twin.drivers.realsense, twin.sim.preview\n"
            "import twin.mirror, twin.trial, calibration.handeye, twin.ros, twin.ros.node, twin.ros.baxter\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr


@pytest.fixture(scope="module")
def no_ros(tmp_path_factory):
    """An environment in which ``import rospy`` fails (a shim first on the path)."""
    import os

    shim = tmp_path_factory.mktemp("no_ros")
    (shim / "rospy.py").write_text("raise ImportError('No module named rospy (test shim)')\n")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(shim), str(ROOT)])}


@pytest.mark.parametrize("command", [
    ["twin.mirror", "--duration", "0.1"],
    ["calibration.handeye", "--poses", "3"],
    # Slow (15-60 s): the trial loads its model and builds the twin before it reaches ROS; the
    # mirror's and the hand-eye's answers above run the same check by default.
    pytest.param(["twin.trial", "--trials-per-object", "1", "--no-overlays"], marks=pytest.mark.slow),
])
def test_ros_missing_exits_2_with_one_message(command, no_ros, tmp_path):
    cfg = setup_file(tmp_path)
    argv = [sys.executable, "-m", command[0], "--config", cfg, *command[1:]]
    if command[0] == "twin.trial":
        argv += ["--out", str(tmp_path / "run")]
    if command[0] == "calibration.handeye":
        argv += ["--out", str(tmp_path / "handeye.yaml")]
    r = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path, env=no_ros, timeout=300)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    errors = [l for l in r.stderr.splitlines() if l.startswith("error:")]
    assert len(errors) == 1 and "ROS is not installed here (rospy cannot be imported" in errors[0], r.stderr
    assert "apt-get install ros-core python3-rospy" in errors[0]


def test_options_are_validated_and_errors_name_the_file(tmp_path):
    opts = BaxterOptions.from_mapping(shared.real_setup().driver.options)
    assert (opts.command_timeout, opts.node_name, opts.topic_timeout, opts.raw) == (0.2, "baxter_grasp_twin", 5.0,
                                                                                   False)
    for key, value, match in (("nmae", "x", r"unknown options \['nmae'\] for the baxter driver"),
                              ("watchdog_timeout", 0.5, "watchdog_timeout 0.5 s must not exceed"),
                              ("master_timeout", 10, "an unreachable master must be reported within 5 s"),
                              ("topic_timeout", -1, "'topic_timeout' must be a positive number"),
                              ("gripper_dead_zone", 150, "gripper_dead_zone is a percentage"),
                              ("raw", "yes", "raw")):
        with pytest.raises(ConfigError, match=match):
            BaxterOptions.from_mapping({key: value})
    f = setup_file(tmp_path, watchdog_timeout=0.5)
    with pytest.raises(ConfigError, match=f"{f}: driver: watchdog_timeout 0.5 s must not exceed"):
        BaxterDriver.from_setup(SetupConfig.from_yaml(f))
    f = setup_file(tmp_path, rate_hz=8)
    with pytest.raises(ConfigError, match=f"{f}: driver: rate_hz 8 is too slow for the 0.1 s watchdog"):
        BaxterDriver.from_setup(SetupConfig.from_yaml(f))
    f = setup_file(tmp_path, camera="sim")
    with pytest.raises(ConfigError, match="needs camera type 'realsense' or 'ros' or 'none', got 'sim'"):
        BaxterDriver.from_setup(SetupConfig.from_yaml(f))


def test_real_config_selects_the_baxter_driver():
    real = shared.real_setup()
    assert (real.driver.type, real.driver.speed_scale, real.camera.type) == ("baxter", 0.3, "realsense")
    assert real.robot == SetupConfig.from_yaml().robot


# --------------------------------------------------------------------------------------
# The ROS camera's images (no ROS needed: messages are plain records)
# --------------------------------------------------------------------------------------
def image_msg(arr: np.ndarray, encoding: str, pad: int = 0):
    h, w = arr.shape[:2]
    rows = arr.reshape(h, -1).view(np.uint8)
    data = np.concatenate([rows, np.zeros((h, pad), np.uint8)], axis=1).tobytes()
    return types.SimpleNamespace(height=h, width=w, step=rows.shape[1] + pad, encoding=encoding, is_bigendian=0,
                                 data=data)


def test_ros_images_become_rgb_and_metres():
    rgb = np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    np.testing.assert_array_equal(image_array(image_msg(rgb, "rgb8", pad=3), "c"), rgb)
    np.testing.assert_array_equal(image_array(image_msg(rgb[..., ::-1].copy(), "bgr8"), "c"), rgb)
    mm = np.array([[0, 500, 1234], [65535, 1, 2]], np.uint16)
    depth = image_array(image_msg(mm, "16UC1", pad=2), "d")
    assert depth.dtype == np.float32
    np.testing.assert_allclose(depth, mm * 0.001, rtol=1e-6)
    assert depth[0, 0] == 0                                                   # 0 stays invalid
    with pytest.raises(CameraError, match="encoding 'yuv422' is not supported"):
        image_array(image_msg(rgb, "yuv422"), "c")
    bad = image_msg(rgb, "rgb8")
    bad.data = bad.data[:-1]
    with pytest.raises(CameraError, match="do not hold a 5x4 rgb8 image"):
        image_array(bad, "c")


def test_ros_camera_options_and_camera_info_check(tmp_path):
    setup = SetupConfig.from_yaml(setup_file(tmp_path, camera="ros"))
    cam = RosCamera.from_setup(setup)
    assert cam.options.depth_topic == "/camera/aligned_depth_to_color/image_raw"
    np.testing.assert_allclose(cam.T_base_camera, setup.extrinsics().matrix)
    with pytest.raises(ConfigError, match=r"unknown options \['serial'\] for a ros camera"):
        RosCameraOptions.from_mapping({"serial": "1"}, "camera")
    i = cam.intrinsics
    info = types.SimpleNamespace(width=i.width, height=i.height, K=[i.fx, 0, i.cx, 0, i.fy, i.cy, 0, 0, 1])
    cam._check_info(info)
    info.K = [i.fx + 20, 0, i.cx, 0, i.fy, i.cy, 0, 0, 1]
    with pytest.raises(CameraError, match="camera_info says fx .* but the intrinsics file holds"):
        cam._check_info(info)
    info.width = 1280
    with pytest.raises(CameraError, match="says 1280x480, but the intrinsics file holds 640x480"):
        cam._check_info(info)
    with pytest.raises(CameraError, match="not started"):
        cam.capture()


# --------------------------------------------------------------------------------------
# RealSense (on the fake pyrealsense2)
# --------------------------------------------------------------------------------------
TABLE_Z = -0.18          # m, base frame
BOX = (0.68, -0.22, 0.02, 0.02, 0.04)


@pytest.fixture
def hw(monkeypatch):
    h = fakes.install(monkeypatch)
    fakes.synthetic_scene(h.camera, shared.real_setup().extrinsics().matrix, TABLE_Z, BOX)
    return h


def test_missing_pyrealsense2_says_what_to_install(hw, monkeypatch):
    fakes.remove(monkeypatch, "pyrealsense2")
    cam = RealSenseCamera.from_setup(shared.real_setup())
    with pytest.raises(RealSenseNotInstalledError, match=r"pip install 'baxter-grasp-twin\[realsense\]'"):
        cam.start()


def test_camera_stream_size_must_match_the_intrinsics_file(tmp_path):
    text = (ROOT / "configs" / "real.yaml").read_text().replace("../", str(ROOT) + "/")
    f = tmp_path / "real.yaml"
    f.write_text(text.replace("width: 640", "width: 1280").replace("height: 480", "height: 720"))
    with pytest.raises(ConfigError, match=r"stream size 1280x720 differs from the 640x480 of the intrinsics file"):
        RealSenseCamera.from_setup(SetupConfig.from_yaml(f))


def test_realsense_frame_is_aligned_in_metres_with_device_intrinsics(hw):
    setup = shared.real_setup()
    cam = RealSenseCamera.from_setup(setup)
    cam.serial = hw.camera.serials[0]
    with cam:
        f = cam.capture()
    streams = [c.args for c in hw.log.find("enable_stream")]
    assert ("stream.depth", 640, 480, "format.z16", 30) in streams
    assert ("stream.color", 640, 480, "format.bgr8", 30) in streams
    expected = hw.camera.depth_aligned.astype(np.float32) * 0.001
    expected[(expected < 0.11) | (expected > 3.0)] = 0
    np.testing.assert_allclose(f.depth, expected, atol=1e-6)
    assert f.depth.dtype == np.float32
    np.testing.assert_array_equal(f.rgb, hw.camera.bgr[..., ::-1])
    assert (f.intrinsics.fx, f.intrinsics.cx) == (615.5, 318.3)        # from the device, not the file
    np.testing.assert_allclose(f.T_base_camera, setup.extrinsics().matrix)
    assert hw.log.keys()[-1] == "rs.pipeline.stop"


def test_realsense_errors_name_the_problem(hw):
    cam = RealSenseCamera.from_setup(shared.real_setup())
    with pytest.raises(CameraError, match="not started"):
        cam.capture()
    cam.serial = "123"
    with pytest.raises(CameraError, match="serial 123"):
        cam.start()


def test_watchdog_trips_once_without_feeds_and_not_while_fed():
    tripped = []
    with Watchdog(0.2, tripped.append) as wd:
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            wd.feed()
            time.sleep(0.005)
        assert not tripped and not wd.tripped
        deadline = time.monotonic() + 3.0
        while not tripped and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.1)
    assert len(tripped) == 1 and tripped[0] > 0.2 and wd.tripped
    assert wd._thread is None                                   # joined on exit


# --------------------------------------------------------------------------------------
# The driver's own logic, in-process on the fake link and a fake clock (no ROS)
# --------------------------------------------------------------------------------------
@pytest.fixture
def rig(monkeypatch):
    """The fake Baxter link and D435, a table with a 4 cm cube in front of the camera."""
    setup = shared.real_setup()
    h = fakes.install(monkeypatch, setup.robot, fk=shared.fake_fk)
    fakes.synthetic_scene(h.camera, setup.extrinsics().matrix, TABLE_Z, BOX)
    return h


def fake_driver(rig, camera=None, **kw):
    setup = shared.real_setup()
    return BaxterDriver(setup.robot, rig.link, camera=camera, speed_scale=setup.driver.speed_scale,
                        workspace=setup.workspace, kinematics=shared.kinematics(), clock=rig.clock,
                        sleep=rig.clock.sleep, **kw)


def commanded(rig, side=ARM):
    """The joint commands sent: times (s) and positions (N, 7, rad) in joint order."""
    calls = [c for c in rig.log.find("link.command_joints") if c.args[0] == side]
    names = shared.robot_config().arm(side).joints
    return np.array([c.t for c in calls]), np.array([[c.args[1][n] for n in names] for c in calls])


def approach(d, z=-0.05):
    from twin.ik import top_down_pose
    from twin.trajectory import plan_joint_motion

    goal = shared.kinematics()[ARM].ik(top_down_pose(np.array([0.68, -0.22, z]), 0.3))
    assert goal.success
    return plan_joint_motion(d.arm_config(ARM), d.joint_positions(ARM), goal.q, d.speed_scale)


def test_setpoints_stream_at_100hz_on_the_fake_clock(rig):
    arm = shared.robot_config().arm(ARM)
    with fake_driver(rig) as d:
        traj = approach(d)
        r = d.execute_trajectory(ARM, traj)
    t, q = commanded(rig)
    n = len(traj.positions)
    np.testing.assert_allclose(np.diff(t[:n]), 0.01, atol=1e-9)
    assert r.completed and r.achieved_rate_hz == pytest.approx(100.0, rel=1e-3)
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    assert np.all(np.abs(np.diff(q[:n], axis=0)) / 0.01 <= 0.3 * arm.max_velocity * 1.05)
    assert all(c.kwargs["raw"] is False for c in rig.log.find("link.command_joints"))
    keys = rig.log.keys()
    assert keys.index("link.set_command_timeout") < keys.index("link.set_super_enable")
    assert rig.log.find("link.set_super_enable")[-1].args == (False,) and not rig.link.state["enabled"]


def test_a_late_tick_shifts_the_schedule_without_a_burst(rig):
    with fake_driver(rig) as d:
        traj = approach(d)
        rig.clock.stall_at[len(rig.clock.sleeps) + 40] = 0.05        # the process stalls 50 ms once
        r = d.execute_trajectory(ARM, traj)
    t, _ = commanded(rig)
    dt = np.diff(t[:len(traj.positions)])
    assert r.completed and r.late_setpoints >= 1
    assert dt.max() == pytest.approx(0.06, abs=1e-6) and dt.min() > 0.0099


def test_watchdog_holds_and_refuses_until_resume(rig):
    from twin.drivers import DriverError

    d = fake_driver(rig)
    with d:
        traj = approach(d)
        rig.clock.stall_at[len(rig.clock.sleeps) + 60] = 0.3         # longer than the 0.1 s watchdog
        with pytest.raises(DriverError, match="watchdog stopped the arm: no setpoint for 3.. ms"):
            d.execute_trajectory(ARM, traj)
        assert "watchdog" in d.fault and rig.link.state["enabled"] and not rig.link.state["stopped"]
        with pytest.raises(DriverError, match="driver stopped the robot .*watchdog.*resume"):
            d.execute_trajectory(ARM, approach(d))
        d.resume()
        assert d.execute_trajectory(ARM, approach(d)).completed
    assert not rig.log.find("link.set_super_stop")


@pytest.mark.parametrize("exc", [RuntimeError("lost the robot"), KeyboardInterrupt()])
def test_exception_or_interrupt_while_streaming_stops_and_disables(rig, exc):
    d = fake_driver(rig)
    real = rig.link.command_joints
    sent = []

    def failing(side, names, q, raw=False):
        sent.append(1)
        if len(sent) == 26:
            raise exc
        real(side, names, q, raw)

    rig.link.command_joints = failing
    with pytest.raises(type(exc)):
        with d:
            d.execute_trajectory(ARM, approach(d))
    assert type(exc).__name__ in d.fault and not d.is_connected
    # Held, never stopped; disconnect left motor power as found (off: the driver enabled it).
    assert not rig.log.find("link.set_super_stop") and not rig.link.state["enabled"]


@pytest.mark.parametrize("what, act, match", [
    ("e-stop", lambda link: link.state.update(estop_button=1), "the robot stopped before setpoint .* e-stop pressed"),
    ("silence", lambda link: setattr(link, "joint_states_age", 2.0), "/robot/joint_states went silent"),
    ("shutdown", lambda link: setattr(link, "shutdown", True), "ROS shut down before setpoint"),
])
def test_the_robot_stopping_mid_trajectory_ends_it(rig, what, act, match):
    from twin.drivers import DriverError

    d = fake_driver(rig)
    real = rig.link.command_joints
    sent = []

    def counting(side, names, q, raw=False):
        sent.append(1)
        if len(sent) == 10:
            act(rig.link)
        real(side, names, q, raw)

    with d:
        rig.link.command_joints = counting
        with pytest.raises(DriverError, match=match):
            d.execute_trajectory(ARM, approach(d))
        assert d.fault and not rig.log.find("link.set_super_stop")


def test_estop_then_release_and_reenable_moves_nothing_until_resume(rig):
    from twin.drivers import DriverError

    d = fake_driver(rig)
    real = rig.link.command_joints
    sent = []

    def counting(side, names, q, raw=False):
        sent.append(1)
        if len(sent) == 30:
            rig.link.state.update(estop_button=1, enabled=False, stopped=True)
        real(side, names, q, raw)

    with d:
        rig.link.command_joints = counting
        with pytest.raises(DriverError, match="e-stop pressed"):
            d.execute_trajectory(ARM, approach(d))
        with pytest.raises(DriverError, match="its e-stop is pressed"):
            d.resume()
        rig.link.state.update(estop_button=3)           # released, then reset and enabled by hand
        rig.link.set_super_reset()
        rig.link.set_super_enable(True)
        n = len(rig.log.find("link.command_joints"))
        with pytest.raises(DriverError, match="driver stopped the robot"):
            d.execute_trajectory(ARM, approach(d))
        with pytest.raises(DriverError, match="driver stopped the robot"):
            d.gripper_open(ARM)
        assert len(rig.log.find("link.command_joints")) == n
        d.resume()
        assert d.fault is None and d.execute_trajectory(ARM, approach(d)).completed


def test_a_blocked_joint_is_a_tracking_fault_that_holds(rig):
    from twin.drivers import DriverError

    d = fake_driver(rig)
    with d:
        traj = approach(d)
        rig.link.blocked = {"right_s0"}
        with pytest.raises(DriverError, match=r"tracking error on right_s0: 0\.\d+ rad .*tracking_tolerance"):
            d.execute_trajectory(ARM, traj)
        _, q = commanded(rig)
        np.testing.assert_allclose(q[-1], d.joint_positions(ARM))     # held at the measured joints
        assert rig.link.state["enabled"] and not rig.log.find("link.set_super_stop") and d.fault


def test_tracking_tolerance_default_follows_the_speed():
    arm = shared.robot_config().arm(ARM)
    lim = BaxterOptions().tracking_limits(arm, 0.3)
    np.testing.assert_allclose(lim[:4], 0.05 + 0.15 * 0.3 * 1.5)
    np.testing.assert_allclose(lim[4:], 0.05 + 0.15 * 0.3 * 4.0)
    assert np.all(BaxterOptions(tracking_tolerance=0.2).tracking_limits(arm, 0.3) == 0.2)


def test_raw_position_mode_is_refused():
    with pytest.raises(ConfigError, match="bypasses Baxter's own safety and collision avoidance"):
        BaxterOptions.from_mapping({"raw": True})


def test_a_start_off_the_measured_joints_is_led_in_smoothly(rig):
    from twin import safety

    arm = shared.robot_config().arm(ARM)
    with fake_driver(rig) as d:
        traj = approach(d)
        n0 = len(rig.log.find("link.command_joints"))
        rig.link.joints["right_w0"] += 0.03                  # the arm sagged / lags: 0.03 rad off
        here = d.joint_positions(ARM)
        r = d.execute_trajectory(ARM, traj)
        _, q = commanded(rig)
        q = q[n0:]
        assert r.completed and np.abs(q[0] - here).max() < 1e-9
        steps = np.abs(np.diff(q[:r.setpoints], axis=0)) / 0.01
        assert np.all(steps <= 0.3 * arm.max_velocity * 1.05)
        traj = approach(d, z=0.0)
        rig.link.joints["right_w0"] += 0.06
        with pytest.raises(safety.SafetyError, match="starts 0.06. rad away from right_w0"):
            d.execute_trajectory(ARM, traj)


def test_tcp_pose_is_forward_kinematics_and_a_mismatch_is_warned(rig, caplog):
    d = fake_driver(rig)
    with caplog.at_level("WARNING"), d:
        assert d.tcp_mismatch[ARM] < 1e-6 and "endpoint_state" not in caplog.text
        np.testing.assert_allclose(d.tcp_pose(ARM), shared.kinematics()[ARM].fk(d.joint_positions(ARM)))
    rig.link.endpoint_offset = (0.0, 0.0, 0.008)
    with caplog.at_level("WARNING"), fake_driver(rig) as d:
        assert d.tcp_mismatch[ARM] == pytest.approx(0.008)
        assert "8.0 mm from Baxter's endpoint_state" in caplog.text


def test_tcp_offset_of_the_robot_file_is_the_urdfs():
    kin = shared.kinematics()[ARM]
    q = np.array(kin.arm.neutral)
    kin.fk(q)
    c = kin.client
    base = c.getLinkState(kin.body, kin.link_index["right_gripper_base_link"], computeForwardKinematics=True)[4]
    tcp = c.getLinkState(kin.body, kin.tcp, computeForwardKinematics=True)[4]
    assert np.linalg.norm(np.subtract(tcp, base)) == pytest.approx(kin.arm.gripper.tcp_offset, abs=1e-4)


def test_disconnect_leaves_a_robot_found_enabled_enabled_and_disable_is_the_operators(rig):
    from twin.drivers import DriverError

    rig.link.state["enabled"] = True
    with fake_driver(rig) as d:
        d.execute_trajectory(ARM, approach(d))
    assert rig.link.state["enabled"] and (False,) not in [c.args for c in rig.log.find("link.set_super_enable")]
    with fake_driver(rig) as d:
        d.disable()
        assert not rig.link.state["enabled"]
        with pytest.raises(DriverError, match="disabled by the operator"):
            d.execute_trajectory(ARM, approach(d))
        d.resume()
        assert rig.link.state["enabled"]


def press_after(rig, n: int, force):
    """From the ``n``-th joint command on, the endpoint force is ``force(k)`` (k commands past
    ``n``): a contact building up while the arm moves."""
    real, sent = rig.link.command_joints, []

    def pressing(side, names, q, raw=False):
        sent.append(1)
        if len(sent) > n:
            rig.link.force[ARM] = force(len(sent) - n)
        real(side, names, q, raw)

    rig.link.command_joints = pressing


def test_a_guarded_move_stops_on_contact_force(rig):
    d = fake_driver(rig)
    rig.link.force[ARM] = (0.0, 0.0, -12.0)                  # the gripper's weight: the bias
    with d:
        press_after(rig, 40, lambda k: (0.0, 3.0, -12.0 + 0.5 * k))
        r = d.execute_trajectory(ARM, approach(d), stop_force=5.0)
        assert r.stopped_by_contact and not r.completed and 5.0 < r.peak_force < 6.0 and d.fault is None
        # over 5 N from setpoint 49 on; the guard stops on its guard_samples-th reading in a row over it
        assert r.setpoints <= 49 + d.options.guard_samples


def test_a_guarded_stop_says_where_the_contact_pressed_about_the_tcp(rig):
    """Baxter's endpoint wrench is about its own endpoint (here 30 mm along x from the TCP);
    the stop's ``contact_wrench`` is the contact's, about the TCP, less the start's reading:
    a push at the endpoint reads as pressing 30 mm along x."""
    from twin.finger_clearance import FingerGeometry, touch_point

    d = fake_driver(rig)
    rig.link.endpoint_offset = (0.03, 0.0, 0.0)
    rig.link.force[ARM] = (0.0, 0.0, -12.0)                  # the gripper's weight: the bias
    rig.link.torque[ARM] = (0.05, -0.02, 0.0)
    with d:
        press_after(rig, 40, lambda k: (0.0, 0.0, -12.0 + 0.5 * k))
        r = d.execute_trajectory(ARM, approach(d), stop_force=5.0)
    assert r.stopped_by_contact and r.contact_wrench is not None
    f = np.array(r.contact_wrench[:3])
    # the force read standing at the stop: the guard's last reading of guard_samples in a row over 5 N (0.5 N a setpoint)
    assert f[:2] == pytest.approx([0.0, 0.0]) and 5.0 < f[2] <= 5.0 + 0.5 * (d.options.guard_samples + 1)
    assert touch_point(r.contact_wrench, 0.0, FingerGeometry(gap_open=0.046)) == pytest.approx(0.03, abs=1e-3)
    assert touch_point(r.contact_wrench, math.pi / 2, FingerGeometry(gap_open=0.046)) == pytest.approx(0.0, abs=1e-3)


def test_a_robot_that_reports_the_force_the_arm_exerts_is_read_as_the_force_on_it(rig):
    """``wrench: by_arm``: Baxter's endpoint wrench taken as the force the arm exerts; the stop's
    ``contact_wrench`` is still the force on the arm (every sign flipped), so the contact reads
    the same; any other value is refused by name."""
    from twin.finger_clearance import FingerGeometry, touch_point

    d = fake_driver(rig, options=BaxterOptions(wrench="by_arm"))
    rig.link.endpoint_offset = (0.03, 0.0, 0.0)
    rig.link.force[ARM] = (0.0, 0.0, 12.0)                   # the gripper's weight, as exerted
    with d:
        press_after(rig, 40, lambda k: (0.0, 0.0, 12.0 - 0.5 * k))
        r = d.execute_trajectory(ARM, approach(d), stop_force=5.0)
    assert r.stopped_by_contact and 5.0 < r.contact_wrench[2] <= 5.0 + 0.5 * (d.options.guard_samples + 1)
    assert touch_point(r.contact_wrench, 0.0, FingerGeometry(gap_open=0.046)) == pytest.approx(0.03, abs=1e-3)
    with pytest.raises(ConfigError, match="wrench must be 'on_arm' .* got 'exerted'"):
        BaxterOptions.from_mapping({"wrench": "exerted"})


def test_gripper_not_electric_is_refused_at_connect(rig):
    from twin.drivers import DriverError

    rig.link.ui_type[ARM] = 1
    with pytest.raises(DriverError, match="right gripper is not electric: .*ui_type 1 \\(a suction cup\\)"):
        fake_driver(rig).connect()
    assert not rig.log.find("link.set_super_enable")


def test_gripper_forces_come_from_the_config_and_an_error_keeps_the_grip(rig):
    from twin.drivers import DriverError

    rig.hold_object(ARM, 0.03)
    with fake_driver(rig, options=BaxterOptions(moving_force=60.0, holding_force=25.0)) as d:
        d.gripper_calibrate(ARM)
        d.gripper_open(ARM)
        d.gripper_close(ARM)
        assert d.gripper_is_holding(ARM)
        d.gripper_open(ARM)
        d.gripper_close(ARM, force=10.0)
        conf = [c.args[2] for c in rig.log.find("link.gripper_command") if c.args[1] == "configure"]
        assert [(c["moving_force"], c["holding_force"]) for c in conf] == [(60.0, 25.0), (50.0, 25.0)]
        assert d.gripper_is_holding(ARM)
        n = len(rig.log.find("link.gripper_command"))
        rig.link.grippers[ARM]["error"] = 1
        with pytest.raises(DriverError, match="right gripper reports an error"):
            d.gripper_is_holding(ARM)
        assert len(rig.log.find("link.gripper_command")) == n          # the gripper is left as it is
        assert rig.link.grippers[ARM]["gripping"] == 1 and rig.link.state["enabled"]
        assert "gripper reports an error" in d.fault and not rig.log.find("link.set_super_stop")


def test_touch_off_measures_the_table_and_writes_the_scene(rig, tmp_path):
    from twin.touchoff import FINGER_TIP_BELOW_TCP, table_z_from_touches, touch_off, write_table_height

    with fake_driver(rig, read_only=True) as d:
        z = touch_off(d, ARM, 2, ask=lambda prompt: "")
        assert z == pytest.approx(d.tcp_pose(ARM)[2, 3] - FINGER_TIP_BELOW_TCP)
    assert not rig.log.find("link.set_super_enable") and not rig.log.find("link.command_joints")
    with pytest.raises(ValueError, match="differ by 5.0 mm"):
        table_z_from_touches([-0.17, -0.175])
    for name in ("real.yaml", "emulated.yaml"):
        f = tmp_path / name
        f.write_text((ROOT / "configs" / name).read_text().replace("../", str(ROOT) + "/"))
        write_table_height(f, 0.7612)
        s = SetupConfig.from_yaml(f)
        assert s.scene.table_height == pytest.approx(0.7612)
        if name == "real.yaml":
            assert s.scene.table_x_min == 0.45 and s.workspace is not None


def test_a_pressed_estop_is_named_on_connect(rig):
    from twin.drivers import DriverError

    rig.link.state["estop_button"] = 1
    d = fake_driver(rig)
    with pytest.raises(DriverError, match="its e-stop is pressed"):
        d.connect()
    assert not d.is_connected and not rig.log.find("link.command_joints")


class StubDetector:
    """Proposes one grasp: across the cube's top, closing along base y."""

    def __init__(self, rect):
        self.rect = rect

    def detect(self, frame, support=None):
        from twin.perception.detector import Detection

        return Detection(grasps=[self.rect], grasps_net=[], maps=np.zeros((4, 224, 224), np.float32), box=None,
                         T_net_image=np.eye(3), timings_ms={"total": 1.0})


def test_full_executive_attempt_behind_the_preview(rig):
    """enable, calibrate, 100 Hz setpoints, close, lift, judged holding, disable."""
    from twin.drivers import with_preview
    from twin.executive import ExecutiveConfig, GraspExecutive, GripperJudge
    from twin.grasp_geometry import table_to_image_grasp

    setup = shared.real_setup()
    world = shared.preview_world()
    rig.hold_object(ARM, 0.040)
    cam = RealSenseCamera.from_setup(setup)
    d = with_preview(setup, fake_driver(rig, camera=cam), world)
    try:
        with d:
            d.gripper_calibrate(ARM)
            frame = d.capture()
            rect = table_to_image_grasp(np.array([BOX[0], BOX[1], TABLE_Z + BOX[4]]), np.pi / 2, 0.04,
                                        frame.intrinsics, frame.T_base_camera)
            ex = GraspExecutive(d, StubDetector(rect), ARM, TABLE_Z, setup.workspace,
                                kinematics=d.kinematics[ARM], config=ExecutiveConfig())
            result = ex.attempt(GripperJudge(ask_operator=True, ask=lambda prompt: "y"))
            assert result.outcome == "success", result.message
    finally:
        world.reset_joints(setup.robot.arm(ARM).joints, setup.robot.arm(ARM).neutral)
    keys = rig.log.keys()
    assert keys.index("link.set_super_enable") < keys.index("link.gripper_command") < keys.index("link.command_joints")
    gripper = [c.args[1] for c in rig.log.find("link.gripper_command")]
    assert gripper[:3] == ["clear_calibration", "reset", "calibrate"] and "configure" in gripper   # gripper.py's calibrate
    assert rig.log.find("link.set_super_enable")[-1].args == (False,)


# --------------------------------------------------------------------------------------
# On the wire: a real master, the fake Baxter and the driver in their own processes
# --------------------------------------------------------------------------------------
PRELUDE = """\
import json, sys, time
import numpy as np
from twin.config import SetupConfig
from twin.drivers import DriverError
from twin.drivers.baxter import BaxterDriver
from twin.trajectory import plan_joint_motion
setup = SetupConfig.from_yaml({setup!r})
out = {{}}
"""


def run_driver(master, setup_path: str, body: str, timeout: float = 120) -> dict:
    """Run ``body`` (driver code filling the dict ``out``) in a child on ``master``; ``out``."""
    code = PRELUDE.format(setup=setup_path) + body + "\nprint('RESULT ' + json.dumps(out))\n"
    r = master.python(code, timeout=timeout)
    lines = [l for l in r.stdout.splitlines() if l.startswith("RESULT ")]
    assert lines, r.stdout + r.stderr
    return json.loads(lines[-1][len("RESULT "):])


class FakeBaxter:
    """``tests/fakes/ros_baxter.py`` on ``master``; ``record()`` ends it and returns what it heard."""

    def __init__(self, master, tmp_path, *flags):
        self.path = tmp_path / f"robot_{time.monotonic_ns()}.json"
        self.log = open(tmp_path / f"{self.path.stem}.log", "w+")
        self.proc = master.popen([sys.executable, str(FAKE_ROBOT), "--record", str(self.path), *flags],
                                 stdout=self.log, stderr=subprocess.STDOUT)

    def record(self) -> dict:
        self.end()
        assert self.path.is_file(), self.output()
        return json.loads(self.path.read_text())

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read()[-3000:]

    def end(self):
        end_process(self.proc)
        self.log.flush()


@contextlib.contextmanager
def fake_baxter(master, tmp_path, *flags):
    robot = FakeBaxter(master, tmp_path, *flags)
    try:
        yield robot
    finally:
        robot.end()


@requires_ros
def test_unreachable_master_is_named_within_5_s(tmp_path):
    import os

    uri = f"http://127.0.0.1:{free_port()}"
    env = {**os.environ, "ROS_MASTER_URI": uri, "ROS_HOME": str(tmp_path), "PYTHONPATH": str(ROOT)}
    cfg = setup_file(tmp_path)
    code = PRELUDE.format(setup=cfg) + (
        "d = BaxterDriver.from_setup(setup)\n"
        "t0 = time.monotonic()\n"
        "try:\n    d.connect()\nexcept DriverError as e:\n    out['error'] = str(e)\n"
        "out['seconds'] = time.monotonic() - t0\n"
        "print('RESULT ' + json.dumps(out))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    out = json.loads(r.stdout.split("RESULT ")[-1])
    assert out["seconds"] < 5.0
    assert f"the ROS master at {uri} cannot be reached" in out["error"]
    assert "ROS_MASTER_URI" in out["error"]
    m = subprocess.run([sys.executable, "-m", "twin.mirror", "--config", cfg], capture_output=True, text=True,
                       env=env, timeout=120)
    assert m.returncode == 2 and "Traceback" not in m.stderr and "cannot be reached" in m.stderr


@requires_ros
def test_connect_stream_gripper_and_disconnect_on_the_wire(ros_master, tmp_path):
    cfg = setup_file(tmp_path, topic_timeout=15, **WIRE)
    body = """
d = BaxterDriver.from_setup(setup)
with d:
    out["status"] = str(d.robot_status())
    try:
        d.joint_positions("middle")
    except Exception as e:
        out["unknown_arm"] = f"{type(e).__name__}: {e}"
    arm = d.arm_config("right")
    q = d.joint_positions("right")
    goal = q.copy(); goal[0] -= 0.1; goal[3] += 0.1
    traj = plan_joint_motion(arm, q, goal, d.speed_scale)
    r = d.execute_trajectory("right", traj)
    out.update(completed=r.completed, setpoints=r.setpoints, planned=len(traj.positions), collisions=len(r.collisions),
               error=float(np.max(np.abs(d.joint_positions("right") - goal))))
    d.gripper_calibrate("right")
    d.gripper_open("right")
    out["open"] = d.gripper_opening("right")
    d.gripper_close("right", force=10.0)
    out.update(holding=d.gripper_is_holding("right"), closed_on=d.gripper_opening("right"),
               tcp=d.endpoint_pose("right")[:3, 3].tolist(), fk=d.tcp_pose("right")[:3, 3].tolist(), mismatch=d.tcp_mismatch["right"], wrench=d.endpoint_wrench("right").tolist())
    d.wait(0.2)
    try:
        d.gripper_open("left")
    except DriverError as e:
        out["uncalibrated"] = str(e)
    out["enabled_after_fault"] = d.enabled
    out["fault"] = d.fault
with d:                                  # reconnect: the fault is cleared, the robot enabled again
    out["status2"] = str(d.robot_status())
    d.gripper_calibrate("left"); d.gripper_open("left"); d.gripper_close("left")
    out["left_holding"] = d.gripper_is_holding("left")
"""
    with fake_baxter(ros_master, tmp_path, "--object", "40") as robot:
        out = run_driver(ros_master, cfg, body)
        rec = robot.record()
    assert out["status"] == "enabled" and out["status2"] == "enabled"
    assert re.search(r"ConfigError: .*unknown arm 'middle'; arms are \['left', 'right'\]", out["unknown_arm"])
    assert out["completed"] and out["setpoints"] == out["planned"] and out["collisions"] == 0
    assert out["error"] < 0.01                                               # settle_tolerance, rad
    g = shared.robot_config().arm(ARM).gripper
    assert out["open"] > g.gap_closed + 0.95 * (g.gap_open - g.gap_closed)      # within the 5 % dead zone
    assert out["holding"] and out["closed_on"] == pytest.approx(g.gap_closed + 0.4 * (g.gap_open - g.gap_closed))
    assert out["tcp"] == pytest.approx([0.7, -0.2, 0.1]) and out["wrench"][2] == pytest.approx(-4.5)
    assert out["mismatch"] > 0.005          # the fake robot's fixed endpoint is not the FK: warned at connect
    assert "left gripper did not open: it is not calibrated" in out["uncalibrated"]
    assert out["enabled_after_fault"] and "DriverError during opening the left gripper" in out["fault"]
    assert out["left_holding"] is False                                      # closed on nothing: missed

    cmds = rec["joint_command"]["right"]
    assert all(c[1] == 1 and c[2] == RIGHT_JOINTS for c in cmds)            # position mode, by name
    # Queue 1 on both ends drops a command the robot is too busy to take, as it should: most arrive.
    assert len(cmds) >= 0.8 * out["planned"]
    t = np.array([c[0] for c in cmds[:int(0.8 * out["planned"])]])
    assert np.median(np.diff(t)) == pytest.approx(0.01, abs=0.003)          # streamed at 100 Hz
    assert rec["command_timeout"] == {"right": 0.5, "left": 0.5}              # latched, as configured
    assert rec["speed_ratio"]["right"] == pytest.approx(0.3)                # 0.45 while connected; Baxter's own at the end
    assert rec["stop"] == 0                          # the gripper fault held the arms; nothing stopped the robot
    assert rec["enable"][0] is True and rec["enable"][-1] is False          # found disabled: left disabled
    right = rec["gripper"]["right"]
    # gripper.py's calibrate: clear the calibration and reset first
    assert [c[0] for c in right] == ["clear_calibration", "reset", "calibrate", "go", "configure", "go"]
    assert right[3][1] == {"position": 100.0} and right[5][1] == {"position": 0.0}
    assert right[4][1] == {"velocity": 50.0, "moving_force": 50.0, "holding_force": 30.0, "dead_zone": 5.0}
    every = right + rec["gripper"]["left"]
    seqs = sorted(c[3] for c in every)
    assert seqs == list(range(1, len(every) + 1))                           # one increasing sequence per node
    assert len({c[2] for c in every}) == 1 and every[0][2].startswith("/baxter_grasp_twin")
    assert all(c[4] == 65664 for c in every)                                 # the state's gripper id
    left = [c[0] for c in rec["gripper"]["left"]]
    assert left == ["clear_calibration", "reset", "calibrate", "go", "configure", "go"]   # no go before the calibration


@requires_ros
def test_a_collision_stops_the_motion_and_is_reported(ros_master, tmp_path):
    cfg = setup_file(tmp_path, topic_timeout=15, **WIRE)
    body = """
d = BaxterDriver.from_setup(setup)
with d:
    arm = d.arm_config("right")
    q = d.joint_positions("right")
    goal = q.copy(); goal[0] -= 0.2
    traj = plan_joint_motion(arm, q, goal, d.speed_scale)
    r = d.execute_trajectory("right", traj)
    out.update(completed=r.completed, setpoints=r.setpoints, planned=len(traj.positions),
               collisions=[str(c) for c in r.collisions], message=r.message, enabled=d.enabled)
"""
    with fake_baxter(ros_master, tmp_path, "--collide-after", "20", "--stopped") as robot:
        out = run_driver(ros_master, cfg, body)
        rec = robot.record()
    assert rec["reset"] >= 1                                                  # connect reset the stopped robot
    assert not out["completed"] and out["collisions"] == ["right_arm->unknown"]
    assert 20 <= out["setpoints"] < 40 < out["planned"]
    assert "collision detection stopped the right arm" in out["message"] and out["enabled"]


@requires_ros
@pytest.mark.parametrize("flags, match", [
    (["--ui-type", "1"], re.escape("the right gripper is not electric: /robot/end_effector/right_gripper/properties "
                                   "says ui_type 1 (a suction cup)")),
    (["--silent", "/robot/limb/left/endpoint_state"], "no message on /robot/limb/left/endpoint_state within 3 s"),
    (["--bad-md5", "/robot/state"], r"/robot/state: the publisher \(/fake_baxter\) sends baxter_core_msgs/AssemblyState "
                                    r"with md5sum [0-9a-f]{32}, but this driver speaks baxter_core_msgs/AssemblyState "
                                    r"with md5sum 356d9dd237ce73b2667da9235f541933"),
])
def test_a_robot_that_does_not_fit_is_named_and_never_enabled(ros_master, tmp_path, flags, match):
    cfg = setup_file(tmp_path, topic_timeout=3)
    body = """
d = BaxterDriver.from_setup(setup)
time.sleep(3)                            # the fake robot is up
t0 = time.monotonic()
try:
    d.connect()
except DriverError as e:
    out["error"] = str(e)
out["seconds"] = time.monotonic() - t0
out["connected"] = d.is_connected
"""
    with fake_baxter(ros_master, tmp_path, *flags) as robot:
        out = run_driver(ros_master, cfg, body)
        rec = robot.record()
    assert not out["connected"]
    assert re.search(match, out["error"]), out["error"]
    assert out["seconds"] < 30
    assert True not in rec["enable"] and not rec["joint_command"]["right"]


@requires_ros
def test_a_gripper_error_is_a_fault(ros_master, tmp_path):
    cfg = setup_file(tmp_path, topic_timeout=15, gripper_timeout=1.0, **WIRE)
    body = """
d = BaxterDriver.from_setup(setup)
with d:
    try:
        d.gripper_calibrate("right")
    except DriverError as e:
        out["error"] = str(e)
    out["enabled"] = d.enabled
"""
    # An error a reset does not clear (calibrate resets first, as gripper.py's does).
    with fake_baxter(ros_master, tmp_path, "--gripper-error", "--sticky-gripper-error") as robot:
        out = run_driver(ros_master, cfg, body)
        rec = robot.record()
    # A fault holds: the robot stays enabled and is never stopped by the driver.
    assert "the right gripper's error did not clear" in out["error"] and out["enabled"]
    assert rec["stop"] == 0


@pytest.mark.slow
@requires_ros
def test_read_only_never_enables_or_commands_and_the_mirror_follows(ros_master, tmp_path):
    cfg = setup_file(tmp_path, topic_timeout=15, **WIRE)
    body = """
d = BaxterDriver.from_setup(setup, read_only=True)
with d:
    out["q"] = d.joint_positions("right").tolist()
    out["opening"] = d.gripper_opening("right")
    errors = []
    for call in (lambda: d.execute_trajectory("right", plan_joint_motion(d.arm_config("right"), out["q"],
                                                                          np.add(out["q"], 0.05), 0.3)),
                 lambda: d.gripper_open("right"), lambda: d.gripper_calibrate("right")):
        try:
            call()
        except DriverError as e:
            errors.append(str(e))
    d.stop()
    out["errors"] = errors
"""
    with fake_baxter(ros_master, tmp_path) as robot:
        out = run_driver(ros_master, cfg, body)
        m = ros_master.python(f"from twin import mirror; import sys; sys.exit(mirror.main(['--config', {cfg!r}, "
                              "'--duration', '0.3', '--rate', '20']))", timeout=120)
        rec = robot.record()
    np.testing.assert_allclose(out["q"], shared.robot_config().arm(ARM).neutral)
    assert len(out["errors"]) == 3 and all("read-only" in e for e in out["errors"])
    assert "mirrored" in m.stdout
    assert rec["enable"] == [] and not any(rec["joint_command"].values()) and not any(rec["gripper"].values())


CAMERA_PUBLISHER = """
import rospy, yaml, numpy as np
from sensor_msgs.msg import CameraInfo, Image
from twin.config import SetupConfig
setup = SetupConfig.from_yaml({setup!r})
i, _ = setup.intrinsics()
rospy.init_node("fake_realsense")
pi = rospy.Publisher("/camera/color/camera_info", CameraInfo, queue_size=1, latch=True)
pc = rospy.Publisher("/camera/color/image_raw", Image, queue_size=1)
pd = rospy.Publisher("/camera/aligned_depth_to_color/image_raw", Image, queue_size=1)
pi.publish(CameraInfo(width=i.width, height=i.height, K=[i.fx, 0, i.cx, 0, i.fy, i.cy, 0, 0, 1]))
bgr = np.zeros((i.height, i.width, 3), np.uint8); bgr[..., 2] = 200            # red, in BGR
mm = np.full((i.height, i.width), 800, np.uint16); mm[:10] = 0
r = rospy.Rate(30)
while not rospy.is_shutdown():
    stamp = rospy.Time.now()
    c = Image(height=i.height, width=i.width, encoding="bgr8", step=3 * i.width, data=bgr.tobytes())
    d = Image(height=i.height, width=i.width, encoding="16UC1", step=2 * i.width, data=mm.tobytes())
    c.header.stamp = d.header.stamp = stamp
    pc.publish(c); pd.publish(d)
    r.sleep()
"""


@requires_ros
def test_ros_camera_frames_in_metres_with_the_calibrated_pose(ros_master, tmp_path):
    cfg = setup_file(tmp_path, camera="ros")
    pub = ros_master.popen([sys.executable, "-c", CAMERA_PUBLISHER.format(setup=cfg)], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        out = run_driver(ros_master, cfg, """
from twin.drivers.ros_camera import RosCamera
cam = RosCamera.from_setup(setup)
time.sleep(2)
with cam:
    f = cam.capture()
out.update(shape=list(f.depth.shape), dtype=str(f.depth.dtype), depth=float(f.depth[100, 100]),
           top=float(f.depth[0, 0]), rgb=f.rgb[5, 5].tolist(),
           pose_ok=bool(np.allclose(f.T_base_camera, setup.extrinsics().matrix)))
""")
    finally:
        end_process(pub)
    assert out["shape"] == [480, 640] and out["dtype"] == "float32"
    assert out["depth"] == pytest.approx(0.8) and out["top"] == 0.0
    assert out["rgb"] == [200, 0, 0] and out["pose_ok"]
