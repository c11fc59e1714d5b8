"""``GraspExecutive``: one grasp attempt, as the stages of an attempt."""
from __future__ import annotations

import math
import time

import numpy as np

from twin.camera import RGBDFrame
from twin.drivers.base import START_TOLERANCE, Driver, DriverError, ExecutionResult
from twin.finger_clearance import (PUSH_SIGMAS, FingerGeometry, side_push, touch_point, touch_spread,
                                   unreadable_push, unreadable_touch)
from twin.ik import Kinematics
from twin.outcomes import Contact, Outcome
from twin.perception.detector import Detection, GraspDetector
from twin.perception.selfmask import remove_robot
from twin.perception.support import SupportFilter
from twin.safety import SafetyError, Workspace
from twin.selfmask import RobotMask
from twin.trajectory import TrajectoryError

from .judges import SuccessJudge
from .motions import Motions
from .planner import FailureMemory, GraspPlan, Planner
from .records import AttemptDetails, AttemptResult, BaseGrasp, ImageGrasp, Rejection, TouchNote
from .recoveries import History, PassOutcome, RecoveryLoop, TouchReading
from .settings import LIFT_REPLAN_TOLERANCE, MESSAGE_REJECTIONS, ExecutiveConfig

#: What an attempt turns into the ``error`` outcome (after stopping the arm) instead of raising.
ATTEMPT_ERRORS = (SafetyError, TrajectoryError, DriverError, ValueError, RuntimeError)


