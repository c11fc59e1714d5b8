"""What the executive does when a grasp does not go as planned: recoveries as strategies.

Each recovery is one object behind the ``Recovery`` protocol: ``applies(outcome, history)`` says
whether it answers how the last pass ended, ``next_plan(outcome, history, executive)`` makes the
plan to carry out next (None: it could not, and its record says why).  ``RecoveryLoop`` runs them
in a fixed order within their budgets, which the setup file's ``executive`` section sets
(``twin.config.ExecutiveSettings``), and each can be switched off there.

Two kinds, by where the arm is when they run:

* at the touch (the guarded descent stopped on contact, the arm still there; budget
  ``touch_retries`` re-aims per candidate): ``CentreBetweenTouches``, ``TouchReAim``,
  ``SidePush``.  Each moves the arm straight up and re-plans the same candidate moved along its
  closing direction.
* after the outcome (the arm back at neutral; budget ``second_tries`` per attempt):
  ``TryNextCandidate`` (both fingers touched: the object does not fit that way),
  ``TurnAfterEmptyClose`` (the fingers closed on nothing though no tip touched: the frame was
  off across the closing direction; a fresh frame, the grasp there turned a quarter) and
  ``LookAgain`` (the touches or a descent moved the object: a fresh frame).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from twin.camera import RGBDFrame
from twin.drivers.base import ExecutionResult
from twin.finger_clearance import at_inner_edge, centre_between_touches, half_way_back, side_shift, touch_shift
from twin.outcomes import Outcome
from twin.perception.detector import Detection
from twin.trajectory import TrajectoryError

from .planner import Candidate, GraspPlan
from .records import AttemptDetails, NextCandidate, TouchNote
from .settings import EMPTY_CLOSE_RADIUS, NEXT_CANDIDATE_REJECTIONS

if TYPE_CHECKING:
    from .executive import GraspExecutive


@dataclass
class TouchReading:
    """What the wrench said at a guarded stop: a tip's touch ``contact`` (m along the closing
    direction) or a push from the side ``push`` (N along it), as measured; the note records them
    at the report's resolution."""

    note: TouchNote
    contact: float | None = None
    push: float | None = None


@dataclass
class PassOutcome:
    """How one pass (approach, descent, close, lift, judge) ended.  ``touch``: the descent
    stopped on contact and the arm is still there (the retreat waits for the recoveries)."""

    outcome: Outcome
    message: str
    touch: TouchReading | None = None
    stop: ExecutionResult | None = None
    pushed: float | None = None            # N: the descent pushed something, then an empty close


@dataclass
class History:
    """What the recoveries know of the attempt so far."""

    frame: RGBDFrame                       # the attempt's first frame and what it detected
    detection: Detection
    details: AttemptDetails
    candidate: GraspPlan                   # the candidate being tried (as first planned)
    last_plan: GraspPlan                   # the plan carried out last (re-aimed, perhaps)
    touches_before: int = 0                # notes in ``details.touches`` before this candidate's
    second_tries: int = 0                  # candidates tried after the first
    no_other: list[str] | None = None      # the next-candidate search found none: its last rejections

    def candidate_notes(self) -> list[TouchNote]:
        """The touch notes of the candidate being tried, oldest first."""
        return (self.details.touches or [])[self.touches_before:]

    def previous_note(self) -> TouchNote | None:
        """The note before the newest one of this candidate (None: the newest is its first)."""
        notes = self.candidate_notes()
        return notes[-2] if len(notes) >= 2 else None

    def re_aim_declined(self) -> bool:
        """The newest touch of this candidate was not re-aimed from (its note says why: a wrench
        too noisy for the touch, a shift beyond the cap, no plan for the moved grasp, no re-aims
        left), so a touch recovery has nothing more to offer it."""
        notes = self.candidate_notes()
        return bool(notes) and notes[-1].why_not is not None

    def stuck(self, out: PassOutcome, fingers) -> bool:
        """The pass ended blocked and the touches cannot be made to help this candidate: both
        fingers' tips have touched (the object does not fit that way) or the last touch was not
        re-aimed from."""
        return out.outcome is Outcome.BLOCKED and (self.both_fingers_touched(fingers) or self.re_aim_declined())

    def stuck_grasps(self) -> tuple:
        """The grasps the stuck candidate was tried at (as first planned, and as last re-aimed):
        another plan near them would meet the same (``FailureMemory.for_now``)."""
        return (self.candidate.grasp, self.last_plan.grasp)

    def inner_edge_touches(self, contact: float, fingers) -> int:
        """How many touches before the newest one of this candidate met the same tip as
        ``contact`` at its inner edge (``finger_clearance.at_inner_edge``) and were re-aimed from."""
        return sum(1 for t in self.candidate_notes()[:-1]
                   if t.re_aimed and t.contact is not None and t.contact * contact > 0
                   and at_inner_edge(t.contact, t.spread, fingers))

    def both_fingers_touched(self, fingers) -> bool:
        """Both fingers' tips have touched the object's top in this attempt's descents."""
        sides = {np.sign(t.contact) for t in self.details.touches or []
                 if t.contact is not None and fingers.touched(t.contact, t.spread) == "tip"}
        return len(sides) == 2


