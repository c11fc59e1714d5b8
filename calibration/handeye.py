"""Eye-to-hand calibration of the torso camera: ``T_base_camera`` from a board on the gripper.

    python -m calibration.handeye --config configs/sim.yaml --poses 20 --out calibration/handeye_twin.yaml
    python -m calibration.handeye --config configs/sim.yaml --poses 30 --sweep 10,20,30
    python -m calibration.handeye --config configs/real.yaml --poses 20 --out calibration/handeye_real.yaml

The procedure, the same on the real Baxter and in the twin (it only uses the ``Driver`` verbs):

1. Sample board poses in front of the camera (depth, image position, tilt, roll), turn them into
   TCP poses with the nominal bracket, keep those the IK reaches.
2. Visit them along straight TCP lines (IK at Cartesian waypoints, ``plan_path``), hold still,
   read ``tcp_pose`` and ``capture`` a colour frame.
3. Detect the ChArUco board (``calibration.target``) and solve its pose with the intrinsics;
   poses where it is not detected are skipped and counted.
4. Solve the eye-to-hand problem for the two unknowns, ``T_base_camera`` and ``T_tcp_target``
   (OpenCV's robot-world/hand-eye solver, or its hand-eye solver with inverted robot poses),
   then refine both by least squares over every corner's reprojection error.
5. Write ``T_base_camera`` in the format ``twin.config.load_extrinsics`` reads, with the method,
   date, per-pose residuals and the estimated mount.

Only building the board into the robot model (and optional image / encoder noise) is twin-specific;
see ``open_rig``.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation, Slerp

from calibration.target import (DEFAULT_TARGET, T_TCP_TARGET_NOMINAL, CharucoTarget,
                                TargetObservation)
from twin import transforms as tf
from twin.config import ConfigError, Extrinsics, Intrinsics, SetupConfig, save_extrinsics
from twin.trajectory import JointTrajectory, TrajectoryError, plan_path

CAMERA_FRAME = "camera_color_optical_frame"

#: Solvers: name -> (OpenCV function, flag).  "robot-world" solves AX = ZB directly for both
#: unknowns; "hand-eye" solves AX = XB on inverted robot poses, then averages the mount.
METHODS = {
    "shah": ("robot_world", cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH),
    "li": ("robot_world", cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI),
    "tsai": ("hand_eye", cv2.CALIB_HAND_EYE_TSAI),
    "park": ("hand_eye", cv2.CALIB_HAND_EYE_PARK),
    "horaud": ("hand_eye", cv2.CALIB_HAND_EYE_HORAUD),
    "andreff": ("hand_eye", cv2.CALIB_HAND_EYE_ANDREFF),
    "daniilidis": ("hand_eye", cv2.CALIB_HAND_EYE_DANIILIDIS),
}


class CalibrationError(RuntimeError):
    """The calibration could not be carried out or solved."""


class InsufficientPosesError(CalibrationError):
    """Too few poses gave a usable detection of the board to solve the eye-to-hand problem."""

    def __init__(self, usable: int, required: int, attempted: int, skipped: list | None = None):
        self.usable, self.required, self.attempted = usable, required, attempted
        self.skipped = list(skipped or [])
        why = "; ".join(f"pose {s.index}: {s.reason}" for s in self.skipped[:5])
        more = f" (+{len(self.skipped) - 5} more)" if len(self.skipped) > 5 else ""
        super().__init__(f"only {usable} usable pose(s) of {attempted} visited, but the eye-to-hand "
                         f"solve needs at least {required}"
                         + (f"; skipped: {why}{more}" if why else ""))


# --------------------------------------------------------------------------------------
# Pose planning
# --------------------------------------------------------------------------------------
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
                          sampler: "PoseSampler", speed_scale: float = 1.0, check_every: int = 5) -> JointTrajectory:
    """The fallback when the straight TCP line is blocked (singularity, joint limit): a
    joint-space move to the IK solution of ``T_goal``, accepted only if the arm's links stay
    ``sampler.arm_clearance`` above the table at every ``check_every``-th setpoint.

    Raises:
        TrajectoryError: no IK solution, or the move would come near the table.
    """
    from twin.trajectory import plan_joint_motion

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


# --------------------------------------------------------------------------------------
# Observation noise (twin only)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObservationNoise:
    """What the twin adds to its perfect observations to look like the real rig.

    The rendered corners already carry the renderer's pixel quantisation (up to 0.5 px per edge);
    on top of that: optical blur (Gaussian, ``blur_sigma`` px), sensor noise (Gaussian,
    ``image_sigma`` grey levels of 255), and encoder / kinematic error on the reported TCP pose
    (Gaussian, ``tcp_position_sigma`` m per axis and ``tcp_rotation_sigma_deg`` degrees per axis).
    """

    image_sigma: float = 2.0
    blur_sigma: float = 0.7
    tcp_position_sigma: float = 0.0002
    tcp_rotation_sigma_deg: float = 0.02

    def image(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = rgb.astype(np.float32)
        if self.blur_sigma > 0:
            out = cv2.GaussianBlur(out, (0, 0), self.blur_sigma)
        if self.image_sigma > 0:
            out = out + rng.normal(0.0, self.image_sigma, out.shape).astype(np.float32)
        return np.clip(np.round(out), 0, 255).astype(np.uint8)

    def pose(self, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        dR = Rotation.from_rotvec(np.radians(rng.normal(0.0, self.tcp_rotation_sigma_deg, 3))).as_matrix()
        return tf.make(T[:3, :3] @ dR, T[:3, 3] + rng.normal(0.0, self.tcp_position_sigma, 3))

    def to_dict(self) -> dict:
        return {"image_sigma_grey_levels": self.image_sigma, "blur_sigma_px": self.blur_sigma,
                "tcp_position_sigma_m": self.tcp_position_sigma,
                "tcp_rotation_sigma_deg": self.tcp_rotation_sigma_deg}


# --------------------------------------------------------------------------------------
# Data collection
# --------------------------------------------------------------------------------------
@dataclass
class PoseSample:
    """One usable pose: what the robot reported and what the camera saw."""

    index: int                          # the pose's number in the plan (draw order)
    q: np.ndarray                       # (7,) rad, measured joints
    T_base_tcp: np.ndarray              # (4, 4) m, reported TCP pose
    observation: TargetObservation


@dataclass
class SkippedPose:
    index: int
    reason: str


@dataclass
class Collection:
    """What a run of the arm over the planned poses gave."""

    samples: list[PoseSample] = field(default_factory=list)
    skipped: list[SkippedPose] = field(default_factory=list)
    intrinsics: Intrinsics | None = None    # of the frames captured (None: no frame)

    @property
    def attempted(self) -> int:
        return len(self.samples) + len(self.skipped)


def arm_kinematics(driver, arm: str):
    """The driver's ``twin.ik.Kinematics`` for ``arm`` (built if the driver has none)."""
    from twin.ik import Kinematics

    side = driver.arm_config(arm).side
    kin = driver.kinematics
    if isinstance(kin, dict):
        if side not in kin:
            kin[side] = Kinematics(driver.robot, side)
        return kin[side]
    return kin


