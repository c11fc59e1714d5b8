"""Kinematics of one Baxter arm: forward kinematics and iterated PyBullet inverse kinematics.

A ``Kinematics`` owns its own DIRECT physics client holding a kinematic copy of the robot, so
solving IK never disturbs the simulation (or needs one: it serves the real robot too).
Poses are ``T_base_tcp`` (4x4, metres) of the arm's TCP link in the robot base frame.  A failure
of that client comes out as ``KinematicsError``, not as ``pybullet.error``.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from twin import bullet
from twin import transforms as tf
from twin.config import ArmConfig, RobotConfig


class KinematicsError(RuntimeError):
    """The kinematics' own PyBullet client failed (e.g. it was disconnected); pybullet's message
    says why."""


@dataclass
class IKResult:
    """An IK solution: joint positions (rad, the arm's joint order) and its residual error."""

    q: np.ndarray
    position_error: float        # m
    orientation_error: float     # degrees
    success: bool
    iterations: int


#: A seed whose pose is this near the target (m, degrees), e.g. a straight line's previous
#: waypoint, is refined by damped least squares alone, at most ``LOCAL_ROUNDS`` rounds, before
#: PyBullet's IK is asked; where that does not converge, the full solve runs.
LOCAL_REACH = (0.02, 5.0)
LOCAL_ROUNDS = 10


class Kinematics:
    """FK / IK for ``arm`` of the robot described by ``robot``.

    Args:
        robot: the robot description.
        arm: which arm ("right" / "left"; default the grasping arm).
        visuals: load the URDF's visual meshes too, for a copy that renders (the self-mask).  FK,
            IK and the Jacobian never read them, and parsing them is most of a load (about 2 s of
            Baxter's 2.1 s on a 2-core EPYC, against 0.05 s without), so a kinematic copy skips them.
    """

    def __init__(self, robot: RobotConfig, arm: str | None = None, visuals: bool = False):
        self.robot_config = robot
        self.arm: ArmConfig = robot.arm(arm)
        self.client = bullet.connect()
        c = self.client
        c.setAdditionalSearchPath(str(robot.mesh_search_path()))
        # Loaded at the identity: IK then works directly in the base frame.
        self.body = c.loadURDF(str(robot.urdf_file()), [0, 0, 0], [0, 0, 0, 1], useFixedBase=True,
                               flags=0 if visuals else pb.URDF_IGNORE_VISUAL_SHAPES)
        self.joint_index, self.link_index = {}, {}
        movable = []
        for j in range(c.getNumJoints(self.body)):
            info = c.getJointInfo(self.body, j)
            self.joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
            if info[2] != pb.JOINT_FIXED:
                movable.append((info[3], info[1].decode(), info[8], info[9]))
        movable.sort()  # qIndex order: the order calculateInverseKinematics returns
        self.movable = [m[1] for m in movable]
        self._arm_pos = [self.movable.index(n) for n in self.arm.joints]
        self.lower = np.array([m[2] for m in movable])
        self.upper = np.array([m[3] for m in movable])
        for i, n in enumerate(self.movable):
            if n in self.arm.joints:
                k = self.arm.joints.index(n)
                self.lower[i], self.upper[i] = self.arm.lower[k], self.arm.upper[k]
        self.tcp = self.link_index[self.arm.tcp_link]
        self._arm_idx = [self.joint_index[n] for n in self.arm.joints]

    def close(self):
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    def _set(self, q):
        # One call for the 7 joints: the same positions and zero velocities as one
        # resetJointState per joint, for a seventh of the cost (each reset updates the body).
        self.client.resetJointStatesMultiDof(self.body, self._arm_idx, [[float(v)] for v in q],
                                             targetVelocities=[[0.0]] * len(self._arm_idx))

    @bullet.errors_as(KinematicsError)
    def fk(self, q) -> np.ndarray:
        """``T_base_tcp`` (4x4, m) for arm joint positions ``q`` (7, rad)."""
        self._set(q)
        s = self.client.getLinkState(self.body, self.tcp, computeForwardKinematics=True)
        return tf.from_pos_quat(s[4], s[5])

    def _jacobian(self, q, is_set: bool = False) -> np.ndarray:
        """Geometric Jacobian (6x7: linear over angular) of the TCP in the base frame (``is_set``:
        the copy is at ``q`` already, as ``fk(q)`` left it)."""
        if not is_set:
            self._set(q)
        all_q = [s[0] for s in self.client.getJointStates(self.body, [self.joint_index[n] for n in self.movable])]
        zeros = [0.0] * len(all_q)
        lin, ang = self.client.calculateJacobian(self.body, self.tcp, self._tcp_in_com, all_q, zeros, zeros)
        J = np.vstack([np.asarray(lin), np.asarray(ang)])
        return J[:, self._arm_pos]

    @functools.cached_property
    def _tcp_in_com(self) -> list[float]:
        """The TCP link frame's origin in the link's centre-of-mass frame (fixed by the
        description): calculateJacobian's point is relative to the centre of mass."""
        ls = self.client.getLinkState(self.body, self.tcp)
        return tf.inv(tf.from_pos_quat(ls[2], ls[3]))[:3, 3].tolist()

    @bullet.errors_as(KinematicsError)
    def tcp_position(self, q) -> np.ndarray:
        """TCP position (3, m, base frame) for ``q``: the safety layer's workspace check."""
        # ``fk(q)[:3, 3]`` without the orientation (the same numbers).
        self._set(q)
        return np.array(self.client.getLinkState(self.body, self.tcp, computeForwardKinematics=True)[4], dtype=float)

    def tcp_positions(self, Q) -> np.ndarray:
        """TCP positions (N, 3, m, base frame) for N rows of arm joint positions (N, 7, rad):
        ``tcp_position`` of each row at once, composed from the URDF's joint origins and axes
        (the same to about 6e-8 m: PyBullet's link frames carry single-precision rounding), for
        a trajectory's workspace check (``twin.drivers.base.setpoint_tcp_positions``)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, len(self.arm.joints))
        T = np.broadcast_to(np.eye(4), (len(Q), 4, 4))
        for T_origin, axis, k, prismatic in self._tcp_chain:
            T = T @ T_origin
            if k is not None:
                T = T @ tf.joint_motion(axis, Q[:, k], prismatic)
        return T[:, :3, 3].copy()

    @functools.cached_property
    def _tcp_chain(self) -> list[tuple[np.ndarray, np.ndarray, int | None, bool]]:
        """The joints from the URDF's root to the TCP link: (origin, axis, index in the arm's
        joints or None, prismatic).  A movable joint of the chain that is not the arm's
        (none on Baxter) is folded into its origin where this copy holds it."""
        import xml.etree.ElementTree as ET

        root = ET.parse(str(self.robot_config.urdf_file())).getroot()
        by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
        chain, link = [], self.arm.tcp_link
        while link in by_child:
            chain.append(by_child[link])
            link = by_child[link].find("parent").get("link")
        out = []
        for j in reversed(chain):
            o, a = j.find("origin"), j.find("axis")
            xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
            rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
            axis = np.array([float(v) for v in (a.get("xyz") if a is not None else "1 0 0").split()])
            name, kind, T_origin = j.get("name"), j.get("type"), tf.from_xyz_rpy(xyz, rpy)
            if kind == "fixed":
                out.append((T_origin, axis, None, False))
            elif name in self.arm.joints:
                out.append((T_origin, axis, self.arm.joints.index(name), kind == "prismatic"))
            else:
                q = self.client.getJointState(self.body, self.joint_index[name])[0]
                out.append((T_origin @ tf.joint_motion(axis, q, kind == "prismatic")[0], axis, None, False))
        return out

    @bullet.errors_as(KinematicsError)
    def ik(self, T_base_tcp: np.ndarray, rest: np.ndarray | None = None, seed: np.ndarray | None = None,
           position_tolerance: float = 5e-4, orientation_tolerance_deg: float = 0.25,
           max_rounds: int = 30, restarts: int = 3) -> IKResult:
        """Solve for joint positions that put the TCP at ``T_base_tcp``.

        PyBullet's damped least-squares IK is iterated from ``seed``: each round starts from the
        previous answer, until the pose error is within the tolerances (m, degrees).  ``rest``
        (7, rad; default neutral) pulls the null space (elbow, wrist roll) towards a
        comfortable posture.  If that does not converge, it restarts from ``restarts``
        perturbed rest postures (a fixed sequence, so answers are repeatable).  The answer always
        lies within the joint limits.  A ``seed`` within ``LOCAL_REACH`` of the target (a
        straight line's previous waypoint) is first refined alone, which is most often enough.
        """
        rest = np.asarray(self.arm.neutral if rest is None else rest, dtype=float)
        if seed is not None:
            # a seed next to the answer (a straight line's next waypoint): refined alone
            local = self._refine(T_base_tcp, rest, np.asarray(seed, dtype=float).copy(), position_tolerance,
                                 orientation_tolerance_deg, LOCAL_ROUNDS, reach=LOCAL_REACH)
            if local is not None and local.success:
                return local
        best = self._solve(T_base_tcp, rest, seed, position_tolerance, orientation_tolerance_deg, max_rounds)
        perturb = None          # made only where a restart needs it (the same fixed sequence)
        for _ in range(restarts):
            if best.success:
                break
            if perturb is None:
                perturb = np.random.default_rng(0)
            start = np.clip(rest + perturb.normal(0, 0.4, 7), self.arm.lower, self.arm.upper)
            r = self._solve(T_base_tcp, rest, start, position_tolerance, orientation_tolerance_deg, max_rounds)
            r.iterations += best.iterations
            if r.success or r.position_error < best.position_error:
                best = r
        return best

    def _solve(self, T_base_tcp, rest, seed, position_tolerance, orientation_tolerance_deg, max_rounds):
        q = np.asarray(rest if seed is None else seed, dtype=float).copy()
        pos, quat = tf.to_pos_quat(T_base_tcp)
        rest_all = np.clip(np.zeros(len(self.movable)), self.lower, self.upper)
        rest_all[self._arm_pos] = rest
        ranges = self.upper - self.lower
        # PyBullet's IK gives a posture in the right basin; damped least squares on the 7 arm
        # joints (Jacobian from PyBullet) then drives the error down to the tolerances.
        self._set(q)
        sol = self.client.calculateInverseKinematics(
            self.body, self.tcp, pos.tolist(), quat.tolist(),
            lowerLimits=self.lower.tolist(), upperLimits=self.upper.tolist(),
            jointRanges=ranges.tolist(), restPoses=rest_all.tolist(),
            maxNumIterations=100, residualThreshold=1e-5)
        q = np.clip(np.asarray(sol)[self._arm_pos], self.arm.lower, self.arm.upper)
        return self._refine(T_base_tcp, rest, q, position_tolerance, orientation_tolerance_deg, max_rounds)

    def _refine(self, T_base_tcp, rest, q, position_tolerance, orientation_tolerance_deg, max_rounds,
                reach: tuple[float, float] | None = None) -> IKResult | None:
        """Damped least squares on the 7 arm joints from ``q`` (Jacobian from PyBullet) down to the
        tolerances; None where ``reach`` (m, degrees) is given and ``q``'s pose is farther than
        that from the target."""
        pos = np.asarray(T_base_tcp[:3, 3], dtype=float)
        best = None
        for r in range(1, max_rounds + 1):
            T = self.fk(q)
            dp = pos - T[:3, 3]
            dR = T_base_tcp[:3, :3] @ T[:3, :3].T
            dw = _rotvec(dR)
            pe, oe = float(np.linalg.norm(dp)), float(np.degrees(np.linalg.norm(dw)))
            if reach is not None and best is None and (pe > reach[0] or oe > reach[1]):
                return None
            if best is None or pe + oe * 1e-3 < best.position_error + best.orientation_error * 1e-3:
                best = IKResult(q.copy(), pe, oe, False, r)
            if pe <= position_tolerance and oe <= orientation_tolerance_deg:
                best.success = True
                break
            J = self._jacobian(q, is_set=True)        # fk(q) has just put the copy at q
            e = np.concatenate([dp, dw])
            lam = 1e-3
            JJt = J @ J.T + lam * np.eye(6)
            dq = J.T @ np.linalg.solve(JJt, e)
            # Null-space pull towards the rest posture keeps the elbow and wrist comfortable;
            # only while far from the target, as its second-order effect would stall convergence.
            if pe > 5e-3:
                N = np.eye(7) - J.T @ np.linalg.solve(JJt, J)
                dq += 0.1 * N @ (rest - q)
            q = np.clip(q + dq, self.arm.lower, self.arm.upper)
        return best


def _rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def top_down_pose(p_base: np.ndarray, yaw: float) -> np.ndarray:
    """``T_base_tcp`` of a top-down grasp at ``p_base`` (m): the approach (TCP z) points down,
    the fingers close along the horizontal direction at ``yaw`` (rad, about base z)."""
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, z)
    return tf.make(np.stack([x, y, z], axis=1), p_base)
