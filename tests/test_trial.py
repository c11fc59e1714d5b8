"""The executive and the trial runner: frame chain, report schema, bad input, a full attempt."""
import json

import numpy as np
import pytest

from twin import paths
from twin import transforms as tf
from twin.camera import project, robust_depth
from twin.config import DEFAULT_GUARD_FORCE
from twin.grasp_geometry import image_to_table_grasp, table_to_image_grasp
from twin.nets import build, checkpoint
from twin.objects import load_object_set
from twin.outcomes import OUTCOMES
from twin.trial import DEFAULT_MODEL, main
from twin.sim.world import World


def test_object_position_through_project_deproject_transform(setup_config):
    """A known object's position -> pixel -> (depth) camera point -> base frame, within 5 mm."""
    from twin.drivers import create_driver

    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        d.noise = False
        with d:
            for name, xy in (("toy_cube", (0.62, -0.15)), ("soap_bar", (0.74, -0.30))):
                w.remove_objects()
                top = placed_top(w, load_object_set("set1").get(name), xy, 0.4)
                f = d.capture()
                uv = project(tf.apply(tf.inv(f.T_base_camera), top), f.intrinsics)
                g = image_to_table_grasp(
                    table_to_image_grasp(top, 0.3, 0.04, f.intrinsics, f.T_base_camera),
                    f.depth, f.intrinsics, f.T_base_camera, w.table_top_z)
                assert np.linalg.norm(g.position[:2] - top[:2]) < 0.005
                assert abs(g.top_z - top[2]) < 0.005
                dyaw = (g.yaw - 0.3 + np.pi / 2) % np.pi - np.pi / 2   # the gripper is symmetric
                assert abs(np.degrees(dyaw)) < 2.0 and abs(g.opening - 0.04) < 0.003
                z = robust_depth(f.depth, *uv)
                assert z > 0


@pytest.fixture(scope="module")
def untrained(tmp_path_factory):
    p = tmp_path_factory.mktemp("ckpt") / "untrained.pt"
    checkpoint.save(build("sparse-grconvnet", k=0.1), p)
    return p


def test_report_schema_and_resume(tmp_path, untrained, tmp_path_factory, capsys):
    objs = tmp_path / "two.yaml"
    objs.write_text(open(load_object_set("set1").source).read().split("  - name: rubber_duck")[0]
                    .replace("urdf: urdf/", f"urdf: {load_object_set('set1').objects[3].urdf.parent}/"))
    out = tmp_path / "run"
    assert main(["--objects", str(objs), "--trials-per-object", "1", "--model", str(untrained),
                 "--out", str(out), "--no-overlays"]) == 0
    r = json.loads((out / "report.json").read_text())
    assert isinstance(r["success_rate"], float)
    assert set(r["per_object"]) == {"jenga_block", "lego_brick"}
    for o in r["per_object"].values():
        assert isinstance(o["attempts"], int) and isinstance(o["successes"], int)
    assert len(r["attempts"]) == 2
    for a in r["attempts"]:
        assert {"object", "trial", "success", "outcome", "grasp_image", "grasp_base", "timings_ms"} <= set(a)
        assert {"perception", "planning", "execution"} <= set(a["timings_ms"])
        assert a["outcome"] in OUTCOMES
    assert r["config"]["objects"] == "set1" and (out / "attempts.csv").is_file()
    assert (out / "summary.png").is_file()
    # Resume with more trials runs only the missing ones.
    assert main(["--objects", str(objs), "--trials-per-object", "2", "--model", str(untrained),
                 "--out", str(out), "--resume", "--no-overlays"]) == 0
    r2 = json.loads((out / "report.json").read_text())
    assert len(r2["attempts"]) == 4
    assert r2["attempts"][:2] == r["attempts"]
    # Attempts made with other settings are never mixed into one report.
    again = ["--objects", str(objs), "--model", str(untrained), "--out", str(out), "--resume", "--no-overlays"]
    for extra, what in ((["--trials-per-object", "2", "--seed", "7"], "seed 0, now 7"),
                        (["--trials-per-object", "1"], "trials_per_object 2, now 1 (fewer)")):
        assert main(again + extra) == 2
        assert what in capsys.readouterr().err
    assert json.loads((out / "report.json").read_text()) == r2


