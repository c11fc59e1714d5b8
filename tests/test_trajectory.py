"""Trajectories stay within joint, velocity, acceleration and jerk limits and end on target."""
import numpy as np
import pytest

from twin.trajectory import TrajectoryError, check_limits, plan_joint_motion, plan_path


@pytest.fixture
def arm(robot_config):
    return robot_config.arm("right")


def _check(arm, traj, goal, scale):
    v, a, j = arm.max_velocity * scale, arm.max_acceleration * scale ** 2, arm.max_jerk * scale ** 3
    assert np.all(np.abs(traj.velocities) <= v * (1 + 1e-6))
    assert np.all(np.abs(traj.accelerations) <= a * (1 + 1e-6))
    assert np.all(np.abs(traj.jerks()) <= j * 1.05)
    # Velocities agree with the positions they come with (finite differences).
    fd = np.diff(traj.positions, axis=0) / traj.dt
    mid = (traj.velocities[1:] + traj.velocities[:-1]) / 2
    assert np.max(np.abs(fd - mid)) < 0.05 * max(v)
    assert np.all(traj.positions >= arm.lower) and np.all(traj.positions <= arm.upper)
    assert np.allclose(traj.positions[-1], goal, atol=1e-9)
    assert np.allclose(traj.velocities[-1], 0) and traj.dt == pytest.approx(0.01)


@pytest.mark.parametrize("scale", [1.0, 0.3])
def test_point_to_point_within_limits(arm, scale):
    rng = np.random.default_rng(int(scale * 10))
    for _ in range(10):
        q0 = rng.uniform(arm.lower * 0.8, arm.upper * 0.8)
        q1 = rng.uniform(arm.lower * 0.8, arm.upper * 0.8)
        traj = plan_joint_motion(arm, q0, q1, speed_scale=scale)
        assert np.allclose(traj.positions[0], q0)
        _check(arm, traj, q1, scale)


def test_path_follows_waypoints_within_limits(arm):
    q0 = np.array(arm.neutral)
    W = np.array([q0 + np.array([0.0, 0.02, 0.0, -0.03, 0.0, 0.01, 0.0]) * i for i in range(12)])
    traj = plan_path(arm, W)
    _check(arm, traj, W[-1], 1.0)
    # Every waypoint is passed: some sample lies within one sample step of it.
    step = np.max(np.abs(np.diff(traj.positions, axis=0)))
    for w in W:
        assert np.min(np.max(np.abs(traj.positions - w), axis=1)) <= step


def test_goal_outside_limits_refused(arm):
    q = np.array(arm.neutral)
    bad = q.copy()
    bad[3] = -0.5
    with pytest.raises(TrajectoryError, match="right_e1"):
        plan_joint_motion(arm, q, bad)


def test_check_limits_catches_overspeed(arm):
    traj = plan_joint_motion(arm, arm.neutral, np.array(arm.neutral) + 0.5)
    traj.velocities[5, 0] = 10.0
    with pytest.raises(TrajectoryError, match="velocity"):
        check_limits(arm, traj)
