"""The grasp executive through the real twin: each stage, each recovery, the failure memory and
what an attempt records.  Every test runs the real executive on the real PyBullet twin with a
scripted detector (the network is tested elsewhere), so what is checked is the executive's own
behaviour."""
import dataclasses
import math

import numpy as np
import pytest

from twin.config import DEFAULT_GUARD_FORCE, SceneConfig
from twin.drivers import create_driver
from twin.executive import (FAILED_BEFORE, AttemptResult, BaseGrasp, ExecutiveConfig, GraspExecutive, RejectReason,
                            TouchNote)
from twin.grasp_geometry import table_to_image_grasp
from twin.objects import load_object_set
from twin.outcomes import Outcome
from twin.sim.stage import TwinJudge
from twin.sim.world import World

from scripted import ScriptedDetector, placed_top


@pytest.mark.parametrize("guard", [DEFAULT_GUARD_FORCE, pytest.param(None, marks=pytest.mark.slow)])
def test_blocked_descent_is_reported_blocked_not_a_fault(setup_config, guard):
    """A grasp centred 12 mm off the axis of an upright spice jar (made heavy, so that it cannot be
    pushed aside) puts one finger on its top: the guarded descent stops on contact, at most 10 N
    above the guard (25 N at most by default), and the executive retreats and reports the attempt
    blocked.  Unguarded, the descent ends short of the grasp pose, and that is reported blocked too,
    instead of planning the lift from where the arm is not (which the safety layer refuses)."""

    jar = dataclasses.replace(load_object_set("set1").get("spice_jar"), mass=3.0, friction=1.0)

    with World(setup_config.robot, SceneConfig(finger_stiffness=3e4)) as w:      # compliant pads
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, jar, (0.65, -0.20), 0.0)
            det = ScriptedDetector(top + [0.012, 0.0, 0.0], 0.0, 0.046)
            table_z = w.table_top_z
            # The finger check would move this grasp clear of the jar's top: off, so that the
            # guard is what is tested.
            ex = GraspExecutive(d, det, setup_config.driver.arm, table_z, setup_config.workspace,
                                config=ExecutiveConfig(guard_force=guard, finger_check=False, touch_retries=0))
            d.gripper_calibrate(setup_config.driver.arm)
            with ex:
                r = ex.attempt(TwinJudge(w, "spice_jar"))
            assert det.calls == 1
            assert r.outcome == "blocked", r.message
            descent = next(m for m in r.details.motions if m.motion == "descent")
            if guard is not None:
                assert "stopped on contact" in r.message and descent.stopped_by_contact
                assert r.details.blocked_force_n == descent.peak_force_n
                assert 0 < r.details.blocked_force_n <= min(guard + 10.0, 25.0)
            else:
                assert "descent was blocked" in r.message and not descent.stopped_by_contact
            # It retreated to neutral with the gripper open, and the arm still takes commands.
            q = d.joint_positions(setup_config.driver.arm)
            neutral = np.array(d.arm_config(setup_config.driver.arm).neutral)
            assert np.max(np.abs(q - neutral)) < 0.05


def test_a_descent_stopped_by_one_finger_is_re_aimed_from_the_wrench(setup_config):
    """The finger check off, a grasp 12 mm off the spice jar's axis puts one finger on its top:
    the guarded descent stops there, the wrench says which finger touched and where, and the
    executive moves the grasp back over the jar, descends again and closes on it (this light,
    smooth jar then slips from the compliant pads at the lift, as it does from a centred grasp)."""

    jar = load_object_set("set1").get("spice_jar")
    with World(setup_config.robot, SceneConfig(finger_stiffness=3e4)) as w:
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, jar, (0.65, -0.20), 0.0)
            det = ScriptedDetector(top + [0.012, 0.0, 0.0], 0.0, 0.046)
            with GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace,
                                config=ExecutiveConfig(guard_force=DEFAULT_GUARD_FORCE, finger_check=False)) as ex:
                d.gripper_calibrate(setup_config.driver.arm)
                r = ex.attempt(TwinJudge(w, "spice_jar"))
            assert r.outcome in ("success", "slipped"), r.message
            assert r.details.gap_after_close_m > 0.03           # closed on the jar, not beside it
            descents = [m for m in r.details.motions if m.motion == "descent"]
            assert len(descents) == 2 and descents[0].stopped_by_contact and not descents[1].stopped_by_contact
            (touch,) = r.details.touches
            # The finger on the jar's side touched, beyond its pad's inner face (23 mm from the
            # TCP), and the grasp moved toward that finger by about the 12 mm it was off.
            assert touch.re_aimed and abs(touch.contact) > 0.020, touch
            assert np.sign(touch.shift) == np.sign(touch.contact), touch
            assert 0.008 < abs(touch.shift) < 0.016, touch
            assert r.details.blocked_force_n <= DEFAULT_GUARD_FORCE + 10.0


