"""The twin previews every motion: normal grasp motions pass, a gripper driven into the table,
a self-collision and a workspace exit are refused with the time, the link and the obstacle,
and a refused motion never reaches the robot."""
import dataclasses

import fakes
import numpy as np
import pytest

from twin.config import SetupConfig
from twin.paths import CONFIGS_DIR
from twin.safety import Workspace
from fakes import shared

from twin.drivers.baxter import BaxterDriver
from twin.sim.driver import SimBaxter
from twin.grasp_geometry import grasp_height
from twin.ik import top_down_pose
from twin.objects import load_object_set
from twin.sim.preview import PreviewDriver, PreviewError, TwinPreview
from twin.trajectory import plan_joint_motion, plan_path
from twin.sim.world import World

ARM = "right"
OBJECT_XY = (0.68, -0.22)


@pytest.fixture(scope="module")
def sim(setup_config):
    """The simulated Baxter with a cube on the table, behind a preview of its own world."""
    world = World(setup_config.robot)
    world.add_object(load_object_set("set1").get("toy_cube"), OBJECT_XY, 0.3)
    world.settle()
    inner = SimBaxter.from_setup(setup_config, world=world)
    inner.kinematics = shared.kinematics()
    d = PreviewDriver(inner, TwinPreview(world, workspace=setup_config.workspace))
    with d:
        yield world, d, world.save()
    world.close()


def line(kin, q_seed, start, end, yaw, n):
    """IK waypoints (rad) along the straight TCP line start -> end (m)."""
    out, q = [q_seed], q_seed
    for s in np.linspace(0, 1, n + 1)[1:]:
        r = kin.ik(top_down_pose(start + s * (end - start), yaw), seed=q, rest=q_seed)
        assert r.success
        out.append(r.q)
        q = r.q
    return out


def test_a_top_down_grasp_passes_and_runs(sim):
    world, d, state = sim
    world.restore(state)
    arm, kin = d.arm_config(ARM), shared.kinematics()[ARM]
    top = float(world.object_pose("toy_cube")[2, 3]) * 2 - world.table_top_z     # cube: centre is mid-height
    p_grasp = np.array([*OBJECT_XY, grasp_height(top, world.table_top_z)])
    p_pre = p_grasp + [0, 0, 0.10]
    yaw = 0.3
    q_pre = kin.ik(top_down_pose(p_pre, yaw)).q
    d.execute_trajectory(ARM, plan_joint_motion(arm, d.joint_positions(ARM), q_pre, d.speed_scale))
    first = d.last_report
    assert first.setpoints > 50 and first.self_checks < first.setpoints
    down = line(kin, d.joint_positions(ARM), p_pre, p_grasp, yaw, 10)
    d.execute_trajectory(ARM, plan_path(arm, down, d.speed_scale))
    rep = d.last_report
    # Fingers come within 2 cm of the table, and near the cube (objects are not obstacles).
    assert 0 < rep.min_finger_table_clearance < 0.02
    d.gripper_close(ARM)
    up = line(kin, d.joint_positions(ARM), p_grasp, p_grasp + [0, 0, 0.15], yaw, 8)
    d.execute_trajectory(ARM, plan_path(arm, up, d.speed_scale))
    d.wait(0.3)
    assert world.object_pose("toy_cube")[2, 3] > world.table_top_z + 0.12       # it ran: the cube is up


def test_gripper_driven_into_the_table_is_refused_and_nothing_moves(sim):
    world, d, state = sim
    world.restore(state)
    arm, kin = d.arm_config(ARM), shared.kinematics()[ARM]
    p = np.array([0.60, -0.35, world.table_top_z + 0.10])            # beside the cube
    q_pre = kin.ik(top_down_pose(p, 0.0)).q
    d.execute_trajectory(ARM, plan_joint_motion(arm, d.joint_positions(ARM), q_pre, d.speed_scale))
    down = line(kin, q_pre, p, p - [0, 0, 0.12], 0.0, 12)            # to 2 cm below the table top
    traj = plan_path(arm, down, d.speed_scale)
    q0, t0 = d.joint_positions(ARM), world.time
    # The workspace floor (8 mm above the table) would refuse this first; lower it here so that
    # the preview's own table check is what refuses the motion.
    saved, d.preview.workspace = d.preview.workspace, Workspace(min=(0.25, -0.95, -0.30), max=(1.1, 0.95, 0.6))
    try:
        with pytest.raises(PreviewError, match=r"at t=\d+\.\d\d s \(setpoint \d+ of \d+\) r_gripper_._finger\w* "
                                               r"would hit the table \(\d\.\d mm deep"):
            d.execute_trajectory(ARM, traj)
    finally:
        d.preview.workspace = saved
    assert world.time == t0                                          # the sim never stepped
    np.testing.assert_allclose(d.joint_positions(ARM), q0, atol=1e-9)


def test_refusals_name_the_link_and_the_obstacle():
    world = shared.preview_world()
    arm, kin = world.robot_config.arm(ARM), shared.kinematics()[ARM]
    check = TwinPreview(world)
    q_before = world.joint_states(arm.joints)[0]
    # The upper arm swung across the chest: the elbow ends up in the head.
    q_chest = kin.ik(top_down_pose(np.array([0.58, -0.09, 0.04]), -1.6)).q
    assert q_chest[0] > 1.5
    with pytest.raises(PreviewError, match="right_lower_elbow would hit the robot's own collision_head_link"):
        check.check(ARM, plan_joint_motion(arm, arm.neutral, q_chest, 0.3))
    high = kin.ik(top_down_pose(np.array([0.6, -0.3, 0.65]), 0.0))
    with pytest.raises(PreviewError, match=r"the TCP would be at \[.*\] m, outside the workspace"):
        check.check(ARM, plan_joint_motion(arm, arm.neutral, high.q, 0.3))
    np.testing.assert_allclose(world.joint_states(arm.joints)[0], q_before)   # the twin is put back


