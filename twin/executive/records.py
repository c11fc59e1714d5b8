"""What an attempt records: the chosen grasp, the motions (the shake among them), the closes, the
touches, the rejected candidates.

Every record holds SI units (metres, radians, newtons) and writes the report's units (mm, degrees)
in ``to_dict``; the attempts CSV's columns and the trial's touch summary are derived from them.
"""
from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field

import numpy as np

from twin.camera import RGBDFrame
from twin.grasp import GraspRectangle
from twin.outcomes import Outcome
from twin.perception.detector import Detection


def _mm(m: float) -> float:
    """A length kept at the report's resolution (0.1 mm), in metres."""
    return 1e-3 * round(m * 1e3, 1)


def _csv(column: str) -> dict:
    """Field metadata: the field is the attempts CSV's column ``column`` (``csv_columns``)."""
    return {"csv": column}


class RejectReason(enum.Enum):
    """Why the planner passed over a candidate."""

    NOT_ON_TABLE = "not_on_table"          # no table grasp under the rectangle (depth, geometry)
    FINGERS_BLOCKED = "fingers_blocked"    # the open fingers would not come down clear
    FAILED_BEFORE = "failed_before"        # a grasp failed there before in this scene
    OUTSIDE_WORKSPACE = "outside_workspace"
    NO_IK = "no_ik"                        # no IK for the pre-grasp, or along a straight line
    NO_TRAJECTORY = "no_trajectory"        # no feasible timing (``TrajectoryError``)

    @property
    def clearance(self) -> bool:
        """The candidate was refused for where its fingers would land, not for the arm."""
        return self in (RejectReason.FINGERS_BLOCKED, RejectReason.FAILED_BEFORE)


@dataclass(frozen=True)
class Rejection:
    """One candidate the planner passed over: which (0 = best quality), why, and what it saw."""

    candidate: int
    reason: RejectReason
    text: str

    def __str__(self) -> str:
        return f"#{self.candidate}: {self.text}"


@dataclass(frozen=True)
class FingerMove:
    """How the finger check moved a candidate: along its closing direction, about the vertical
    (a quarter turn included), across it; and why a quarter turn was made."""

    shift: float                        # m
    turn: float                         # rad
    across: float = 0.0                 # m
    quarter_because: str | None = None  # "failed_before" or "fingers_blocked"

    def to_dict(self) -> dict:
        d = {"shift_mm": round(self.shift * 1e3, 1), "turn_deg": round(math.degrees(self.turn), 1)}
        if self.across:
            d["across_mm"] = round(self.across * 1e3, 1)
        if self.quarter_because is not None:
            d[self.quarter_because] = True
        return d


@dataclass
class TouchNote:
    """A guarded descent stopped by contact, and what the executive made of it.

    ``contact`` (m along the closing direction from the TCP, + toward the pad at +a) where the
    wrench says a finger's tip pressed, or ``side_push`` (N along the closing direction) where it
    was a push from the side; ``axis`` the closing direction (rad, base frame); ``error`` how far
    (m) the object's edge was from where the frame showed it; ``shift`` the move made (m);
    ``why_not`` why the grasp was not re-aimed; ``spread`` (m) how far the wrench's noise may have
    moved the contact (``finger_clearance.touch_spread``, 0 for an exact wrench).  Lengths and
    forces are kept at the report's resolution (0.1 mm, 0.1 N), so later re-aims computed from a
    note are the ones the report shows.
    """

    peak: float                         # N
    contact: float | None = None
    side_push: float | None = None
    axis: float | None = None
    error: float | None = None
    shift: float | None = None
    between_touches: bool = False       # centred between the two fingers' touches
    between_pushes: bool = False        # half way back after pushes from both sides
    why_not: str | None = None
    spread: float = 0.0                 # m

    @property
    def re_aimed(self) -> bool:
        """The grasp was moved after this touch and the descent tried again."""
        return self.shift is not None and self.why_not is None

    def set_contact(self, contact: float) -> None:
        self.contact = _mm(contact)

    def set_error(self, error: float) -> None:
        self.error = _mm(error)

    def set_spread(self, spread: float) -> None:
        self.spread = _mm(spread)

    def set_shift(self, shift: float) -> None:
        self.shift = _mm(shift)

    def to_dict(self) -> dict:
        d: dict = {"peak_n": round(self.peak, 1)}
        if self.contact is not None:
            d["contact_mm"] = round(self.contact * 1e3, 1)
        if self.side_push is not None:
            d["side_push_n"] = round(self.side_push, 1)
        if self.axis is not None:
            d["axis_deg"] = round(math.degrees(self.axis), 1)
        if self.error is not None:
            d["error_mm"] = round(self.error * 1e3, 1)
        if self.between_pushes:
            d["between_pushes"] = True
        if self.between_touches:
            d["between_touches"] = True
        if self.shift is not None:
            d["shift_mm"] = round(self.shift * 1e3, 1)
        if self.why_not is not None:
            d["why_not"] = self.why_not
        if self.spread:
            d["spread_mm"] = round(self.spread * 1e3, 1)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TouchNote":
        """A note as a report holds it (``to_dict``)."""
        def m(key):
            return None if key not in d else 1e-3 * float(d[key])
        return cls(float(d["peak_n"]), m("contact_mm"), d.get("side_push_n"),
                   None if "axis_deg" not in d else math.radians(d["axis_deg"]), m("error_mm"), m("shift_mm"),
                   bool(d.get("between_touches")), bool(d.get("between_pushes")), d.get("why_not"),
                   m("spread_mm") or 0.0)


