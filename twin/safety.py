"""The one validation function every command to a robot passes, simulated or real.

``check_command`` rejects NaN, positions outside the joint limits, velocities above the
velocity limits (scaled by the speed scale), steps between setpoints that would need more than
that velocity, and TCP positions outside the workspace box; ``WorkspacePath`` applies the
workspace rule along a whole trajectory (an arm outside the box may come back into it).
``check_command`` returns the command that will actually be sent: positions clipped into the
limits by at most ``tolerance`` (numerical noise from trajectory generation), never more.
``check_setpoints`` is ``check_command`` over a trajectory's setpoints at once.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from twin.config import DEFAULT_WORKSPACE, ArmConfig, Workspace  # noqa: F401 (re-exported)


class SafetyError(RuntimeError):
    """A command was refused by the safety layer; the message says which joint and why."""


class WorkspacePath:
    """The workspace rule along one trajectory, fed the TCP position of each setpoint in order.

    A trajectory that starts inside the box must stay inside it.  One that starts outside (the
    arm tucked, moved by hand, or parked beside the table) may only come back: it must end inside
    the box, the first setpoint inside ends the return (the rest must stay inside), and until
    then the TCP may not go lower than where it started or than the box's floor, whichever is
    lower, so the way back cannot reach down to the table.  (From Baxter's tuck pose the arm
    swings out behind and beside the box on the way to neutral; the twin preview checks that
    swing for collisions.)  Without this an arm outside the box could not be moved at all.

    Args:
        workspace: the box.
        start: TCP position (3, m, base frame) where the arm is now.
    """

    #: m the way back may dip below its floor (rounding)
    FLOOR_SLACK = 1e-6

    def __init__(self, workspace: "Workspace", start):
        self.workspace = workspace
        self.start = np.asarray(start, dtype=float).reshape(3)
        self.inside = workspace.contains(self.start)
        self.floor = min(float(self.start[2]), float(workspace.min[2]))

    def _box(self) -> str:
        return f"{list(self.workspace.min)}..{list(self.workspace.max)}"

    def check(self, p, where: str = "a setpoint") -> None:
        """Check the next setpoint's TCP position ``p`` (3, m).

        Raises:
            SafetyError: it leaves the box, or, on the way back into it, goes below the floor.
        """
        p = np.asarray(p, dtype=float).reshape(3)
        if self.workspace.contains(p):
            self.inside = True
            return
        if self.inside:
            raise SafetyError(f"TCP {np.round(p, 3).tolist()} m at {where} would leave the workspace {self._box()}")
        if p[2] < self.floor - self.FLOOR_SLACK:
            raise SafetyError(f"the arm starts outside the workspace {self._box()} (TCP "
                              f"{np.round(self.start, 3).tolist()} m); on the way back the TCP may not go below "
                              f"z = {self.floor:.3f} m, but at {where} it would be at {np.round(p, 3).tolist()} m")

    def finish(self) -> None:
        """After the last setpoint.

        Raises:
            SafetyError: the trajectory started outside the box and does not end inside it.
        """
        if not self.inside:
            raise SafetyError(f"the arm starts outside the workspace {self._box()} (TCP "
                              f"{np.round(self.start, 3).tolist()} m) and this trajectory does not bring it "
                              "back inside: move it into the workspace first")


#: Default TCP box: in front of Baxter, from 8 mm above the table top (the finger pads reach
#: ~5 mm below the TCP) to shoulder height.


@dataclass(frozen=True)
class SafeCommand:
    """What will actually be sent: joint positions (rad) and velocities (rad/s) of one arm."""

    names: tuple[str, ...]
    positions: np.ndarray
    velocities: np.ndarray | None


def check_command(arm: ArmConfig, positions, velocities=None, *, previous=None, dt: float | None = None,
                  speed_scale: float = 1.0, workspace: Workspace | None = None,
                  tcp_position: Callable[[np.ndarray], np.ndarray] | None = None,
                  tolerance: float = 1e-3, velocity_tolerance: float = 1.05) -> SafeCommand:
    """Validate one joint command for ``arm``.

    Args:
        positions: 7 joint positions (rad), in ``arm.joints`` order.
        velocities: optional 7 joint velocities (rad/s).
        previous: the previous setpoint (rad); with ``dt`` (s) the implied velocity is checked.
        speed_scale: fraction (0, 1] of the velocity limits allowed.
        workspace: TCP box; needs ``tcp_position`` (forward kinematics, q -> (3,) m in base).
        tolerance: rad by which a position may exceed a limit and be clipped back.
        velocity_tolerance: factor on the velocity limit for rounding in trajectory sampling.

    Returns:
        The command to send.

    Raises:
        SafetyError: naming the joint (or the TCP) and the violated limit.
    """
    if not 0 < speed_scale <= 1:
        raise SafetyError(f"speed scale must be in (0, 1], got {speed_scale}")
    q = np.asarray(positions, dtype=float).reshape(-1)
    names = arm.joints
    if q.shape != (len(names),):
        raise SafetyError(f"expected {len(names)} joint positions for the {arm.side} arm, got {q.shape[0]}")
    if not np.all(np.isfinite(q)):
        bad = [n for n, v in zip(names, q) if not np.isfinite(v)]
        raise SafetyError(f"non-finite joint position for {bad}")
    lo, hi = arm.lower, arm.upper
    for n, v, a, b in zip(names, q, lo, hi):
        if v < a - tolerance or v > b + tolerance:
            raise SafetyError(f"{n} = {v:.4f} rad is outside its limits [{a:.4f}, {b:.4f}]")
    q = np.clip(q, lo, hi)
    vmax = arm.max_velocity * speed_scale * velocity_tolerance
    qd = None
    if velocities is not None:
        qd = np.asarray(velocities, dtype=float).reshape(-1)
        if qd.shape != q.shape or not np.all(np.isfinite(qd)):
            raise SafetyError(f"joint velocities must be {len(names)} finite numbers, got {velocities!r}")
        for n, v, m in zip(names, qd, vmax):
            if abs(v) > m:
                raise SafetyError(f"{n} velocity {v:.3f} rad/s exceeds its limit {m:.3f} rad/s")
    if previous is not None and dt is not None:
        step = np.abs(q - np.asarray(previous, dtype=float))
        for n, s, m in zip(names, step, vmax):
            if s > m * dt + tolerance:
                raise SafetyError(f"{n} jumps {s:.4f} rad in {dt * 1e3:.0f} ms: faster than {m:.3f} rad/s")
    if workspace is not None:
        if tcp_position is None:
            raise SafetyError("a workspace check needs the forward kinematics (tcp_position)")
        p = np.asarray(tcp_position(q))
        if not workspace.contains(p):
            raise SafetyError(f"TCP {np.round(p, 3).tolist()} m would leave the workspace "
                              f"{list(workspace.min)}..{list(workspace.max)}")
    return SafeCommand(names=tuple(names), positions=q, velocities=qd)


def check_setpoints(arm: ArmConfig, positions, velocities, *, start, dt: float, speed_scale: float = 1.0,
                    tolerance: float = 1e-3, velocity_tolerance: float = 1.05) -> tuple[list[SafeCommand], int | None]:
    """``check_command`` on each of a trajectory's setpoints in turn (each one's ``previous`` the
    setpoint before it, the first one's ``start``), in one pass over the arrays.

    Args:
        positions, velocities: (N, 7) rad and rad/s, in ``arm.joints`` order (anything else is
            checked setpoint by setpoint, by ``check_command`` itself).
        start: where the arm is (7, rad): the first setpoint's previous.

    Returns:
        The commands of the setpoints up to the first refused one, and that one's index (None:
        none refused).  ``check_command`` on it raises the refusal, word for word: the caller
        runs its other checks (the workspace's) on the ones before it first, in order.

    Raises:
        SafetyError: a speed scale outside (0, 1].
    """
    if not 0 < speed_scale <= 1:
        raise SafetyError(f"speed scale must be in (0, 1], got {speed_scale}")
    joints = len(arm.joints)
    try:
        Q, QD = np.asarray(positions, dtype=float), np.asarray(velocities, dtype=float)
        start = np.asarray(start, dtype=float).reshape(1, joints)
    except ValueError:                       # ragged or the wrong size: one setpoint at a time
        Q = QD = None
    if Q is None or Q.ndim != 2 or Q.shape[1] != joints or QD.shape != Q.shape:
        return _check_one_by_one(arm, positions, velocities, start, dt, speed_scale, tolerance,
                                 velocity_tolerance)
    lo, hi = np.asarray(arm.lower, dtype=float), np.asarray(arm.upper, dtype=float)
    vmax = np.asarray(arm.max_velocity, dtype=float) * speed_scale * velocity_tolerance
    clipped = np.clip(Q, lo, hi)
    previous = np.concatenate([start, Q[:-1]])
    # the comparisons check_command makes, element by element (the jump from the previous
    # setpoint as given to this one as sent; a NaN or an inf is caught as not finite)
    with np.errstate(invalid="ignore"):
        bad = (~np.isfinite(Q) | (Q < lo - tolerance) | (Q > hi + tolerance) | ~np.isfinite(QD)
               | (np.abs(QD) > vmax) | (np.abs(clipped - previous) > vmax * dt + tolerance)).any(axis=1)
    refused = int(np.argmax(bad)) if bad.any() else None
    names = tuple(arm.joints)
    return [SafeCommand(names, clipped[i], QD[i]) for i in range(len(Q) if refused is None else refused)], refused


def _check_one_by_one(arm, positions, velocities, start, dt, speed_scale, tolerance, velocity_tolerance):
    """``check_setpoints`` for input that is not a pair of (N, 7) arrays: ``check_command`` on
    each setpoint, up to the first it refuses."""
    out, previous = [], start
    for i, (q, qd) in enumerate(zip(positions, velocities)):
        try:
            out.append(check_command(arm, q, qd, previous=previous, dt=dt, speed_scale=speed_scale,
                                     tolerance=tolerance, velocity_tolerance=velocity_tolerance))
        except SafetyError:
            return out, i
        previous = q
    return out, None
