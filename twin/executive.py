"""The grasp executive: one grasp attempt, as the paper's robot made it.

Stages, each a method with its own timing:

1. ``perceive``  capture a frame; crop, preprocess, run the network, decode the top-N grasps.
2. ``plan``      for each grasp, best quality first: image -> camera (intrinsics + robust depth)
                 -> base frame (``T_base_camera`` from calibration) -> top-down pre-grasp, grasp
                 and lift poses; IK at Cartesian waypoints along the straight approach and lift
                 (the arm only, within limits, rest posture for the null space); jerk-limited
                 ruckig trajectories.  The first grasp that is reachable is kept.  A
                 candidate whose open fingers would not come down clear in the depth image is
                 moved until they do; where no move clears it, or a grasp failed there before
                 in this scene, the next candidate is taken, and only where none can be, the
                 first such one turned a quarter (the object held across its other way) where
                 that is clear.
3. ``execute``   open; move to the pre-grasp; descend; close force-limited; lift; hold; verify;
                 release (with ``ExecutiveConfig.drop_at``: carry the object off and release it
                 there) and return to neutral.  The descent and the close are guarded moves:
                 they stop as soon as the contact force on the arm and gripper exceeds
                 ``guard_force`` (the fingers on the object's top), and the attempt retreats as
                 blocked.  The descent's last stretch, from just above the object's top, is slow,
                 so that a stop comes before the force overshoots.  A descent stopped by one
                 finger on the object's top is re-aimed first (``touch_retries`` times): the
                 wrench at the stop says where the finger touched, and so how far the object
                 really is from where the frame showed it (a calibration error); the arm goes
                 straight up, the grasp moves by that, and the descent is tried again; where
                 the other finger touches after such a move, both of the object's edges have
                 been felt and the grasp is centred between them; where both fingers have
                 touched and the descent is still stopped, the object does not fit that way,
                 and the frame's next candidate is tried (once, from neutral); where the frame
                 has none that can be planned, the touches may have pushed the object, and a
                 fresh frame's best candidate is tried instead.  A descent stopped by a push
                 from the side (a tip on a steep flank: ``side_push``) moves half a tip along
                 the push, less where the frame shows less room (``side_shift``).  A descent
                 that pushed something below the guard (``touch_force``) and whose fingers then
                 closed on nothing moved the object: a fresh frame's best candidate is tried,
                 once (``details.pushed_n``).  A descent
                 that stops short of the grasp pose beyond ``START_TOLERANCE`` is blocked too; a
                 little short, the lift is re-planned from the measured joints.

Every attempt ends with one outcome (``twin.outcomes.Outcome``).  Success is decided by a judge: in the
twin from the object's true pose, on the real robot from the gripper (and the operator).
"""
from __future__ import annotations

import math
import time
import dataclasses
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pybullet as pb

from twin.camera import RGBDFrame
from twin.config import DEFAULT_GUARD_FORCE, DEFAULT_TOUCH_RETRIES
from twin.perception.detector import Detection, GraspDetector
from twin.perception.selfmask import remove_robot
from twin.perception.support import SupportFilter
from twin.selfmask import RobotMask
from twin.drivers.base import START_TOLERANCE, Driver, DriverError, ExecutionResult
from twin.finger_clearance import (FingerGeometry, Refinement, centre_between_touches, half_way_back, local_table_z,
                                   refine, side_push, side_shift, touch_point, touch_shift)
from twin.grasp import GraspRectangle
from twin.grasp_geometry import TableGrasp, image_to_table_grasp
from twin.ik import Kinematics, top_down_pose
from twin.outcomes import OUTCOMES, Contact, Outcome  # noqa: F401 (OUTCOMES: re-exported)
from twin.safety import SafetyError, Workspace
from twin.trajectory import JointTrajectory, TrajectoryError, plan_joint_motion, plan_path

#: The reason a candidate was skipped when its open fingers would land on a surface.
FINGERS_BLOCKED = "fingers not clear"
#: Surface points of the object a candidate turned a quarter must hold between its pads (``refine``'s
#: ``min_between``, asked of the turned pose as it is too).
TURNED_MIN_BETWEEN = 5
#: The reason a candidate was skipped where a grasp failed before (``GraspExecutive.remember_failure``).
FAILED_BEFORE = "a grasp failed there before"

#: A descent that stops more than this short of the grasp pose (rad, any joint) gets its lift
#: re-planned from the measured joints (beyond ``START_TOLERANCE`` it counts as blocked).
LIFT_REPLAN_TOLERANCE = 0.005

