"""One contract for every driver: the simulated Baxter, the real-Baxter driver on the fake SDK,
and the same behind the twin preview.  What the executive relies on must hold for all of them."""

import fakes
import numpy as np
import pytest
from fakes import shared

from twin.camera import RGBDFrame
from twin.drivers import DriverError
from twin.drivers.baxter import BaxterDriver
from twin.drivers.realsense import RealSenseCamera
from twin.sim.driver import SimBaxter
from twin.ik import top_down_pose
from twin.safety import SafetyError
from twin.trajectory import JointTrajectory, plan_joint_motion
from twin.sim.world import World

ARM = "right"
KINDS = ["sim", "baxter", "baxter+preview"]


@pytest.fixture(scope="module")
def sim_rig(setup_config):
    world = World(setup_config.robot)
    driver = SimBaxter.from_setup(setup_config, world=world)
    driver.kinematics = shared.kinematics()
    state = world.save()
    yield world, driver, state
    world.close()


def fake_baxter(monkeypatch):
    """A BaxterDriver on a fake link to the robot's topics with a fake D435 looking at a table
    with a 4 cm box."""
    setup = shared.real_setup()
    hw = fakes.install(monkeypatch, setup.robot, fk=shared.fake_fk)
    T_base_camera = setup.extrinsics().matrix
    fakes.synthetic_scene(hw.camera, T_base_camera, table_z=-0.18, box=(0.68, -0.22, 0.02, 0.02, 0.04))
    cam = RealSenseCamera.from_setup(setup)
    driver = BaxterDriver(setup.robot, hw.link, camera=cam,
                          speed_scale=setup.driver.speed_scale, workspace=setup.workspace,
                          kinematics=shared.kinematics(), clock=hw.clock, sleep=hw.clock.sleep)
    return driver, hw


@pytest.fixture(params=KINDS)
def driver(request, monkeypatch):
    """An unconnected driver of each kind, on a fresh (or restored) robot."""
    if request.param == "sim":
        world, d, state = request.getfixturevalue("sim_rig")
        world.restore(state)
        yield d
        d.disconnect()
        return
    d, hw = fake_baxter(monkeypatch)
    if request.param == "baxter+preview":
        from twin.sim.preview import PreviewDriver, TwinPreview

        world = shared.preview_world()
        d = PreviewDriver(d, TwinPreview(world, workspace=shared.real_setup().workspace))
    yield d
    d.disconnect()


def goal_near_neutral(d):
    arm = d.arm_config(ARM)
    goal = np.array(arm.neutral)
    goal[0] -= 0.2
    goal[3] += 0.15
    goal[5] -= 0.2
    return goal


def test_commands_need_a_connection(driver):
    arm = driver.arm_config(ARM)
    traj = plan_joint_motion(arm, arm.neutral, goal_near_neutral(driver), driver.speed_scale)
    assert not driver.is_connected
    for call in (lambda: driver.execute_trajectory(ARM, traj), driver.capture,
                 lambda: driver.gripper_close(ARM)):
        with pytest.raises(DriverError, match="not connected"):
            call()
    with driver:
        assert driver.is_connected
    assert not driver.is_connected
    driver.disconnect()          # twice is fine


def test_joint_state(driver):
    with driver:
        arm = driver.arm_config(ARM)
        assert driver.joint_names(ARM) == arm.joints and len(arm.joints) == 7
        q, qd = driver.joint_positions(ARM), driver.joint_velocities(ARM)
        assert q.shape == (7,) and qd.shape == (7,)
        assert np.all(np.isfinite(qd))
        assert np.all(q >= arm.lower - 1e-6) and np.all(q <= arm.upper + 1e-6)
        np.testing.assert_allclose(q, arm.neutral, atol=0.02)