class Recovery(Protocol):
    """One recovery: when it applies, and the plan it makes."""

    name: str            # its switch in ``executive.recoveries``
    at_touch: bool       # runs with the arm at the touch (a re-aim) or after the outcome

    def applies(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> bool: ...

    def next_plan(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> GraspPlan | None: ...


# ------------------------------------------------------------------ at the touch
def re_aimed(plan: GraspPlan, note: TouchNote, shift: float, history: History,
             ex: "GraspExecutive") -> GraspPlan | None:
    """``plan``'s grasp moved ``shift`` m along its closing direction (in the frame's terms), the
    arm straight up from the touch to the new pre-grasp height, and the grasp planned from there;
    None where any step cannot be made (``note.why_not`` says which)."""
    note.set_shift(shift)
    axis = np.array([math.cos(plan.seen.yaw), math.sin(plan.seen.yaw), 0.0])
    seen = dataclasses.replace(plan.seen, position=plan.seen.position + shift * axis)
    offset = float(plan.grasp.position[2] - plan.seen.position[2])
    c = ex.config
    pre_z = max(plan.grasp.position[2] + c.approach_height, plan.grasp.top_z + c.min_clearance)
    try:
        up = ex.motions.up_from_here(pre_z - float(ex.driver.tcp_pose(ex.arm)[2, 3]), plan.yaw)
    except TrajectoryError as exc:
        note.why_not = f"no way up from the touch: {exc}"
        return None
    if up is None:
        note.why_not = "no IK straight up from the touch"
        return None
    ex.motions.run(up, "up from the touch", history.details)
    rejected: list = []
    again = ex.planner.plan_motions(Candidate(plan.index, plan.rect, plan.seen, plan.table_here), seen, plan.moved,
                                    ex.driver.joint_positions(ex.arm), plan.frame, rejected, offset=offset)
    if again is None:
        note.why_not = "; ".join(str(r) for r in rejected) or "no plan for the re-aimed grasp"
    return again


class CentreBetweenTouches:
    """The other finger's tip touched after a re-aim onto the object's edge: that move overshot,
    and both of the object's edges have now been felt; the grasp goes between them
    (``twin.finger_clearance.centre_between_touches``)."""

    name, at_touch = "centring", True

    def applies(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> bool:
        a, last = out.touch.contact, history.previous_note()
        return (a is not None and ex.fingers.touched(a, out.touch.note.spread) == "tip" and last is not None
                and last.error is not None and last.re_aimed and last.contact is not None and last.contact * a < 0)

    def next_plan(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> GraspPlan | None:
        plan, note, a = history.last_plan, out.touch.note, out.touch.contact
        t = touch_shift(plan.frame, plan.seen, ex.fingers, plan.table_here, a, spread=note.spread)
        if t.error is not None:
            note.set_error(t.error)
        last = history.previous_note()
        note.between_touches = True
        return re_aimed(plan, note, centre_between_touches(a, last.contact, last.shift), history, ex)


class TouchReAim:
    """A finger's tip touched the object's top: the wrench says where, which says how far the
    object really is from where the frame showed it (``twin.finger_clearance.touch_shift``)."""

    name, at_touch = "touch_reaim", True

    def applies(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> bool:
        return out.touch.contact is not None

    def next_plan(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> GraspPlan | None:
        plan, note = history.last_plan, out.touch.note
        t = touch_shift(plan.frame, plan.seen, ex.fingers, plan.table_here, out.touch.contact, spread=note.spread,
                        inner_before=history.inner_edge_touches(out.touch.contact, ex.fingers))
        if t.error is not None:
            note.set_error(t.error)
        if t.shift is None:
            note.why_not = t.why
            return None
        return re_aimed(plan, note, t.shift, history, ex)


class SidePush:
    """A push from the side (a tip on a steep flank): along the push by half a tip, less where
    the frame shows less room (``side_shift``); after pushes from both sides, half way back
    (``half_way_back``)."""

    name, at_touch = "side_push", True

    def applies(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> bool:
        return out.touch.push is not None

    def next_plan(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> GraspPlan | None:
        plan, note, push = history.last_plan, out.touch.note, out.touch.push
        t = side_shift(plan.frame, plan.seen, ex.fingers, plan.table_here, push)
        if t.shift is None:
            note.why_not = t.why
            return None
        last = history.previous_note()
        back = None if last is None or not last.re_aimed else half_way_back(push, last.side_push, last.shift)
        if back is not None:
            note.between_pushes = True
        return re_aimed(plan, note, t.shift if back is None else back, history, ex)


# ------------------------------------------------------------------ after the outcome
class TryNextCandidate:
    """The descent is stopped and the touches cannot help this candidate (``History.stuck``):
    both fingers have touched, so the object does not fit between the pads that way, or the
    last touch was not re-aimed from (a wrench too noisy to place it, a shift beyond the cap).
    The frame's next candidate is tried (from neutral); a candidate near the stuck grasp would
    meet the same and is not tried as proposed (the planner's failure memory: where no other
    candidate is left, the stuck one turned a quarter, where the frame shows it clear)."""

    name, at_touch = "next_candidate", False

    def applies(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> bool:
        return history.stuck(out, ex.fingers)

    def next_plan(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> GraspPlan | None:
        with ex.memory.for_now(*history.stuck_grasps()):
            again, rejected = ex.plan(history.frame, history.detection)
        if again is None:
            history.no_other = [str(r) for r in rejected[-NEXT_CANDIDATE_REJECTIONS:]]
            return None
        history.details.next_candidate = NextCandidate(again.index)
        return again


class LookAgain:
    """The scene has changed under the frame, or the frame has nothing better: the touches may
    have pushed the object (the descent stuck, ``History.stuck``, and the frame has no other
    candidate), or a descent pushed something below the guard and the fingers then closed on
    nothing.  A fresh frame (the arm at neutral) and its best candidate; after a stuck descent,
    a candidate within the failure memory's reach of the stuck grasp is not tried as proposed
    (the fresh frame of an unmoved object would propose it again)."""

    name, at_touch = "look_again", False

    def applies(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> bool:
        return (history.stuck(out, ex.fingers)
                or (out.outcome is Outcome.NO_CONTACT and out.pushed is not None))

    def next_plan(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> GraspPlan | None:
        blocked = out.outcome is Outcome.BLOCKED
        with ex.memory.for_now(*(history.stuck_grasps() if blocked else ())):
            again, rejected = ex.plan(*ex.perceive())
        if again is not None:
            history.details.next_candidate = NextCandidate(again.index, looked_again=True)
            return again
        why = (history.no_other or [] if blocked else []) + [str(r) for r in rejected[-NEXT_CANDIDATE_REJECTIONS:]]
        history.details.next_candidate = NextCandidate(
            why_not="; ".join(why) or ("no other candidate" if blocked else "no candidate in a fresh look"))
        return None


class TurnAfterEmptyClose:
    """The fingers closed on nothing and no tip touched the object's top on the way down.  An
    object off the grasp along the closing direction by more than the open pads' room would
    have met a tip (a touch, re-aimed from), so the frame was most likely off *across* it, where
    no touch can tell: the pads came down beside the object, or on a chord of a round one,
    which the close squeezed out sideways (a calibration error does this).  A descent that
    pushed something on the way down (``PassOutcome.pushed``) may have grazed the object's flank
    the same way.  A fresh frame (the object may have moved), and its candidates within
    ``EMPTY_CLOSE_RADIUS`` and ``avoid_turn`` of the failed grasp turned a quarter
    (``Planner.plan``'s ``turn_failed``): the error then lies along the closing direction,
    where the touch finds it.  One the frame shows would not fit turned is skipped; candidates
    elsewhere are tried as proposed.  Asked before ``LookAgain``, which (where this one is
    switched off) retries a pushed empty close's fresh frame as proposed."""

    name, at_touch = "turn_after_empty_close", False

    def applies(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> bool:
        return out.outcome is Outcome.NO_CONTACT

    def next_plan(self, out: PassOutcome, history: History, ex: "GraspExecutive") -> GraspPlan | None:
        frame, det = ex.perceive()
        with ex.memory.for_now(history.last_plan.grasp, radius=EMPTY_CLOSE_RADIUS):
            again, rejected = ex.plan(frame, det, turn_failed=True)
        if again is None:
            history.details.next_candidate = NextCandidate(
                why_not="; ".join(str(r) for r in rejected[-NEXT_CANDIDATE_REJECTIONS:]) or "no candidate in a fresh look")
            return None
        turned = again.moved is not None and again.moved.quarter_because is not None
        history.details.next_candidate = NextCandidate(again.index, looked_again=True, turned=turned)
        return again


#: The recoveries in the order they are asked: the more particular first.
RECOVERIES: tuple[Recovery, ...] = (CentreBetweenTouches(), TouchReAim(), SidePush(), TryNextCandidate(),
                                    TurnAfterEmptyClose(), LookAgain())


class RecoveryLoop:
    """Asks the recoveries switched on in ``ex.config.recoveries``, in ``RECOVERIES`` order,
    within their budgets: ``touch_retries`` re-aims per candidate, ``second_tries`` candidates
    after the first per attempt."""

    def __init__(self, ex: "GraspExecutive", recoveries: tuple[Recovery, ...] = RECOVERIES):
        on = ex.config.recoveries
        self.ex = ex
        self.at_touch = [r for r in recoveries if r.at_touch and getattr(on, r.name)]
        self.after = [r for r in recoveries if not r.at_touch and getattr(on, r.name)]
        self.switched_off = [r.name for r in recoveries if r.at_touch and not getattr(on, r.name)]

    def re_aim(self, out: PassOutcome, history: History) -> GraspPlan | None:
        """At a touch: the re-aimed plan of the first recovery that applies; None where none
        can (the touch's note says why)."""
        note = out.touch.note
        if note.why_not is not None:
            return None
        retries = self.ex.config.touch_retries
        if len(history.candidate_notes()) - 1 >= retries:
            note.why_not = f"no re-aims left (touch_retries {retries})"
            return None
        for r in self.at_touch:
            if r.applies(out, history, self.ex):
                return r.next_plan(out, history, self.ex)
        note.why_not = ("no re-aim for such a touch is switched on (executive.recoveries: "
                        f"{', '.join(self.switched_off)} off)")
        return None

    def second_try(self, out: PassOutcome, history: History) -> GraspPlan | None:
        """After the outcome: another candidate's plan, from the first recovery that applies and
        finds one; None where none does or the budget is spent."""
        if history.second_tries >= self.ex.config.second_tries:
            return None
        for r in self.after:
            if r.applies(out, history, self.ex):
                again = r.next_plan(out, history, self.ex)
                if again is not None:
                    history.second_tries += 1
                    history.candidate = history.last_plan = again
                    history.touches_before = len(history.details.touches or [])
                    return again
        return None