def collect(driver, arm: str, poses: list[np.ndarray], target: CharucoTarget = DEFAULT_TARGET,
            speed_scale: float | None = None, settle_time: float = 0.3, min_corners: int = 6,
            noise: ObservationNoise | None = None, rng: np.random.Generator | None = None,
            order: bool = True, clearance: PoseSampler = PoseSampler(), log=None) -> Collection:
    """Move ``arm`` of a connected driver to each TCP pose, capture, detect the board.

    Args:
        driver: a connected ``twin.drivers.Driver`` (sim or real).
        arm: the arm that holds the board.
        poses: ``T_base_tcp`` goals (4x4, m), numbered in list order.
        speed_scale: fraction of the velocity limits (default the driver's).
        settle_time: s to hold still before reading the TCP and capturing.
        min_corners: fewer detected corners skip the pose.
        noise: twin only: image and TCP-pose noise (needs ``rng``).
        order: visit in a short greedy tour instead of list order.
        clearance: the table clearances a joint-space fallback move must keep.
        log: callable for progress lines (default silent).

    Returns:
        the usable samples and the skipped poses with their reasons.
    """
    log = log or (lambda *_: None)
    rng = rng if rng is not None else np.random.default_rng(0)
    cfg = driver.arm_config(arm)
    kin = arm_kinematics(driver, arm)
    speed = driver.speed_scale if speed_scale is None else min(speed_scale, driver.speed_scale)
    out = Collection()
    visit = order_poses(poses, driver.tcp_pose(arm)) if order else list(range(len(poses)))
    for k, i in enumerate(visit):
        q_now = driver.joint_positions(arm)
        try:
            traj = plan_cartesian_move(kin, cfg, q_now, poses[i], speed_scale=speed)
        except TrajectoryError as exc:
            try:
                traj = plan_clear_joint_move(kin, cfg, q_now, poses[i], clearance, speed_scale=speed)
            except TrajectoryError as exc2:
                out.skipped.append(SkippedPose(i, f"no path: {exc}; {exc2}"))
                log(f"[{k + 1}/{len(poses)}] pose {i}: skipped, no path ({exc}; {exc2})")
                continue
        res = driver.execute_trajectory(arm, traj)
        if res.collisions:
            log(f"  warning: the arm touched {', '.join(res.collisions)} on the way to pose {i}")
        short = float(np.max(np.abs(driver.joint_positions(arm) - traj.positions[-1])))
        if short > 0.05:
            out.skipped.append(SkippedPose(i, f"the arm stopped {short:.2f} rad short of the pose"))
            log(f"[{k + 1}/{len(poses)}] pose {i}: skipped, the arm stopped {short:.2f} rad short")
            driver.stop(arm)
            continue
        driver.execute_trajectory(arm, hold(cfg.joints, traj.positions[-1], settle_time))
        T_before = driver.tcp_pose(arm)
        frame = driver.capture()
        T_base_tcp = driver.tcp_pose(arm)
        moved = np.linalg.norm(T_base_tcp[:3, 3] - T_before[:3, 3])
        if moved > 5e-4:
            out.skipped.append(SkippedPose(i, f"arm moved {moved * 1000:.1f} mm during the capture"))
            continue
        rgb = frame.rgb
        if noise is not None:
            rgb = noise.image(rgb, rng)
            T_base_tcp = noise.pose(T_base_tcp, rng)
        out.intrinsics = frame.intrinsics
        obs = target.detect(rgb, frame.intrinsics, min_corners=min_corners)
        if obs is None:
            out.skipped.append(SkippedPose(i, "board not detected"))
            log(f"[{k + 1}/{len(poses)}] pose {i}: skipped, board not detected")
            continue
        out.samples.append(PoseSample(i, driver.joint_positions(arm), T_base_tcp, obs))
        log(f"[{k + 1}/{len(poses)}] pose {i}: {obs.count} corners, PnP {obs.reprojection_rms:.2f} px")
    return out


