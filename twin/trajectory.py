"""Time-optimal, jerk-limited joint trajectories with ruckig.

Two kinds of motion:

* ``plan_joint_motion``: a point-to-point move in joint space, all joints synchronised, from
  rest to rest (ruckig on 7 DoF).
* ``plan_path``: a motion along a given sequence of joint waypoints (e.g. IK solutions at
  Cartesian waypoints on a straight line), following the path exactly: the path is a cubic
  spline q(s) and ruckig plans the path parameter s(t) with limits derived from the joint limits,
  then the result is checked joint by joint and slowed down if needed.

The community ruckig ignores position limits, so every sampled setpoint is checked against the
joint limits here.  Trajectories are sampled at the 100 Hz command rate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory
from scipy.interpolate import CubicSpline

from twin.config import ArmConfig

COMMAND_RATE_HZ = 100.0


class TrajectoryError(RuntimeError):
    """No trajectory within the limits could be planned."""


@dataclass
class JointTrajectory:
    """Setpoints for one arm at a fixed rate.

    ``positions[i]`` (rad), ``velocities[i]`` (rad/s) and ``accelerations[i]`` (rad/s^2) hold at
    time ``i * dt`` (s); columns follow ``names``.
    """

    names: tuple[str, ...]
    dt: float
    positions: np.ndarray       # (N, 7)
    velocities: np.ndarray      # (N, 7)
    accelerations: np.ndarray   # (N, 7)
    #: The setpoint from which a guarded move takes its wrench bias afresh: where its slow,
    #: guarded stretch starts (a descent joined from a fast and a slow line); 0: the start.
    rebias_at: int = 0

    @property
    def duration(self) -> float:
        return (len(self.positions) - 1) * self.dt

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self.positions)) * self.dt

    def jerks(self) -> np.ndarray:
        """Jerk (rad/s^3) by finite differences of the accelerations, (N-1, 7)."""
        return np.diff(self.accelerations, axis=0) / self.dt

    def __add__(self, other: "JointTrajectory") -> "JointTrajectory":
        """Concatenate: ``other`` must start where this one ends (within 1e-6 rad)."""
        if other.names != self.names or other.dt != self.dt:
            raise ValueError("can only join trajectories of the same joints and rate")
        if not np.allclose(self.positions[-1], other.positions[0], atol=1e-6):
            raise ValueError("trajectories do not meet: the second must start where the first ends")
        return JointTrajectory(self.names, self.dt, np.vstack([self.positions, other.positions[1:]]),
                               np.vstack([self.velocities, other.velocities[1:]]),
                               np.vstack([self.accelerations, other.accelerations[1:]]),
                               rebias_at=self.rebias_at)


def _limits(arm: ArmConfig, speed_scale: float):
    if not 0 < speed_scale <= 1:
        raise ValueError(f"speed_scale must be in (0, 1], got {speed_scale}")
    # Scaling velocity by s, acceleration by s^2 and jerk by s^3 is the same motion slowed in time.
    return (arm.max_velocity * speed_scale, arm.max_acceleration * speed_scale ** 2,
            arm.max_jerk * speed_scale ** 3)


def check_limits(arm: ArmConfig, traj: JointTrajectory, speed_scale: float = 1.0, rtol: float = 1e-6,
                 jerk_tolerance: float = 1.05):
    """Raise ``TrajectoryError`` if a setpoint leaves the joint limits or exceeds the scaled
    velocity / acceleration limits, or the sampled jerk exceeds the jerk limit (with a small
    tolerance for finite differencing)."""
    v, a, j = _limits(arm, speed_scale)
    q = traj.positions
    lo, hi = arm.lower, arm.upper
    bad = (q < lo - 1e-9) | (q > hi + 1e-9)
    if bad.any():
        i, k = np.argwhere(bad)[0]
        raise TrajectoryError(f"{arm.joints[k]} reaches {q[i, k]:.4f} rad at t={i * traj.dt:.2f} s, "
                              f"outside [{lo[k]:.4f}, {hi[k]:.4f}]")
    for name, val, lim in (("velocity", traj.velocities, v), ("acceleration", traj.accelerations, a)):
        over = np.abs(val) > lim * (1 + rtol) + 1e-9
        if over.any():
            i, k = np.argwhere(over)[0]
            raise TrajectoryError(f"{arm.joints[k]} {name} {val[i, k]:.3f} exceeds {lim[k]:.3f} at t={i * traj.dt:.2f} s")
    if len(q) > 2:
        jk = np.abs(traj.jerks())
        over = jk > j * jerk_tolerance + 1e-9
        if over.any():
            i, k = np.argwhere(over)[0]
            raise TrajectoryError(f"{arm.joints[k]} jerk {jk[i, k]:.2f} exceeds {j[k]:.2f} at t={i * traj.dt:.2f} s")


def plan_joint_motion(arm: ArmConfig, q_start, q_goal, speed_scale: float = 1.0,
                      dt: float = 1.0 / COMMAND_RATE_HZ) -> JointTrajectory:
    """Time-optimal jerk-limited rest-to-rest move from ``q_start`` to ``q_goal`` (7, rad).

    Raises:
        TrajectoryError: a goal outside the joint limits, or ruckig found no trajectory.
    """
    q0, q1 = np.asarray(q_start, float), np.asarray(q_goal, float)
    for name, q in (("start", q0), ("goal", q1)):
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise TrajectoryError(f"{name} must be 7 finite joint positions, got {q!r}")
        out = (q < arm.lower - 1e-9) | (q > arm.upper + 1e-9)
        if out.any():
            k = int(np.argmax(out))
            raise TrajectoryError(f"{name} {arm.joints[k]} = {q[k]:.4f} rad is outside the joint limits")
    v, a, j = _limits(arm, speed_scale)
    otg = Ruckig(7)
    inp = InputParameter(7)
    inp.current_position = q0.tolist()
    inp.current_velocity = [0.0] * 7
    inp.current_acceleration = [0.0] * 7
    inp.target_position = q1.tolist()
    inp.target_velocity = [0.0] * 7
    inp.target_acceleration = [0.0] * 7
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = v.tolist(), a.tolist(), j.tolist()
    traj = Trajectory(7)
    result = otg.calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"ruckig could not plan the move: {result}")
    n = max(int(np.ceil(traj.duration / dt)), 1)
    P, V, A = np.zeros((n + 1, 7)), np.zeros((n + 1, 7)), np.zeros((n + 1, 7))
    for i in range(n + 1):
        p, vel, acc = traj.at_time(min(i * dt, traj.duration))
        P[i], V[i], A[i] = p, vel, acc
    P[-1], V[-1], A[-1] = q1, 0.0, 0.0
    out = JointTrajectory(tuple(arm.joints), dt, P, V, A)
    check_limits(arm, out, speed_scale)
    return out


def plan_path(arm: ArmConfig, waypoints, speed_scale: float = 1.0, dt: float = 1.0 / COMMAND_RATE_HZ,
              max_tries: int = 8, velocity_scale: float | None = None,
              max_path_speed: float | None = None) -> JointTrajectory:
    """Follow joint ``waypoints`` ((M, 7) rad, M >= 2) from rest to rest, jerk-limited.

    ``velocity_scale`` (a fraction of the velocity limits, at most ``speed_scale``) caps the
    speed alone, the accelerations and jerks staying at ``speed_scale``'s: a slow stretch that
    reaches its low speed at once, rather than the same motion slowed down in time (whose jerk
    falls with the cube of the scale).  ``max_path_speed`` (rad/s along the waypoints' joint-space
    path) caps it further: a caller that knows how far the tool moves per radian of the path
    (a straight line's length over its joint-space length) caps the tool's speed with it.

    The path q(s) is a cubic spline through the waypoints over their cumulative joint-space
    distance s; ruckig plans s(t) within limits derived from max |dq/ds|, and the sampled joint
    velocities, accelerations and jerks are checked; the path limits shrink until they hold.

    Raises:
        TrajectoryError: waypoints outside the joint limits or no feasible timing.
    """
    W = np.asarray(waypoints, float)
    if W.ndim != 2 or W.shape[1] != 7 or len(W) < 2:
        raise TrajectoryError(f"waypoints must be (M >= 2, 7), got {W.shape}")
    if np.any(W < arm.lower - 1e-9) or np.any(W > arm.upper + 1e-9):
        raise TrajectoryError("a waypoint is outside the joint limits")
    seg = np.linalg.norm(np.diff(W, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    W = W[keep]
    if len(W) < 2:
        return JointTrajectory(tuple(arm.joints), dt, W[:1].copy(), np.zeros((1, 7)), np.zeros((1, 7)))
    s_knots = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1))])
    L = s_knots[-1]
    spline = CubicSpline(s_knots, W, axis=0, bc_type="natural")
    d1, d2 = spline.derivative(1), spline.derivative(2)
    ss = np.linspace(0, L, 200)
    m1 = np.max(np.abs(d1(ss)), axis=0) + 1e-9
    v, a, j = _limits(arm, speed_scale)
    if velocity_scale is not None:
        if not 0 < velocity_scale <= speed_scale:
            raise ValueError(f"velocity_scale must be in (0, speed_scale={speed_scale}], got {velocity_scale}")
        v = arm.max_velocity * velocity_scale
    vs, as_, js = np.min(v / m1), np.min(a / m1), np.min(j / m1)
    if max_path_speed is not None:
        if not max_path_speed > 0:
            raise ValueError(f"max_path_speed must be > 0, got {max_path_speed}")
        vs = min(vs, float(max_path_speed))
    factor = 1.0
    for _ in range(max_tries):
        otg = Ruckig(1)
        inp = InputParameter(1)
        inp.current_position, inp.target_position = [0.0], [L]
        inp.current_velocity = inp.current_acceleration = [0.0]
        inp.target_velocity = inp.target_acceleration = [0.0]
        inp.max_velocity = [vs * factor]
        inp.max_acceleration = [as_ * factor ** 2]
        inp.max_jerk = [js * factor ** 3]
        traj = Trajectory(1)
        result = otg.calculate(inp, traj)
        if result not in (Result.Working, Result.Finished):
            raise TrajectoryError(f"ruckig could not time the path: {result}")
        n = max(int(np.ceil(traj.duration / dt)), 1)
        S = np.zeros((n + 1, 4))
        for i in range(n + 1):
            t = min(i * dt, traj.duration)
            p, vel, acc = traj.at_time(t)
            S[i, :3] = p[0], vel[0], acc[0]
        S[-1, :3] = L, 0.0, 0.0
        s, sd, sdd = np.clip(S[:, 0], 0, L), S[:, 1], S[:, 2]
        q1, q2 = d1(s), d2(s)
        P = spline(s)
        V = q1 * sd[:, None]
        A = q2 * sd[:, None] ** 2 + q1 * sdd[:, None]
        P[0], P[-1] = W[0], W[-1]
        out = JointTrajectory(tuple(arm.joints), dt, P, V, A)
        try:
            check_limits(arm, out, speed_scale)
            return out
        except TrajectoryError:
            factor *= 0.8
    raise TrajectoryError(f"no timing of the path within the limits after {max_tries} tries")
