"""The one safety function: NaN, joint limits, velocity limits, jumps, workspace (one command and a path)."""
import warnings

import numpy as np
import pytest

from twin.safety import SafetyError, Workspace, WorkspacePath, check_command, check_setpoints


@pytest.fixture
def arm(robot_config):
    return robot_config.arm("right")


def test_valid_command_passes_and_is_returned(arm):
    q = np.array(arm.neutral)
    out = check_command(arm, q, np.zeros(7))
    assert np.array_equal(out.positions, q) and out.names == arm.joints


def test_nan_rejected(arm):
    q = np.array(arm.neutral)
    q[2] = np.nan
    with pytest.raises(SafetyError, match="non-finite.*right_e0"):
        check_command(arm, q)


def test_position_outside_limits_rejected_and_tiny_excess_clipped(arm):
    q = np.array(arm.neutral)
    q[1] = arm.upper[1] + 0.1
    with pytest.raises(SafetyError, match=r"right_s1 = 1\.1470 rad is outside"):
        check_command(arm, q)
    q[1] = arm.upper[1] + 1e-4
    assert check_command(arm, q).positions[1] == arm.upper[1]


def test_velocity_and_jump_limits(arm):
    q = np.array(arm.neutral)
    qd = np.zeros(7)
    qd[5] = 5.0
    with pytest.raises(SafetyError, match="right_w1 velocity 5.000"):
        check_command(arm, q, qd)
    qd[5] = 3.0
    check_command(arm, q, qd)
    with pytest.raises(SafetyError, match="right_w1 velocity"):
        check_command(arm, q, qd, speed_scale=0.3)
    prev = q.copy()
    prev[0] -= 0.1                       # 0.1 rad in 10 ms = 10 rad/s
    with pytest.raises(SafetyError, match="right_s0 jumps"):
        check_command(arm, q, previous=prev, dt=0.01)


def _one_by_one(arm, Q, QD, start, dt, speed_scale):
    """check_command on each setpoint in turn: (the commands before the first refusal, its
    index and message)."""
    out, prev = [], start
    for i, (q, qd) in enumerate(zip(Q, QD)):
        try:
            out.append(check_command(arm, q, qd, previous=prev, dt=dt, speed_scale=speed_scale))
        except SafetyError as e:
            return out, i, str(e)
        prev = q
    return out, None, None


@pytest.mark.parametrize("fault", ["none", "nan", "limit", "clipped", "velocity", "jump", "nan_velocity"])
def test_setpoints_at_once_are_check_command_one_by_one(arm, fault):
    rng = np.random.default_rng(3)
    dt, n = 0.01, 40
    start = np.array(arm.neutral)
    if fault == "clipped":                          # within the tolerance past a limit: clipped, sent
        start[1] = arm.upper[1] - 0.002
    Q = start + np.cumsum(rng.uniform(-0.004, 0.004, (n, 7)), axis=0)
    if fault == "clipped":
        Q[:, 1] = arm.upper[1] + 5e-4
    QD = np.diff(np.vstack([start, Q]), axis=0) / dt
    k = 17
    if fault == "nan":
        Q[k, 3] = np.nan
    elif fault == "limit":
        Q[k:, 1] = arm.upper[1] + 0.01
    elif fault == "velocity":
        QD[k, 6] = 9.0
    elif fault == "jump":
        Q[k:, 0] += 0.1
    elif fault == "nan_velocity":
        QD[k, 2] = np.nan
    for scale in (1.0, 0.5):
        expected, at, message = _one_by_one(arm, Q, QD, start, dt, scale)
        got, refused = check_setpoints(arm, Q, QD, start=start, dt=dt, speed_scale=scale)
        assert refused == at
        assert (at is None) == (fault in ("none", "clipped")) or scale < 1
        assert [c.names for c in got] == [c.names for c in expected]
        for a, b in zip(got, expected):             # the same numbers, to the bit
            assert np.array_equal(a.positions, b.positions) and np.array_equal(a.velocities, b.velocities)
        if at is not None:
            prev = start if at == 0 else Q[at - 1]
            with pytest.raises(SafetyError) as e:
                check_command(arm, Q[at], QD[at], previous=prev, dt=dt, speed_scale=scale)
            assert str(e.value) == message
    if fault == "clipped":
        assert all(c.positions[1] == arm.upper[1] for c in got)


