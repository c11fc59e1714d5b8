"""The real-robot side on the fake SDK: the Baxter driver, the RealSense camera, the config
swap, mirror mode, the watchdog, and a full grasp attempt by the executive."""
import subprocess
import sys
import time

import fakes
import numpy as np
import pytest
from fakes import shared

from twin.config import ConfigError, SetupConfig
from twin.drivers import DriverError, create_driver, with_preview
from twin.drivers.baxter import BaxterDriver, BaxterOptions, SDKNotInstalledError
from twin.drivers.realsense import CameraError, RealSenseCamera, RealSenseNotInstalledError
from twin.ik import top_down_pose
from twin.paths import ROOT
from twin.safety import SafetyError
from twin.trajectory import plan_joint_motion
from twin.watchdog import Watchdog

ARM = "right"
TABLE_Z = -0.18          # m, base frame: 0.75 m table, base 0.93 m above the floor
BOX = (0.68, -0.22, 0.02, 0.02, 0.04)   # x, y, half sizes, height (m): a 4 cm cube


@pytest.fixture
def hw(monkeypatch):
    """The fake SDK installed, a table with a 4 cm cube in front of the fake D435."""
    setup = shared.real_setup()
    h = fakes.install(monkeypatch, setup.robot, fk=shared.fake_fk)
    fakes.synthetic_scene(h.camera, setup.extrinsics().matrix, TABLE_Z, BOX)
    return h


def make_driver(hw, preview=False, setup=None, **kw):
    """The driver as ``python -m twin.trial --config configs/real.yaml`` builds it (on the fake
    SDK's simulated clock)."""
    setup = setup or shared.real_setup()
    d = BaxterDriver.from_setup(setup, kinematics=shared.kinematics(), clock=hw.clock, sleep=hw.clock.sleep, **kw)
    return with_preview(setup, d, shared.preview_world()) if preview else d


def commanded(hw, side=ARM):
    """The set_joint_positions calls: times (s) and positions (N, 7, rad) in joint order."""
    calls = [c for c in hw.log.find(f"Limb.{side}.set_joint_positions")]
    names = shared.robot_config().arm(side).joints
    return np.array([c.t for c in calls]), np.array([[c.args[0][n] for n in names] for c in calls])


def approach(d, z=-0.05):
    arm = d.arm_config(ARM)
    goal = shared.kinematics()[ARM].ik(top_down_pose(np.array([0.68, -0.22, z]), 0.3))
    assert goal.success
    return plan_joint_motion(arm, d.joint_positions(ARM), goal.q, d.speed_scale)