# --------------------------------------------------------------------------------------
# Solving
# --------------------------------------------------------------------------------------
@dataclass
class PoseResidual:
    index: int
    corners: int
    reprojection_px: float      # RMS over the pose's corners, through the calibrated chain
    translation_mm: float       # board centre: via camera vs via robot
    rotation_deg: float         # board orientation: via camera vs via robot

    def to_dict(self) -> dict:
        return {"pose": self.index, "corners": self.corners,
                "reprojection_px": round(self.reprojection_px, 4),
                "translation_mm": round(self.translation_mm, 4),
                "rotation_deg": round(self.rotation_deg, 5)}


@dataclass
class HandEyeResult:
    """The calibration: ``T_base_camera`` and the board mount ``T_tcp_target`` (4x4, m)."""

    T_base_camera: np.ndarray
    T_tcp_target: np.ndarray
    method: str
    residuals: list[PoseResidual]
    initial_T_base_camera: np.ndarray           # the closed-form solution before refinement
    poses_used: int = 0
    poses_skipped: int = 0
    poses_unreachable: int = 0
    skipped: list[SkippedPose] = field(default_factory=list)

    @property
    def reprojection_rms(self) -> float:
        """px, over all corners of all used poses."""
        n = sum(r.corners for r in self.residuals)
        return float(np.sqrt(sum(r.corners * r.reprojection_px ** 2 for r in self.residuals) / n))

    def metadata(self, tcp_link: str = "tcp", target: CharucoTarget | None = None) -> dict:
        """The keys written next to the transform."""
        p, q = tf.to_pos_quat(self.T_tcp_target)
        meta = {
            "method": self.method,
            "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "poses_used": self.poses_used,
            "poses_skipped": self.poses_skipped,
            "poses_unreachable": self.poses_unreachable,
            "skipped": [{"pose": s.index, "reason": s.reason} for s in self.skipped],
            "reprojection_rms_px": round(self.reprojection_rms, 4),
            "residuals": [r.to_dict() for r in self.residuals],
            "T_tcp_target": {"parent": tcp_link, "child": "calibration_target",
                             "translation": [float(v) for v in p],
                             "quaternion_xyzw": [float(v) for v in q]},
        }
        if target is not None:
            meta["target"] = {"type": "charuco", "squares": [target.squares_x, target.squares_y],
                              "square_length": target.square_length,
                              "marker_length": target.marker_length, "dictionary": target.dictionary}
        return meta


