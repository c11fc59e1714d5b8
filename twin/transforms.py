"""Rigid transforms, named by their frames: ``T_a_b`` maps points in frame ``b`` to frame ``a``.

Matrices are 4x4 float64 homogeneous transforms in metres; quaternions are ``[x, y, z, w]``
(PyBullet and SciPy order).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def make(R: np.ndarray | None = None, t=None) -> np.ndarray:
    """Build a 4x4 transform from a 3x3 rotation ``R`` and a translation ``t`` (m)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def from_pos_quat(pos, quat_xyzw) -> np.ndarray:
    """4x4 transform from a position (m) and a quaternion ``[x, y, z, w]``."""
    return make(Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).as_matrix(), pos)


def to_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split a 4x4 transform into position (m) and quaternion ``[x, y, z, w]``."""
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


def from_xyz_rpy(xyz, rpy) -> np.ndarray:
    """4x4 transform from a position (m) and fixed-axis roll, pitch, yaw (rad), as URDF."""
    return make(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)


def inv(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, without a general matrix inverse."""
    R, t = T[:3, :3], T[:3, 3]
    return make(R.T, -R.T @ t)


def apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Transform points ``p`` ((3,) or (N, 3), metres) by ``T``."""
    p = np.asarray(p, dtype=float)
    return p @ T[:3, :3].T + T[:3, 3]


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_parent_optical`` of a camera at ``eye`` looking at ``target`` (both in the parent
    frame), in the optical convention: z forward, x right, y down in the image."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make(np.stack([x, y, z], axis=1), eye)


def joint_motion(axis, q, prismatic: bool = False) -> np.ndarray:
    """(N, 4, 4): a joint's motion by each of ``q`` (N,: rad, or m for a prismatic joint) as
    PyBullet moves it: a turn about ``axis`` made unit, or a slide of ``q`` times ``axis`` as it
    is given."""
    axis, q = np.asarray(axis, dtype=float), np.atleast_1d(np.asarray(q, dtype=float))
    M = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
    if prismatic:
        M[:, :3, 3] = q[:, None] * axis
    else:
        M[:, :3, :3] = Rotation.from_rotvec(q[:, None] * (axis / np.linalg.norm(axis))).as_matrix()
    return M


def rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (degrees) of the rotation taking ``R_b`` to ``R_a``."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