# --------------------------------------------------------------------------------------
# Optional SDKs
# --------------------------------------------------------------------------------------
def test_modules_import_without_ros_or_realsense():
    code = ("import sys\n"
            "for m in ('rospy', 'baxter_interface', 'pyrealsense2'): sys.modules[m] = None\n"
            "import twin.drivers.baxter, twin.drivers.realsense, twin.sim.preview, twin.mirror, twin.watchdog\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("missing", ["rospy", "baxter_interface"])
def test_missing_sdk_says_what_to_install(hw, monkeypatch, missing):
    fakes.remove(monkeypatch, missing)
    with pytest.raises(SDKNotInstalledError, match="install ROS .rospy. and baxter_interface from "
                                                   "https://github.com/RethinkRobotics/baxter_interface"):
        create_driver(shared.real_setup())


def test_missing_pyrealsense2_says_what_to_install(hw, monkeypatch):
    fakes.remove(monkeypatch, "pyrealsense2")
    cam = RealSenseCamera.from_setup(shared.real_setup())
    with pytest.raises(RealSenseNotInstalledError, match=r"pip install 'baxter-grasp-twin\[realsense\]'"):
        cam.start()


# --------------------------------------------------------------------------------------
# Config swap
# --------------------------------------------------------------------------------------
def test_real_config_selects_the_baxter_driver_behind_the_preview(hw):
    sim, real = SetupConfig.from_yaml(), shared.real_setup()
    assert (sim.driver.type, real.driver.type) == ("sim", "baxter")
    assert real.driver.speed_scale == 0.3 and real.camera.type == "realsense"
    assert real.robot == sim.robot and real.driver.arm == sim.driver.arm
    d = make_driver(hw, preview=True)
    from twin.sim.preview import PreviewDriver

    assert isinstance(d, PreviewDriver) and isinstance(d.inner, BaxterDriver)
    assert d.inner.options.command_timeout == 0.2 and d.inner.options.node_name == "baxter_grasp_twin"
    assert isinstance(d.inner.camera, RealSenseCamera)
    assert d.speed_scale == 0.3


def test_unknown_or_bad_options_name_the_file(hw, tmp_path):
    text = (ROOT / "configs" / "real.yaml").read_text().replace("../", str(ROOT) + "/")
    for bad, match in (("  node_name: baxter_grasp_twin", "unknown options \\['nmae'\\]"),
                       ("  watchdog_timeout: 0.1", "watchdog_timeout 0.5 s must not exceed")):
        repl = "  nmae: x" if "node" in bad else "  watchdog_timeout: 0.5"
        f = tmp_path / "real.yaml"
        f.write_text(text.replace(bad, repl))
        with pytest.raises(ConfigError, match=f"{f}: driver: {match}"):
            create_driver(SetupConfig.from_yaml(f))
    with pytest.raises(ConfigError, match="must be a positive number"):
        BaxterOptions.from_mapping({"command_timeout": -1})


def test_a_real_config_without_speed_scale_runs_slow_and_bad_rates_are_refused(hw, tmp_path):
    text = (ROOT / "configs" / "real.yaml").read_text().replace("../", str(ROOT) + "/")
    f = tmp_path / "real.yaml"
    f.write_text("\n".join(l for l in text.splitlines() if "speed_scale:" not in l))
    assert SetupConfig.from_yaml(f).driver.speed_scale == 0.3
    sim = (ROOT / "configs" / "sim.yaml").read_text().replace("../", str(ROOT) + "/")
    g = tmp_path / "sim.yaml"
    g.write_text("\n".join(l for l in sim.splitlines() if "speed_scale:" not in l))
    assert SetupConfig.from_yaml(g).driver.speed_scale == 1.0
    # wait() re-sends held positions at rate_hz: slower than twice per watchdog period would trip it.
    f.write_text(text.replace("rate_hz: 100", "rate_hz: 8"))
    with pytest.raises(ConfigError, match=f"{f}: driver: rate_hz 8 is too slow for the 0.1 s watchdog"):
        create_driver(SetupConfig.from_yaml(f))


def test_camera_stream_size_must_match_the_intrinsics_file(hw, tmp_path):
    text = (ROOT / "configs" / "real.yaml").read_text().replace("../", str(ROOT) + "/")
    f = tmp_path / "real.yaml"
    f.write_text(text.replace("width: 640", "width: 1280").replace("height: 480", "height: 720"))
    with pytest.raises(ConfigError, match=r"stream size 1280x720 differs from the 640x480 of the intrinsics file"):
        RealSenseCamera.from_setup(SetupConfig.from_yaml(f))


# --------------------------------------------------------------------------------------
# Lifecycle and streaming
# --------------------------------------------------------------------------------------
def test_connect_enables_and_disconnect_disables(hw):
    d = make_driver(hw)
    with d:
        assert hw.enabled and d.enabled
        keys = hw.log.keys()
        assert keys.index("rospy.init_node") < keys.index("RobotEnable.enable")
        init = hw.log.find("rospy.init_node")[0]
        assert init.kwargs["disable_signals"] is True      # Ctrl-C must reach the control loop
        assert [c.args[0] for c in hw.log.find("set_command_timeout")] == [0.2, 0.2]
        assert hw.camera.frames_served >= 30                 # warm-up frames dropped
    assert not hw.enabled
    keys = hw.log.keys()
    assert keys[-4:-1] == ["Limb.right.exit_control_mode", "Limb.left.exit_control_mode", "RobotEnable.disable"]
    assert keys[-1] == "rs.pipeline.stop"
    d.disconnect()
    assert hw.log.keys().count("RobotEnable.disable") == 1


def test_a_failed_connect_leaves_the_robot_disabled(hw):
    hw.camera.fail_start = True
    d = make_driver(hw)
    with pytest.raises(CameraError, match="could not start"):
        d.connect()
    assert not d.is_connected and not hw.enabled
    keys = hw.log.keys()
    assert keys.index("RobotEnable.enable") < keys.index("RobotEnable.disable")


def test_bad_preview_options_name_the_file(hw, monkeypatch):
    import dataclasses

    setup = shared.real_setup()
    bad = dataclasses.replace(setup, driver=dataclasses.replace(setup.driver,
                                                                preview_options={"finger_tolerance": 0.01}))
    with pytest.raises(ConfigError, match="real.yaml: driver: preview_options: .*finger_tolerance"):
        create_driver(bad, world=shared.preview_world())


def test_setpoints_stream_at_100hz_within_the_scaled_limits(hw):
    with make_driver(hw) as d:
        traj = approach(d)
        r = d.execute_trajectory(ARM, traj)
    t, q = commanded(hw)
    assert len(t) >= len(traj.positions)
    arm = shared.robot_config().arm(ARM)
    dt = np.diff(t[:len(traj.positions)])
    np.testing.assert_allclose(dt, 0.01, atol=1e-9)                 # on the trajectory's 10 ms ticks
    assert r.achieved_rate_hz == pytest.approx(100.0, rel=1e-3) and "100.0 Hz" in r.message
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    v = np.abs(np.diff(q, axis=0)) / 0.01
    assert np.all(v <= 0.3 * arm.max_velocity * 1.05)              # speed scale 0.3
    assert not hw.timeouts                                          # Baxter never timed out
    assert all(c.kwargs["raw"] is False for c in hw.log.find("set_joint_positions"))
    np.testing.assert_allclose(q[-1], traj.positions[-1], atol=1e-9)


def test_full_speed_trajectory_is_refused_on_the_real_robot(hw):
    with make_driver(hw) as d:
        arm = d.arm_config(ARM)
        goal = shared.kinematics()[ARM].ik(top_down_pose(np.array([0.68, -0.22, -0.05]), 0.3)).q
        fast = plan_joint_motion(arm, d.joint_positions(ARM), goal, 1.0)
        with pytest.raises(SafetyError, match="exceeds its limit"):
            d.execute_trajectory(ARM, fast)
    assert not hw.log.find("set_joint_positions")


def test_a_late_tick_shifts_the_schedule_without_a_burst(hw):
    with make_driver(hw) as d:
        traj = approach(d)
        hw.clock.stall_at[40] = 0.05                 # the process stalls 50 ms once
        r = d.execute_trajectory(ARM, traj)
    t, _ = commanded(hw)
    dt = np.diff(t)
    assert r.completed and r.late_setpoints >= 1
    assert dt.max() == pytest.approx(0.06, abs=1e-6) and dt.min() > 0.0099


def test_watchdog_stops_and_disables_the_arm_when_setpoints_stop(hw):
    d = make_driver(hw)
    with d:
        traj = approach(d)
        hw.clock.stall_at[60] = 0.3                  # longer than the 0.1 s watchdog
        with pytest.raises(DriverError, match="watchdog stopped the arm: no setpoint for 3.. ms"):
            d.execute_trajectory(ARM, traj)
        assert not hw.enabled and not d.enabled
        keys = hw.log.keys()
        last_cmd = max(i for i, k in enumerate(keys) if k.endswith("set_joint_positions"))
        assert "Limb.right.exit_control_mode" in keys[last_cmd:]
        assert len(hw.log.find("set_joint_positions")) == 61
        with pytest.raises(DriverError, match="robot is disabled .*watchdog"):
            d.execute_trajectory(ARM, approach(d))
        with pytest.raises(DriverError, match="disabled"):
            d.gripper_close(ARM)


@pytest.mark.parametrize("exc", [RuntimeError("lost the robot"), KeyboardInterrupt()])
def test_exception_or_interrupt_while_streaming_stops_and_disables(hw, exc):
    d = make_driver(hw)
    with pytest.raises(type(exc)):
        with d:
            hw.fail["Limb.set_joint_positions"] = (25, exc)
            d.execute_trajectory(ARM, approach(d))
    keys = hw.log.keys()
    assert len(hw.log.find("set_joint_positions")) == 26
    after = keys[keys.index("RobotEnable.enable"):]
    assert "Limb.right.exit_control_mode" in after and "RobotEnable.disable" in after
    assert not hw.enabled and not d.is_connected
    assert type(exc).__name__ in d.fault


def test_ros_shutdown_disables_and_ends_the_stream(hw):
    import rospy       # the fake

    d = make_driver(hw)
    with d:
        hw.fail["Limb.set_joint_positions"] = (10, lambda: rospy.signal_shutdown("roscore died"))
        with pytest.raises(DriverError, match="ROS shut down before setpoint 11"):
            d.execute_trajectory(ARM, approach(d))
        keys = hw.log.keys()
        shutdown = keys.index("rospy.signal_shutdown")
        assert keys[shutdown + 1:shutdown + 4] == ["Limb.right.exit_control_mode", "Limb.left.exit_control_mode",
                                                   "RobotEnable.disable"]
        assert not hw.enabled and "ROS shut down" in d.fault


TUCKED = [1.0, -2.07, -3.0, 2.55, 0.0, 0.01, 0.0]    # Baxter's tuck pose, right arm


def test_an_arm_outside_the_workspace_may_only_come_back(hw):
    ws = shared.real_setup().workspace
    kin = shared.kinematics()[ARM]
    assert not ws.contains(kin.tcp_position(TUCKED))
    hw.angles.update(zip(shared.robot_config().arm(ARM).joints, TUCKED))
    with make_driver(hw) as d:
        arm = d.arm_config(ARM)
        hw.log.calls.clear()
        with pytest.raises(SafetyError, match="does not bring it back inside"):
            d.execute_trajectory(ARM, plan_joint_motion(arm, TUCKED, np.add(TUCKED, [0, 0.1, 0, 0, 0, 0, 0]),
                                                        d.speed_scale))
        assert not hw.log.find("set_joint_positions")
        d.execute_trajectory(ARM, plan_joint_motion(arm, TUCKED, arm.neutral, d.speed_scale))
        assert ws.contains(kin.tcp_position(hw.arm_angles(ARM)))
        # Back inside, the usual rule: leaving is refused.
        with pytest.raises(SafetyError, match="would leave the workspace"):
            d.execute_trajectory(ARM, plan_joint_motion(arm, hw.arm_angles(ARM), TUCKED, d.speed_scale))


def test_the_workspace_check_never_switches_off_for_want_of_kinematics(hw):
    d = BaxterDriver.from_setup(shared.real_setup(), kinematics={ARM: shared.kinematics()[ARM]}, clock=hw.clock,
                                sleep=hw.clock.sleep)
    with d:
        left = d.arm_config("left")
        q = hw.arm_angles("left")
        with pytest.raises(SafetyError, match="no forward kinematics for the left arm"):
            d.execute_trajectory("left", plan_joint_motion(left, q, q + 0.05, d.speed_scale))
    assert not hw.log.find("Limb.left.set_joint_positions")


# --------------------------------------------------------------------------------------
# Gripper, endpoint, read-only
# --------------------------------------------------------------------------------------
def test_a_gripper_that_does_not_move_is_a_fault(hw):
    with make_driver(hw) as d:
        with pytest.raises(DriverError, match="right gripper did not open: it is not calibrated"):
            d.gripper_open(ARM)
        assert not d.enabled
    with make_driver(hw) as d:
        d.gripper_calibrate(ARM)
        hw.gripper_stuck = True
        with pytest.raises(DriverError, match="did not open within 5.0 s"):
            d.gripper_open(ARM)
        assert not d.enabled and hw.log.find("RobotEnable.disable")
    hw.gripper_stuck = False
    with make_driver(hw) as d:
        d.gripper_calibrate(ARM)
        d.gripper_open(ARM)
        hw.gripper_stuck = True           # still closing at the timeout: a warning, not a fault
        d.gripper_close(ARM)
        assert d.enabled and not d.gripper_is_holding(ARM)


def test_stops_keep_the_configured_command_timeout(hw):
    with make_driver(hw) as d:
        d.execute_trajectory(ARM, approach(d))
        d.stop(ARM)
    stops = hw.log.find("Limb.right.exit_control_mode")
    assert stops and all(c.args == (0.2,) for c in stops)



def test_gripper_percent_conversions_and_holding(hw):
    g = shared.robot_config().arm(ARM).gripper
    with make_driver(hw) as d:
        d.gripper_calibrate(ARM)
        assert hw.log.find("Gripper.right.calibrate")[0].kwargs["block"] is True
        hw.grippers[ARM].position = 50.0
        assert d.gripper_opening(ARM) == pytest.approx((g.gap_closed + g.gap_open) / 2)
        d.gripper_open(ARM)
        hw.hold_object(ARM, 0.030)
        d.gripper_close(ARM, force=10.0)                       # N per finger of 20 N: 50 %
        assert hw.log.find("set_moving_force")[-1].args == (50.0,)
        assert hw.log.find("set_holding_force")[-1].args == (50.0,)
        assert d.gripper_opening(ARM) == pytest.approx(0.030, abs=1e-6)
        assert d.gripper_is_holding(ARM) and d.gripper_force(ARM) > 5
        hw.grippers[ARM].force = 0.0                            # slipped out: no squeeze left
        assert not d.gripper_is_holding(ARM)
        hw.grippers[ARM].object_position = None                 # taken out of the hand
        d.gripper_command(ARM, 0.02)
        assert d.gripper_opening(ARM) == pytest.approx(0.02, abs=1e-6)


def test_tcp_pose_from_the_endpoint_state(hw):
    with make_driver(hw) as d:
        T = d.tcp_pose(ARM)
        np.testing.assert_allclose(T, shared.kinematics()[ARM].fk(d.joint_positions(ARM)), atol=1e-9)


def test_read_only_connection_never_enables_or_commands(hw):
    d = BaxterDriver.from_setup(shared.real_setup(), read_only=True, kinematics=shared.kinematics())
    with d:
        np.testing.assert_allclose(d.joint_positions(ARM), shared.robot_config().arm(ARM).neutral)
        for call in (lambda: d.execute_trajectory(ARM, approach(d)), lambda: d.gripper_open(ARM)):
            with pytest.raises(DriverError, match="read-only"):
                call()
        d.stop()                          # the executive's error path: nothing is sent
    assert not any(k.startswith("RobotEnable") for k in hw.log.keys())
    assert not hw.log.find("set_joint_positions") and not hw.log.find("rs.pipeline.start")
    assert not hw.log.find("exit_control_mode")


# --------------------------------------------------------------------------------------
# RealSense
# --------------------------------------------------------------------------------------
def test_realsense_frame_is_aligned_in_metres_with_device_intrinsics(hw):
    setup = shared.real_setup()
    cam = RealSenseCamera.from_setup(setup)
    cam.serial = hw.camera.serials[0]
    with cam:
        f = cam.capture()
    assert ("rs.config", "enable_device", (cam.serial,)) in [(c.target, c.name, c.args) for c in hw.log.calls]
    streams = [c.args for c in hw.log.find("enable_stream")]
    assert ("stream.depth", 640, 480, "format.z16", 30) in streams
    assert ("stream.color", 640, 480, "format.bgr8", 30) in streams
    assert hw.log.find("rs.align.__init__")[0].args == ("stream.color",)
    # Depth is the colour-aligned image, in metres; out-of-range pixels are invalid (0).
    expected = hw.camera.depth_aligned.astype(np.float32) * 0.001
    expected[(expected < 0.11) | (expected > 3.0)] = 0
    np.testing.assert_allclose(f.depth, expected, atol=1e-6)
    assert f.depth.dtype == np.float32
    np.testing.assert_array_equal(f.rgb, hw.camera.bgr[..., ::-1])
    assert (f.intrinsics.fx, f.intrinsics.cx) == (615.5, 318.3)        # from the device, not the file
    np.testing.assert_allclose(f.T_base_camera, setup.extrinsics().matrix)
    assert f.timestamp == pytest.approx(hw.clock())
    assert hw.log.keys()[-1] == "rs.pipeline.stop"


def test_realsense_errors_name_the_problem(hw):
    cam = RealSenseCamera.from_setup(shared.real_setup())
    with pytest.raises(CameraError, match="not started"):
        cam.capture()
    cam.serial = "123"
    with pytest.raises(CameraError, match="serial 123"):
        cam.start()


# --------------------------------------------------------------------------------------
# Mirror mode
# --------------------------------------------------------------------------------------
class _Borrowed:
    """The shared twin, lent to code that closes its world when done."""

    def __init__(self, world):
        self._w = world

    def __getattr__(self, name):
        return getattr(self._w, name)

    def close(self):
        pass


def test_mirror_follows_the_real_joints_read_only(hw, monkeypatch, capsys):
    from twin import mirror

    world = shared.preview_world()
    monkeypatch.setattr("twin.sim.world.World", lambda *a, **k: _Borrowed(world))
    arm = shared.robot_config().arm(ARM)
    q_real = np.array(arm.neutral) + [0.3, -0.1, 0.2, 0.3, -0.2, 0.1, 0.4]
    hw.angles.update(zip(arm.joints, q_real))
    hw.grippers[ARM].position = 25.0
    try:
        assert mirror.main(["--config", str(shared.REAL_CONFIG), "--rate", "50", "--duration", "0.1"]) == 0
        q_twin, _ = world.joint_states(arm.joints)
        np.testing.assert_allclose(q_twin, q_real, atol=1e-9)
        gap = arm.gripper.gap_from_travel(world.joint_states(arm.gripper.joints)[0][0])
        assert gap == pytest.approx(arm.gripper.gap_closed + 0.25 * (arm.gripper.gap_open - arm.gripper.gap_closed))
    finally:
        world.reset_joints(arm.joints, arm.neutral)
    assert "mirrored" in capsys.readouterr().out
    assert not any(k.startswith("RobotEnable") for k in hw.log.keys())
    assert not hw.log.find("set_joint_positions")


def test_mirror_rate_on_a_fake_clock(hw):
    from twin.sim.mirror import Mirror

    world = shared.preview_world()
    d = create_driver(shared.real_setup(), read_only=True)
    with d:
        stats = Mirror(d, world, clock=hw.clock, sleep=hw.clock.sleep).run(rate_hz=30, duration=1.0)
    assert stats.updates == 30 and stats.achieved_rate_hz == pytest.approx(30, rel=1e-6)


# --------------------------------------------------------------------------------------
# Watchdog
# --------------------------------------------------------------------------------------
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
# A full attempt of the executive
# --------------------------------------------------------------------------------------
class StubDetector:
    """Proposes one grasp: across the cube's top, closing along base y."""

    def __init__(self, rect):
        self.rect = rect

    def detect(self, frame):
        from twin.perception.detector import Detection

        return Detection(grasps=[self.rect], grasps_net=[], maps=np.zeros((4, 224, 224), np.float32), box=None,
                         T_net_image=np.eye(3), timings_ms={"total": 1.0})


def test_full_executive_attempt_on_the_fake_baxter(hw):
    """enable, gripper calibrate, 100 Hz setpoints within the scaled limits, close, lift, disable."""
    from twin.executive import ExecutiveConfig, GraspExecutive, GripperJudge
    from twin.grasp_geometry import table_to_image_grasp

    setup = shared.real_setup()
    world = shared.preview_world()
    hw.hold_object(ARM, 0.040)
    d = make_driver(hw, preview=True)
    with d:
        d.gripper_calibrate(ARM)
        frame = d.capture()
        rect = table_to_image_grasp(np.array([BOX[0], BOX[1], TABLE_Z + BOX[4]]), np.pi / 2, 0.04,
                                    frame.intrinsics, frame.T_base_camera)
        ex = GraspExecutive(d, StubDetector(rect), ARM, TABLE_Z, setup.workspace,
                            kinematics=d.kinematics[ARM], config=ExecutiveConfig())
        n_before = len(hw.log.calls)
        result = ex.attempt(GripperJudge(ask_operator=True, ask=lambda prompt: "y"))
        assert result.outcome == "success", result.message
        assert "holding" in result.message and "operator said 'y'" in result.message
        assert d.last_report is not None                       # every motion went through the preview
    world.reset_joints(setup.robot.arm(ARM).joints, setup.robot.arm(ARM).neutral)

    keys = hw.log.keys()
    enable, calib = keys.index("RobotEnable.enable"), keys.index("Gripper.right.calibrate")
    first_cmd = keys.index("Limb.right.set_joint_positions", n_before)
    close = keys.index("Gripper.right.close", n_before)
    reopen = keys.index("Gripper.right.open", close)
    disable = keys.index("RobotEnable.disable")
    assert enable < calib < first_cmd < close < reopen < disable
    assert keys[-2:] == ["RobotEnable.disable", "rs.pipeline.stop"]       # disabled on disconnect
    lift = [c for c in hw.log.calls[close:reopen] if c.name == "set_joint_positions"]
    assert len(lift) > 50
    kin = shared.kinematics()[ARM]
    names = setup.robot.arm(ARM).joints
    z = [kin.fk([c.args[0][n] for n in names])[2, 3] for c in (lift[0], lift[-1])]
    assert z[1] - z[0] == pytest.approx(ExecutiveConfig().lift_height, abs=0.005)   # lifted 15 cm
    t, q = commanded(hw)
    arm = setup.robot.arm(ARM)
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    dt = np.diff(t)
    joined = dt < 1e-9                              # the next motion starts where the last one ended
    np.testing.assert_allclose(q[1:][joined], q[:-1][joined], atol=1e-6)
    moving = ~joined & (dt < 0.05)                  # within motions, not across the gripper's pauses
    np.testing.assert_allclose(dt[moving], 0.01, atol=1e-9)
    v = np.abs(np.diff(q, axis=0))[moving] / dt[moving, None]
    assert np.all(v <= 0.3 * arm.max_velocity * 1.05)
    assert not hw.timeouts
    assert hw.log.find("Gripper.right.set_moving_force")[-1].args == (100.0,)


def test_trial_runs_on_the_real_config_with_no_code_change(hw, monkeypatch, tmp_path):
    """``python -m twin.trial --config configs/real.yaml``: the trial's own code, with the fake
    SDK, a stub detector, the shared twin and a fake clock slipped in at its seams."""
    import functools
    import json

    from twin import trial
    from twin.config import Intrinsics
    from twin.executive import GripperJudge
    from twin.grasp_geometry import table_to_image_grasp
    from twin.paths import OBJECTS_DIR

    setup = shared.real_setup()
    hw.hold_object(ARM, 0.040)
    objs = tmp_path / "one.yaml"
    objs.write_text(f"name: one\nobjects:\n  - name: toy_cube\n    urdf: {OBJECTS_DIR / 'urdf' / 'toy_cube.urdf'}\n")
    ckpt = tmp_path / "stub.pt"
    ckpt.write_bytes(b"")

    def stub_detector(path, box, **kw):
        c = hw.camera
        intr = Intrinsics(c.width, c.height, c.fx, c.fy, c.ppx, c.ppy)        # what the device reports
        rect = table_to_image_grasp(np.array([BOX[0], BOX[1], TABLE_Z + BOX[4]]), np.pi / 2, 0.04, intr,
                                    setup.extrinsics().matrix)
        det = StubDetector(rect)
        det.name, det.k, det.bf16, det.tta = "stub", 0.1, False, "none"
        return det

    world = shared.preview_world()
    monkeypatch.setattr(trial.GraspDetector, "from_checkpoint", staticmethod(stub_detector))
    monkeypatch.setattr(trial, "create_driver", lambda s, world=None, read_only=False: with_preview(
        s, BaxterDriver.from_setup(s, kinematics=shared.kinematics(), clock=hw.clock, sleep=hw.clock.sleep), world))
    monkeypatch.setattr(trial, "GripperJudge", functools.partial(GripperJudge, ask=lambda prompt: "y"))
    monkeypatch.setattr("builtins.input", lambda prompt="": "")
    try:
        rc = trial.main(["--config", str(shared.REAL_CONFIG), "--objects", str(objs), "--trials-per-object", "1",
                         "--model", str(ckpt), "--out", str(tmp_path / "run"), "--no-overlays"])
    finally:
        arm = setup.robot.arm(ARM)
        world.reset_joints(arm.joints, arm.neutral)
    assert rc == 0
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["config"]["driver"] == "baxter"
    assert report["attempts"][0]["outcome"] == "success", report["attempts"][0]["message"]
    keys = hw.log.keys()
    assert keys.index("RobotEnable.enable") < keys.index("Gripper.right.calibrate") < keys.index("Gripper.right.close")
    assert keys[-2:] == ["RobotEnable.disable", "rs.pipeline.stop"]