@pytest.mark.parametrize("offset, expected", [(0.012, "moved"), pytest.param(0.0, "as is", marks=pytest.mark.slow)])
def test_the_finger_check_centres_a_grasp_whose_finger_would_land_on_the_object(setup_config, offset, expected):
    """The spice jar upright: a grasp 12 mm off its axis has a finger over the jar's top, and the
    finger check (on by default) moves it back over the jar before the guarded descent, which then
    is not blocked; a centred grasp goes as it is."""

    jar = load_object_set("set1").get("spice_jar")
    with World(setup_config.robot, SceneConfig(finger_stiffness=3e4)) as w:
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, jar, (0.65, -0.20), 0.0)
            det = ScriptedDetector(top + [offset, 0.0, 0.0], 0.0, 0.046)
            with GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace,
                                config=ExecutiveConfig(guard_force=DEFAULT_GUARD_FORCE)) as ex:
                d.gripper_calibrate(setup_config.driver.arm)
                r = ex.attempt(TwinJudge(w, "spice_jar"))
            assert r.outcome not in ("blocked", "no_clear_grasp", "error"), r.message
            descent = next(m for m in r.details.motions if m.motion == "descent")
            assert not descent.stopped_by_contact and descent.peak_force_n < DEFAULT_GUARD_FORCE
            moved = r.details.fingers_moved
            if expected == "moved":
                # Back over the jar (the shift's sign is along the closing direction the planner
                # took, which may be the detected one turned by 180 degrees).
                assert moved is not None and abs(moved.shift) >= 0.005, moved
                assert abs(r.grasp_base.x - top[0]) < 0.005
            else:
                # Centred: as it is, or nudged by a millimetre or two where the depth's edge of the
                # jar stands closer to a pad than the 2.5 mm the check calls comfortable.
                assert moved is None or (abs(moved.shift) <= 0.002 and moved.turn == 0.0), moved
                assert abs(r.grasp_base.x - top[0]) < 0.003


def test_no_clear_grasp_when_every_candidate_s_finger_would_land_on_the_object(setup_config):
    """A grasp across the long side of a soap bar lying flat (85 mm, more than the 46 mm the
    gripper opens) has both fingers over the bar's top: nothing within 10 mm and 45 degrees clears
    them, so the planner turns it a quarter, across the bar's 40 mm.  Where a grasp failed that way
    before, the attempt ends ``no_clear_grasp`` before any motion."""

    soap = load_object_set("set1").get("soap_bar")
    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, soap, (0.65, -0.20), 0.0)     # long side along base x
            det = ScriptedDetector(top, 0.0, 0.09)            # closing along x: across 85 mm
            with GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace,
                                config=ExecutiveConfig()) as ex:
                plan, _ = ex.plan(*ex.perceive())
                assert plan is not None and plan.moved.quarter_because == "fingers_blocked", plan and plan.moved
                assert abs(math.cos(plan.yaw)) < math.sin(math.radians(20.0)), math.degrees(plan.yaw)
                p = plan.grasp.position
                ex.remember_failure(AttemptResult(Outcome.SLIPPED, grasp_base=BaseGrasp(
                    float(p[0]), float(p[1]), float(p[2]), math.degrees(plan.yaw), 0.04, float(p[2]))))
                r = ex.attempt(TwinJudge(w, "soap_bar"))
            assert r.outcome == "no_clear_grasp", r.message
            assert "fingers not clear" in r.message and not r.details.motions
            assert {x.reason for x in r.details.rejected} <= {RejectReason.FINGERS_BLOCKED, RejectReason.FAILED_BEFORE}


def test_lift_after_a_slightly_short_descent_starts_where_the_arm_is(setup_config):
    """A descent that ends a little short of the grasp pose (within the start tolerance, as when a
    finger presses an object's rim) must not lift along the lift planned from the grasp pose: its
    first setpoint would be a faster step than the joint limits allow, and the safety layer stops
    the arm.  The executive lifts straight up from the measured joints instead."""
    from twin.executive.planner import straight_line
    from twin.ik import top_down_pose
    from twin.safety import SafetyError
    from twin.trajectory import plan_joint_motion, plan_path

    arm = setup_config.driver.arm
    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        with d:
            ex = GraspExecutive(d, ScriptedDetector(np.zeros(3), 0.0, 0.04), arm, w.table_top_z,
                                setup_config.workspace, config=ExecutiveConfig())
            cfg = d.arm_config(arm)
            grasp = np.array([0.65, -0.20, w.table_top_z + 0.03])
            r = ex.kin.ik(top_down_pose(grasp, 0.0), rest=np.array(cfg.neutral))
            assert r.success
            d.execute_trajectory(arm, plan_joint_motion(cfg, d.joint_positions(arm), r.q, ex.speed_scale))
            here = d.joint_positions(arm)
            # the lift as planned from a grasp pose 0.03 rad (elbow) away from where the arm stopped
            q_grasp = here.copy()
            q_grasp[cfg.joints.index(f"{arm}_e1")] += 0.03
            T = d.tcp_pose(arm)
            planned = straight_line(ex.kin, ex.config, T[:3, 3], T[:3, 3] + [0, 0, 0.15], 0.0, q_grasp)
            with pytest.raises(SafetyError, match="jumps"):
                d.execute_trajectory(arm, plan_path(cfg, planned, ex.speed_scale))
            lift = ex.motions.lift_from_here(0.0)
            assert lift is not None and np.array_equal(lift.positions[0], d.joint_positions(arm))
            z0 = d.tcp_pose(arm)[2, 3]
            d.execute_trajectory(arm, lift)
            assert d.tcp_pose(arm)[2, 3] - z0 == pytest.approx(ex.config.lift_height, abs=0.01)