def _initial_solution(samples: list[PoseSample], method: str) -> tuple[np.ndarray, np.ndarray]:
    kind, flag = METHODS[method]
    T_tcp_base = [tf.inv(s.T_base_tcp) for s in samples]
    T_cam_target = [s.observation.T_camera_target for s in samples]
    if kind == "robot_world":
        # OpenCV's "world" is our camera (fixed to the base), its "camera" our board (fixed to
        # the gripper): inputs T_target_camera and T_tcp_base, outputs T_camera_base, T_target_tcp.
        T_target_cam = [tf.inv(T) for T in T_cam_target]
        R_cb, t_cb, R_tt, t_tt = cv2.calibrateRobotWorldHandEye(
            [T[:3, :3] for T in T_target_cam], [T[:3, 3:] for T in T_target_cam],
            [T[:3, :3] for T in T_tcp_base], [T[:3, 3:] for T in T_tcp_base], method=flag)
        T_base_camera = tf.inv(tf.make(R_cb, np.asarray(t_cb).reshape(3)))
        T_tcp_target = tf.inv(tf.make(R_tt, np.asarray(t_tt).reshape(3)))
    else:
        # Eye-to-hand with the eye-in-hand solver: pass T_tcp_base where it expects
        # T_base_gripper; its "camera to gripper" answer is then T_base_camera.
        R, t = cv2.calibrateHandEye([T[:3, :3] for T in T_tcp_base], [T[:3, 3:] for T in T_tcp_base],
                                    [T[:3, :3] for T in T_cam_target], [T[:3, 3:] for T in T_cam_target],
                                    method=flag)
        T_base_camera = tf.make(R, np.asarray(t).reshape(3))
        each = [tb @ T_base_camera @ tc for tb, tc in zip(T_tcp_base, T_cam_target)]
        R_mean = Rotation.from_matrix(np.stack([T[:3, :3] for T in each])).mean().as_matrix()
        T_tcp_target = tf.make(R_mean, np.mean([T[:3, 3] for T in each], axis=0))
    if not (np.all(np.isfinite(T_base_camera)) and np.all(np.isfinite(T_tcp_target))):
        raise CalibrationError(f"the {method} solver returned no finite solution "
                               "(are the poses' rotations too similar?)")
    return T_base_camera, T_tcp_target


def _compose(T0: np.ndarray, x: np.ndarray) -> np.ndarray:
    return T0 @ tf.make(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:])


