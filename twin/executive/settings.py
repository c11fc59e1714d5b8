"""How the executive carries out a grasp: ``ExecutiveConfig`` and the named thresholds it uses."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from twin.config import (DEFAULT_GUARD_FORCE, DEFAULT_SHAKE_AMPLITUDE, DEFAULT_SHAKE_MOVES, DEFAULT_TOUCH_RETRIES,
                         ExecutiveSettings, RecoverySettings)

#: rad, how far a candidate turned a quarter may be refined further about the vertical.
TURNED_MAX_TURN = math.radians(20.0)
#: Surface points of the object a candidate turned a quarter must hold between its pads (``refine``'s
#: ``min_between``, asked of the turned pose as it is too).
TURNED_MIN_BETWEEN = 5
#: m: after the fingers closed on nothing with no touch on the way down, a fresh frame's candidate
#: this near the grasp (and within ``avoid_turn`` of its yaw) is tried turned a quarter: the close
#: may have pushed the object this far across (``recoveries.TurnAfterEmptyClose``).
EMPTY_CLOSE_RADIUS = 0.03
#: m: a table seen in the frame within this of the configured height is taken as the configured one.
TABLE_SEEN_TOLERANCE = 1e-3
#: m: a descent whose slow stretch starts less than this below the pre-grasp is one slow line.
MIN_FAST_STRETCH = 1e-3
#: A descent that stops more than this short of the grasp pose (rad, any joint) gets its lift
#: re-planned from the measured joints (beyond ``START_TOLERANCE`` it counts as blocked).
LIFT_REPLAN_TOLERANCE = 0.005
#: m above the table below which the retreat first goes straight up, and by how much.
RETREAT_LOW = 0.08
RETREAT_UP = 0.10
#: The rejections an attempt that found no plan quotes in its message (the last ones).
MESSAGE_REJECTIONS = 3
#: The rejections of the next-candidate search quoted where it found none (the last ones).
NEXT_CANDIDATE_REJECTIONS = 2


@dataclass(frozen=True)
class ExecutiveConfig:
    """How a grasp is carried out.  Metres, seconds, newtons, radians."""

    approach_height: float = 0.10      # pre-grasp above the grasp
    min_clearance: float = 0.06        # pre-grasp at least this above the object's top
    lift_height: float = 0.15          # lift above the grasp
    waypoint_spacing: float = 0.01     # IK waypoints along straight lines
    hold_time: float = 1.0             # hold after the lift (and the shake) before judging
    shake_amplitude: float = DEFAULT_SHAKE_AMPLITUDE   # m: after the lift, straight moves this far
                                       # sideways and back, along the gripper's y then x axis
    shake_moves: int = DEFAULT_SHAKE_MOVES   # the shake's sideways moves (0: no shake)
    max_candidates: int = 5            # grasps tried in planning, best quality first
    max_joint_step: float = 0.25       # rad between neighbouring IK waypoints (no flips)
    gripper_force: float | None = None # N; default the gripper's limit
    guard_force: float | None = DEFAULT_GUARD_FORCE   # N; the descent and the close stop above
                                       # this contact force (None: unguarded)
    guard_height: float = 0.015        # the descent slows down this far above the object's top
    guard_speed: float = 0.013         # m/s, the TCP's speed on that last stretch, reached at once: with
                                       # the wrench read at 100 Hz the stop comes ~30 ms after the force
                                       # crosses the guard, ~0.4 mm further into the contact
    guard_speed_scale: float = 0.08    # fraction of the velocity limits on that last stretch, at most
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
                                       # grasp is skipped (``FailureMemory``)
    touch_retries: int = DEFAULT_TOUCH_RETRIES   # re-aims per candidate after a guarded descent
                                       # stopped by a touch (touch re-aim, side push, centring
                                       # together); 0: report it blocked at once
    second_tries: int = 1              # per attempt: candidates tried after the first one (the
                                       # frame's next candidate, or a fresh look's best)
    touch_force: float = 4.0           # N: a descent whose peak contact force reached this (below
                                       # the guard) and whose fingers then closed on nothing pushed
                                       # the object away: the frame is out of date, and the attempt
                                       # looks again (on a noisy wrench a false reading costs
                                       # one more look after a grasp that failed anyway)
    recoveries: RecoverySettings = field(default_factory=RecoverySettings)   # which are on

    @classmethod
    def from_settings(cls, s: ExecutiveSettings, **kwargs) -> "ExecutiveConfig":
        """The configuration a setup file's ``executive:`` section (``ExecutiveSettings``) says,
        with ``kwargs`` (e.g. ``drop_at``) on top."""
        return cls(guard_force=s.guard_force, touch_retries=s.touch_retries, second_tries=s.second_tries,
                   touch_force=s.touch_force, recoveries=s.recoveries, shake_amplitude=s.shake_amplitude,
                   shake_moves=s.shake_moves, **kwargs)
