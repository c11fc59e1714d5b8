"""Solving: ``T_base_camera`` and ``T_tcp_target`` from the collected samples (the eye-to-hand
AX = ZB problem), the per-pose residuals, and the result file.

1. A closed form (OpenCV's robot-world/hand-eye solver, or its hand-eye solver with inverted
   robot poses) gives both transforms.
2. A least-squares refinement of both over every corner's reprojection error follows.
3. ``write_result`` writes ``T_base_camera`` in the format ``twin.config.load_extrinsics`` reads,
   with the method, date, per-pose residuals and the estimated mount.
"""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibration.collect import PoseSample, SkippedPose, collect
from calibration.errors import CalibrationError, InsufficientPosesError
from calibration.target import DEFAULT_TARGET, CharucoTarget
from twin import transforms as tf
from twin.config import Extrinsics, Intrinsics, save_extrinsics

#: The child frame of the calibrated transform: the D435's colour optical frame.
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


@dataclass
class PoseResidual:
    """How well one used pose agrees with the calibrated transforms (see ``pose_residuals``)."""

    index: int
    corners: int
    reprojection_px: float      # RMS over the pose's corners, through the calibrated chain
    translation_mm: float       # board centre: via camera vs via robot
    rotation_deg: float         # board orientation: via camera vs via robot

    def to_dict(self) -> dict:
        """The entry of the result file's ``residuals`` list (rounded)."""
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


def write_result(path: Path, T_base_camera: np.ndarray, metadata: dict, poses_planned: int) -> None:
    """Write the calibration in ``load_extrinsics``' format, headed by a comment saying what it is.

    Args:
        path: the result file (YAML); overwritten.
        T_base_camera: (4, 4) m, maps points in ``CAMERA_FRAME`` to the ``base`` frame.
        metadata: keys written next to the transform (``HandEyeResult.metadata`` plus the
            command line's); its ``config`` names the setup in the header.
        poses_planned: the ``--poses`` the header says the file was written with.
    """
    save_extrinsics(path, Extrinsics("base", CAMERA_FRAME, T_base_camera), **metadata)
    head = ("# Hand-eye (eye-to-hand) calibration of the torso D435: T_base_camera maps points in the\n"
            "# camera's colour optical frame to the Baxter base frame.  Metres; quaternion x, y, z, w.\n"
            f"# Written by: python -m calibration.handeye --config {metadata.get('config', '?')} "
            f"--poses {poses_planned}\n"
            "# residuals: per pose, corner reprojection RMS through the calibrated chain (px) and the\n"
            "# board pose seen by the camera vs. given by the robot and T_tcp_target (mm, deg).\n")
    path = Path(path)
    path.write_text(head + path.read_text())