def test_bad_input_exits_2(tmp_path, capsys, untrained):
    assert main(["--model", str(tmp_path / "none.pt"), "--out", str(tmp_path)]) == 2
    assert "none.pt not found" in capsys.readouterr().err
    assert main(["--objects", "set99", "--model", str(untrained), "--out", str(tmp_path)]) == 2
    assert "unknown object set 'set99'" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("driver: [1, 2\n")
    assert main(["--config", str(bad), "--model", str(untrained), "--out", str(tmp_path)]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    bad.write_text("driver: {type: sim}\n")
    assert main(["--config", str(bad), "--model", str(untrained), "--out", str(tmp_path)]) == 2
    assert "missing key 'camera'" in capsys.readouterr().err
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    assert main(["--model", str(junk), "--out", str(tmp_path)]) == 2
    assert "junk.pt" in capsys.readouterr().err
    sym = tmp_path / "sym.yaml"
    sym.write_text((paths.CONFIGS_DIR / "sim.yaml").read_text().replace("type: sim", "type: sym", 1)
                   .replace("../", f"{paths.ROOT}/"))
    assert main(["--config", str(sym), "--model", str(untrained), "--out", str(tmp_path)]) == 2
    assert "unknown driver type 'sym'" in capsys.readouterr().err
    assert main(["--model", str(untrained), "--out", str(junk)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_full_attempt_with_the_shipped_model_succeeds(tmp_path):
    assert DEFAULT_MODEL.is_file(), f"the shipped checkpoint {DEFAULT_MODEL} is missing"
    objs = tmp_path / "cube.yaml"
    cube = load_object_set("set1").get("toy_cube")
    objs.write_text(f"name: easy\nobjects:\n  - {{name: toy_cube, urdf: {cube.urdf}, mass: 0.03, friction: 0.9}}\n")
    out = tmp_path / "run"
    assert main(["--objects", str(objs), "--trials-per-object", "1", "--seed", "1", "--out", str(out)]) == 0
    r = json.loads((out / "report.json").read_text())
    assert r["attempts"][0]["outcome"] == "success", r["attempts"][0]["message"]
    # The twin tracks how near the arm came to the camera's housing; at the design mount it
    # keeps well clear (python -m twin.faults requires 20 mm).
    assert r["min_camera_clearance_mm"] == r["attempts"][0]["camera_clearance_mm"] > 20.0


def placed_top(w, spec, xy, yaw):
    """Place ``spec`` at ``xy`` (m) with ``yaw`` (rad), let it settle, and return the centre of its
    top face (base frame, m)."""
    w.add_object(spec, xy, yaw)
    w.settle()
    T = w.object_pose(spec.name)
    _, hi = w.client.getAABB(w.objects[spec.name].body)
    return np.array([T[0, 3], T[1, 3], hi[2] - w.T_world_base[2, 3]])


class ScriptedDetector:
    """Proposes one fixed grasp, given in the base frame, whatever the frame shows."""

    name, k, bf16, object_side = "scripted", None, False, None

    def __init__(self, centre, yaw, opening):
        self.centre, self.yaw, self.opening = np.asarray(centre, float), yaw, opening
        self.calls = 0

    def detect(self, frame, support=None):
        from twin.perception.preprocess import CropBox
        from twin.perception.detector import Detection

        self.calls += 1
        rect = table_to_image_grasp(self.centre, self.yaw, self.opening, frame.intrinsics,
                                    frame.T_base_camera).with_quality(0.9)
        box = CropBox(0, 0, min(frame.rgb.shape[:2]))
        return Detection([rect], [rect], np.zeros((4, 224, 224), np.float32), box, np.eye(3),
                         {"preprocess": 0.0, "network": 0.0, "decode": 0.0, "total": 0.0})


@pytest.mark.parametrize("guard", [DEFAULT_GUARD_FORCE, pytest.param(None, marks=pytest.mark.slow)])
def test_blocked_descent_is_reported_blocked_not_a_fault(setup_config, guard):
    """A grasp centred 12 mm off the axis of an upright spice jar (made heavy, so that it cannot be
    pushed aside) puts one finger on its top: the guarded descent stops on contact, at most 10 N
    above the guard (25 N at most by default), and the executive retreats and reports the attempt
    blocked.  Unguarded, the descent ends short of the grasp pose, and that is reported blocked too,
    instead of planning the lift from where the arm is not (which the safety layer refuses)."""
    import dataclasses

    from twin.drivers import create_driver
    from twin.executive import ExecutiveConfig, GraspExecutive
    from twin.trial import TwinJudge

    jar = dataclasses.replace(load_object_set("set1").get("spice_jar"), mass=3.0, friction=1.0)
    from twin.config import SceneConfig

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
    from twin.config import SceneConfig
    from twin.drivers import create_driver
    from twin.executive import ExecutiveConfig, GraspExecutive
    from twin.trial import TwinJudge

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
            assert abs(touch["contact_mm"]) > 20.0, touch
            assert np.sign(touch["shift_mm"]) == np.sign(touch["contact_mm"]), touch
            assert 8.0 < abs(touch["shift_mm"]) < 16.0, touch
            assert r.details.blocked_force_n <= DEFAULT_GUARD_FORCE + 10.0


@pytest.mark.parametrize("offset, expected", [(0.012, "moved"), pytest.param(0.0, "as is", marks=pytest.mark.slow)])
def test_the_finger_check_centres_a_grasp_whose_finger_would_land_on_the_object(setup_config, offset, expected):
    """The spice jar upright: a grasp 12 mm off its axis has a finger over the jar's top, and the
    finger check (on by default) moves it back over the jar before the guarded descent, which then
    is not blocked; a centred grasp goes as it is."""
    from twin.drivers import create_driver
    from twin.executive import ExecutiveConfig, GraspExecutive
    from twin.config import SceneConfig
    from twin.trial import TwinJudge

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
                assert moved is not None and abs(moved["shift_mm"]) >= 5.0, moved
                assert abs(r.grasp_base.x - top[0]) < 0.005
            else:
                # Centred: as it is, or nudged by a millimetre or two where the depth's edge of the
                # jar stands closer to a pad than the 2.5 mm the check calls comfortable.
                assert moved is None or (abs(moved["shift_mm"]) <= 2.0 and moved["turn_deg"] == 0.0), moved
                assert abs(r.grasp_base.x - top[0]) < 0.003


def test_no_clear_grasp_when_every_candidate_s_finger_would_land_on_the_object(setup_config):
    """A grasp across the long side of a soap bar lying flat (85 mm, more than the 46 mm the
    gripper opens) has both fingers over the bar's top: nothing within 10 mm and 45 degrees clears
    them, so the planner turns it a quarter, across the bar's 40 mm.  Where a grasp failed that way
    before, the attempt ends ``no_clear_grasp`` before any motion."""
    import math

    from twin.drivers import create_driver
    from twin.executive import AttemptResult, BaseGrasp, ExecutiveConfig, GraspExecutive
    from twin.outcomes import Outcome
    from twin.trial import TwinJudge

    soap = load_object_set("set1").get("soap_bar")
    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, soap, (0.65, -0.20), 0.0)     # long side along base x
            det = ScriptedDetector(top, 0.0, 0.09)            # closing along x: across 85 mm
            with GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace,
                                config=ExecutiveConfig()) as ex:
                plan, _ = ex.plan(*ex.perceive())
                assert plan is not None and plan.moved["fingers_blocked"], plan and plan.moved
                assert abs(math.cos(plan.yaw)) < math.sin(math.radians(20.0)), math.degrees(plan.yaw)
                p = plan.grasp.position
                ex.remember_failure(AttemptResult(Outcome.SLIPPED, grasp_base=BaseGrasp(
                    float(p[0]), float(p[1]), float(p[2]), math.degrees(plan.yaw), 0.04, float(p[2]))))
                r = ex.attempt(TwinJudge(w, "soap_bar"))
            assert r.outcome == "no_clear_grasp", r.message
            assert "fingers not clear" in r.message and not r.details.motions


def test_lift_after_a_slightly_short_descent_starts_where_the_arm_is(setup_config):
    """A descent that ends a little short of the grasp pose (within the start tolerance, as when a
    finger presses an object's rim) must not lift along the lift planned from the grasp pose: its
    first setpoint would be a faster step than the joint limits allow, and the safety layer stops
    the arm.  The executive lifts straight up from the measured joints instead."""
    from twin.drivers import create_driver
    from twin.executive import ExecutiveConfig, GraspExecutive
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
            planned = ex._line(T[:3, 3], T[:3, 3] + [0, 0, 0.15], 0.0, q_grasp)
            with pytest.raises(SafetyError, match="jumps"):
                d.execute_trajectory(arm, plan_path(cfg, planned, ex.speed_scale))
            lift = ex._lift_from_here(0.0)
            assert lift is not None and np.array_equal(lift.positions[0], d.joint_positions(arm))
            z0 = d.tcp_pose(arm)[2, 3]
            d.execute_trajectory(arm, lift)
            assert d.tcp_pose(arm)[2, 3] - z0 == pytest.approx(ex.config.lift_height, abs=0.01)


def test_after_an_error_the_arm_goes_back_and_a_lift_out_of_the_box_is_not_planned(setup_config):
    """A motion refused halfway through an attempt leaves the arm at neutral with the gripper
    open, so the next attempt starts from there; a grasp whose lift would leave the workspace is
    rejected while planning, before anything moves."""
    from twin.drivers import create_driver
    from twin.executive import ExecutiveConfig, GraspExecutive
    from twin.safety import SafetyError, Workspace
    from twin.trial import TwinJudge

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


def test_the_touches_say_how_far_the_camera_had_the_objects_off():
    """Touches on closing directions that span the table give the objects' offset by least
    squares; touches all along one direction give none."""
    from twin.trial import touch_summary

    off = np.array([3.0, -5.0])
    axes = [0.0, 40.0, 95.0, 150.0, -60.0]
    touched = [{"success": i != 2, "details": {"touches": [
        {"peak_n": 15.0, "axis_deg": a, "error_mm": float(off @ [np.cos(np.radians(a)), np.sin(np.radians(a))]),
         "shift_mm": 4.0}]}} for i, a in enumerate(axes)]
    s = touch_summary(touched)
    assert s["attempts"] == 5 and s["touches"] == 5 and s["re_aimed"] == 5 and s["succeeded"] == 4
    assert s["object_offset_mm"] == pytest.approx(off.tolist(), abs=0.11) and s["offset_rms_mm"] <= 0.1
    one_way = [{"success": True, "details": {"touches": [{"axis_deg": a, "error_mm": 4.0, "shift_mm": 4.0}]}}
               for a in (10.0, 12.0, 9.0, 190.0)]
    assert touch_summary(one_way)["re_aimed"] == 4 and "object_offset_mm" not in touch_summary(one_way)
    assert "object_offset_mm" in touch_summary(one_way + touched)


def test_a_remembered_failure_is_not_tried_again(setup_config):
    """Clutter removal remembers a round's failed grasps: the same candidate (its closing
    direction either way round) is not tried again until the executive forgets.  The toy cube
    held across its other way clears the fingers in the frame, so that is tried instead; once
    that failed too, the candidate is skipped with a reason."""
    import math

    from twin.drivers import create_driver
    from twin.executive import FAILED_BEFORE, AttemptResult, BaseGrasp, GraspExecutive
    from twin.outcomes import Outcome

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
                assert turned is not None and turned.moved["failed_before"]
                quarter = abs((turned.yaw - plan.yaw + math.pi / 2) % math.pi - math.pi / 2)
                assert abs(quarter - math.pi / 2) <= math.radians(45.0) + 1e-9, math.degrees(quarter)
                q = turned.grasp.position
                ex.remember_failure(AttemptResult(Outcome.NO_CONTACT, grasp_base=BaseGrasp(
                    float(q[0]), float(q[1]), float(q[2]), math.degrees(turned.yaw), 0.04, float(q[2]))))
                again, reasons = ex.plan(frame, detection)
                assert again is None and FAILED_BEFORE in reasons[0], reasons
                ex.forget()
                assert ex.plan(frame, detection)[0] is not None


def test_a_descent_that_pushed_the_object_away_looks_again(setup_config):
    """The descent pushed something below the guard and the fingers closed on nothing: the
    object has moved, so the executive captures a fresh frame and tries its best candidate,
    once; a miss without such a push is reported as it is."""
    from twin.drivers import create_driver
    from twin.executive import GraspExecutive
    from twin.outcomes import Outcome
    from twin.trial import TwinJudge

    jar = load_object_set("set1").get("spice_jar")
    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, jar, (0.65, -0.20), 0.0)
            for pushed, looks in ((6.9, 2), (None, 1)):
                det = ScriptedDetector(top, 0.0, 0.046)
                with GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace) as ex:
                    executed = []

                    def execute(plan, judge, details, pushed=pushed):
                        executed.append(plan)
                        if len(executed) == 1:
                            details.pushed_n = pushed
                            return Outcome.NO_CONTACT, "the fingers closed on nothing"
                        return Outcome.SUCCESS, "held"

                    ex._execute = execute
                    r = ex.attempt(TwinJudge(w, "spice_jar"))
                assert det.calls == looks and len(executed) == looks
                if pushed:
                    assert executed[1].frame is not executed[0].frame
                    assert r.details.next_candidate == {"index": 0, "looked_again": True}
                    assert r.outcome == "success", r.message
                else:
                    assert r.details.next_candidate is None and r.outcome == "no_contact"