@dataclass(frozen=True)
class ExecutiveConfig:
    """How a grasp is carried out.  Metres and seconds."""

    approach_height: float = 0.10      # pre-grasp above the grasp
    min_clearance: float = 0.06        # pre-grasp at least this above the object's top
    lift_height: float = 0.15          # lift above the grasp
    waypoint_spacing: float = 0.01     # IK waypoints along straight lines
    hold_time: float = 1.0             # hold after the lift before judging
    max_candidates: int = 5            # grasps tried in planning, best quality first
    max_joint_step: float = 0.25       # rad between neighbouring IK waypoints (no flips)
    gripper_force: float | None = None # N; default the gripper's limit
    guard_force: float | None = DEFAULT_GUARD_FORCE   # N; the descent and the close stop above
                                       # this contact force (None: unguarded)
    guard_height: float = 0.015        # the descent slows down this far above the object's top
    guard_speed_scale: float = 0.08    # fraction of the velocity limits on that last stretch
                                       # (~13 mm/s at the TCP: with the force read at 100 Hz the
                                       # stop comes before it overshoots the guard by more than a
                                       # few N, over ROS too)
    self_mask: bool = True             # render the robot at its measured joints from the frame's
                                       # camera pose and take its pixels out of the network's
                                       # input (``twin.selfmask``, ``twin.perception.selfmask``)
    support_check: bool = True         # drop candidates whose centre is not on something resting
                                       # on the table, before ranking (``twin.perception.support``)
    finger_check: bool = True          # check each candidate's open fingers against the depth
                                       # image and move it (a few mm, a few degrees) until they
                                       # come down clear, or skip it (``twin.finger_clearance``)
    drop_at: tuple[float, float, float] | None = None   # m, base frame: after the judge, carry
                                       # what the gripper still holds there (top-down) and open,
                                       # off the table (clutter removal); None: release it on the
                                       # way back to neutral, where it was lifted
    drop_wait: float = 0.5             # s, after opening at ``drop_at``, for the object to fall
    avoid_radius: float = 0.015        # m, and
    avoid_turn: float = math.radians(30.0)   # rad: a candidate this near a remembered failed
                                       # grasp is skipped (``GraspExecutive.remember_failure``)
    touch_retries: int = DEFAULT_TOUCH_RETRIES   # a guarded descent stopped by one finger on the object's
                                       # top: this many times, read from the wrench where the
                                       # finger touched, move the grasp by what the camera pose
                                       # was off and descend again (``twin.finger_clearance.
                                       # touch_shift``); 0: report it blocked at once
    touch_force: float = 4.0           # N: a descent whose peak contact force reached this (below
                                       # the guard) and whose fingers then closed on nothing pushed
                                       # the object away: the frame is out of date, and the attempt
                                       # looks again once (on a noisy wrench a false reading costs
                                       # one more look after a grasp that failed anyway)


@dataclass
class GraspPlan:
    """A reachable grasp and the motions that carry it out."""

    index: int                          # which detected grasp (0 = best quality)
    rect: GraspRectangle                # image pixels
    grasp: TableGrasp                   # base frame
    yaw: float                          # rad, the closing direction actually used (grasp.yaw or +pi)
    approach: JointTrajectory           # current -> pre-grasp (joint space)
    descent: JointTrajectory            # pre-grasp -> grasp (straight line), the part above
                                        # ``guard_height`` over the object's top at full speed
    lift: JointTrajectory               # grasp -> lift (straight line)
    moved: dict | None = None           # the finger check moved the grasp: shift_mm, turn_deg
    frame: RGBDFrame | None = field(default=None, repr=False)   # the frame it was planned in
    seen: TableGrasp | None = None      # the grasp in that frame's terms (before ``grasp`` was put
                                        # onto the table the robot knows)
    table_here: float | None = None     # m, the table's height as that frame sees it there


def _moved(ref: Refinement, quarter: bool = False) -> dict:
    """How the finger check moved a candidate (``AttemptDetails.fingers_moved``): ``ref`` made
    from it, turned a quarter first where ``quarter``."""
    moved = {"shift_mm": round(ref.shift * 1e3, 1),
             "turn_deg": round(math.degrees(ref.turn + (math.pi / 2 if quarter else 0.0)), 1)}
    if ref.across:
        moved["across_mm"] = round(ref.across * 1e3, 1)
    return moved


def _csv(column: str) -> dict:
    """Field metadata: the field is the attempts CSV's column ``column`` (``csv_columns``)."""
    return {"csv": column}


def _set_fields(record) -> dict:
    """The record as a dict, without the fields it never set (None), so reports hold only
    what happened."""
    return {k: v for k, v in dataclasses.asdict(record).items() if v is not None}


@dataclass(frozen=True)
class ImageGrasp:
    """The chosen grasp as the network proposed it.  Camera-image pixels, degrees."""

    index: int                          # among the detected grasps (0 = best quality)
    x: float = field(metadata=_csv("grasp_x_px"))
    y: float = field(metadata=_csv("grasp_y_px"))
    angle_deg: float = field(metadata=_csv("grasp_angle_deg"))
    opening_px: float
    jaw_px: float
    quality: float | None = field(metadata=_csv("grasp_quality"))

    @classmethod
    def of(cls, r: GraspRectangle, index: int) -> "ImageGrasp":
        return cls(index, float(r.x), float(r.y), float(np.degrees(r.angle)), float(r.opening), float(r.jaw),
                   None if r.quality is None else float(r.quality))


@dataclass(frozen=True)
class BaseGrasp:
    """The chosen grasp on the table.  Metres and degrees, robot base frame."""

    x: float = field(metadata=_csv("base_x"))
    y: float = field(metadata=_csv("base_y"))
    z: float = field(metadata=_csv("base_z"))
    yaw_deg: float = field(metadata=_csv("base_yaw_deg"))   # the closing direction actually used
    opening_m: float = field(metadata=_csv("opening_m"))
    top_z: float                                            # the object's top under the grasp


@dataclass(frozen=True)
class Motion:
    """One trajectory the attempt ran."""

    motion: str                         # approach, descent, lift
    duration_s: float                   # robot time
    setpoints: int
    max_tracking_error_rad: float
    collisions: list[str]               # ``Contact``s as "link->other"
    peak_force_n: float = 0.0           # N, largest contact force on the arm and gripper
    stopped_by_contact: bool = False    # a guarded move stopped above ``guard_force``


