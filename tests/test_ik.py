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
