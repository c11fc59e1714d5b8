"""How a grasp attempt ends and what the arm touched on the way: typed results shared by the
drivers, the executive and the trial's reports."""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol


class Outcome(str, enum.Enum):
    """The one code every attempt ends with.  Its value is what reports and file names show."""

    SUCCESS = "success"                      # the judge saw the object held after lift and hold
    NO_GRASP_DETECTED = "no_grasp_detected"  # no grasp above the network's quality threshold
    IK_FAILED = "ik_failed"                  # no candidate could be reached (each one's reason kept)
    NO_CLEAR_GRASP = "no_clear_grasp"        # every candidate's open fingers would land on a surface
    COLLISION = "collision"                  # the arm hit something
    BLOCKED = "blocked"                      # a guarded move (descent, close) stopped on contact
    NO_CONTACT = "no_contact"                # the fingers closed on nothing
    SLIPPED = "slipped"                      # held after closing, not after the lift and hold
    MULTIPLE_OBJECTS = "multiple_objects"    # clutter: two or more objects came up together (no success)
    DISTURBED = "disturbed"                  # clutter: nothing came up, but another object moved > 2 cm
    ERROR = "error"                          # a fault (safety refusal, driver error); the arm stopped

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)

    @property
    def success(self) -> bool:
        return self is Outcome.SUCCESS


#: Every outcome code, in report order.
OUTCOMES = tuple(o.value for o in Outcome)


@dataclass(frozen=True)
class Contact:
    """A contact of the robot with something other than itself, as a driver reports it."""

    link: str          # the robot's link (URDF name)
    other: str         # "table", an object's name, or "body<id>" for anything else
    finger: bool       # the link is a gripper finger (pad or tip)

    def __str__(self) -> str:
        return f"{self.link}->{self.other}"


class TablePoint(Protocol):
    """A point on the table, robot base frame (m)."""

    x: float
    y: float


class AttemptRecord(Protocol):
    """What the staging of a trial reads and amends of an attempt's result (``twin.sim.stage``
    judges clutter rounds by it); ``twin.executive.AttemptResult`` is one."""

    outcome: Outcome
    message: str

    @property
    def grasp_base(self) -> TablePoint | None:
        """Where the chosen grasp is on the table; None: no grasp was chosen."""
