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
from twin.executive import FAILED_BEFORE, AttemptResult, BaseGrasp, ExecutiveConfig, GraspExecutive, RejectReason
from twin.objects import load_object_set
from twin.outcomes import Outcome
from twin.sim.stage import TwinJudge
from twin.sim.world import World

from scripted import ScriptedDetector, placed_top


@pytest.mark.parametrize("guard", [DEFAULT_GUARD_FORCE, pytest.param(None, marks=pytest.mark.slow)])
def test_blocked_descent_is_reported_blocked_not_a_fault(setup_config, guard):
    """A grasp centred 12 mm off the axis of an upright spice jar (made heavy, so that it cannot be
    pushed aside) puts one finger on its top (the recoveries given no budget: no re-aim, no
    second try): the guarded descent stops on contact, at most 10 N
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
                                config=ExecutiveConfig(guard_force=guard, finger_check=False, touch_retries=0,
                                                      second_tries=0))
            d.gripper_calibrate(setup_config.driver.arm)
            with ex:
                r = ex.attempt(TwinJudge(w, "spice_jar"))
            assert det.calls == 1
            assert r.outcome == "blocked", r.message
            descent = next(m for m in r.details.motions if m.motion == "descent")
            if guard is not None:
                assert "stopped on contact" in r.message and descent.stopped_by_contact
                assert r.details.blocked_force_n == descent.peak_force_n
                # as read: through the wrench's noise (3 sigma of it on top; none in the ideal twin)
                slack = 3 * d.wrench_noise(setup_config.driver.arm).force
                assert 0 < r.details.blocked_force_n <= min(guard + 10.0, 25.0) + slack
            else:
                assert "descent was blocked" in r.message and not descent.stopped_by_contact
            # It retreated to neutral with the gripper open, and the arm still takes commands.
            q = d.joint_positions(setup_config.driver.arm)
            neutral = np.array(d.arm_config(setup_config.driver.arm).neutral)
            assert np.max(np.abs(q - neutral)) < 0.05


def test_a_descent_stopped_by_one_finger_is_re_aimed_from_the_wrench(setup_config):
    """``TouchReAim``.  The finger check off, a grasp 12 mm off the spice jar's axis puts one
    finger on its top: the guarded descent stops there, the wrench says which finger touched and
    where, and the executive moves the grasp back over the jar (within 3 mm of its axis, and
    within what the wrench's noise lets a touch say: ``TouchNote.spread``), descends again
    without a stop and closes on the jar, not beside it."""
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
            assert r.details.gap_after_close_m > 0.03, r.message      # closed on the jar, not beside it
            assert "between the fingers" in r.message, r.message
            descents = [m for m in r.details.motions if m.motion == "descent"]
            touches = r.details.touches
            # each touch re-aimed, the last descent not stopped (a noisy first reading may take two)
            assert 1 <= len(touches) <= 2 and all(t.re_aimed for t in touches), touches
            assert len(descents) == len(touches) + 1 and not descents[-1].stopped_by_contact
            assert all(m.stopped_by_contact for m in descents[:-1])
            assert [m.motion for m in r.details.motions].count("up from the touch") == len(touches)
            touch = touches[0]
            # The finger on the jar's side touched, on its tip (within the noise of its pad's inner
            # face, 23 mm from the TCP), and the grasp moved toward that finger by about the 12 mm
            # it was off, as far as the wrench lets the touch say.
            assert abs(touch.contact) + touch.spread > 0.020, touch
            assert all(np.sign(t.shift) == np.sign(touch.contact) for t in touches), touches
            moved = sum(t.shift for t in touches)
            assert abs(abs(moved) - 0.012) < 0.004 + touch.spread, touches
            near = 0.003 + touches[-1].spread / 2
            assert abs(r.grasp_base.x - top[0]) < near and abs(r.grasp_base.y - top[1]) < near, r.grasp_base
            assert r.details.blocked_force_n <= DEFAULT_GUARD_FORCE + 10.0
            assert r.to_dict()["details"]["touches"][0]["shift_mm"] == round(touch.shift * 1e3, 1)
            # Re-aimed at the touch, before any close: the one close is the attempt's first.
            assert r.details.closes == 1 and r.first_close_success == r.success


def _calibrated_off(setup_config, tmp_path, dx):
    """The setup with the executive's camera pose ``dx`` m off in base x (a hand-eye error): the
    twin renders from the true pose, the frames carry the wrong one."""
    from twin import paths
    from twin.config import SetupConfig

    cal = (paths.ROOT / "calibration" / "T_base_camera.yaml").read_text()
    (tmp_path / "off.yaml").write_text(cal.replace("translation: [0.25, 0.04, 0.45]",
                                                   f"translation: [{0.25 + dx}, 0.04, 0.45]"))
    text = (paths.CONFIGS_DIR / "sim.yaml").read_text().replace("../", f"{paths.ROOT}/")
    text = text.replace(f"extrinsics: {paths.ROOT}/calibration/T_base_camera.yaml",
                        f"extrinsics: {tmp_path}/off.yaml\n  true_extrinsics: {paths.ROOT}/calibration/T_base_camera.yaml")
    (tmp_path / "off_setup.yaml").write_text(text)
    return SetupConfig.from_yaml(tmp_path / "off_setup.yaml")


# Slow (the default run re-aims from a touch in the test above, and drives a calibration error
# through the touch in the quarter-turn test below): TouchReAim with the error where it arises.
@pytest.mark.slow
def test_a_calibration_error_is_felt_by_the_touch_and_re_aimed(setup_config, tmp_path):
    """``TouchReAim`` as the robot meets it: the camera pose 12 mm off, the frame shows the jar
    12 mm from where it is; the finger check finds the grasp clear in the frame, a tip lands on the
    jar's top, and the touches measure the error (within 3 mm of the 12 mm, as far as the wrench's
    noise lets them: ``TouchNote.spread``) and move the grasp by it, toward the jar each time,
    within the ``touch_retries`` re-aims."""
    setup = _calibrated_off(setup_config, tmp_path, 0.012)
    from scripted import PoseDetector

    jar = load_object_set("set1").get("spice_jar")
    with World(setup.robot, setup.scene) as w:
        d = create_driver(setup, world=w)
        with d:
            top = placed_top(w, jar, (0.65, -0.20), 0.0)
            det = PoseDetector(w, "spice_jar", [(0.0, 0.0, 0.0, 0.046)], T_true=setup.true_extrinsics().matrix)
            with GraspExecutive(d, det, setup.driver.arm, w.table_top_z, setup.workspace,
                                config=ExecutiveConfig.from_settings(setup.executive)) as ex:
                d.gripper_calibrate(setup.driver.arm)
                r = ex.attempt(TwinJudge(w, "spice_jar"))
    touches = [t for t in r.details.touches if t.re_aimed]
    assert touches and touches == r.details.touches[:len(touches)], r.details.touches
    assert len(r.details.touches) <= setup.executive.touch_retries + 1
    touch = touches[0]
    assert touch.error is not None, touch
    # the closing direction is base x either way round: the error along it is the 12 mm, as far as
    # the wrench's noise lets the touches say (the spread: 2 sigma of the contact point; none in
    # the ideal twin); every move toward the jar
    assert all(np.sign(t.shift) == np.sign(touch.shift) for t in touches), touches
    moved = sum(t.shift for t in touches)
    assert abs(abs(moved) - 0.012) < 0.003 + touch.spread, touches
    assert abs(r.grasp_base.x - top[0]) < 0.004 + touches[-1].spread / 2, (r.grasp_base, top)
    assert r.details.gap_after_close_m > 0.03, r.message


@pytest.fixture(scope="module")
def jar_twin(setup_config):
    """One twin for the tests that touch the heavy spice jar: (world, driver)."""
    jar = dataclasses.replace(load_object_set("set1").get("spice_jar"), mass=3.0, friction=1.0)
    with World(setup_config.robot, SceneConfig(finger_stiffness=3e4)) as w:
        d = create_driver(setup_config, world=w)
        with d:
            d.gripper_calibrate(setup_config.driver.arm)
            w.jar_top = placed_top(w, jar, (0.65, -0.20), 0.0)
            yield w, d


def _touched(setup_config, jar_twin, offset=0.012, **config):
    """A real guarded descent onto the heavy jar's top, ``offset`` m off its axis (the finger
    check off): the executive, the plan, the attempt's history and what the wrench said at the
    stop (None where the descent did not stop)."""
    from scripted import PoseDetector
    from twin.executive import AttemptDetails, History

    w, d = jar_twin
    det = PoseDetector(w, "spice_jar", [(offset, 0.0, 0.0, 0.046), (0.0, 0.0, math.pi / 2, 0.046)])
    ex = GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace,
                        config=ExecutiveConfig(finger_check=False, **config))
    frame, detection = ex.perceive()
    plan, _ = ex.plan(frame, detection)
    details = ex.details = AttemptDetails()
    ex.motions.run(plan.approach, "approach", details)
    history = History(frame, detection, details, plan, plan)
    if not offset:
        return ex, plan, history, None
    stop = ex.motions.run(plan.descent, "descent", details, stop_force=ex.config.guard_force)
    assert stop.stopped_by_contact, "the descent must stop on the jar's top"
    d.stop(ex.arm)
    return ex, plan, history, ex.read_touch(plan, stop, details)


def _axis_shift(a, b, yaw):
    return float((b.grasp.position - a.grasp.position)[:2] @ [math.cos(yaw), math.sin(yaw)])


def test_the_other_tip_touching_after_a_re_aim_centres_between_the_two_edges(setup_config, jar_twin):
    """``CentreBetweenTouches``: the tip that touched now is on the other side of the last one,
    which re-aimed the grasp: both edges are known and the grasp goes to the middle between them
    (``centre_between_touches``), from above the touch, instead of a plain re-aim."""
    from twin.executive import CentreBetweenTouches, PassOutcome, TouchNote, TouchReAim
    from twin.finger_clearance import centre_between_touches

    ex, plan, history, reading = _touched(setup_config, jar_twin)
    with ex:
        out = PassOutcome(Outcome.BLOCKED, "stopped", touch=reading)
        a = reading.contact
        assert a is not None and ex.fingers.touched(a) == "tip"
        centring = CentreBetweenTouches()
        assert not centring.applies(out, history, ex)         # the first touch of this candidate
        last = TouchNote(15.0, axis=plan.seen.yaw)
        last.set_contact(-a)
        last.set_error(0.004)
        last.set_shift(-0.006)
        history.details.touches.insert(0, last)                # as if the other tip had touched before
        assert centring.applies(out, history, ex) and TouchReAim().applies(out, history, ex)
        again = centring.next_plan(out, history, ex)
    assert again is not None and reading.note.between_touches and reading.note.re_aimed
    want = centre_between_touches(a, last.contact, last.shift)
    assert reading.note.shift == pytest.approx(want, abs=1e-4)
    assert _axis_shift(plan, again, plan.seen.yaw) == pytest.approx(want, abs=1e-6)
    assert history.details.motions[-1].motion == "up from the touch"
    assert jar_twin[1].tcp_pose(ex.arm)[2, 3] > jar_twin[0].jar_top[2] + ex.config.min_clearance - 0.01
    ex.motions.retreat()


def test_a_push_from_the_side_moves_along_it_and_half_way_back_after_one_the_other_way(setup_config, jar_twin):
    """``SidePush``: a push along the closing direction moves the grasp along it by at most half a
    tip (``side_shift``); after a push the other way that re-aimed, half way back.  (The arm waits
    above a grasp centred on the jar, so the frame leaves room both ways; the pushes are given.)"""
    from twin.executive import PassOutcome, SidePush, TouchNote, TouchReading
    from twin.finger_clearance import side_shift

    ex, plan, history, _ = _touched(setup_config, jar_twin, offset=0.0)
    push = SidePush()
    with ex:
        first = TouchNote(15.0, side_push=9.0, axis=plan.seen.yaw)
        history.details.touches = [first]
        out = PassOutcome(Outcome.BLOCKED, "stopped", touch=TouchReading(first, push=9.0))
        assert push.applies(out, history, ex)
        step = side_shift(plan.frame, plan.seen, ex.fingers, plan.table_here, 9.0).shift
        again = push.next_plan(out, history, ex)
        assert again is not None and 0 < step <= ex.fingers.tip_size / 2
        assert first.shift == pytest.approx(step, abs=1e-4) and not first.between_pushes
        assert _axis_shift(plan, again, plan.seen.yaw) == pytest.approx(step, abs=1e-6)
        assert history.details.motions[-1].motion == "up from the touch"
        # pushed back the other way on the next descent: half way back
        back = TouchNote(15.0, side_push=-9.0, axis=plan.seen.yaw)
        history.details.touches.append(back)
        history.last_plan = again
        third = push.next_plan(PassOutcome(Outcome.BLOCKED, "stopped", touch=TouchReading(back, push=-9.0)),
                               history, ex)
        assert third is not None and back.between_pushes, back
        assert back.shift == pytest.approx(-0.5 * first.shift, abs=1e-4)
        assert _axis_shift(again, third, plan.seen.yaw) == pytest.approx(-0.5 * step, abs=2e-4)
        ex.motions.retreat()


def test_the_re_aim_budget_and_switches_are_said_in_the_touch_note(setup_config, jar_twin):
    """No re-aims left (``touch_retries``), or the re-aim for such a touch switched off: the
    loop says so in the touch's note and makes no plan (the attempt then retreats, blocked)."""
    from twin.config import RecoverySettings
    from twin.executive import PassOutcome

    for config, why in (({"touch_retries": 0}, "no re-aims left (touch_retries 0)"),
                        ({"recoveries": RecoverySettings(touch_reaim=False, centring=False)},
                         "centring, touch_reaim off")):
        ex, plan, history, reading = _touched(setup_config, jar_twin, **config)
        with ex:
            assert ex.recoveries.re_aim(PassOutcome(Outcome.BLOCKED, "stopped", touch=reading), history) is None
            assert why in reading.note.why_not and not reading.note.re_aimed
            ex.motions.retreat()


