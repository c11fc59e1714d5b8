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
    rng = np.random.default_rng(0)
    arm = kin.arm
    n_ok = 0
    for _ in range(60):
        p = np.array([rng.uniform(0.55, 0.80), rng.uniform(-0.38, -0.06), rng.uniform(-0.17, 0.05)])
        yaw = rng.uniform(-np.pi / 2, np.pi / 2)
        tilt = tf.make(Rotation.from_rotvec(rng.normal(0, 0.1, 3)).as_matrix())
        target = top_down_pose(p, yaw) @ tilt
        r = kin.ik(target)
        assert r.success, f"IK failed at {p} yaw {yaw:.2f}: {r.position_error * 1e3:.2f} mm, {r.orientation_error:.2f} deg"
        assert np.all(r.q >= arm.lower) and np.all(r.q <= arm.upper)
        T = kin.fk(r.q)
        assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < POSITION_TOL_M
        assert tf.rotation_error_deg(T[:3, :3], target[:3, :3]) < ORIENTATION_TOL_DEG
        n_ok += 1
    assert n_ok >= 50


def test_unreachable_pose_is_reported(kin):
    r = kin.ik(top_down_pose(np.array([2.0, -0.2, 0.0]), 0.0))
    assert not r.success and r.position_error > 0.5
