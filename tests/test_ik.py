"""IK followed by FK returns the target (1 mm, 0.5 degrees) over the workspace, within limits."""
import numpy as np
import pytest

from twin import transforms as tf
from scipy.spatial.transform import Rotation
from twin.ik import Kinematics, top_down_pose

POSITION_TOL_M = 1e-3
ORIENTATION_TOL_DEG = 0.5


@pytest.fixture(scope="module")
def kin(robot_config):
    k = Kinematics(robot_config, "right")
    yield k
    k.close()


def test_ik_fk_round_trip_over_the_workspace(kin):
    """Every one of 60 targets sampled over the grasp workspace (top-down, any yaw, tilted ~6
    degrees) is reached: IK succeeds within the joint limits and FK of its answer is the target."""
    rng = np.random.default_rng(0)
    arm = kin.arm
    failures = []
    for i in range(60):
        p = np.array([rng.uniform(0.55, 0.80), rng.uniform(-0.38, -0.06), rng.uniform(-0.17, 0.05)])
        yaw = rng.uniform(-np.pi / 2, np.pi / 2)
        tilt = tf.make(Rotation.from_rotvec(rng.normal(0, 0.1, 3)).as_matrix())
        target = top_down_pose(p, yaw) @ tilt
        r = kin.ik(target)
        T = kin.fk(r.q)
        dp = np.linalg.norm(T[:3, 3] - target[:3, 3])
        da = tf.rotation_error_deg(T[:3, :3], target[:3, :3])
        within = bool(np.all(r.q >= arm.lower) and np.all(r.q <= arm.upper))
        if not (r.success and within and dp < POSITION_TOL_M and da < ORIENTATION_TOL_DEG):
            failures.append(f"#{i} {np.round(p, 3).tolist()} yaw {yaw:+.2f}: success {r.success}, "
                            f"within limits {within}, {dp * 1e3:.2f} mm, {da:.2f} deg")
    assert not failures, f"{len(failures)} of 60 targets not reached:\n" + "\n".join(failures)


def test_unreachable_pose_is_reported(kin):
    r = kin.ik(top_down_pose(np.array([2.0, -0.2, 0.0]), 0.0))
    assert not r.success and r.position_error > 0.5


@pytest.mark.parametrize("side", ["right", "left"])
def test_the_batched_tcp_positions_are_pybullets(robot_config, side):
    """``tcp_positions`` of 300 random poses within the limits against ``tcp_position`` of each."""
    k = Kinematics(robot_config, side)
    try:
        Q = np.random.default_rng(1).uniform(k.arm.lower, k.arm.upper, (300, 7))
        P = k.tcp_positions(Q)
        assert P.shape == (300, 3)
        np.testing.assert_allclose(P, [k.tcp_position(q) for q in Q], rtol=0, atol=1e-7)
        np.testing.assert_allclose(k.tcp_positions(Q[3]), [k.tcp_position(Q[3])], rtol=0, atol=1e-7)
    finally:
        k.close()


def test_a_setpoint_at_a_threshold_of_the_workspace_is_checked_with_pybullets_fk(kin):
    """Where the batched FK puts a TCP next to a threshold the workspace check compares with (a
    face of the box, or the height the way back into it may not go below), the check uses
    PyBullet's position, bit for bit, so that it decides as PyBullet's FK would."""
    from twin.config import Workspace
    from twin.drivers.base import setpoint_tcp_positions
    from twin.safety import WorkspacePath

    Q = np.array(kin.arm.neutral) + np.linspace(0.0, 0.3, 20)[:, None]
    exact = np.array([kin.tcp_position(q) for q in Q])
    big = 2.0
    for ws, on in ((Workspace(min=(exact[7, 0], -big, -big), max=(big, big, big)), 7),       # a min face
                   (Workspace(min=(-big, -big, -big), max=(big, exact[5, 1], big)), 5),       # a max face
                   # the start outside the box (x), above its floor: the way back's floor is the
                   # box's, less the slack; setpoint 9 half a micrometre above it (out of reach of
                   # the face's own margin)
                   (Workspace(min=(exact[0, 0] + 0.5, -big, exact[9, 2] + 0.5e-6 + WorkspacePath.FLOOR_SLACK),
                              max=(big, big, big)), 9)):
        P = setpoint_tcp_positions(kin, Q, ws)
        assert np.array_equal(P[[0, on]], exact[[0, on]])          # the start, and the one at the threshold
        np.testing.assert_allclose(P, exact, rtol=0, atol=1e-7)
    assert setpoint_tcp_positions(kin, [], ws).shape == (0, 3)     # every setpoint refused: none