def test_both_fingers_touched_tries_the_frame_s_next_candidate_within_the_budget(setup_config, jar_twin):
    """``TryNextCandidate``: with a tip's touch on each side the object does not fit this way;
    the frame's next candidate (here the same jar across the other way) is planned from neutral,
    and said in ``details.next_candidate``; with ``second_tries`` 0 nothing more is tried.  One
    side touched twice, or a touch between the pads, is not both fingers."""
    from twin.executive import NextCandidate, PassOutcome, TouchNote

    ex, plan, history, reading = _touched(setup_config, jar_twin)
    with ex:
        ex.motions.retreat()
        out = PassOutcome(Outcome.BLOCKED, "stopped")
        a = reading.contact
        assert not history.both_fingers_touched(ex.fingers)
        other = TouchNote(15.0)
        other.set_contact(-a)
        history.details.touches.append(other)
        assert history.both_fingers_touched(ex.fingers)
        again = ex.recoveries.second_try(out, history)
        assert again is not None and again.index == 1 and history.details.next_candidate == NextCandidate(1)
        assert history.candidate is again and history.second_tries == 1
        assert history.touches_before == len(history.details.touches)
        assert ex.recoveries.second_try(out, history) is None          # the budget is spent
    between = TouchNote(15.0)
    between.set_contact(0.004)
    same = TouchNote(15.0)
    same.set_contact(a * 1.1)
    history.details.touches = [reading.note, same, between]
    assert not history.both_fingers_touched(ex.fingers)