def test_after_an_error_the_arm_goes_back_and_a_lift_out_of_the_box_is_not_planned(setup_config):
    """A motion refused halfway through an attempt leaves the arm at neutral with the gripper
    open, so the next attempt starts from there; a grasp whose lift would leave the workspace is
    rejected while planning, before anything moves."""
    from twin.safety import SafetyError, Workspace

    arm = setup_config.driver.arm
    cube = load_object_set("set1").get("toy_cube")
    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, cube, (0.65, -0.20), 0.3)
            ex = GraspExecutive(d, ScriptedDetector(top, 0.3, 0.04), arm, w.table_top_z, setup_config.workspace,
                                config=ExecutiveConfig())
            d.gripper_calibrate(arm)
            low = Workspace(min=setup_config.workspace.min, max=(1.10, 0.95, -0.06))
            ex.workspace = low
            r = ex.attempt(TwinJudge(w, "toy_cube"))
            assert r.outcome == "ik_failed" and "lift point" in r.message and "outside the workspace" in r.message
            assert not r.details.motions
            ex.workspace = setup_config.workspace
            real_execute, calls = d.execute_trajectory, []

            def refuse_the_lift(side, traj, stop_force=None):
                calls.append(traj)
                if len(calls) == 3:               # approach, descent, then the lift
                    raise SafetyError("refused for the test")
                return real_execute(side, traj, stop_force=stop_force)

            d.execute_trajectory = refuse_the_lift
            r = ex.attempt(TwinJudge(w, "toy_cube"))
            assert r.outcome == "error" and "refused for the test" in r.message
            assert r.details.recovered is True
            q = d.joint_positions(arm)
            assert np.max(np.abs(q - np.array(d.arm_config(arm).neutral))) < 0.05
            assert d.gripper_opening(arm) > 0.04


def test_a_remembered_failure_is_not_tried_again(setup_config):
    """Clutter removal remembers a round's failed grasps: the same candidate (its closing
    direction either way round) is not tried again until the executive forgets.  The toy cube
    held across its other way clears the fingers in the frame, so that is tried instead; once
    that failed too, the candidate is skipped with a reason."""

    cube = load_object_set("set1").get("toy_cube")
    with World(setup_config.robot, setup_config.scene) as w:
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, cube, (0.65, -0.20), 0.0)
            det = ScriptedDetector(top, 0.0, 0.046)
            with GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace) as ex:
                frame, detection = ex.perceive()
                plan, _ = ex.plan(frame, detection)
                assert plan is not None
                p = plan.grasp.position
                failed = AttemptResult(Outcome.NO_CONTACT, grasp_base=BaseGrasp(
                    float(p[0]) + 0.01, float(p[1]), float(p[2]), math.degrees(plan.yaw) + 180.0, 0.04, float(p[2])))
                ex.remember_failure(AttemptResult(Outcome.SUCCESS, grasp_base=failed.grasp_base))   # not a failure
                assert ex.plan(frame, detection)[0] is not None
                ex.remember_failure(failed)
                turned, _ = ex.plan(frame, detection)
                assert turned is not None and turned.moved.quarter_because == "failed_before"
                quarter = abs((turned.yaw - plan.yaw + math.pi / 2) % math.pi - math.pi / 2)
                assert abs(quarter - math.pi / 2) <= math.radians(45.0) + 1e-9, math.degrees(quarter)
                q = turned.grasp.position
                ex.remember_failure(AttemptResult(Outcome.NO_CONTACT, grasp_base=BaseGrasp(
                    float(q[0]), float(q[1]), float(q[2]), math.degrees(turned.yaw), 0.04, float(q[2]))))
                again, reasons = ex.plan(frame, detection)
                assert again is None and reasons[0].reason is RejectReason.FAILED_BEFORE, reasons
                assert FAILED_BEFORE in str(reasons[0])
                ex.forget()
                assert ex.plan(frame, detection)[0] is not None