def test_a_step_onto_a_position_clipped_into_its_limit_is_measured_to_where_it_is_sent(arm):
    """check_command measures the jump to the clipped position: a step just under the limit's
    jump that way, onto a position within the tolerance past the limit, is sent."""
    dt, hi = 0.01, arm.upper
    jump = arm.max_velocity * 1.05 * dt + 1e-3
    q0, q1 = np.array(arm.neutral), np.array(arm.neutral)
    q0[1], q1[1] = hi[1] - jump[1] + 2e-4, hi[1] + 5e-4
    Q = np.array([q0, q1])
    got, refused = check_setpoints(arm, Q, np.zeros_like(Q), start=q0, dt=dt)
    assert refused is None and got[1].positions[1] == hi[1]
    check_command(arm, q1, np.zeros(7), previous=q0, dt=dt)       # as one by one


def test_setpoints_of_the_wrong_shape_are_checked_one_by_one(arm):
    """Anything but (N, 7) arrays goes through check_command itself: its refusal, word for word."""
    Q = np.tile(np.array(arm.neutral), (3, 1))
    with pytest.raises(SafetyError, match="speed scale"):
        check_setpoints(arm, Q, np.zeros_like(Q), start=Q[0], dt=0.01, speed_scale=0.0)
    for positions, velocities in ((Q[:, :6], np.zeros((3, 6))), (Q, np.zeros((3, 6))), (1.0, 0.0)):
        got, refused = check_setpoints(arm, np.atleast_1d(positions), np.atleast_1d(velocities), start=Q[0], dt=0.01)
        assert got == [] and refused == 0
    got, refused = check_setpoints(arm, [list(q) for q in Q], [[0.0] * 7] * 3, start=Q[0], dt=0.01)
    assert refused is None and len(got) == 3                        # lists are arrays too
    Q[1:, 0] = np.inf                                               # inf twice: refused at the first
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_setpoints(arm, Q, np.zeros_like(Q), start=Q[0], dt=0.01)[1] == 1


def test_workspace(arm):
    ws = Workspace(min=(0.3, -0.9, -0.17), max=(1.0, 0.9, 0.6))
    q = np.array(arm.neutral)
    check_command(arm, q, workspace=ws, tcp_position=lambda q: np.array([0.6, -0.8, 0.0]))
    with pytest.raises(SafetyError, match="leave the workspace"):
        check_command(arm, q, workspace=ws, tcp_position=lambda q: np.array([0.6, -0.8, -0.2]))
    with pytest.raises(SafetyError, match="needs the forward kinematics"):
        check_command(arm, q, workspace=ws)


def test_workspace_path_inside_must_stay_inside():
    ws = Workspace(min=(0.0, -1.0, -0.2), max=(1.0, 1.0, 0.6))
    path = WorkspacePath(ws, [0.5, 0.0, 0.0])
    path.check([0.9, 0.0, 0.0])
    with pytest.raises(SafetyError, match=r"TCP \[1.1, 0.0, 0.0\] m at setpoint 3 would leave the workspace"):
        path.check([1.1, 0.0, 0.0], "setpoint 3")


def test_workspace_path_from_outside_may_only_come_back():
    ws = Workspace(min=(0.0, -1.0, -0.2), max=(1.0, 1.0, 0.6))
    back = WorkspacePath(ws, [-0.3, -0.4, 0.0])        # behind the box, as from Baxter's tuck pose
    for p in ([-0.5, -1.1, 0.0], [-0.1, -0.9, -0.01], [0.5, -0.5, -0.1]):   # swings out, then in
        back.check(p)
    back.finish()
    with pytest.raises(SafetyError, match="would leave the workspace"):
        back.check([-0.1, 0.0, 0.0])                   # once inside, the usual rule
    low = WorkspacePath(ws, [-0.3, -0.4, 0.0])
    with pytest.raises(SafetyError, match=r"may not go below z = -0.200 m"):
        low.check([-0.2, -0.4, -0.25])                 # under the box floor on the way back
    stays_out = WorkspacePath(ws, [-0.3, -0.4, 0.0])
    stays_out.check([-0.2, -0.4, 0.0])
    with pytest.raises(SafetyError, match="does not bring it back inside"):
        stays_out.finish()
    below = WorkspacePath(ws, [0.5, 0.0, -0.3])         # starts under the floor: may not go lower
    below.check([0.5, 0.0, -0.3])
    with pytest.raises(SafetyError, match=r"below z = -0.300 m"):
        below.check([0.5, 0.0, -0.31])