def test_a_touch_not_re_aimed_from_tries_the_next_candidate_then_a_fresh_look(setup_config, jar_twin):
    """A touch the wrench cannot place (here: the note says the noise is too wide for it, as the
    Baxter profile's wrench says of a light touch) leaves nothing to re-aim: ``History.stuck``,
    and the frame's next candidate is tried.  With that switched off, a fresh look, whose
    candidate at the stuck grasp is not tried as proposed (its next one is), and the failure
    memory is as it was afterwards."""
    from twin.config import RecoverySettings
    from twin.executive import NextCandidate, PassOutcome

    for next_on in (True, False):
        ex, plan, history, reading = _touched(setup_config, jar_twin,
                                              recoveries=RecoverySettings(next_candidate=next_on))
        with ex:
            reading.note.why_not = "the wrench's noise puts the touch within +-18 mm: not re-aimed from it"
            out = PassOutcome(Outcome.BLOCKED, "stopped", touch=reading)
            assert ex.recoveries.re_aim(out, history) is None
            ex.motions.retreat()
            assert not history.both_fingers_touched(ex.fingers) and history.stuck(out, ex.fingers)
            again = ex.recoveries.second_try(out, history)
            assert again is not None and again.index == 1, history.details.next_candidate
            assert history.details.next_candidate == NextCandidate(1, looked_again=not next_on)
            assert ex.memory.failed == []
    # a touch that was re-aimed from is not stuck; a blocked close without touches is not either
    reading.note.why_not = None
    reading.note.set_shift(0.01)
    assert not history.stuck(PassOutcome(Outcome.BLOCKED, "stopped", touch=reading), ex.fingers)
    history.touches_before = len(history.details.touches)
    assert not history.stuck(PassOutcome(Outcome.BLOCKED, "the close stopped on contact"), ex.fingers)