def _project(T_camera_target: np.ndarray, pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    p = tf.apply(T_camera_target, pts)
    return (p[:, :2] / p[:, 2:3]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]


def _refine(samples, intr: Intrinsics, T_bc0, T_tt0, f_scale: float = 1.0):
    """Least squares over every corner's reprojection error (px; Huber loss beyond ``f_scale``)
    for both transforms, parametrised as corrections (rotation vector, translation) of the
    closed-form solution."""
    K = intr.K

    def residuals(x):
        T_camera_base = tf.inv(_compose(T_bc0, x[:6]))
        T_tcp_target = _compose(T_tt0, x[6:])
        r = []
        for s in samples:
            T_ct = T_camera_base @ s.T_base_tcp @ T_tcp_target
            r.append((_project(T_ct, s.observation.object_points, K) - s.observation.image_points).ravel())
        return np.concatenate(r)

    sol = least_squares(residuals, np.zeros(12), loss="huber", f_scale=f_scale, x_scale="jac",
                        method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    return _compose(T_bc0, sol.x[:6]), _compose(T_tt0, sol.x[6:])


def pose_residuals(samples, intr: Intrinsics, T_base_camera, T_tcp_target,
                   target: CharucoTarget = DEFAULT_TARGET) -> list[PoseResidual]:
    """Per pose: reprojection RMS (px) of its corners through base -> camera with the calibrated
    transforms, and how far the board seen by the camera is from where the robot says it is."""
    out = []
    T_camera_base = tf.inv(T_base_camera)
    for s in samples:
        o = s.observation
        T_ct = T_camera_base @ s.T_base_tcp @ T_tcp_target
        e = _project(T_ct, o.object_points, intr.K) - o.image_points
        via_cam = T_base_camera @ o.T_camera_target
        via_robot = s.T_base_tcp @ T_tcp_target
        c = target.centre
        out.append(PoseResidual(
            s.index, o.count, float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))),
            float(np.linalg.norm(tf.apply(via_cam, c) - tf.apply(via_robot, c)) * 1000),
            tf.rotation_error_deg(via_cam[:3, :3], via_robot[:3, :3])))
    return out


def solve(samples: list[PoseSample], intrinsics: Intrinsics, method: str = "shah", refine: bool = True,
          min_poses: int = 4, target: CharucoTarget = DEFAULT_TARGET, skipped: list | None = None,
          attempted: int | None = None) -> HandEyeResult:
    """Solve the eye-to-hand problem: ``T_base_camera`` and ``T_tcp_target`` from the samples.

    The closed-form solution (``method``, see ``METHODS``) starts a least-squares refinement of
    both transforms over every corner's reprojection error (Huber loss, 1 px), which weighs each
    observation by what it actually measures instead of trusting the PnP depth.

    Raises:
        InsufficientPosesError: fewer than ``min_poses`` samples.
        CalibrationError: unknown method or a degenerate solution.
    """
    skipped = list(skipped or [])
    if method not in METHODS:
        raise CalibrationError(f"unknown method {method!r}; known are {sorted(METHODS)}")
    if len(samples) < max(min_poses, 3):
        raise InsufficientPosesError(len(samples), max(min_poses, 3),
                                     attempted if attempted is not None else len(samples) + len(skipped),
                                     skipped)
    T_bc0, T_tt0 = _initial_solution(samples, method)
    name = f"{method} ({'cv2.calibrateRobotWorldHandEye' if METHODS[method][0] == 'robot_world' else 'cv2.calibrateHandEye, inverted robot poses'})"
    T_bc, T_tt = (T_bc0, T_tt0)
    if refine:
        T_bc, T_tt = _refine(samples, intrinsics, T_bc0, T_tt0)
        name += " + reprojection least squares over all corners (scipy, Huber 1 px)"
    return HandEyeResult(T_bc, T_tt, name, pose_residuals(samples, intrinsics, T_bc, T_tt, target),
                         initial_T_base_camera=T_bc0, poses_used=len(samples), poses_skipped=len(skipped),
                         skipped=skipped)


