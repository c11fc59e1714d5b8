"""The simulated Baxter driver: lifecycle, joint tracking, limits, gripper, capture."""
import numpy as np
import pytest

from twin.drivers import DriverError, create_driver
from twin.ik import top_down_pose
from twin.objects import ObjectSpec
from twin.paths import OBJECTS_DIR
from twin.safety import SafetyError
from twin.trajectory import JointTrajectory, plan_joint_motion, plan_path
from twin.sim.world import World


@pytest.fixture(scope="module")
def rig(setup_config):
    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        with d:
            yield w, d


def test_lifecycle(setup_config):
    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        assert not d.is_connected
        with pytest.raises(DriverError, match="not connected"):
            d.capture()
        with d:
            assert d.is_connected
            assert d.capture().rgb.shape == (480, 640, 3)
        assert not d.is_connected


def test_joint_reaches_target(rig):
    w, d = rig
    arm = d.arm_config("right")
    goal = np.array(arm.neutral)
    goal[0] -= 0.3
    goal[5] += 0.2
    r = d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), goal))
    w.step(40)
    assert r.completed and r.setpoints > 10
    assert np.max(np.abs(d.joint_positions("right") - goal)) < 0.01
    back = plan_joint_motion(arm, d.joint_positions("right"), arm.neutral)
    d.execute_trajectory("right", back)


def test_out_of_limit_commands_rejected_before_moving(rig):
    w, d = rig
    arm = d.arm_config("right")
    q0 = d.joint_positions("right")
    P = np.linspace(q0, q0 + np.array([0, 0, 0, 0, 0, 1.0, 0]), 100)   # w1 above 2.094
    bad = JointTrajectory(arm.joints, 0.01, P, np.zeros_like(P), np.zeros_like(P))
    with pytest.raises(SafetyError, match="right_w1 = 2.09"):
        d.execute_trajectory("right", bad)
    assert np.allclose(d.joint_positions("right"), q0, atol=1e-3)
    fast = JointTrajectory(arm.joints, 0.01, np.linspace(q0, q0 + 0.5, 3), np.zeros((3, 7)), np.zeros((3, 7)))
    with pytest.raises(SafetyError, match="jumps"):
        d.execute_trajectory("right", fast)
    with pytest.raises(SafetyError, match="gripper force"):
        d.gripper_close("right", force=100.0)


def _move_tcp_to(d, p, yaw=0.0):
    arm = d.arm_config("right")
    kin = d.kinematics["right"]
    pre = kin.ik(top_down_pose(np.asarray(p) + [0, 0, 0.10], yaw))
    d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), pre.q))
    W, q = [pre.q], pre.q
    for dz in np.linspace(0.10, 0.0, 11)[1:]:
        q = kin.ik(top_down_pose(np.asarray(p) + [0, 0, dz], yaw), seed=q, rest=pre.q).q
        W.append(q)
    d.execute_trajectory("right", plan_path(arm, W))
    return W


def test_gripper_holds_a_4cm_block_and_not_nothing(rig, tmp_path):
    w, d = rig
    spec = ObjectSpec(name="block4", urdf=OBJECTS_DIR / "urdf" / "toy_cube.urdf", scale=4 / 3, mass=0.05,
                      friction=0.9)
    w.remove_objects()
    w.add_object(spec, (0.68, -0.22), 0.0)
    w.settle()
    p = w.object_pose("block4")[:3, 3]
    d.gripper_open("right")
    assert d.gripper_opening("right") == pytest.approx(0.046, abs=1e-3)
    W = _move_tcp_to(d, p)
    d.gripper_close("right")
    assert d.gripper_opening("right") == pytest.approx(0.040, abs=0.003)
    assert d.gripper_is_holding("right")
    d.execute_trajectory("right", plan_path(d.arm_config("right"), W[::-1]))
    assert w.object_pose("block4")[2, 3] > p[2] + 0.08
    assert d.gripper_is_holding("right")
    d.gripper_open("right")
    w.settle()
    w.remove_objects()
    d.gripper_close("right")
    assert d.gripper_opening("right") < 0.0065
    assert not d.gripper_is_holding("right")
    d.gripper_open("right")
    d.execute_trajectory("right", plan_joint_motion(d.arm_config("right"), d.joint_positions("right"),
                                                    d.arm_config("right").neutral))


def test_tcp_pose_matches_kinematics(rig):
    w, d = rig
    q = d.joint_positions("right")
    assert np.allclose(d.tcp_pose("right"), d.kinematics["right"].fk(q), atol=1e-6)
