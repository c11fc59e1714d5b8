"""The errors of the hand-eye calibration (planning, collection and solving raise them)."""
from __future__ import annotations


class CalibrationError(RuntimeError):
    """The calibration could not be carried out or solved."""


class InsufficientPosesError(CalibrationError):
    """Too few poses gave a usable detection of the board to solve the eye-to-hand problem.

    Attributes:
        usable: poses with a usable detection.
        required: the fewest the solve accepts.
        attempted: poses visited.
        skipped: the ``calibration.collect.SkippedPose`` entries, with their reasons.
    """

    def __init__(self, usable: int, required: int, attempted: int, skipped: list | None = None):
        self.usable, self.required, self.attempted = usable, required, attempted
        self.skipped = list(skipped or [])
        why = "; ".join(f"pose {s.index}: {s.reason}" for s in self.skipped[:5])
        more = f" (+{len(self.skipped) - 5} more)" if len(self.skipped) > 5 else ""
        super().__init__(f"only {usable} usable pose(s) of {attempted} visited, but the eye-to-hand "
                         f"solve needs at least {required}"
                         + (f"; skipped: {why}{more}" if why else ""))