def test_both_fingers_touched_means_the_object_does_not_fit_this_way():
    """Tip touches on both sides (23-41 mm out) send the executive to the frame's next
    candidate; one side, a touch between the pads or a neighbour beyond the tip do not."""
    import types

    from twin.executive import AttemptDetails, GraspExecutive
    from twin.finger_clearance import FingerGeometry

    ex = types.SimpleNamespace(fingers=FingerGeometry(gap_open=0.046))

    def both(*contacts):
        return GraspExecutive._both_fingers_touched(ex, AttemptDetails(touches=[
            {"peak_n": 15.0, "contact_mm": c} for c in contacts] + [{"peak_n": 15.0, "why_not": "sideways"}]))

    assert both(24.0, -26.3) and both(-23.5, 40.0, 25.0)
    assert not both(24.0, 30.0) and not both(24.0, -9.0) and not both(-24.0, 42.5) and not both()


def test_both_tips_blocked_with_no_other_candidate_looks_again(setup_config):
    """Both fingers' tips touched and the descent is still stopped: with no other candidate in the
    frame (the scripted detector has one), the touches may have pushed the object, so the
    executive captures a fresh frame and tries its best candidate, once."""
    from twin.drivers import create_driver
    from twin.executive import ExecutiveConfig, GraspExecutive
    from twin.outcomes import Outcome
    from twin.trial import TwinJudge

    jar = load_object_set("set1").get("spice_jar")
    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        with d:
            top = placed_top(w, jar, (0.65, -0.20), 0.0)
            det = ScriptedDetector(top, 0.0, 0.046)
            with GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace,
                                config=ExecutiveConfig(finger_check=False)) as ex:
                executed = []

                def execute(plan, judge, details):
                    executed.append(plan)
                    if len(executed) == 1:
                        details.touches = [{"peak_n": 15.1, "contact_mm": 22.5}, {"peak_n": 15.0, "contact_mm": -26.1}]
                        return Outcome.BLOCKED, "the descent stopped on contact"
                    return Outcome.SUCCESS, "held"

                ex._execute = execute
                r = ex.attempt(TwinJudge(w, "spice_jar"))
    assert det.calls == 2 and len(executed) == 2 and executed[1].frame is not executed[0].frame
    assert r.details.next_candidate == {"index": 0, "looked_again": True}
    assert r.outcome == "success", r.message