@dataclass
class AttemptDetails:
    """What an attempt saw and did on the way to its outcome; None: did not happen."""

    n_detected: int | None = None               # grasps the network proposed
    crop_box: list[int] | None = None           # [x0, y0, side] the network saw, image pixels
    object_found: bool | None = None            # object-centred crop: an object was found
    rejected: list[str] | None = None           # why each candidate before the chosen one failed
    not_on_table: list[str] | None = None       # candidates the support check dropped, and why
    robot_pixels: int | None = None             # pixels of the frame the robot's own links cover
    fingers_moved: dict | None = None           # the finger check moved the grasp (shift_mm, turn_deg;
                                                # turned a quarter, because a grasp failed there
                                                # before, failed_before, or its fingers would not
                                                # come down clear as it was, fingers_blocked)
    motions: list[Motion] = field(default_factory=list)
    gap_after_close_m: float | None = None
    blocked_force_n: float | None = None        # a guarded move stopped: the peak contact force (N)
    descent_short_rad: float | None = None      # the descent stopped this far from the grasp pose
    lift_replanned_from_rad: float | None = None
    retreat_error: str | None = None            # the retreat after a judged grasp failed
    drop_off_error: str | None = None           # the object could not be carried to ``drop_at``
    recovered: bool | None = None               # after an error: the arm went back to neutral
    next_candidate: dict | None = None          # both fingers touched: the frame's next candidate
                                                # tried (index), or where none could be planned a
                                                # fresh frame's best (index, looked_again), or why
                                                # not (why_not); after ``pushed_n``, the fresh
                                                # frame's best
    touches: list[dict] | None = None           # guarded descents stopped by a finger's touch and
                                                # how each re-aimed the grasp: peak_n, contact_mm
                                                # and error_mm along the closing direction
                                                # axis_deg (base frame), shift_mm or why_not;
                                                # between_touches: the other finger touched after
                                                # a re-aim, and the grasp is centred between the
                                                # two touched edges; side_push_n instead of
                                                # contact_mm: a push from the side, along the
                                                # closing direction (``side_push``)
    pushed_n: float | None = None               # the descent pushed something below the guard
                                                # (peak N, at least ``touch_force``) and the fingers
                                                # then closed on nothing

    def to_dict(self) -> dict:
        d = _set_fields(self)
        if not self.motions:
            d.pop("motions")
        return d


#: The timings of an attempt (``AttemptResult.timings_ms``) that the CSV has a column for.
TIMED_STAGES = ("perception", "planning", "execution", "wall")


def csv_columns() -> list[str]:
    """The attempts CSV's columns: the attempt's identity and outcome, then every record field
    that names a column, then the stage timings."""
    fields = [f.metadata["csv"] for rec in (ImageGrasp, BaseGrasp) for f in dataclasses.fields(rec)
              if "csv" in f.metadata]
    return ["object", "trial", "success", "outcome", "message", *fields, *(f"{k}_ms" for k in TIMED_STAGES)]


def csv_row(record: dict) -> dict:
    """One CSV row from an attempt's report entry (``AttemptResult.to_dict`` plus ``object`` and
    ``trial``); a column the attempt never reached is empty."""
    row = {"object": record["object"], "trial": record["trial"], "success": int(record["success"]),
           "outcome": record["outcome"], "message": record["message"]}
    for rec, key in ((ImageGrasp, "grasp_image"), (BaseGrasp, "grasp_base")):
        for f in dataclasses.fields(rec):
            if "csv" in f.metadata:
                row[f.metadata["csv"]] = record[key].get(f.name)
    row.update({f"{k}_ms": record["timings_ms"].get(k) for k in TIMED_STAGES})
    return row


@dataclass
class AttemptResult:
    """What one attempt did and how it ended; success follows from the outcome."""

    outcome: Outcome
    message: str = ""
    grasp_image: ImageGrasp | None = None
    grasp_base: BaseGrasp | None = None
    timings_ms: dict = field(default_factory=dict)     # stage -> ms
    details: AttemptDetails = field(default_factory=AttemptDetails)
    frame: RGBDFrame | None = field(default=None, repr=False)
    detection: Detection | None = field(default=None, repr=False)

    @property
    def success(self) -> bool:
        return self.outcome.success

    def to_dict(self) -> dict:
        """The report entry: plain JSON types, the outcome as its code."""
        return {"outcome": self.outcome.value, "success": self.success, "message": self.message,
                "grasp_image": {} if self.grasp_image is None else dataclasses.asdict(self.grasp_image),
                "grasp_base": {} if self.grasp_base is None else dataclasses.asdict(self.grasp_base),
                "timings_ms": dict(self.timings_ms), "details": self.details.to_dict()}


class SuccessJudge(Protocol):
    """Decides, after the lift and hold, whether the grasp succeeded."""

    def verify(self, driver: Driver, arm: str) -> tuple[bool, str]:
        """(success, reason)."""


class GripperJudge:
    """Success from the gripper alone (the real robot, where object poses are unknown): the
    fingers stopped on something and still squeeze it after the lift and hold.  With
    ``ask_operator`` the operator confirms."""

    def __init__(self, ask_operator: bool = False, ask=input):
        self.ask_operator = ask_operator
        self.ask = ask

    def verify(self, driver: Driver, arm: str) -> tuple[bool, str]:
        holding = driver.gripper_is_holding(arm)
        gap = driver.gripper_opening(arm)
        reason = f"gripper {'holding' if holding else 'not holding'}, gap {gap * 1e3:.1f} mm"
        if self.ask_operator:
            answer = self.ask(f"{reason}. Is the object held? [y/n] ").strip().lower()
            return answer.startswith("y"), reason + f"; operator said {answer!r}"
        return holding, reason