def test_resting_poses_pass_and_the_gripper_is_checked_against_the_body():
    world = shared.preview_world()
    check = TwinPreview(world)
    li = world.link_index
    for side, cfg in world.robot_config.arms.items():
        still = plan_joint_motion(cfg, cfg.neutral, np.array(cfg.neutral) + 1e-3, 0.3)
        check.check(side, still)
    ignored = check.ignored_pairs
    assert frozenset((li["right_upper_shoulder"], li["torso"])) in ignored      # hull of the whole torso
    assert frozenset((li["r_gripper_l_finger"], li["r_gripper_r_finger"])) in ignored
    for link in ("right_hand_link", "right_gripper_base_link", "r_gripper_l_finger", "right_lower_forearm"):
        for other in ("torso", "pedestal", "right_upper_shoulder", "left_hand_link"):
            assert frozenset((li[link], li[other])) not in ignored, (link, other)


def test_preview_refusal_never_reaches_the_real_robot(monkeypatch):
    setup = shared.real_setup()
    hw = fakes.install(monkeypatch, setup.robot, fk=shared.fake_fk)
    world = shared.preview_world()
    inner = BaxterDriver(setup.robot, hw.link, speed_scale=0.3, workspace=None, kinematics=shared.kinematics(),
                         clock=hw.clock, sleep=hw.clock.sleep)
    d = PreviewDriver(inner, TwinPreview(world, workspace=None))
    arm, kin = setup.robot.arm(ARM), shared.kinematics()[ARM]
    try:
        with d:
            p = np.array([0.60, -0.35, -0.08])
            q = kin.ik(top_down_pose(p, 0.0)).q
            hw.angles.update(zip(arm.joints, q))                     # the real arm is above the table
            d.sync_twin()
            down = line(kin, q, p, p - [0, 0, 0.12], 0.0, 12)
            with pytest.raises(PreviewError, match="would hit the table"):
                d.execute_trajectory(ARM, plan_path(arm, down, 0.3))
        # Nothing but holds at the measured angles reached the robot (disconnecting sends one per arm).
        measured = dict(zip(arm.joints, q))
        for call in hw.log.find("link.command_joints"):
            side, cmd = call.args[0], call.args[1]
            if side == ARM:
                assert all(abs(cmd[j] - measured[j]) < 1e-9 for j in arm.joints), cmd
        assert hw.log.find("link.set_super_enable")[-1].args == (False,)
    finally:
        world.reset_joints(arm.joints, arm.neutral)
        g = arm.gripper
        world.reset_joints(g.joints, [g.finger_travel, -g.finger_travel])


#: A camera above the right shoulder, aimed at the workspace: where the right upper elbow passes.
SHOULDER_MOUNT = ((0.20, -0.22, 0.45), (0.68, -0.22, -0.18))


def test_the_camera_housing_is_avoided_where_it_is_a_collision_body(setup_config):
    """With the housing as a collision body at a mount in the arm's way, the preview refuses a
    motion that sweeps the upper arm through it, naming the camera; measured only, it does not."""
    from twin import transforms as tf
    from twin.ik import Kinematics

    for collide in (True, False):
        with World(setup_config.robot) as w:
            w.add_camera_body(tf.look_at(*SHOULDER_MOUNT), collide=collide)
            arm = setup_config.robot.arm("right")
            kin = Kinematics(setup_config.robot, "right")
            pre = kin.ik(top_down_pose(np.array([0.68, -0.22, w.table_top_z + 0.12]), 0.0), rest=np.array(arm.neutral))
            kin.close()
            traj = plan_joint_motion(arm, np.array(arm.neutral), pre.q)
            preview = TwinPreview(w, workspace=setup_config.workspace)
            if collide:
                with pytest.raises(PreviewError, match="would hit the camera"):
                    preview.check("right", traj)
            else:
                assert preview.check("right", traj).min_camera_clearance == np.inf


def test_the_design_mount_keeps_clear_of_the_arm_and_the_real_preview_knows_it(setup_config, tmp_path):
    """At the design mount the same motion passes with room to spare, and a real robot's preview
    (``with_preview``) puts the housing where ``camera.extrinsics`` says, unless ``housing: false``."""
    from twin.drivers import with_preview
    from twin.ik import Kinematics

    with World(setup_config.robot) as w:
        w.add_camera_body(setup_config.extrinsics().matrix, collide=True)
        arm = setup_config.robot.arm("right")
        kin = Kinematics(setup_config.robot, "right")
        pre = kin.ik(top_down_pose(np.array([0.68, -0.22, w.table_top_z + 0.12]), 0.0), rest=np.array(arm.neutral))
        kin.close()
        report = TwinPreview(w, workspace=setup_config.workspace, report_distance=0.5).check(
            "right", plan_joint_motion(arm, np.array(arm.neutral), pre.q))
        assert report.min_camera_clearance > 0.05

    real = SetupConfig.from_yaml(CONFIGS_DIR / "real.yaml")
    assert real.camera.housing
    for housing in (True, False):
        setup = dataclasses.replace(real, camera=dataclasses.replace(real.camera, housing=housing))
        with World(setup.robot, setup.scene) as w:
            with_preview(setup, object(), world=w)     # the robot is not reached: no driver needed
            assert (w.camera_body is not None) == housing
            if housing:
                assert w.camera_body_collides
                pos, _ = w.client.getBasePositionAndOrientation(w.camera_body)
                assert np.linalg.norm(np.asarray(pos) - (w.T_world_base @ setup.extrinsics().matrix)[:3, 3]) < 0.02