def calibrate(driver, arm: str, poses: list[np.ndarray], target: CharucoTarget = DEFAULT_TARGET,
              method: str = "shah", refine: bool = True, min_poses: int = 4, unreachable: int = 0,
              **collect_kwargs) -> HandEyeResult:
    """Collect at ``poses`` and solve (``collect`` then ``solve``).

    Raises:
        InsufficientPosesError: too few poses gave a detection (names how many and how many
            are needed).
    """
    col = collect(driver, arm, poses, target, **collect_kwargs)
    if col.intrinsics is None:
        raise InsufficientPosesError(0, max(min_poses, 3), col.attempted, col.skipped)
    res = solve(col.samples, col.intrinsics, method, refine, min_poses, target, col.skipped, col.attempted)
    res.poses_unreachable = unreachable
    return res


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error in mm, rotation error in degrees) of ``T_est`` against ``T_true``."""
    return (float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) * 1000),
            tf.rotation_error_deg(T_est[:3, :3], T_true[:3, :3]))


# --------------------------------------------------------------------------------------
# The rig: the only place that knows the twin from the real robot
# --------------------------------------------------------------------------------------
@dataclass
class Rig:
    driver: object
    world: object = None                        # twin only
    twin_target: object = None                  # twin only: calibration.target.TwinTarget
    T_base_camera_true: np.ndarray | None = None
    T_tcp_target_true: np.ndarray | None = None

    def close(self):
        self.driver.disconnect()
        if self.world is not None:
            self.world.close()


def perturbed_mount(T: np.ndarray, rng: np.random.Generator, position: float, angle_deg: float) -> np.ndarray:
    """``T`` moved by ``position`` m and turned by ``angle_deg`` about random directions."""
    d = rng.normal(size=3)
    w = rng.normal(size=3)
    dR = Rotation.from_rotvec(np.radians(angle_deg) * w / np.linalg.norm(w)).as_matrix()
    return tf.make(T[:3, :3] @ dR, T[:3, 3] + position * d / np.linalg.norm(d))


def open_rig(setup: SetupConfig, rng: np.random.Generator, target: CharucoTarget = DEFAULT_TARGET,
             mount_error: tuple[float, float] = (0.003, 1.5)) -> Rig:
    """Connect the driver the setup names.  In the twin, build the world and fix the board to the
    gripper, mounted ``mount_error`` (m, degrees) off the design as a real bracket would be, so the
    solver has to find the mount too."""
    from twin.drivers import create_driver

    if setup.driver.type != "sim":
        driver = create_driver(setup, rng=rng)
        driver.connect()
        return Rig(driver)
    from calibration.target import attach_to_gripper
    from twin.sim.world import World

    world = World(setup.robot, setup.scene)
    driver = create_driver(setup, world=world, rng=rng)
    driver.connect()
    mount = perturbed_mount(T_TCP_TARGET_NOMINAL, rng, *mount_error)
    tt = attach_to_gripper(world, target, mount, arm=setup.driver.arm)
    return Rig(driver, world, tt, setup.true_extrinsics().matrix, mount)


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------
def _repo_relative(path) -> str:
    from twin.paths import ROOT

    p = Path(path).resolve()
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(p)


def write_result(path: Path, T_base_camera: np.ndarray, metadata: dict, poses_planned: int) -> None:
    """Write the calibration in ``load_extrinsics``' format, headed by a comment saying what it is."""
    save_extrinsics(path, Extrinsics("base", CAMERA_FRAME, T_base_camera), **metadata)
    head = ("# Hand-eye (eye-to-hand) calibration of the torso D435: T_base_camera maps points in the\n"
            "# camera's colour optical frame to the Baxter base frame.  Metres; quaternion x, y, z, w.\n"
            f"# Written by: python -m calibration.handeye --config {metadata.get('config', '?')} "
            f"--poses {poses_planned}\n"
            "# residuals: per pose, corner reprojection RMS through the calibrated chain (px) and the\n"
            "# board pose seen by the camera vs. given by the robot and T_tcp_target (mm, deg).\n")
    path = Path(path)
    path.write_text(head + path.read_text())


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m calibration.handeye", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="setup file (default configs/sim.yaml)")
    p.add_argument("--poses", type=int, default=20, help="number of poses to visit (default 20)")
    p.add_argument("--out", type=Path, default=None,
                   help="result file (default calibration/handeye_<driver type>.yaml)")
    p.add_argument("--method", choices=sorted(METHODS), default="shah", help="closed-form solver")
    p.add_argument("--no-refine", action="store_true", help="skip the reprojection refinement")
    p.add_argument("--min-poses", type=int, default=4, help="fewest usable poses to solve (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pose sampling and the twin's noise")
    p.add_argument("--speed", type=float, default=0.5, help="fraction of the driver's speed (default 0.5)")
    p.add_argument("--sweep", default=None,
                   help="also solve with the first K poses (draw order) for each K in this comma list "
                        "and print the errors (twin: against the truth)")
    g = p.add_argument_group("twin only")
    g.add_argument("--image-noise", type=float, default=2.0, help="grey levels (default 2.0; 0 = off)")
    g.add_argument("--blur", type=float, default=0.7, help="Gaussian blur sigma, px (default 0.7; 0 = off)")
    g.add_argument("--tcp-noise", type=float, nargs=2, default=(0.2, 0.02), metavar=("MM", "DEG"),
                   help="reported TCP pose noise per axis (default 0.2 mm 0.02 deg)")
    g.add_argument("--mount-error", type=float, nargs=2, default=(3.0, 1.5), metavar=("MM", "DEG"),
                   help="how far the twin's bracket is from its design (default 3 mm 1.5 deg)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        setup = SetupConfig.from_yaml(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    target = DEFAULT_TARGET
    out = args.out or Path(__file__).resolve().parent / f"handeye_{setup.driver.type}.yaml"
    arm = setup.driver.arm
    intr, _ = setup.intrinsics()
    rig = open_rig(setup, rng, target, (args.mount_error[0] / 1000, args.mount_error[1]))
    twin = rig.world is not None
    noise = ObservationNoise(args.image_noise, args.blur, args.tcp_noise[0] / 1000, args.tcp_noise[1]) \
        if twin else None
    try:
        cfg = rig.driver.arm_config(arm)
        kin = arm_kinematics(rig.driver, arm)
        poses, unreachable = plan_poses(args.poses, kin, setup.extrinsics().matrix, intr, rng, target,
                                        workspace=setup.workspace)
        print(f"planned {len(poses)} poses ({unreachable} draws unreachable)")
        col = collect(rig.driver, arm, poses, target, speed_scale=rig.driver.speed_scale * args.speed,
                      noise=noise, rng=rng, log=print)
    finally:
        rig.close()
    intr_used = col.intrinsics or intr
    try:
        res = solve(col.samples, intr_used, args.method, not args.no_refine, args.min_poses, target,
                    col.skipped, col.attempted)
    except InsufficientPosesError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    res.poses_unreachable = unreachable
    meta = res.metadata(cfg.tcp_link, target)
    meta["driver"] = setup.driver.type
    meta["config"] = _repo_relative(setup.source)
    meta["intrinsics"] = _repo_relative(setup.camera.intrinsics)
    if twin:
        et, er = transform_error(res.T_base_camera, rig.T_base_camera_true)
        mt, mr = transform_error(res.T_tcp_target, rig.T_tcp_target_true)
        meta["twin"] = {"truth": _repo_relative(setup.camera.true_extrinsics or setup.camera.extrinsics),
                        "T_base_camera_error_mm": round(et, 4), "T_base_camera_error_deg": round(er, 5),
                        "T_tcp_target_error_mm": round(mt, 4), "T_tcp_target_error_deg": round(mr, 5),
                        "noise": noise.to_dict(),
                        "mount_error": {"mm": args.mount_error[0], "deg": args.mount_error[1]},
                        "seed": args.seed}
    write_result(out, res.T_base_camera, meta, args.poses)
    print(f"{res.poses_used} poses used, {res.poses_skipped} skipped, {unreachable} unreachable; "
          f"reprojection RMS {res.reprojection_rms:.3f} px")
    if twin:
        print(f"T_base_camera error vs truth: {et:.3f} mm, {er:.4f} deg "
              f"(T_tcp_target: {mt:.3f} mm, {mr:.4f} deg)")
    if args.sweep:
        ks = [int(k) for k in args.sweep.split(",")]
        by_draw = sorted(col.samples, key=lambda s: s.index)
        print("poses  used  error_mm  error_deg")
        for k in ks:
            sub = [s for s in by_draw if s.index < k]
            try:
                r = solve(sub, intr_used, args.method, not args.no_refine, args.min_poses, target)
            except CalibrationError as exc:
                print(f"{k:5d}  {len(sub):4d}  {exc}")
                continue
            if twin:
                e_t, e_r = transform_error(r.T_base_camera, rig.T_base_camera_true)
                print(f"{k:5d}  {len(sub):4d}  {e_t:8.3f}  {e_r:9.4f}")
            else:
                e_t, e_r = transform_error(r.T_base_camera, res.T_base_camera)
                print(f"{k:5d}  {len(sub):4d}  {e_t:8.3f}  {e_r:9.4f}  (vs the full solution)")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
