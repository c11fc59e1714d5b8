"""Where the board goes and how the arm gets there: calibration poses in front of the camera,
their visiting order, and the arm moves between them.

Only nominal knowledge is used (the camera mount as designed or last calibrated, the bracket as
designed): enough to aim, not what is being measured.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from calibration.errors import CalibrationError
from calibration.target import DEFAULT_TARGET, T_TCP_TARGET_NOMINAL, CharucoTarget
from twin import transforms as tf
from twin.config import Intrinsics
from twin.trajectory import JointTrajectory, TrajectoryError, plan_joint_motion, plan_path


@dataclass(frozen=True)
class PoseSampler:
    """Where to put the board: its centre at ``depth`` (m, along the optical axis) and at a
    random image position within ``image_fraction`` of the half-width/height from the image
    centre; its face towards the camera, tilted by up to ``max_tilt_deg`` about a random axis in
    the board plane and rolled about its normal within ``roll_deg`` (degrees, 0 = TCP z along
    the camera's "down" in the board plane; 70..170 keeps Baxter's right wrist comfortable).
    The wider the spread in depth, image position and orientation, the better the camera's
    rotation separates from its translation (a Monte-Carlo over these ranges halved the error).
    The board's lowest point stays ``table_clearance`` (m) above ``table_z`` (m, base frame), and
    the origins of the arm's links from the elbow to the gripper ``arm_clearance`` (m) above it
    (the forearm is about 10 cm thick)."""

    depth: tuple[float, float] = (0.38, 0.70)
    image_fraction: float = 0.70
    max_tilt_deg: float = 40.0
    roll_deg: tuple[float, float] = (70.0, 170.0)
    table_z: float = -0.18
    table_clearance: float = 0.10
    arm_clearance: float = 0.12
    arm_links: tuple[str, ...] = ("upper_elbow", "lower_elbow", "upper_forearm", "lower_forearm",
                                  "wrist", "hand_link", "gripper_base_link")

    def board_pose(self, rng: np.random.Generator, T_base_camera: np.ndarray, intr: Intrinsics,
                   target: CharucoTarget) -> np.ndarray:
        """One random ``T_base_target`` (4x4, m) facing the camera at ``T_base_camera``."""
        z = rng.uniform(*self.depth)
        u = intr.cx + rng.uniform(-1, 1) * self.image_fraction * intr.width / 2
        v = intr.cy + rng.uniform(-1, 1) * self.image_fraction * intr.height / 2
        p_cam = np.array([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z])
        p = tf.apply(T_base_camera, p_cam)
        n = T_base_camera[:3, 3] - p
        n /= np.linalg.norm(n)                      # printed face's normal: towards the camera
        # In-plane basis: a = horizontal, b = "down" as seen by the camera.
        a = np.cross(n, [0.0, 0.0, 1.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        axis_angle = rng.uniform(0, 2 * np.pi)
        tilt = np.radians(rng.uniform(0, self.max_tilt_deg))
        tilt_axis = np.cos(axis_angle) * a + np.sin(axis_angle) * b
        R_tilt = Rotation.from_rotvec(tilt * tilt_axis).as_matrix()
        roll = np.radians(rng.uniform(*self.roll_deg))
        # TCP z direction in the board plane; the nominal mount has TCP x = face normal.
        z_tcp = np.cos(roll) * b + np.sin(roll) * a
        R_base_tcp = R_tilt @ np.stack([n, np.cross(z_tcp, n), z_tcp], axis=1)
        R_base_target = R_base_tcp @ T_TCP_TARGET_NOMINAL[:3, :3]
        return tf.make(R_base_target, p - R_base_target @ target.centre)

    def clear_of_table(self, T_base_target: np.ndarray, target: CharucoTarget) -> bool:
        """True if the board's outline at ``T_base_target`` (4x4, m) keeps ``table_clearance``
        above the table."""
        low = tf.apply(T_base_target, target.outline())[:, 2].min()
        return bool(low >= self.table_z + self.table_clearance)

    def arm_clear_of_table(self, kinematics, q: np.ndarray) -> bool:
        """True if the arm's links (elbow to gripper) at ``q`` stay ``arm_clearance`` above the table."""
        kinematics.fk(q)          # poses the kinematic copy of the robot at q
        side = kinematics.arm.side
        for name in self.arm_links:
            link = kinematics.link_index.get(f"{side}_{name}")
            if link is None:
                continue
            z = kinematics.client.getLinkState(kinematics.body, link, computeForwardKinematics=True)[4][2]
            if z < self.table_z + self.arm_clearance:
                return False
        return True