class GraspExecutive:
    """Runs grasp attempts with ``driver`` and ``detector``.

    Args:
        driver: any ``twin.drivers.Driver`` (connected by the caller).
        detector: the grasp network with its pre/post-processing.
        arm: the grasping arm.
        table_z: table top height in the base frame (m).
        workspace: the grasp positions must lie in this box.
        kinematics: IK/FK for the arm (default: a new ``Kinematics``).
        speed_scale: fraction of the velocity limits (default the driver's).
    """

    def __init__(self, driver: Driver, detector: GraspDetector, arm: str, table_z: float,
                 workspace: Workspace | None = None, kinematics: Kinematics | None = None,
                 config: ExecutiveConfig | None = None, speed_scale: float | None = None):
        self.driver = driver
        self.detector = detector
        self.arm = arm
        self.arm_cfg = driver.arm_config(arm)
        self.table_z = table_z
        self.workspace = workspace
        self.kin = kinematics or Kinematics(driver.robot, arm)
        self.config = config or ExecutiveConfig()
        self.speed_scale = driver.speed_scale if speed_scale is None else speed_scale
        self.fingers = FingerGeometry.of(self.arm_cfg.gripper)
        c = self.config
        self.robot_mask = RobotMask(driver.robot) if c.self_mask else None
        self.support = SupportFilter(table_z, workspace) if c.support_check else None
        self.failed: list[tuple[float, float, float]] = []     # (x, y, yaw rad), base frame
        self._executed: GraspPlan | None = None                # the plan carried out last
        self._touches_before = 0                               # touches before this candidate's

    def remember_failure(self, result: "AttemptResult") -> None:
        """Keep a failed attempt's grasp: until ``forget``, candidates within ``avoid_radius``
        and ``avoid_turn`` of it are skipped (the same frame of an unchanged scene would
        otherwise propose the same grasp again).  Clutter removal remembers a round's failures."""
        g = result.grasp_base
        if g is not None and not result.success and result.outcome is not Outcome.ERROR:
            self.failed.append((g.x, g.y, math.radians(g.yaw_deg)))

    def forget(self) -> None:
        """Forget the failed grasps (a new scene)."""
        self.failed.clear()

    def _failed_near(self, g: TableGrasp) -> bool:
        c = self.config
        for x, y, yaw in self.failed:
            turn = abs((g.yaw - yaw + math.pi / 2) % math.pi - math.pi / 2)
            if math.hypot(g.position[0] - x, g.position[1] - y) <= c.avoid_radius and turn <= c.avoid_turn:
                return True
        return False

    def _turned(self, frame: RGBDFrame, g: TableGrasp, table_here: float, why: str) -> tuple[TableGrasp, dict] | None:
        """A detected candidate ``g`` that cannot be tried as it is (``why``: "failed_before", a
        grasp failed there before; "fingers_blocked", its fingers would not come down clear),
        turned a quarter (the object held across its other way) and refined in the frame like any
        candidate, by at most 20 degrees more; None where its fingers would not come down clear,
        fewer surface points than a refined pose needs lie between the pads, or it is near a
        failure."""
        ref, _ = refine(frame, dataclasses.replace(g, yaw=g.yaw + math.pi / 2), self.fingers, table_here,
                        max_turn=math.radians(20.0))
        if ref is None or ref.clearance.between < TURNED_MIN_BETWEEN or self._failed_near(ref.grasp):
            return None
        return ref.grasp, {**_moved(ref, quarter=True), why: True}

    def close(self) -> None:
        """Free the self-mask's renderer (the driver stays the caller's)."""
        if self.robot_mask is not None:
            self.robot_mask.close()
            self.robot_mask = None

    def __enter__(self) -> "GraspExecutive":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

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

    # ------------------------------------------------------------------ stages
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

    def _line(self, start: np.ndarray, end: np.ndarray, yaw: float, q_seed: np.ndarray) -> list[np.ndarray] | None:
        """IK at waypoints every ``waypoint_spacing`` on the straight line start -> end."""
        n = max(int(math.ceil(np.linalg.norm(end - start) / self.config.waypoint_spacing)), 1)
        out, q = [q_seed], q_seed
        for s in np.linspace(0, 1, n + 1)[1:]:
            r = self.kin.ik(top_down_pose(start + s * (end - start), yaw), seed=q, rest=q_seed)
            if not r.success or np.max(np.abs(r.q - q)) > self.config.max_joint_step:
                return None
            out.append(r.q)
            q = r.q
        return out

    def plan(self, frame: RGBDFrame, detection: Detection, start: int = 0) -> tuple[GraspPlan | None, list[str]]:
        """The first reachable grasp (best quality first, from candidate ``start`` on) and its
        trajectories.

        Returns:
            (plan or None, why each rejected candidate was rejected).
        """
        c = self.config
        reasons = []
        q_now = self.driver.joint_positions(self.arm)
        turned_ones = []            # (i, rect, detected grasp, table_here, why): turned a quarter where
                                    # no candidate can be tried as it is
        for i, rect in enumerate(detection.grasps[:c.max_candidates]):
            if i < start:
                continue
            try:
                g = image_to_table_grasp(rect, frame.depth, frame.intrinsics, frame.T_base_camera, self.table_z)
                # Heights are read against the table as the frame sees it around the grasp (a
                # calibration error puts it millimetres off the configured height, which the
                # touch-off measured with the robot); the grasp is then placed on the table the
                # robot knows.
                table_here = local_table_z(frame, g.position, self.table_z)
                if abs(table_here - self.table_z) <= 1e-3:
                    table_here = self.table_z
                else:
                    g = image_to_table_grasp(rect, frame.depth, frame.intrinsics, frame.T_base_camera, table_here)
            except ValueError as exc:
                reasons.append(f"#{i}: {exc}")
                continue
            moved, detected = None, g
            if c.finger_check:          # in the frame's own terms: its surfaces, its table
                ref, as_is = refine(frame, g, self.fingers, table_here)
                if ref is None:
                    what = (f"the {as_is.where} would come down {-as_is.margin * 1e3:.0f} mm into a surface"
                            if as_is.margin < 0 else
                            f"the object leaves the fingers {max(as_is.room, 0.0) * 1e3:.1f} mm of room")
                    reasons.append(f"#{i}: {FINGERS_BLOCKED}: {what}, and no pose within 10 mm and 45 deg clears it")
                    # Across the other way, the fingers may come down clear (a neighbour beside one
                    # side only, an object lying on another).
                    turned_ones.append((i, rect, g, table_here, "fingers_blocked"))
                    continue
                if ref.shift or ref.turn or ref.across:
                    moved, g = _moved(ref), ref.grasp
            if self.failed and self._failed_near(g):
                reasons.append(f"#{i}: {FAILED_BEFORE} (within {c.avoid_radius * 1e3:.0f} mm and "
                               f"{math.degrees(c.avoid_turn):.0f} deg)")
                if c.finger_check:
                    turned_ones.append((i, rect, detected, table_here, "failed_before"))
                continue
            plan, why = self._plan_motions(i, rect, g, self.table_z - table_here, moved, q_now, frame, table_here)
            if plan is not None:
                return plan, reasons
            reasons.extend(why)
        # No candidate can be tried as the network proposed it: the same places across the other
        # way, where the frame shows the fingers clear (best quality first).
        for i, rect, detected, table_here, why_turned in turned_ones:
            turned = self._turned(frame, detected, table_here, why_turned)
            if turned is None:
                continue
            g, moved = turned
            plan, why = self._plan_motions(i, rect, g, self.table_z - table_here, moved, q_now, frame, table_here)
            if plan is not None:
                return plan, reasons
            reasons.extend(why)
        return None, reasons

    def _plan_motions(self, i: int, rect: GraspRectangle, g: TableGrasp, offset: float, moved: dict | None,
                      q_now: np.ndarray, frame: RGBDFrame, table_here: float) -> tuple[GraspPlan | None, list[str]]:
        """The motions for the grasp ``g`` (in the frame's terms; ``offset`` up onto the table the
        robot knows) from the joints ``q_now``; or None and why not."""
        c = self.config
        reasons = []
        seen = g
        rest = np.array(self.arm_cfg.neutral)
        if offset:
            g = dataclasses.replace(g, position=g.position + [0.0, 0.0, offset], top_z=g.top_z + offset)
        if self.workspace is not None and not self.workspace.contains(g.position):
            reasons.append(f"#{i}: grasp {np.round(g.position, 3).tolist()} outside the workspace"
                           + (" (moved by the finger check)" if moved else ""))
            return None, reasons
        pre = g.position.copy()
        pre[2] = max(g.position[2] + c.approach_height, g.top_z + c.min_clearance)
        lift = g.position + [0.0, 0.0, c.lift_height]
        # The lines are straight: if both ends are in the box, so is everything between.
        out = next(((name, p) for name, p in (("pre-grasp", pre), ("lift", lift))
                    if self.workspace is not None and not self.workspace.contains(p)), None)
        if out is not None:
            reasons.append(f"#{i}: the {out[0]} point {np.round(out[1], 3).tolist()} is outside the workspace")
            return None, reasons
        # The gripper is symmetric: of yaw and yaw + pi, try first the one nearer the wrist's rest.
        options = []
        for yaw in (g.yaw, g.yaw + math.pi):
            r = self.kin.ik(top_down_pose(pre, yaw), rest=rest)
            if r.success:
                options.append((abs(r.q[6] - rest[6]), yaw, r.q))
        if not options:
            reasons.append(f"#{i}: no IK solution for the pre-grasp {np.round(pre, 3).tolist()}")
            return None, reasons
        # A guarded descent slows down just above the object's top, where the fingers may land
        # on it; an unguarded one is one straight line at full speed.
        slow_z = (float(np.clip(g.top_z + c.guard_height, g.position[2], pre[2])) if c.guard_force is not None
                  else float(pre[2]))
        slow_speed = c.guard_speed_scale if c.guard_force is not None else 1.0
        split = np.array([pre[0], pre[1], slow_z])
        for _, yaw, q_pre in sorted(options, key=lambda o: o[0]):
            fast = self._line(pre, split, yaw, q_pre) if slow_z < pre[2] - 1e-3 else [q_pre]
            slow = self._line(split, g.position, yaw, fast[-1]) if fast else None
            up = self._line(g.position, lift, yaw, slow[-1]) if slow else None
            if slow is None or up is None:
                reasons.append(f"#{i}: no IK along the straight {'descent' if slow is None else 'lift'}")
                continue
            try:
                approach = plan_joint_motion(self.arm_cfg, q_now, q_pre, self.speed_scale)
                descent = plan_path(self.arm_cfg, slow, min(self.speed_scale, slow_speed))
                if len(fast) > 1:
                    descent = plan_path(self.arm_cfg, fast, self.speed_scale) + descent
                lift_t = plan_path(self.arm_cfg, up, self.speed_scale)
            except TrajectoryError as exc:
                reasons.append(f"#{i}: {exc}")
                continue
            return GraspPlan(i, rect, g, yaw, approach, descent, lift_t, moved, frame, seen, table_here), reasons
        return None, reasons

    def _re_aim(self, plan: GraspPlan, stopped: ExecutionResult, details: AttemptDetails,
                allowed: bool = True) -> GraspPlan | None:
        """After a guarded descent stopped on contact: where the wrench says a finger touched
        the object's top, the grasp moved by what the frame had the object off
        (``touch_shift``), and the arm straight up to its new pre-grasp height, planned from
        there; None (said in ``details.touches``) where it cannot be re-aimed, or is not
        ``allowed`` (no re-aims left: the touch is only noted)."""
        note = {"peak_n": round(stopped.peak_force, 1)}
        details.touches = (details.touches or []) + [note]
        if stopped.contact_wrench is None or plan.frame is None or plan.seen is None:
            note["why_not"] = "the robot did not say where the touch was"
            return None
        a = touch_point(stopped.contact_wrench, plan.seen.yaw, self.fingers)
        push = side_push(stopped.contact_wrench, plan.seen.yaw) if a is None else None
        if a is None and push is None:
            note["why_not"] = ("the contact force was neither upward nor along the closing direction: "
                               "a push from the side")
            return None
        if a is not None:
            note["contact_mm"] = round(a * 1e3, 1)
        else:
            note["side_push_n"] = round(push, 1)
        note["axis_deg"] = round(math.degrees(plan.seen.yaw), 1)
        if not allowed:
            note["why_not"] = f"no re-aims left (touch_retries {self.config.touch_retries})"
            return None
        if a is None:
            # A tip on a steep flank, pushed sideways: further along the push, by half a tip.
            t = side_shift(plan.frame, plan.seen, self.fingers, plan.table_here, push)
        else:
            t = touch_shift(plan.frame, plan.seen, self.fingers, plan.table_here, a)
            if t.error is not None:
                note["error_mm"] = round(t.error * 1e3, 1)
        shift = t.shift
        last = details.touches[-2] if len(details.touches) - 1 > self._touches_before else None
        back = half_way_back(push, last) if a is None and shift is not None else None
        if back is not None:
            shift = back
            note["between_pushes"] = True
        if a is not None:
            on_a_tip = self.fingers.touched(a) == "tip"
            if (on_a_tip and last is not None and "error_mm" in last and "shift_mm" in last
                    and "why_not" not in last and last["contact_mm"] * a < 0):
                # The other finger's tip touched after a re-aim onto the object's edge: that move
                # overshot, and both of the object's edges have now been felt.  Centre between them.
                shift = centre_between_touches(a, 1e-3 * last["contact_mm"], 1e-3 * last["shift_mm"])
                note["between_touches"] = True
        if shift is None:
            note["why_not"] = t.why
            return None
        note["shift_mm"] = round(shift * 1e3, 1)
        axis = np.array([math.cos(plan.seen.yaw), math.sin(plan.seen.yaw), 0.0])
        seen = dataclasses.replace(plan.seen, position=plan.seen.position + shift * axis)
        offset = float(plan.grasp.position[2] - plan.seen.position[2])
        pre_z = max(plan.grasp.position[2] + self.config.approach_height, plan.grasp.top_z + self.config.min_clearance)
        try:
            up = self._up_from_here(pre_z - float(self.driver.tcp_pose(self.arm)[2, 3]), plan.yaw)
        except TrajectoryError as exc:
            note["why_not"] = f"no way up from the touch: {exc}"
            return None
        if up is None:
            note["why_not"] = "no IK straight up from the touch"
            return None
        self._run(up, "up from the touch", details)
        again, why = self._plan_motions(plan.index, plan.rect, seen, offset, plan.moved,
                                        self.driver.joint_positions(self.arm), plan.frame, plan.table_here)
        if again is None:
            note["why_not"] = "; ".join(why) or "no plan for the re-aimed grasp"
        return again

    def _run(self, traj: JointTrajectory, what: str, details: AttemptDetails,
             stop_force: float | None = None) -> ExecutionResult:
        r = self.driver.execute_trajectory(self.arm, traj, stop_force=stop_force)
        details.motions.append(Motion(what, round(r.duration, 3), r.setpoints, round(r.max_tracking_error, 4),
                                      [str(c) for c in r.collisions], round(r.peak_force, 1),
                                      r.stopped_by_contact))
        return r

    def _up_from_here(self, height: float, yaw: float | None = None) -> JointTrajectory | None:
        """A straight top-down move ``height`` up, starting exactly at the arm's measured joints
        (``yaw``: the gripper's, default the current one); None where IK fails along the line.

        Raises:
            TrajectoryError: no feasible timing for the line.
        """
        q = self.driver.joint_positions(self.arm)
        T = self.driver.tcp_pose(self.arm)
        if yaw is None:
            yaw = math.atan2(T[1, 1], T[0, 1])
        line = self._line(T[:3, 3], T[:3, 3] + [0.0, 0.0, height], yaw, q)
        return None if line is None else plan_path(self.arm_cfg, line, self.speed_scale)

    def _lift_from_here(self, yaw: float) -> JointTrajectory | None:
        """A straight lift of ``lift_height`` starting exactly at the arm's measured joints."""
        try:
            return self._up_from_here(self.config.lift_height, yaw)
        except TrajectoryError:
            return None

    def _retreat(self):
        """Open and go back to neutral (from wherever the arm is, moving up first)."""
        self.driver.gripper_open(self.arm)
        if self.driver.tcp_pose(self.arm)[2, 3] < self.table_z + 0.08:
            try:
                up = self._up_from_here(0.10)
            except TrajectoryError:
                up = None
            if up is not None:
                self.driver.execute_trajectory(self.arm, up)
        q = self.driver.joint_positions(self.arm)
        self.driver.execute_trajectory(self.arm, plan_joint_motion(self.arm_cfg, q, self.arm_cfg.neutral,
                                                                   self.speed_scale))

    def _drop_off(self, details: AttemptDetails) -> None:
        """Carry what the gripper holds to ``config.drop_at`` (top-down, the wrist turned either
        way) and open there.  Where no IK reaches it, says so in ``details.drop_off_error`` and
        leaves the arm where it is (the retreat then releases the object).

        Raises:
            TrajectoryError: no feasible timing to the drop-off pose.
        """
        c, d = self.config, self.driver
        q = d.joint_positions(self.arm)
        T = d.tcp_pose(self.arm)
        yaw = math.atan2(T[1, 1], T[0, 1])
        for turn in (yaw, yaw + math.pi):
            r = self.kin.ik(top_down_pose(np.asarray(c.drop_at, dtype=float), turn), seed=q,
                            rest=np.array(self.arm_cfg.neutral))
            if r.success:
                break
        else:
            details.drop_off_error = f"no IK solution for the drop-off point {list(c.drop_at)}"
            return
        self._run(plan_joint_motion(self.arm_cfg, q, r.q, self.speed_scale), "drop-off", details)
        d.gripper_open(self.arm)
        d.wait(c.drop_wait)

    # ------------------------------------------------------------------ one attempt
    def attempt(self, judge: SuccessJudge) -> AttemptResult:
        """Perceive, plan, execute and verify one grasp.  Never raises: faults become the
        ``error`` outcome (after the arm is stopped)."""
        timings = {"perception": 0.0, "planning": 0.0, "execution": 0.0}
        details = AttemptDetails()
        res = AttemptResult(Outcome.ERROR, timings_ms=timings, details=details)
        try:
            t0 = time.perf_counter()
            frame, det = self.perceive(details)
            res.frame, res.detection = frame, det
            timings["perception"] = det.timings_ms["total"]
            timings["capture"] = 1e3 * (time.perf_counter() - t0) - det.timings_ms["total"]
            details.n_detected = len(det.grasps)
            if det.rejected:
                details.not_on_table = list(det.rejected)
            if "self_mask" in det.timings_ms:
                timings["self_mask"] = det.timings_ms["self_mask"]
            if det.box is not None:
                details.crop_box = [det.box.x0, det.box.y0, det.box.side]
            details.object_found = det.object_found
            if not det.grasps:
                res.outcome, res.message = Outcome.NO_GRASP_DETECTED, "no grasp above the quality threshold"
                return res
            t1 = time.perf_counter()
            plan, reasons = self.plan(frame, det)
            timings["planning"] = 1e3 * (time.perf_counter() - t1)
            details.rejected = reasons
            if plan is not None:
                details.fingers_moved = plan.moved
            if plan is None:
                clearance_only = reasons and all(FINGERS_BLOCKED in r or FAILED_BEFORE in r for r in reasons)
                res.outcome = Outcome.NO_CLEAR_GRASP if clearance_only else Outcome.IK_FAILED
                res.message = "; ".join(reasons[-3:])
                return res
            res.grasp_image = ImageGrasp.of(plan.rect, plan.index)
            res.grasp_base = self._base_grasp(plan)
            t2 = time.perf_counter()
            self._executed, self._touches_before = plan, 0
            try:
                res.outcome, res.message = self._execute(plan, judge, details)
                again = None
                if res.outcome is Outcome.BLOCKED and self._both_fingers_touched(details):
                    # The object does not fit between the pads this way: the frame's next
                    # candidate, once (the arm is back at neutral).
                    again, why = self.plan(frame, det, start=plan.index + 1)
                    if again is not None:
                        details.next_candidate = {"index": again.index}
                    else:
                        # None that can be reached: the touches may have pushed the object, so
                        # a fresh look (the arm is back at neutral) and its best candidate.
                        again = self._look_again(details, why[-2:], "no other candidate")
                elif res.outcome is Outcome.NO_CONTACT and details.pushed_n is not None:
                    # The descent pushed the object away before the fingers closed: the frame no
                    # longer shows where it is.  A fresh look and its best candidate, once.
                    again = self._look_again(details, [], "no candidate in a fresh look")
                if again is not None:
                    res.grasp_image = ImageGrasp.of(again.rect, again.index)
                    self._touches_before = len(details.touches or [])
                    res.outcome, res.message = self._execute(again, judge, details)
            finally:
                timings["execution"] = 1e3 * (time.perf_counter() - t2)
                if self._executed is not plan:         # re-aimed after a touch: the grasp made
                    res.grasp_base = self._base_grasp(self._executed)
        except (SafetyError, TrajectoryError, DriverError, ValueError, RuntimeError, pb.error) as exc:
            res.outcome, res.message = Outcome.ERROR, f"{type(exc).__name__}: {exc}"
            try:
                self.driver.stop(self.arm)
            except Exception:
                pass
            # Leave the arm where the next attempt can start: open, up, neutral (every motion
            # through the safety layer as usual; a faulted robot refuses, and that is said).
            try:
                self._retreat()
                details.recovered = True
            except Exception as again:  # noqa: BLE001 - the first error is the one reported
                details.recovered = False
                res.message += f"; the arm could not go back to neutral ({type(again).__name__}: {again})"
        return res

    def _look_again(self, details: AttemptDetails, why_before: list[str], none: str) -> GraspPlan | None:
        """A fresh frame (the arm back at neutral) and the plan of its best candidate, said in
        ``details.next_candidate`` (with why not, after ``why_before``, where there is none)."""
        again, why = self.plan(*self.perceive())
        details.next_candidate = ({"index": again.index, "looked_again": True} if again is not None else
                                  {"why_not": "; ".join(why_before + why[-2:]) or none})
        return again

    def _both_fingers_touched(self, details: AttemptDetails) -> bool:
        """Both fingers' tips have touched the object's top in this attempt's descents."""
        sides = {np.sign(t["contact_mm"]) for t in details.touches or []
                 if "contact_mm" in t and self.fingers.touched(1e-3 * t["contact_mm"]) == "tip"}
        return len(sides) == 2

    @staticmethod
    def _base_grasp(plan: GraspPlan) -> BaseGrasp:
        g = plan.grasp
        return BaseGrasp(float(g.position[0]), float(g.position[1]), float(g.position[2]),
                         float(np.degrees(plan.yaw)), float(g.opening), float(g.top_z))

    def _execute(self, plan: GraspPlan, judge: SuccessJudge, details: AttemptDetails) -> tuple[Outcome, str]:
        d, arm = self.driver, self.arm
        self._executed = plan
        finger_table = False

        def arm_hits(collisions: list[Contact]) -> list[str]:
            nonlocal finger_table
            finger_table |= any(c.finger and c.other == "table" for c in collisions)
            return [str(c) for c in collisions if not c.finger]

        guard = self.config.guard_force
        d.gripper_open(arm)
        hit = arm_hits(self._run(plan.approach, "approach", details).collisions)
        if hit:
            self._retreat()
            return Outcome.COLLISION, f"arm contact during the approach: {hit}"
        r = self._run(plan.descent, "descent", details, stop_force=guard)
        if r.stopped_by_contact:
            details.blocked_force_n = round(r.peak_force, 1)
            d.stop(arm)
            again = self._re_aim(plan, r, details,
                                 len(details.touches or []) - self._touches_before < self.config.touch_retries)
            if again is not None:
                return self._execute(again, judge, details)
            self._retreat()
            return Outcome.BLOCKED, f"the descent stopped on contact, peak {r.peak_force:.1f} N: {r.message}"
        hit = arm_hits(r.collisions)
        if hit:
            self._retreat()
            return Outcome.COLLISION, f"arm contact during the descent: {hit}"
        if d.gripper_close(arm, self.config.gripper_force, stop_force=guard):
            d.stop(arm)
            self._retreat()
            return Outcome.BLOCKED, f"the close stopped on contact: the gripper pushed the scene above {guard:g} N"
        details.gap_after_close_m = round(d.gripper_opening(arm), 4)
        short = float(np.max(np.abs(d.joint_positions(arm) - plan.descent.positions[-1])))
        if short > START_TOLERANCE:
            # Something (the fingers on the object's top, most often) stopped the descent: the
            # lift, planned from the grasp pose, would not start where the arm is.
            details.descent_short_rad = round(short, 4)
            self._retreat()
            return Outcome.BLOCKED, (f"the descent was blocked {short:.3f} rad short of the grasp "
                                     "pose (the fingers landed on the object?)")
        if not d.gripper_is_holding(arm):
            self._retreat()
            if finger_table:
                return Outcome.COLLISION, "the fingers hit the table and closed on nothing"
            if r.peak_force >= self.config.touch_force:
                details.pushed_n = round(r.peak_force, 1)
                return Outcome.NO_CONTACT, (f"the descent pushed something ({r.peak_force:.1f} N) and the fingers "
                                            f"closed on nothing (gap {details.gap_after_close_m * 1e3:.1f} mm)")
            return Outcome.NO_CONTACT, f"the fingers closed on nothing (gap {details.gap_after_close_m * 1e3:.1f} mm)"
        lift = plan.lift
        if short > LIFT_REPLAN_TOLERANCE:
            # Stopped a little short (within the start tolerance): the planned lift's first
            # setpoint could still be a faster step than the joint limits allow, so lift straight
            # up from where the arm is.
            details.lift_replanned_from_rad = round(short, 4)
            lift = self._lift_from_here(plan.yaw)
            if lift is None:
                self._retreat()
                return Outcome.IK_FAILED, "no IK for a straight lift from where the descent stopped"
        self._run(lift, "lift", details)
        d.wait(self.config.hold_time)
        ok, why = judge.verify(d, arm)
        try:
            if self.config.drop_at is not None and d.gripper_is_holding(arm):
                self._drop_off(details)
            self._retreat()
        except (SafetyError, TrajectoryError, DriverError) as exc:
            # The grasp has been judged; a retreat that fails does not change that.
            details.retreat_error = f"{type(exc).__name__}: {exc}"
            d.stop(arm)
        return (Outcome.SUCCESS if ok else Outcome.SLIPPED), why
