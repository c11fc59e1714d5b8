"""The one validation function every command to a robot passes, simulated or real.

``check_command`` rejects NaN, positions outside the joint limits, velocities above the
velocity limits (scaled by the speed scale), steps between setpoints that would need more than
that velocity, and TCP positions outside the workspace box.  It returns the command that will
actually be sent: positions clipped into the limits by at most ``tolerance`` (numerical noise from
trajectory generation), never more.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from twin.config import ArmConfig, ConfigError


class SafetyError(RuntimeError):
    """A command was refused by the safety layer; the message says which joint and why."""


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box (m, base frame) the TCP must stay in."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def __post_init__(self):
        if not all(a < b for a, b in zip(self.min, self.max)):
            raise ConfigError(f"workspace: min {self.min} must be below max {self.max} on every axis")

    def contains(self, p: np.ndarray) -> bool:
        p = np.asarray(p, dtype=float)
        return bool(np.all(p >= np.asarray(self.min)) and np.all(p <= np.asarray(self.max)))

    @classmethod
    def from_dict(cls, d: dict, where: str = "workspace") -> "Workspace":
        try:
            lo, hi = d["min"], d["max"]
            return cls(tuple(float(v) for v in lo), tuple(float(v) for v in hi))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: needs 'min' and 'max', three numbers each ({exc})") from None


#: Default TCP box: in front of Baxter, from 8 mm above the table top (the finger pads reach
#: ~5 mm below the TCP) to shoulder height.
DEFAULT_WORKSPACE = Workspace(min=(0.25, -0.95, -0.172), max=(1.10, 0.95, 0.60))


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