@dataclass(frozen=True)
class NextCandidate:
    """The attempt tried another candidate: the frame's next one (``index``), a fresh frame's
    best (``looked_again``; ``turned``: turned a quarter from the grasp that closed on nothing),
    or none, and why not."""

    index: int | None = None
    looked_again: bool = False
    why_not: str | None = None
    turned: bool = False

    def to_dict(self) -> dict:
        if self.index is None:
            return {"why_not": self.why_not}
        d = {"index": self.index}
        if self.looked_again:
            d["looked_again"] = True
        if self.turned:
            d["turned"] = True
        return d


@dataclass(frozen=True)
class Shake:
    """The shake after the lift: how far each sideways move went from the lift point (m) and how
    many were made; why fewer or smaller ones than configured (``cut_because``), or why none
    (``why_not``)."""

    amplitude: float = 0.0              # m
    moves: int = 0
    cut_because: str | None = None
    why_not: str | None = None

    def to_dict(self) -> dict:
        if self.why_not is not None:
            return {"why_not": self.why_not}
        d = {"amplitude_mm": round(self.amplitude * 1e3, 1), "moves": self.moves}
        if self.cut_because is not None:
            d["cut_because"] = self.cut_because
        return d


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

    motion: str                         # approach, descent, lift, shake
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
    rejected: list[Rejection] | None = None     # the candidates before the chosen one, and why
    not_on_table: list[str] | None = None       # candidates the support check dropped, and why
    robot_pixels: int | None = None             # pixels of the frame the robot's own links cover
    fingers_moved: FingerMove | None = None     # the finger check moved the chosen grasp
    motions: list[Motion] = field(default_factory=list)
    closes: int = field(default=0, metadata=_csv("closes"))   # gripper closes, every pass's together
    gap_after_close_m: float | None = None
    shake: Shake | None = None                  # the shake after the lift (``shake_moves`` 0: none)
    blocked_force_n: float | None = None        # a guarded move stopped: the peak contact force (N)
    descent_short_rad: float | None = None      # the descent stopped this far from the grasp pose
    lift_replanned_from_rad: float | None = None
    retreat_error: str | None = None            # the retreat after a judged grasp failed
    drop_off_error: str | None = None           # the object could not be carried to ``drop_at``
    recovered: bool | None = None               # after an error: the arm went back to neutral
    next_candidate: NextCandidate | None = None  # another candidate tried (``recoveries``)
    touches: list[TouchNote] | None = None      # guarded descents stopped by contact
    pushed_n: float | None = None               # the descent pushed something below the guard
                                                # (peak N, at least ``touch_force``) and the fingers
                                                # then closed on nothing

    def to_dict(self) -> dict:
        """The report's ``details``: only what happened (fields left None are left out)."""
        d = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None or (f.name == "motions" and not v):
                continue
            if f.name == "rejected":
                v = [str(r) for r in v]
            elif f.name == "touches":
                v = [t.to_dict() for t in v]
            elif f.name == "motions":
                v = [dataclasses.asdict(m) for m in v]
            elif hasattr(v, "to_dict"):
                v = v.to_dict()
            d[f.name] = v
        return d


#: The timings of an attempt (``AttemptResult.timings_ms``) that the CSV has a column for:
#: the frame's capture, perception (the network, the self-mask within it), planning and
#: execution, which add up to the attempt's wall time.
TIMED_STAGES = ("capture", "perception", "planning", "execution", "wall")
#: Those and the self-mask (part of perception): the medians a trial's summary reports.
REPORTED_TIMINGS = ("capture", "perception", "self_mask", "planning", "execution", "wall")
#: The records whose fields name CSV columns, and their keys in an attempt's report entry.
CSV_RECORDS = ((ImageGrasp, "grasp_image"), (BaseGrasp, "grasp_base"), (AttemptDetails, "details"))


def csv_columns() -> list[str]:
    """The attempts CSV's columns: the attempt's identity and outcome, then every record field
    that names a column, then the stage timings."""
    fields = [f.metadata["csv"] for rec, _ in CSV_RECORDS for f in dataclasses.fields(rec) if "csv" in f.metadata]
    return ["object", "trial", "success", "first_close_success", "outcome", "message", *fields,
            *(f"{k}_ms" for k in TIMED_STAGES)]


def csv_row(record: dict) -> dict:
    """One CSV row from an attempt's report entry (``AttemptResult.to_dict`` plus ``object`` and
    ``trial``); a column the attempt never reached (or its report did not record) is empty."""
    first = record.get("first_close_success")
    row = {"object": record["object"], "trial": record["trial"], "success": int(record["success"]),
           "first_close_success": None if first is None else int(first),
           "outcome": record["outcome"], "message": record["message"]}
    for rec, key in CSV_RECORDS:
        for f in dataclasses.fields(rec):
            if "csv" in f.metadata:
                row[f.metadata["csv"]] = record.get(key, {}).get(f.name)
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

    @property
    def first_close_success(self) -> bool:
        """It succeeded on the attempt's first close: no pass closed the gripper before the one
        that held."""
        return self.success and self.details.closes == 1

    def to_dict(self) -> dict:
        """The report entry: plain JSON types, the outcome as its code."""
        return {"outcome": self.outcome.value, "success": self.success,
                "first_close_success": self.first_close_success, "message": self.message,
                "grasp_image": {} if self.grasp_image is None else dataclasses.asdict(self.grasp_image),
                "grasp_base": {} if self.grasp_base is None else dataclasses.asdict(self.grasp_base),
                "timings_ms": dict(self.timings_ms), "details": self.details.to_dict()}
