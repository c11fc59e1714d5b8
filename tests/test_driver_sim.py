"""The simulated Baxter driver: lifecycle, joint tracking, limits, gripper, capture."""
import numpy as np
import pytest

from twin.config import DEFAULT_GUARD_FORCE
from twin.executive import ExecutiveConfig
from twin.drivers import DriverError, create_driver
from twin.ik import top_down_pose
from twin.objects import ObjectSpec
from twin.paths import OBJECTS_DIR
from twin.safety import SafetyError
from twin.trajectory import JointTrajectory, plan_joint_motion, plan_path
from twin.config import SceneConfig
from twin.sim.world import World


@pytest.fixture(scope="module")
def rig(setup_config):
    # Compliant finger pads, as the guarded setups have them (configs/sim.yaml).
    with World(setup_config.robot, SceneConfig(finger_stiffness=3e4)) as w:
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


def test_the_e_stop_stops_a_motion_where_it_is_and_refuses_commands_until_released(rig):
    """``press_estop`` halfway through a motion: the motion ends there, not completed, with the arm
    short of its goal and held; a trajectory meanwhile is refused; released, the arm takes
    commands again."""
    w, d = rig
    arm = d.arm_config("right")
    start = d.joint_positions("right")
    goal = np.array(arm.neutral)
    goal[0] += 0.3
    traj = plan_joint_motion(arm, start, goal)
    t0 = w.time
    d.press_estop(after=traj.duration / 2)
    r = d.execute_trajectory("right", traj)
    assert not r.completed and "e-stop" in r.message, r
    assert abs(w.time - t0 - traj.duration / 2) < 0.02 and r.setpoints < len(traj.positions)
    q_press = d.joint_positions("right")
    assert 0.05 < abs(q_press[0] - start[0]) < 0.25, (q_press, start)
    with pytest.raises(DriverError, match="e-stop is pressed"):
        d.execute_trajectory("right", plan_joint_motion(arm, q_press, goal))
    w.step(240)
    assert np.max(np.abs(d.joint_positions("right") - q_press)) < 0.05     # held, not moving on
    d.release_estop()
    r = d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), arm.neutral))
    assert r.completed and np.max(np.abs(d.joint_positions("right") - np.array(arm.neutral))) < 0.02
    with pytest.raises(ValueError, match="after must be"):
        d.press_estop(after=-1.0)


def test_out_of_limit_commands_rejected_before_moving(rig):
    w, d = rig
    arm = d.arm_config("right")
    q0 = d.joint_positions("right")
    P = np.linspace(q0, q0 + np.array([0, 0, 0, 0, 0, 1.0, 0]), 100)   # w1 above 2.094
    bad = JointTrajectory(arm.joints, 0.01, P, np.zeros_like(P), np.zeros_like(P))
    with pytest.raises(SafetyError, match=r"right_w1 = 2\.\d+ rad is outside its limits"):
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
    """The TCP is where the kinematics put it at the joints the robot reads: each read carries
    the arm model's joint noise (0.4 mrad), so two reads agree to about a millimetre."""
    w, d = rig
    q = d.joint_positions("right")
    assert np.allclose(d.tcp_pose("right"), d.kinematics["right"].fk(q), atol=2e-3)
    d.wait(0.02)                                        # two joint-state messages later: another draw
    assert not np.allclose(d.joint_positions("right"), q, atol=1e-7)
    assert np.allclose(w.link_pose("right_gripper"), d.kinematics["right"].fk(d._true_q("right")), atol=1e-6)


def _descend_onto_jar_top(d, w, stop_force):
    """Closed fingers lowered along a straight line onto an upright spice jar's top."""
    from twin.objects import load_object_set

    jar = load_object_set("set1").get("spice_jar")
    w.remove_objects()
    w.add_object(jar, (0.68, -0.22), 0.0)
    w.settle()
    p = w.object_pose("spice_jar")[:3, 3]
    top = p[2] + 0.035
    arm, kin = d.arm_config("right"), d.kinematics["right"]
    target = np.array([p[0], p[1], top - 0.03])       # the grasp pose, 3 cm into the jar
    pre = kin.ik(top_down_pose(target + [0, 0, 0.05], 0.0))
    d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), pre.q))
    d.gripper_close("right")
    W, q = [pre.q], pre.q
    for dz in np.linspace(0.05, 0.0, 6)[1:]:
        q = kin.ik(top_down_pose(target + [0, 0, dz], 0.0), seed=q, rest=pre.q).q
        W.append(q)
    # As the executive times its guarded stretch.
    from twin.executive.planner import plan_guarded

    r = d.execute_trajectory("right", plan_guarded(arm, W, target + [0, 0, 0.05], target, ExecutiveConfig()),
                             stop_force=stop_force)
    return r, top, p


# 8 N, not lower: Baxter's wrench noise (1.5 N per axis) and its pose-dependent bias along a 5 cm
# descent would reach a 5 N guard now and then (the guard reads what the robot publishes).
@pytest.mark.parametrize("stop_force", [DEFAULT_GUARD_FORCE, 8.0])
def test_a_guarded_descent_onto_the_spice_jar_stops_within_10n_of_the_guard(rig, stop_force):
    w, d = rig
    r, top, p = _descend_onto_jar_top(d, w, stop_force)
    try:
        assert r.stopped_by_contact and not r.completed, r
        # The force as read: over the limit on two readings in a row, through the wrench's noise,
        # and ~30 ms late (a reading's delay and the second reading): 0.4 mm further into a
        # 30 N/mm pad, up to ~12 N more.
        slack = 10.0 + 3 * d.wrench_noise("right").force + (5.0 if d.fidelity.wrench is not None else 0.0)
        assert stop_force < r.peak_force <= stop_force + slack
        assert r.peak_force <= 25.0 + 3 * d.wrench_noise("right").force + 5.0
        # It stopped on the top (the finger tips reach ~5 mm below the TCP) and the jar stayed put.
        assert d.tcp_pose("right")[2, 3] == pytest.approx(top + 0.005, abs=0.004)
        assert np.linalg.norm(w.object_pose("spice_jar")[:3, 3] - p) < 0.002
    finally:
        d.gripper_open("right")
        up = plan_path(d.arm_config("right"), [d.joint_positions("right"), d.arm_config("right").neutral])
        d.execute_trajectory("right", up)
        w.remove_objects()


