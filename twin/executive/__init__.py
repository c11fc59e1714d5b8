"""The grasp executive: one grasp attempt, as the paper's robot made it.

An attempt (``GraspExecutive.attempt``) runs these stages, each timed:

1. perceive (``GraspExecutive.perceive``): capture a frame; the robot's own pixels out; crop,
   preprocess, run the network, decode the candidates on the table's objects.
2. plan (``planner.Planner``): for each candidate, best quality first: image -> camera -> base
   frame; the finger check moves it until its open fingers come down clear; a candidate near a
   remembered failure is passed over; IK along the straight approach and lift, ruckig timing.
   Only where no candidate can be tried as proposed, the first such one turned a quarter.
3. execute (one pass: ``GraspExecutive._pass``): open, approach, guarded descent (slow over the
   object's top), guarded close, lift, hold, judge, drop-off (clutter removal), retreat.
4. recover (``recoveries``): a pass that did not end well is answered by the recoveries that
   apply, within their budgets: at a touch the grasp is re-aimed (``TouchReAim``,
   ``CentreBetweenTouches``, ``SidePush``), after a blocked or pushed attempt another candidate
   is tried (``TryNextCandidate``, ``LookAgain``).

Every attempt ends with one outcome (``twin.outcomes.Outcome``).  Success is decided by a judge
(``judges``): in the twin from the object's true pose, on the real robot from the gripper (and
the operator).  What happened is in typed records (``records``).
"""
from twin.outcomes import OUTCOMES, Contact, Outcome  # noqa: F401 (re-exported)

from .executive import ATTEMPT_ERRORS, GraspExecutive  # noqa: F401
from .judges import GripperJudge, SuccessJudge  # noqa: F401
from .motions import Motions  # noqa: F401
from .planner import FAILED_BEFORE, FINGERS_BLOCKED, FailureMemory, GraspPlan, Planner  # noqa: F401
from .records import (REPORTED_TIMINGS, TIMED_STAGES, AttemptDetails, AttemptResult, BaseGrasp,  # noqa: F401
                      FingerMove, ImageGrasp, Motion, NextCandidate, RejectReason, Rejection, TouchNote, csv_columns, csv_row)
from .recoveries import (RECOVERIES, CentreBetweenTouches, History, LookAgain, PassOutcome, Recovery,  # noqa: F401
                         RecoveryLoop, SidePush, TouchReAim, TouchReading, TryNextCandidate)
from .settings import (LIFT_REPLAN_TOLERANCE, TURNED_MIN_BETWEEN, ExecutiveConfig)  # noqa: F401