def plan_poses(count: int, kinematics, T_base_camera_nominal: np.ndarray, intr: Intrinsics,
               rng: np.random.Generator, target: CharucoTarget = DEFAULT_TARGET,
               T_tcp_target_nominal: np.ndarray = T_TCP_TARGET_NOMINAL,
               sampler: PoseSampler = PoseSampler(), workspace=None,
               max_draws: int | None = None) -> tuple[list[np.ndarray], int]:
    """Draw ``count`` reachable TCP poses that put the board in front of the camera.

    Uses only nominal knowledge (the camera mount as designed or last calibrated, the bracket as
    designed), which is enough to aim.

    Returns:
        the ``T_base_tcp`` poses (4x4, m) and how many draws were unreachable (IK failed, left
        the workspace or brought the board near the table).

    Raises:
        CalibrationError: fewer than ``count`` reachable poses in ``max_draws`` draws.
    """
    max_draws = max_draws or 30 * count
    poses, unreachable = [], 0
    for _ in range(max_draws):
        if len(poses) == count:
            break
        T_base_target = sampler.board_pose(rng, T_base_camera_nominal, intr, target)
        T_base_tcp = T_base_target @ tf.inv(T_tcp_target_nominal)
        ok = sampler.clear_of_table(T_base_target, target)
        ok = ok and (workspace is None or workspace.contains(T_base_tcp[:3, 3]))
        if ok:
            r = kinematics.ik(T_base_tcp)
            ok = r.success and sampler.arm_clear_of_table(kinematics, r.q)
        if ok:
            poses.append(T_base_tcp)
        else:
            unreachable += 1
    if len(poses) < count:
        raise CalibrationError(f"found only {len(poses)} reachable board poses of {count} asked in "
                               f"{max_draws} draws; widen the PoseSampler ranges")
    return poses, unreachable


def order_poses(poses: list[np.ndarray], T_start: np.ndarray, rotation_weight: float = 0.2) -> list[int]:
    """Greedy tour over ``poses`` from ``T_start``: indices in visiting order.  Distance is
    the TCP translation (m) plus ``rotation_weight`` m per radian of rotation."""
    left = list(range(len(poses)))
    order, here = [], T_start
    while left:
        d = [np.linalg.norm(poses[i][:3, 3] - here[:3, 3]) + rotation_weight *
             np.radians(tf.rotation_error_deg(poses[i][:3, :3], here[:3, :3])) for i in left]
        k = left.pop(int(np.argmin(d)))
        order.append(k)
        here = poses[k]
    return order


def plan_cartesian_move(kinematics, arm_cfg, q_start: np.ndarray, T_goal: np.ndarray,
                        speed_scale: float = 1.0, step: float = 0.02, step_deg: float = 6.0,
                        max_joint_step: float = 0.35) -> JointTrajectory:
    """A TCP move along the straight line (and the slerp of orientations) from the pose at
    ``q_start`` to ``T_goal``: IK at waypoints every ``step`` m / ``step_deg`` degrees, each
    seeded with the previous solution, then timed by ``plan_path``.

    A straight line between two poses above the table stays above it, where a joint-space
    move may sweep the gripper down through it.

    Raises:
        TrajectoryError: a waypoint is out of reach or IK jumps (> ``max_joint_step`` rad).
    """
    T0 = kinematics.fk(q_start)
    dist = np.linalg.norm(T_goal[:3, 3] - T0[:3, 3])
    ang = tf.rotation_error_deg(T_goal[:3, :3], T0[:3, :3])
    n = max(int(np.ceil(max(dist / step, ang / step_deg))), 1)
    slerp = Slerp([0, 1], Rotation.from_matrix(np.stack([T0[:3, :3], T_goal[:3, :3]])))
    q = np.asarray(q_start, float)
    waypoints = [q]
    for s in np.linspace(0, 1, n + 1)[1:]:
        T = tf.make(slerp([s]).as_matrix()[0], (1 - s) * T0[:3, 3] + s * T_goal[:3, 3])
        r = kinematics.ik(T, seed=q, rest=q)
        if not r.success:
            raise TrajectoryError(f"waypoint {s:.2f} of the way is out of reach "
                                  f"({r.position_error * 1000:.1f} mm, {r.orientation_error:.1f} deg off)")
        if np.max(np.abs(r.q - q)) > max_joint_step:
            raise TrajectoryError(f"IK jumps {np.max(np.abs(r.q - q)):.2f} rad between waypoints")
        q = r.q
        waypoints.append(q)
    return plan_path(arm_cfg, np.array(waypoints), speed_scale=speed_scale)


def plan_clear_joint_move(kinematics, arm_cfg, q_start: np.ndarray, T_goal: np.ndarray,
                          sampler: PoseSampler, speed_scale: float = 1.0, check_every: int = 5) -> JointTrajectory:
    """The fallback when the straight TCP line is blocked (singularity, joint limit): a
    joint-space move to the IK solution of ``T_goal``, accepted only if the arm's links stay
    ``sampler.arm_clearance`` above the table at every ``check_every``-th setpoint.

    Raises:
        TrajectoryError: no IK solution, or the move would come near the table.
    """
    r = kinematics.ik(T_goal, seed=q_start, rest=q_start)
    if not r.success:
        r = kinematics.ik(T_goal)
    if not r.success:
        raise TrajectoryError("no IK solution for the pose")
    traj = plan_joint_motion(arm_cfg, q_start, r.q, speed_scale=speed_scale)
    for q in traj.positions[::check_every]:
        if not sampler.arm_clear_of_table(kinematics, q):
            raise TrajectoryError("a joint-space move would bring the arm near the table")
    return traj


def hold(names, q: np.ndarray, duration: float, dt: float = 0.01) -> JointTrajectory:
    """A trajectory that stays at ``q`` (7, rad) for ``duration`` s: lets the arm settle."""
    n = max(int(round(duration / dt)), 1) + 1
    z = np.zeros((n, len(q)))
    return JointTrajectory(tuple(names), dt, np.repeat(np.asarray(q, float)[None], n, 0), z, z.copy())