def test_an_unguarded_descent_reports_its_peak_force_and_does_not_stop(rig):
    w, d = rig
    r, top, p = _descend_onto_jar_top(d, w, None)
    try:
        assert r.completed and not r.stopped_by_contact
        assert r.peak_force > 50.0           # it pushed on: the guard is what keeps it low
    finally:
        d.gripper_open("right")
        d.execute_trajectory("right", plan_path(d.arm_config("right"),
                                                [d.joint_positions("right"), d.arm_config("right").neutral]))
        w.remove_objects()


def test_guarded_close_does_not_stop_on_the_squeeze_and_stop_force_is_checked(rig):
    """The fingers squeezing a block press it from both sides: that is no contact to stop on."""
    w, d = rig
    spec = ObjectSpec(name="block4", urdf=OBJECTS_DIR / "urdf" / "toy_cube.urdf", scale=4 / 3, mass=0.05,
                      friction=0.9)
    w.remove_objects()
    w.add_object(spec, (0.68, -0.22), 0.0)
    w.settle()
    d.gripper_open("right")
    W = _move_tcp_to(d, w.object_pose("block4")[:3, 3])
    try:
        assert d.gripper_close("right", stop_force=DEFAULT_GUARD_FORCE) is False
        assert d.gripper_is_holding("right")
        assert d.contact_force("right") < 5.0          # 2 x 20 N of squeeze, balanced
        with pytest.raises(ValueError, match="stop_force"):
            d.execute_trajectory("right", plan_path(d.arm_config("right"), W[::-1]), stop_force=0.0)
        r = d.execute_trajectory("right", plan_path(d.arm_config("right"), W[::-1]), stop_force=DEFAULT_GUARD_FORCE)
        assert r.completed and not r.stopped_by_contact and r.peak_force < DEFAULT_GUARD_FORCE
    finally:
        d.gripper_open("right")
        w.settle()
        w.remove_objects()
        d.execute_trajectory("right", plan_joint_motion(d.arm_config("right"), d.joint_positions("right"),
                                                        d.arm_config("right").neutral))


def test_guarded_close_stops_when_one_finger_pushes_what_it_cannot_move(rig):
    """Before the fingers grip, a finger closing onto something that does not give (a 20 kg
    3 cm block off the gap's middle) is a contact to stop on; the other finger never reaches it."""
    w, d = rig
    spec = ObjectSpec(name="anvil", urdf=OBJECTS_DIR / "urdf" / "toy_cube.urdf", scale=1.0, mass=20.0,
                      friction=1.0)
    w.remove_objects()
    d.gripper_open("right")
    centre = np.array([0.68, -0.22, w.table_top_z + 0.02])
    W = _move_tcp_to(d, centre)
    near = w.link_pose("r_gripper_l_finger_tip")[:3, 3]         # base frame
    along = (near[:2] - centre[:2]) / np.linalg.norm(near[:2] - centre[:2])
    # 4 mm towards the near finger: its face is 19 mm out, inside the open pad (23 mm), and
    # the far one stops as far out on its side, 8 mm short of the block.
    xy = (centre[:2] + 0.004 * along).tolist()
    try:
        w.add_object(spec, tuple(xy), 0.0)
        w.settle()
        assert d.gripper_close("right", stop_force=DEFAULT_GUARD_FORCE) is True
        assert d.held_object("right") is None
        assert d.gripper_opening("right") > 0.01        # stopped on the block, not closed
    finally:
        d.gripper_open("right")
        w.remove_objects()
        d.execute_trajectory("right", plan_path(d.arm_config("right"), W[::-1]))
        d.execute_trajectory("right", plan_joint_motion(d.arm_config("right"), d.joint_positions("right"),
                                                        d.arm_config("right").neutral))


def test_camera_housing_sits_at_the_true_mount_and_is_measured(rig, setup_config):
    """The housing is a body at the camera's true mount (behind the lens, out of its own view);
    the driver tracks the closest any executed setpoint came to it."""
    from twin import transforms as tf
    from twin.sim.world import CAMERA_BODY_HALF_EXTENTS

    w, d = rig
    assert w.camera_body is not None
    pos, _ = w.client.getBasePositionAndOrientation(w.camera_body)
    T = setup_config.true_extrinsics().matrix
    expected = tf.apply(w.T_world_base @ T, np.array([0.0, 0.0, -CAMERA_BODY_HALF_EXTENTS[2]]))
    assert np.allclose(pos, expected, atol=1e-6)
    lo, hi = w.client.getAABB(w.camera_body)
    assert max(np.subtract(hi, lo)) == pytest.approx(0.09, abs=0.01)
    assert np.isfinite(d.camera_clearance)       # earlier tests moved the arm near it
    frame = d.capture()                           # the housing is not in its own frames
    assert np.isfinite(frame.depth).all()