class GraspExecutive:
    """Runs grasp attempts with ``driver`` and ``detector``.

    Args:
        driver: any ``twin.drivers.Driver`` (connected by the caller).
        detector: the grasp network with its pre/post-processing.
        arm: the grasping arm.
        table_z: table top height in the base frame (m).
        workspace: the grasp positions must lie in this box.
        kinematics: IK/FK for the arm (default: a new ``Kinematics``).
        config: how grasps are carried out, and which recoveries run.
        speed_scale: fraction of the velocity limits (default the driver's).
    """

    def __init__(self, driver: Driver, detector: GraspDetector, arm: str, table_z: float,
                 workspace: Workspace | None = None, kinematics: Kinematics | None = None,
                 config: ExecutiveConfig | None = None, speed_scale: float | None = None):
        self.driver, self.detector, self.arm = driver, detector, arm
        self.arm_cfg = driver.arm_config(arm)
        self.table_z, self._workspace = table_z, workspace
        self.kin = kinematics or Kinematics(driver.robot, arm)
        self.config = c = config or ExecutiveConfig()
        self.speed_scale = driver.speed_scale if speed_scale is None else speed_scale
        self.fingers = FingerGeometry.of(self.arm_cfg.gripper)
        self.robot_mask = RobotMask(driver.robot) if c.self_mask else None
        self.support = SupportFilter(table_z, workspace) if c.support_check else None
        self.memory = FailureMemory(c.avoid_radius, c.avoid_turn)
        self.planner = Planner(self.kin, self.arm_cfg, c, self.fingers, table_z, workspace, self.speed_scale,
                               self.memory)
        self.motions = Motions(driver, arm, self.arm_cfg, self.kin, c, table_z, self.speed_scale)
        self.recoveries = RecoveryLoop(self)
        self.details = AttemptDetails()            # the attempt under way (the last one, after it)

    @property
    def workspace(self) -> Workspace | None:
        """The box the grasps must lie in (the planner's)."""
        return self._workspace

    @workspace.setter
    def workspace(self, box: Workspace | None) -> None:
        self._workspace = self.planner.workspace = box

    # ------------------------------------------------------------------ the scene's memory
    @property
    def failed(self) -> list[tuple[float, float, float]]:
        """The remembered failed grasps: (x, y, yaw rad), base frame."""
        return self.memory.failed

    def remember_failure(self, result: AttemptResult) -> None:
        """Keep a failed attempt's grasp: until ``forget``, candidates within ``avoid_radius``
        and ``avoid_turn`` of it are not tried as proposed."""
        g = result.grasp_base
        if g is not None and not result.success and result.outcome is not Outcome.ERROR:
            self.memory.remember(g.x, g.y, math.radians(g.yaw_deg))

    def forget(self) -> None:
        """Forget the failed grasps (a new scene)."""
        self.memory.forget()

    def close(self) -> None:
        """Free the self-mask's renderer (the driver stays the caller's)."""
        if self.robot_mask is not None:
            self.robot_mask.close()
            self.robot_mask = None

    def __enter__(self) -> "GraspExecutive":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ stages
    def measured_joints(self) -> dict[str, float]:
        """Every arm's joints and finger positions as the driver measures them (name -> rad / m)."""
        out = {}
        for side in self.driver.robot.arms:
            cfg = self.driver.arm_config(side)
            out.update(zip(cfg.joints, (float(q) for q in self.driver.joint_positions(side))))
            g = cfg.gripper
            try:
                travel = g.travel_from_gap(self.driver.gripper_opening(side))
            except DriverError:         # a gripper that cannot say: drawn open, the larger silhouette
                travel = g.finger_travel
            out[g.joints[0]], out[g.joints[1]] = travel, g.mimic.multiplier * travel
        return out

    def perceive(self, details: AttemptDetails | None = None) -> tuple[RGBDFrame, Detection]:
        """Capture a frame and detect grasps in it: the robot's own pixels replaced by the bare
        table (``ExecutiveConfig.self_mask``; the mask in ``metadata["robot_mask"]``), candidates
        not on the table dropped (``support_check``).  The frame returned is that one, and the
        planner works on it too: where the arm was at the capture is no obstacle to its own
        fingers, and no part of the object under a rectangle."""
        frame = self.driver.capture()
        seen, mask_ms = frame, None
        if self.robot_mask is not None:
            t0 = time.perf_counter()
            mask = self.robot_mask.render(self.measured_joints(), frame.T_base_camera, frame.intrinsics)
            seen = remove_robot(frame, mask, self.table_z)
            mask_ms = 1e3 * (time.perf_counter() - t0)
            if details is not None:
                details.robot_pixels = int(np.count_nonzero(mask))
        det = self.detector.detect(seen, support=self.support)
        if mask_ms is not None:
            det.timings_ms["self_mask"] = mask_ms
            det.timings_ms["total"] += mask_ms
        return seen, det

    def plan(self, frame: RGBDFrame, detection: Detection, start: int = 0,
             turn_failed: bool = False) -> tuple[GraspPlan | None, list[Rejection]]:
        """The first candidate from ``start`` on that can be carried out from where the arm is
        (``Planner.plan``, ``turn_failed`` as there), and the candidates rejected before it."""
        return self.planner.plan(frame, detection, self.driver.joint_positions(self.arm), start, turn_failed)

    # ------------------------------------------------------------------ one attempt
    def attempt(self, judge: SuccessJudge) -> AttemptResult:
        """Perceive, plan, execute and verify one grasp.  Never raises: faults become the
        ``error`` outcome (after the arm is stopped)."""
        timings = {"perception": 0.0, "planning": 0.0, "execution": 0.0}
        details = self.details = AttemptDetails()
        res = AttemptResult(Outcome.ERROR, timings_ms=timings, details=details)
        try:
            t0 = time.perf_counter()
            res.frame, res.detection = frame, det = self.perceive(details)
            self._note_perception(det, timings, details, 1e3 * (time.perf_counter() - t0))
            if not det.grasps:
                res.outcome, res.message = Outcome.NO_GRASP_DETECTED, "no grasp above the quality threshold"
                return res
            t1 = time.perf_counter()
            plan, details.rejected = self.plan(frame, det)
            timings["planning"] = 1e3 * (time.perf_counter() - t1)
            if plan is None:
                clearance_only = details.rejected and all(r.reason.clearance for r in details.rejected)
                res.outcome = Outcome.NO_CLEAR_GRASP if clearance_only else Outcome.IK_FAILED
                res.message = "; ".join(str(r) for r in details.rejected[-MESSAGE_REJECTIONS:])
                return res
            details.fingers_moved = plan.moved
            res.grasp_image, res.grasp_base = ImageGrasp.of(plan.rect, plan.index), self._base_grasp(plan)
            history = History(frame, det, details, plan, plan)
            t2 = time.perf_counter()
            try:
                out = self._carry_out(history, judge)
                res.outcome, res.message = out.outcome, out.message
            finally:
                timings["execution"] = 1e3 * (time.perf_counter() - t2)
                res.grasp_image = ImageGrasp.of(history.candidate.rect, history.candidate.index)
                res.grasp_base = self._base_grasp(history.last_plan)
        except ATTEMPT_ERRORS as exc:
            res.outcome, res.message = Outcome.ERROR, f"{type(exc).__name__}: {exc}"
            self._recover_from_error(res)
        return res

    @staticmethod
    def _note_perception(det: Detection, timings: dict, details: AttemptDetails, stage_ms: float) -> None:
        """The perception stage's timings and what it found, into the attempt's records."""
        timings["perception"] = det.timings_ms["total"]
        timings["capture"] = stage_ms - det.timings_ms["total"]
        if "self_mask" in det.timings_ms:
            timings["self_mask"] = det.timings_ms["self_mask"]
        details.n_detected = len(det.grasps)
        if det.rejected:
            details.not_on_table = list(det.rejected)
        if det.box is not None:
            details.crop_box = [det.box.x0, det.box.y0, det.box.side]
        details.object_found = det.object_found

    def _recover_from_error(self, res: AttemptResult) -> None:
        """After a fault: stop the arm, then leave it where the next attempt can start (open, up,
        neutral; every motion through the safety layer as usual: a faulted robot refuses, and
        that is said)."""
        try:
            self.driver.stop(self.arm)
        except Exception:  # noqa: BLE001 - stopping is best effort; the retreat says what is wrong
            pass
        try:
            self.motions.retreat()
            res.details.recovered = True
        except Exception as again:  # noqa: BLE001 - the first error is the one reported
            res.details.recovered = False
            res.message += f"; the arm could not go back to neutral ({type(again).__name__}: {again})"

    def _carry_out(self, history: History, judge: SuccessJudge) -> PassOutcome:
        """Carry out the attempt's candidate, and what the recoveries make of each pass, until a
        pass ends with no recovery left to try."""
        plan = history.candidate
        while True:
            out = self._pass(plan, history, judge)
            if out.touch is not None:
                again = self.recoveries.re_aim(out, history)
                if again is not None:
                    plan = again
                    continue
                self.motions.retreat()
            plan = self.recoveries.second_try(out, history)
            if plan is None:
                return out

    # ------------------------------------------------------------------ one pass
    def _pass(self, plan: GraspPlan, history: History, judge: SuccessJudge) -> PassOutcome:
        """Open, approach, descend (guarded), close (guarded), lift, hold and judge ``plan``.  A
        descent stopped on contact leaves the arm at the touch (``PassOutcome.touch``); every
        other ending has retreated."""
        d, arm, details, guard = self.driver, self.arm, history.details, self.config.guard_force
        history.last_plan = plan
        finger_table = False

        def arm_hits(collisions: list[Contact]) -> list[str]:
            nonlocal finger_table
            finger_table |= any(c.finger and c.other == "table" for c in collisions)
            return [str(c) for c in collisions if not c.finger]

        d.gripper_open(arm)
        hit = arm_hits(self.motions.run(plan.approach, "approach", details).collisions)
        if hit:
            return self._retreated(Outcome.COLLISION, f"arm contact during the approach: {hit}")
        r = self.motions.run(plan.descent, "descent", details, stop_force=guard)
        if r.stopped_by_contact:
            details.blocked_force_n = round(r.peak_force, 1)
            d.stop(arm)
            return PassOutcome(Outcome.BLOCKED, f"the descent stopped on contact, peak {r.peak_force:.1f} N: "
                               f"{r.message}", touch=self.read_touch(plan, r, details), stop=r)
        hit = arm_hits(r.collisions)
        if hit:
            return self._retreated(Outcome.COLLISION, f"arm contact during the descent: {hit}")
        ended, short = self._close(plan, r, details, finger_table)
        if ended is not None:
            return ended
        return self._lift_and_judge(plan, short, details, judge)

    def _retreated(self, outcome: Outcome, message: str, pushed: float | None = None) -> PassOutcome:
        self.motions.retreat()
        return PassOutcome(outcome, message, pushed=pushed)

    def _close(self, plan: GraspPlan, descent: ExecutionResult, details: AttemptDetails,
               finger_table: bool) -> tuple[PassOutcome | None, float]:
        """Close the gripper at the bottom of the descent: (the pass's end where the close did
        not grip, None where it holds something; rad, how far short of the grasp pose the arm
        stopped, any joint)."""
        d, arm, guard = self.driver, self.arm, self.config.guard_force
        details.closes += 1
        if d.gripper_close(arm, self.config.gripper_force, stop_force=guard):
            d.stop(arm)
            return self._retreated(Outcome.BLOCKED, "the close stopped on contact: the gripper pushed the "
                                                    f"scene above {guard:g} N"), 0.0
        details.gap_after_close_m = round(d.gripper_opening(arm), 4)
        short = float(np.max(np.abs(d.joint_positions(arm) - plan.descent.positions[-1])))
        if short > START_TOLERANCE:
            # Something (the fingers on the object's top, most often) stopped the descent: the
            # lift, planned from the grasp pose, would not start where the arm is.
            details.descent_short_rad = round(short, 4)
            return self._retreated(Outcome.BLOCKED, f"the descent was blocked {short:.3f} rad short of the grasp "
                                                    "pose (the fingers landed on the object?)"), short
        if d.gripper_is_holding(arm):
            return None, short
        gap_mm = details.gap_after_close_m * 1e3
        if finger_table:
            return self._retreated(Outcome.COLLISION, "the fingers hit the table and closed on nothing"), short
        if descent.peak_force >= self.push_threshold():
            details.pushed_n = round(descent.peak_force, 1)
            return self._retreated(Outcome.NO_CONTACT, f"the descent pushed something ({descent.peak_force:.1f} N) "
                                                       f"and the fingers closed on nothing (gap {gap_mm:.1f} mm)",
                                   pushed=details.pushed_n), short
        return self._retreated(Outcome.NO_CONTACT, f"the fingers closed on nothing (gap {gap_mm:.1f} mm)"), short

    def _lift_and_judge(self, plan: GraspPlan, short: float, details: AttemptDetails,
                        judge: SuccessJudge) -> PassOutcome:
        """Lift what the fingers hold (``short``: rad the descent stopped short of the grasp
        pose); where the gripper still holds it, shake, hold and judge it; then carry it off
        (``drop_at``) and retreat.  An object lost on the way is ``slipped``, and the message
        says when."""
        d, arm = self.driver, self.arm
        lift = plan.lift
        if short > LIFT_REPLAN_TOLERANCE:
            # Stopped a little short (within the start tolerance): the planned lift's first
            # setpoint could still be a faster step than the joint limits allow, so lift straight
            # up from where the arm is.
            details.lift_replanned_from_rad = round(short, 4)
            lift = self.motions.lift_from_here(plan.yaw)
            if lift is None:
                return self._retreated(Outcome.IK_FAILED, "no IK for a straight lift from where the descent stopped")
        self.motions.run(lift, "lift", details)
        if d.gripper_is_holding(arm):
            ok, why = self._shake_hold_and_judge(details, judge)
        else:
            ok, why = False, ("lost during the lift: the gripper is not holding "
                              f"(gap {d.gripper_opening(arm) * 1e3:.1f} mm)")
        try:
            if self.config.drop_at is not None and d.gripper_is_holding(arm):
                self.motions.drop_off(details)
            self.motions.retreat()
        except (SafetyError, TrajectoryError, DriverError) as exc:
            # The grasp's outcome is decided; a retreat that fails does not change it.
            details.retreat_error = f"{type(exc).__name__}: {exc}"
            d.stop(arm)
        return PassOutcome(Outcome.SUCCESS if ok else Outcome.SLIPPED, why)

    def _shake_hold_and_judge(self, details: AttemptDetails, judge: SuccessJudge) -> tuple[bool, str]:
        """Shake what the lifted gripper holds, hold it ``hold_time`` and ask ``judge``: (success,
        the judge's reason; where it failed and the gripper had let go, when: during the shake or
        the hold)."""
        d, arm = self.driver, self.arm
        self.motions.shake(details)
        held_through_shake = d.gripper_is_holding(arm)
        d.wait(self.config.hold_time)
        ok, why = judge.verify(d, arm)
        if ok:
            return ok, why
        if not held_through_shake:
            return False, f"lost during the shake: {why}"
        if not d.gripper_is_holding(arm):
            return False, f"lost during the hold: {why}"
        return False, why

    def push_threshold(self) -> float:
        """N: a descent whose (sustained) peak force reached this pushed something: the
        configured ``touch_force``, or ``PUSH_SIGMAS`` times the wrench's measured noise per
        reading where that is higher (the noise alone would reach the figure)."""
        noise = self.driver.wrench_noise(self.arm)
        floor = 0.0 if noise is None else PUSH_SIGMAS * noise.force
        return max(self.config.touch_force, floor)

    def read_touch(self, plan: GraspPlan, stopped: ExecutionResult, details: AttemptDetails) -> TouchReading:
        """What the wrench at a guarded stop says (a tip's touch, a push from the side, or
        neither), noted in ``details.touches``."""
        note = TouchNote(stopped.peak_force)
        details.touches = (details.touches or []) + [note]
        reading = TouchReading(note)
        if stopped.contact_wrench is None or plan.frame is None or plan.seen is None:
            note.why_not = "the robot did not say where the touch was"
            return reading
        noise = self.driver.wrench_noise(self.arm)
        noise = noise.at(stopped.contact_readings) if noise is not None else None
        reading.contact = touch_point(stopped.contact_wrench, plan.seen.yaw, self.fingers)
        if reading.contact is not None:
            why = unreadable_touch(stopped.contact_wrench, noise, self.fingers)
            if why is not None:
                note.why_not, reading.contact = why, None
                return reading
        reading.push = side_push(stopped.contact_wrench, plan.seen.yaw) if reading.contact is None else None
        if reading.push is not None:
            why = unreadable_push(reading.push, noise)
            if why is not None:
                note.why_not, reading.push = why, None
                return reading
        if reading.contact is None and reading.push is None:
            note.why_not = "the contact force was neither upward nor along the closing direction: a push from the side"
            return reading
        if reading.contact is not None:
            note.set_contact(reading.contact)
            note.set_spread(touch_spread(stopped.contact_wrench, noise, self.fingers))
        else:
            note.side_push = round(reading.push, 1)
        note.axis = plan.seen.yaw
        return reading

    @staticmethod
    def _base_grasp(plan: GraspPlan) -> BaseGrasp:
        g = plan.grasp
        return BaseGrasp(float(g.position[0]), float(g.position[1]), float(g.position[2]),
                         float(np.degrees(plan.yaw)), float(g.opening), float(g.top_z))