def test_trajectory_reaches_its_goal(driver):
    with driver:
        arm = driver.arm_config(ARM)
        goal = goal_near_neutral(driver)
        traj = plan_joint_motion(arm, driver.joint_positions(ARM), goal, driver.speed_scale)
        r = driver.execute_trajectory(ARM, traj)
        driver.wait(0.2)
        assert r.completed and r.setpoints == len(traj.positions)
        assert r.duration == pytest.approx(traj.duration, abs=0.05)
        assert np.max(np.abs(driver.joint_positions(ARM) - goal)) < 0.02     # rad
        T = driver.tcp_pose(ARM)
        assert T.shape == (4, 4)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
        expected = shared.kinematics()[ARM].fk(goal)
        assert np.linalg.norm(T[:3, 3] - expected[:3, 3]) < 0.01              # m


def test_unsafe_trajectories_are_refused_before_anything_moves(driver):
    with driver:
        arm = driver.arm_config(ARM)
        q0 = driver.joint_positions(ARM)
        P = np.linspace(q0, q0 + [0, 0, 0, 0, 0, 1.0, 0], 300)          # w1 past 2.094 rad
        cases = {
            "outside its limits": JointTrajectory(arm.joints, 0.01, P, np.zeros_like(P), np.zeros_like(P)),
            "jumps": JointTrajectory(arm.joints, 0.01, np.linspace(q0, q0 + 0.3, 3), np.zeros((3, 7)),
                                     np.zeros((3, 7))),
            "away from": plan_joint_motion(arm, q0 + 0.2, q0 + 0.3, driver.speed_scale),
        }
        if driver.speed_scale < 1:
            cases["exceeds its limit"] = plan_joint_motion(arm, q0, goal_near_neutral(driver), 1.0)
        for match, traj in cases.items():
            with pytest.raises(SafetyError, match=match):
                driver.execute_trajectory(ARM, traj)
            np.testing.assert_allclose(driver.joint_positions(ARM), q0, atol=1e-3)


def test_leaving_the_workspace_is_refused(driver):
    with driver:
        arm = driver.arm_config(ARM)
        kin = shared.kinematics()[ARM]
        q0 = driver.joint_positions(ARM)
        low = kin.ik(top_down_pose(np.array([0.70, -0.25, -0.25]), 0.0))    # 7 cm under the table top
        assert low.success
        traj = plan_joint_motion(arm, q0, low.q, driver.speed_scale)
        # The safety layer sees the TCP leave the box; the preview sees the fingers hit the table first.
        with pytest.raises(SafetyError, match="workspace|would hit the table"):
            driver.execute_trajectory(ARM, traj)
        np.testing.assert_allclose(driver.joint_positions(ARM), q0, atol=1e-3)


def test_gripper(driver):
    with driver:
        g = driver.arm_config(ARM).gripper
        driver.gripper_calibrate(ARM)
        driver.gripper_open(ARM)
        assert driver.gripper_opening(ARM) == pytest.approx(g.gap_open, abs=0.002)
        assert not driver.gripper_is_holding(ARM)
        driver.gripper_close(ARM, force=10.0)
        assert driver.gripper_opening(ARM) == pytest.approx(g.gap_closed, abs=0.002)
        assert not driver.gripper_is_holding(ARM)          # closed on nothing
        with pytest.raises(SafetyError, match="gripper force"):
            driver.gripper_close(ARM, force=2 * g.force_limit)
        driver.gripper_open(ARM)


def test_capture(driver):
    with driver:
        f = driver.capture()
        assert isinstance(f, RGBDFrame)
        intr = f.intrinsics
        assert f.rgb.shape == (intr.height, intr.width, 3) and f.rgb.dtype == np.uint8
        assert f.depth.shape == (intr.height, intr.width) and f.depth.dtype == np.float32
        valid = f.depth > 0
        assert valid.mean() > 0.5
        # Metres: the table is 0.5-1.5 m from the torso camera.
        assert 0.3 < np.median(f.depth[valid]) < 1.5
        assert f.T_base_camera.shape == (4, 4)