def test_a_descent_that_pushed_the_object_away_looks_again(setup_config):
    """``LookAgain`` (``TurnAfterEmptyClose``, asked first, switched off): a light cube under the outside of one finger is pushed along the table below
    the guard and the fingers close on nothing; the object has moved, so a fresh frame is taken
    and its best candidate (where the cube is now) tried, once: two closes, so whatever the
    second one did, no success on the first close.  Switched off, the attempt ends as it was,
    after its one close."""
    from scripted import PoseDetector
    from twin.config import RecoverySettings

    cube = dataclasses.replace(load_object_set("set1").get("toy_cube"), mass=0.01)
    with World(setup_config.robot, setup_config.scene) as w:
        d = create_driver(setup_config, world=w)
        with d:
            d.gripper_calibrate(setup_config.driver.arm)
            for look in (True, False):
                w.remove_objects()
                start = placed_top(w, cube, (0.65, -0.20), 0.0)
                det = PoseDetector(w, "toy_cube", [(0.035, 0.0, 0.0, 0.046)], [(0.0, 0.0, 0.0, 0.046)])
                config = ExecutiveConfig(finger_check=False,
                                         recoveries=RecoverySettings(look_again=look, turn_after_empty_close=False))
                with GraspExecutive(d, det, setup_config.driver.arm, w.table_top_z, setup_config.workspace,
                                    config=config) as ex:
                    r = ex.attempt(TwinJudge(w, "toy_cube"))
                descents = [m for m in r.details.motions if m.motion == "descent"]
                assert r.details.pushed_n is not None and r.details.pushed_n >= ex.config.touch_force, r.message
                assert not descents[0].stopped_by_contact
                if look:
                    assert det.calls == 2 and len(descents) == 2
                    assert r.details.next_candidate.to_dict() == {"index": 0, "looked_again": True}
                    moved_to = det.top()
                    assert np.linalg.norm(moved_to[:2] - start[:2]) > 2e-4      # it was pushed
                    assert r.details.gap_after_close_m > 0.02, r.message        # the second close found it
                    assert r.details.closes == 2 and not r.first_close_success
                    assert r.to_dict()["first_close_success"] is False
                else:
                    assert det.calls == 1 and len(descents) == 1 and r.details.next_candidate is None
                    assert r.outcome == "no_contact", r.message
                    assert r.details.closes == 1 and not r.first_close_success


@pytest.mark.parametrize("turn", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_an_empty_close_with_no_touch_looks_again_with_the_grasp_turned_a_quarter(setup_config, tmp_path, turn):
    """``TurnAfterEmptyClose`` as a calibration error makes it: the camera pose 28 mm off in base
    x, every frame's grasp closing along base y, so the error lies across the closing direction:
    the pads come down beside the jar, no tip on its top, and close on nothing.  A fresh frame;
    its candidate, at the failed grasp and its yaw (within ``EMPTY_CLOSE_RADIUS`` and
    ``avoid_turn``), is not tried as proposed but turned a quarter (closing along base x: the
    error now along the closing direction, where a tip lands on the jar's top and the touch
    re-aims).  Switched off, every close is along base y and fails."""
    from scripted import PoseDetector
    from twin.config import RecoverySettings

    setup = _calibrated_off(setup_config, tmp_path, 0.028)
    jar = load_object_set("set1").get("spice_jar")
    with World(setup.robot, setup.scene) as w:
        d = create_driver(setup, world=w)
        with d:
            d.gripper_calibrate(setup.driver.arm)
            placed_top(w, jar, (0.65, -0.20), 0.0)
            det = PoseDetector(w, "spice_jar", [(0.0, 0.0, math.pi / 2, 0.046)], T_true=setup.true_extrinsics().matrix)
            config = ExecutiveConfig.from_settings(setup.executive)
            config = dataclasses.replace(config, recoveries=RecoverySettings(turn_after_empty_close=turn))
            with GraspExecutive(d, det, setup.driver.arm, w.table_top_z, setup.workspace, config=config) as ex:
                r = ex.attempt(TwinJudge(w, "spice_jar"))
    descents = [m for m in r.details.motions if m.motion == "descent"]
    assert not descents[0].stopped_by_contact, r.details.motions        # no touch on the first way down
    if not turn:
        # (the pads may graze the jar's flank: ``LookAgain`` then retries a fresh frame as proposed)
        assert r.outcome == "no_contact", r.message
        again = r.details.next_candidate
        assert again is None or "turned" not in again.to_dict(), again
        assert abs(math.cos(math.radians(r.grasp_base.yaw_deg))) < math.sin(math.radians(20)), r.grasp_base
        return
    assert det.calls == 2 and r.details.closes == 2, r.message           # a fresh frame, a second close
    assert r.details.next_candidate.to_dict() == {"index": 0, "looked_again": True, "turned": True}
    # the grasp carried out last closes along base x, a quarter from the proposed base y
    assert abs(math.cos(math.radians(r.grasp_base.yaw_deg))) > math.cos(math.radians(20)), r.grasp_base
    assert any(t.re_aimed for t in r.details.touches or []), r.details.touches
    assert not r.first_close_success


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
            # from the joints as read (each read carries the encoders' noise, 0.4 mrad)
            assert lift is not None and np.allclose(lift.positions[0], d.joint_positions(arm), atol=3e-3)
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


# ------------------------------------------------------------------ the shake, the hold, the closes
#: The executive of the shake tests: no finger check and no guard (a cube square under the
#: fingers needs neither), so that an attempt costs seconds.
QUICK = {"finger_check": False, "guard_force": None}


@pytest.fixture(scope="module")
def cube_twin(setup_config):
    """One twin for the attempts on the toy cube: (world, driver)."""
    with World(setup_config.robot, setup_config.scene) as w:
        d = create_driver(setup_config, world=w)
        with d:
            d.gripper_calibrate(setup_config.driver.arm)
            yield w, d


def _cube_attempt(setup_config, cube_twin, before_run=None, **config):
    """One attempt on the toy cube, alone on the table and square under the fingers (with its
    rest height taken after settling, as ``TwinStage`` does): the executive's config is
    ``QUICK`` with ``config`` on top (a key ``cube`` holds changes to the cube's spec);
    ``before_run(motion, world)`` is called before each motion the attempt runs."""
    w, d = cube_twin
    cube = dataclasses.replace(load_object_set("set1").get("toy_cube"), **config.pop("cube", {}))
    w.remove_objects()
    top = placed_top(w, cube, (0.65, -0.20), 0.0)
    w.objects[cube.name].rest_z = float(w.object_pose(cube.name)[2, 3])
    with GraspExecutive(d, ScriptedDetector(top, 0.0, 0.046), setup_config.driver.arm, w.table_top_z,
                        setup_config.workspace, config=ExecutiveConfig(**{**QUICK, **config})) as ex:
        if before_run is not None:
            run = ex.motions.run

            def announced(traj, what, details, stop_force=None):
                before_run(what, w)
                return run(traj, what, details, stop_force=stop_force)

            ex.motions.run = announced
        return ex.attempt(TwinJudge(w, cube.name))


def test_a_held_object_survives_the_shake_and_is_judged_after_it_on_the_first_close(setup_config, cube_twin):
    """The shake after the lift: the data generator's four 2 cm moves, one motion between the
    lift and the judge; the cube held firmly stays 15 cm up between the fingers, the attempt
    closed once and succeeded on that close."""
    from twin.executive.records import Shake

    r = _cube_attempt(setup_config, cube_twin)
    assert r.outcome == "success", r.message
    assert [m.motion for m in r.details.motions] == ["approach", "descent", "lift", "shake"]
    assert r.details.shake == Shake(0.02, 4)
    assert r.details.closes == 1 and r.first_close_success
    rec = r.to_dict()
    assert rec["first_close_success"] is True and rec["details"]["closes"] == 1
    assert rec["details"]["shake"] == {"amplitude_mm": 20.0, "moves": 4}
    shake = next(m for m in r.details.motions if m.motion == "shake")
    assert shake.duration_s > 1.0 and not shake.collisions


def test_an_object_that_comes_loose_in_the_shake_is_slipped_and_said(setup_config, cube_twin):
    """Held through the lift, lost in the shake: ``slipped``, the message saying when, with the
    judge's reason after the hold.  (Baxter's jerk-limited shake is gentle, about 1 m/s^2
    sideways against the lift's 0.9 m/s^2 upward, so a cube held through the lift is held through
    the shake; here the grip is loosened to 0.1 N as the shake starts.)"""
    _, d = cube_twin

    def loosen(what, _):
        if what == "shake":
            d.gripper_close(setup_config.driver.arm, 0.1)

    r = _cube_attempt(setup_config, cube_twin, before_run=loosen)
    assert r.outcome == "slipped", r.message
    assert r.message.startswith("lost during the shake: object ") and "not between the fingers" in r.message
    assert [m.motion for m in r.details.motions][-2:] == ["lift", "shake"]
    assert r.details.closes == 1 and not r.first_close_success


def test_an_object_lost_during_the_lift_is_slipped_before_any_shake(setup_config, cube_twin):
    """A heavy, slippery cube in a weak grip (3 N) comes away from the fingers as the arm lifts:
    the gripper no longer holds after the lift, so there is no shake, and the attempt is
    ``slipped``, lost during the lift."""
    r = _cube_attempt(setup_config, cube_twin, gripper_force=3.0, cube={"mass": 0.3, "friction": 0.2})
    assert r.outcome == "slipped", r.message
    assert r.message.startswith("lost during the lift: the gripper is not holding"), r.message
    assert [m.motion for m in r.details.motions] == ["approach", "descent", "lift"]
    assert r.details.shake is None and r.details.closes == 1


def test_a_shake_that_cannot_be_made_is_made_smaller_or_skipped_with_the_reason(setup_config, cube_twin):
    """The shake's moves must stay in the driver's workspace: where the full 2 cm would leave it
    the shake is made at 1 cm, and where no move can be made there is none, each said in
    ``details.shake``; the arm ends where it started either way."""
    from twin.executive import AttemptDetails
    from twin.ik import top_down_pose
    from twin.safety import Workspace
    from twin.trajectory import plan_joint_motion

    w, d = cube_twin
    w.remove_objects()
    arm = setup_config.driver.arm
    ex = GraspExecutive(d, ScriptedDetector(np.zeros(3), 0.0, 0.04), arm, w.table_top_z, setup_config.workspace,
                        config=ExecutiveConfig(**QUICK))
    cfg = d.arm_config(arm)
    here = np.array([0.65, -0.20, w.table_top_z + 0.15])
    r = ex.kin.ik(top_down_pose(here, 0.0), rest=np.array(cfg.neutral))
    assert r.success
    box = d.workspace
    try:
        d.execute_trajectory(arm, plan_joint_motion(cfg, d.joint_positions(arm), r.q, ex.speed_scale))
        p = d.tcp_pose(arm)[:3, 3]
        for half, want in ((0.015, {"amplitude_mm": 10.0, "moves": 4}), (0.005, None)):
            d.workspace = Workspace(min=tuple(p - [half, half, 0.05]), max=tuple(p + [half, half, 0.05]))
            details = AttemptDetails()
            ex.motions.shake(details)
            got = details.shake.to_dict()
            if want is not None:
                assert {k: got[k] for k in want} == want, got
                assert got["cut_because"].startswith("20 mm, 4 moves: move 1 would leave the workspace"), got
                assert [m.motion for m in details.motions] == ["shake"]
            else:
                assert set(got) == {"why_not"} and "would leave the workspace" in got["why_not"], got
                assert not details.motions
            # where it started, within what a motion's end leaves (SETTLE_TOLERANCE, 0.01 rad: a few mm)
            assert np.linalg.norm(d.tcp_pose(arm)[:3, 3] - p) < 0.005
    finally:
        d.workspace = box
        ex.motions.retreat()
        ex.close()


def test_the_shake_is_switched_and_sized_in_the_executive_section(setup_config, tmp_path):
    """``executive.shake_amplitude`` (m) and ``shake_moves`` reach the executive's config; 0
    moves is no shake; a value out of range fails naming the file and the key."""
    from twin import paths
    from twin.config import SetupConfig
    from twin.validation import ConfigError

    base = (paths.CONFIGS_DIR / "sim.yaml").read_text().replace("../", f"{paths.ROOT}/")
    assert "shake_amplitude: 0.02" in base and "shake_moves: 4" in base
    assert ExecutiveConfig.from_settings(setup_config.executive).shake_amplitude == 0.02
    path = tmp_path / "s.yaml"
    path.write_text(base.replace("shake_amplitude: 0.02", "shake_amplitude: 0.01").replace("shake_moves: 4",
                                                                                          "shake_moves: 0"))
    c = ExecutiveConfig.from_settings(SetupConfig.from_yaml(path).executive)
    assert (c.shake_amplitude, c.shake_moves) == (0.01, 0)
    for bad, message in (("shake_amplitude: 20", r"s\.yaml: executive: shake_amplitude must be a length in m above 0 "
                                                 r"and at most 0\.05, got 20"),
                         ("shake_amplitude: 0", "shake_amplitude must be a length in m above 0"),
                         ("shake_amplitude: fast", "'shake_amplitude' must be a finite number"),
                         ("shake_moves: -1", "shake_moves must be a whole number from 0 to 8, got -1"),
                         ("shake_moves: 2.5", "shake_moves must be a whole number from 0 to 8, got 2.5")):
        key = bad.split(":")[0]
        path.write_text(base.replace(f"{key}: {'0.02' if key == 'shake_amplitude' else '4'}", bad))
        with pytest.raises(ConfigError, match=message):
            SetupConfig.from_yaml(path)


def test_the_shake_goes_as_the_data_generator_s_along_the_gripper_s_y_then_x_axis():
    """``shake_pattern``: move k goes + for even k and - for odd, along the closing direction (the
    gripper's y axis) for the first half of the moves and across it (its x axis) for the rest,
    as ``twin.datagen.gripper.FreeGripper.attempt`` shakes; all of them level."""
    from twin.executive.motions import shake_pattern

    yaw = 0.3
    y, x = np.array([math.cos(yaw), math.sin(yaw), 0.0]), np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    want = [y, -y, x, -x]
    got = shake_pattern(yaw, 4)
    assert len(got) == 4 and all(np.allclose(g, v) for g, v in zip(got, want)), got
    assert np.allclose(shake_pattern(yaw, 3), [y, -x, x]) and shake_pattern(yaw, 0) == []
