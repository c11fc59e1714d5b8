"""From the network's candidates to a grasp the arm can make: candidate filters (the finger
check, the memory of failed grasps, the quarter turn) and the motion planner (IK along straight
lines, ruckig timing)."""
from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from twin.camera import RGBDFrame
from twin.config import ArmConfig
from twin.finger_clearance import (REFINE_MAX_SHIFT, REFINE_MAX_TURN, FingerGeometry, Refinement, local_table_z,
                                   refine)
from twin.grasp import GraspRectangle
from twin.grasp_geometry import TableGrasp, image_to_table_grasp
from twin.ik import Kinematics, top_down_pose
from twin.safety import Workspace
from twin.trajectory import JointTrajectory, TrajectoryError, plan_joint_motion, plan_path
from twin.perception.detector import Detection

from .records import FingerMove, RejectReason, Rejection
from .settings import MIN_FAST_STRETCH, TABLE_SEEN_TOLERANCE, TURNED_MAX_TURN, TURNED_MIN_BETWEEN, ExecutiveConfig

#: The text of a candidate skipped where its open fingers would land on a surface.
FINGERS_BLOCKED = "fingers not clear"
#: The text of a candidate skipped where a grasp failed before (``FailureMemory``).
FAILED_BEFORE = "a grasp failed there before"


@dataclass
class GraspPlan:
    """A reachable grasp and the motions that carry it out."""

    index: int                          # which detected grasp (0 = best quality)
    rect: GraspRectangle                # image pixels
    grasp: TableGrasp                   # base frame
    yaw: float                          # rad, the closing direction actually used (grasp.yaw or +pi)
    approach: JointTrajectory           # current -> pre-grasp (joint space)
    descent: JointTrajectory            # pre-grasp -> grasp (straight line), the part above
                                        # ``guard_height`` over the object's top at full speed
    lift: JointTrajectory               # grasp -> lift (straight line)
    moved: FingerMove | None = None     # the finger check moved the grasp
    frame: RGBDFrame | None = field(default=None, repr=False)   # the frame it was planned in
    seen: TableGrasp | None = None      # the grasp in that frame's terms (before ``grasp`` was put
                                        # onto the table the robot knows)
    table_here: float | None = None     # m, the table's height as that frame sees it there


def finger_move(ref: Refinement, quarter_because: str | None = None) -> FingerMove:
    """How the finger check moved a candidate: ``ref`` made from it, turned a quarter first where
    ``quarter_because`` says why."""
    return FingerMove(ref.shift, ref.turn + (math.pi / 2 if quarter_because else 0.0), ref.across, quarter_because)


def plan_guarded(arm_cfg: ArmConfig, waypoints, p_from, p_to, config: ExecutiveConfig,
                 speed_scale: float = 1.0) -> JointTrajectory:
    """The slow, guarded stretch of a descent: joint ``waypoints`` along the straight line from
    ``p_from`` to ``p_to`` (m) with the TCP at ``config.guard_speed``, reached at once (the joints
    at most ``guard_speed_scale`` of their limits).

    Raises:
        TrajectoryError: no feasible timing.
    """
    W = np.asarray(waypoints, dtype=float)
    joint_len = float(np.sum(np.linalg.norm(np.diff(W, axis=0), axis=1)))
    tcp_len = float(np.linalg.norm(np.asarray(p_to, dtype=float) - np.asarray(p_from, dtype=float)))
    path_speed = config.guard_speed * joint_len / tcp_len if tcp_len > 1e-6 and joint_len > 0 else None
    return plan_path(arm_cfg, W, speed_scale, velocity_scale=min(speed_scale, config.guard_speed_scale),
                     max_path_speed=path_speed)


def straight_line(kin: Kinematics, config: ExecutiveConfig, start: np.ndarray, end: np.ndarray, yaw: float,
                  q_seed: np.ndarray) -> list[np.ndarray] | None:
    """IK at waypoints every ``waypoint_spacing`` on the straight top-down line start -> end,
    from ``q_seed``; None where a waypoint has no solution or a joint would jump more than
    ``max_joint_step``."""
    n = max(int(math.ceil(np.linalg.norm(end - start) / config.waypoint_spacing)), 1)
    out, q = [q_seed], q_seed
    for s in np.linspace(0, 1, n + 1)[1:]:
        r = kin.ik(top_down_pose(start + s * (end - start), yaw), seed=q, rest=q_seed)
        if not r.success or np.max(np.abs(r.q - q)) > config.max_joint_step:
            return None
        out.append(r.q)
        q = r.q
    return out


class FailureMemory:
    """Where grasps failed in this scene: a candidate within ``avoid_radius`` and ``avoid_turn``
    of one is not tried as proposed (the same frame of an unchanged scene would otherwise
    propose the same grasp again).  Clutter removal remembers a round's failures."""

    def __init__(self, radius: float, turn: float):
        self.radius, self.turn = radius, turn
        self.failed: list[tuple[float, float, float]] = []     # (x, y, yaw rad), base frame
        self._for_now: list[tuple[float, float, float, float]] = []   # (x, y, yaw, radius m)

    def remember(self, x: float, y: float, yaw: float) -> None:
        self.failed.append((x, y, yaw))

    def forget(self) -> None:
        self.failed.clear()

    @contextlib.contextmanager
    def for_now(self, *grasps: TableGrasp, radius: float | None = None):
        """Remember ``grasps`` until the ``with`` block ends, each for candidates within
        ``radius`` (default ``avoid_radius``) of it."""
        n, r = len(self._for_now), self.radius if radius is None else radius
        self._for_now += [(float(g.position[0]), float(g.position[1]), float(g.yaw), r) for g in grasps]
        try:
            yield
        finally:
            del self._for_now[n:]

    def near(self, g: TableGrasp) -> bool:
        remembered = ((x, y, yaw, self.radius) for x, y, yaw in self.failed)
        for x, y, yaw, radius in itertools.chain(remembered, self._for_now):
            turn = abs((g.yaw - yaw + math.pi / 2) % math.pi - math.pi / 2)
            if math.hypot(g.position[0] - x, g.position[1] - y) <= radius and turn <= self.turn:
                return True
        return False


@dataclass
class Candidate:
    """A detected candidate on the table, in the frame's terms."""

    index: int
    rect: GraspRectangle
    grasp: TableGrasp                  # as detected, on the table the frame sees there
    table_here: float


class Planner:
    """Chooses the first candidate that can be carried out and plans its motions.

    Args:
        kin: the arm's IK.
        arm_cfg: the arm's joints, limits and neutral pose.
        config: the executive's configuration.
        fingers: the gripper's geometry (the finger check).
        table_z: the table top (m, base frame) the robot knows.
        workspace: the TCP must stay in this box.
        speed_scale: fraction of the velocity limits.
        memory: the failed grasps of this scene.
    """

    def __init__(self, kin: Kinematics, arm_cfg: ArmConfig, config: ExecutiveConfig, fingers: FingerGeometry,
                 table_z: float, workspace: Workspace | None, speed_scale: float, memory: FailureMemory):
        self.kin, self.arm_cfg, self.config, self.fingers = kin, arm_cfg, config, fingers
        self.table_z, self.workspace, self.speed_scale, self.memory = table_z, workspace, speed_scale, memory

    def plan(self, frame: RGBDFrame, detection: Detection, q_now: np.ndarray, start: int = 0,
             turn_failed: bool = False) -> tuple[GraspPlan | None, list[Rejection]]:
        """The first candidate (best quality first, from ``start`` on) that passes the filters
        and can be planned; only where none can, the first of those refused for their fingers
        or a failure, turned a quarter where that is clear.  ``turn_failed``: a candidate
        refused for a failure near it is tried turned a quarter at once, before the candidates
        after it (the failure says that way does not hold it, not that the place is wrong).

        Returns:
            (the plan or None, the rejected candidates).
        """
        rejected: list[Rejection] = []
        turned_ones: list[tuple[Candidate, str]] = []   # (candidate as detected, why it was not tried)
        for i, rect in enumerate(detection.grasps[:self.config.max_candidates]):
            if i < start:
                continue
            cand = self._on_table(i, rect, frame, rejected)
            if cand is None:
                continue
            g, moved = self._filtered(cand, frame, rejected, turned_ones)
            if g is None and turn_failed and turned_ones and turned_ones[-1][0] is cand \
                    and turned_ones[-1][1] == "failed_before":
                turned_ones.pop()
                g, moved = self._turned(frame, cand, "failed_before") or (None, None)
            if g is None:
                continue
            plan = self.plan_motions(cand, g, moved, q_now, frame, rejected)
            if plan is not None:
                return plan, rejected
        # No candidate can be tried as the network proposed it: the same places across the other
        # way, where the frame shows the fingers clear (best quality first).
        for cand, why in turned_ones:
            turned = self._turned(frame, cand, why)
            if turned is not None:
                plan = self.plan_motions(cand, *turned, q_now, frame, rejected)
                if plan is not None:
                    return plan, rejected
        return None, rejected

    def _on_table(self, i: int, rect: GraspRectangle, frame: RGBDFrame, rejected: list[Rejection]) -> Candidate | None:
        """The candidate on the table as the frame sees it around the grasp (a calibration error
        puts it millimetres off the configured height, which the touch-off measured with the
        robot); None (said in ``rejected``) where the rectangle gives no table grasp."""
        try:
            g = image_to_table_grasp(rect, frame.depth, frame.intrinsics, frame.T_base_camera, self.table_z)
            table_here = local_table_z(frame, g.position, self.table_z)
            if abs(table_here - self.table_z) <= TABLE_SEEN_TOLERANCE:
                table_here = self.table_z
            else:
                g = image_to_table_grasp(rect, frame.depth, frame.intrinsics, frame.T_base_camera, table_here)
        except ValueError as exc:
            rejected.append(Rejection(i, RejectReason.NOT_ON_TABLE, str(exc)))
            return None
        return Candidate(i, rect, g, table_here)

    def _filtered(self, cand: Candidate, frame: RGBDFrame, rejected: list[Rejection],
                  turned_ones: list) -> tuple[TableGrasp | None, FingerMove | None]:
        """The candidate after the finger check (moved until its fingers come down clear) and the
        failure memory; (None, None) where either refuses it, said in ``rejected`` (and kept in
        ``turned_ones`` to be tried turned a quarter)."""
        c, g, moved = self.config, cand.grasp, None
        if c.finger_check:          # in the frame's own terms: its surfaces, its table
            ref, as_is = refine(frame, g, self.fingers, cand.table_here)
            if ref is None:
                what = (f"the {as_is.where} would come down {-as_is.margin * 1e3:.0f} mm into a surface"
                        if as_is.margin < 0 else
                        f"the object leaves the fingers {max(as_is.room, 0.0) * 1e3:.1f} mm of room")
                rejected.append(Rejection(cand.index, RejectReason.FINGERS_BLOCKED,
                                          f"{FINGERS_BLOCKED}: {what}, and no pose within "
                                          f"{REFINE_MAX_SHIFT * 1e3:.0f} mm and "
                                          f"{math.degrees(REFINE_MAX_TURN):.0f} deg clears it"))
                # Across the other way, the fingers may come down clear (a neighbour beside one
                # side only, an object lying on another).
                turned_ones.append((cand, "fingers_blocked"))
                return None, None
            if ref.shift or ref.turn or ref.across:
                moved, g = finger_move(ref), ref.grasp
        if self.memory.near(g):
            rejected.append(Rejection(cand.index, RejectReason.FAILED_BEFORE,
                                      f"{FAILED_BEFORE} (within {c.avoid_radius * 1e3:.0f} mm and "
                                      f"{math.degrees(c.avoid_turn):.0f} deg)"))
            if c.finger_check:
                turned_ones.append((cand, "failed_before"))
            return None, None
        return g, moved

    def _turned(self, frame: RGBDFrame, cand: Candidate, why: str) -> tuple[TableGrasp, FingerMove] | None:
        """A candidate that cannot be tried as it is (``why``: "failed_before", a grasp failed
        there before; "fingers_blocked", its fingers would not come down clear), turned a quarter
        (the object held across its other way) and refined in the frame like any candidate, by at
        most ``TURNED_MAX_TURN`` more; None where its fingers would not come down clear, fewer
        surface points than a refined pose needs lie between the pads, or it is near a failure."""
        g = cand.grasp
        ref, _ = refine(frame, dataclasses.replace(g, yaw=g.yaw + math.pi / 2), self.fingers, cand.table_here,
                        max_turn=TURNED_MAX_TURN)
        if ref is None or ref.clearance.between < TURNED_MIN_BETWEEN or self.memory.near(ref.grasp):
            return None
        return ref.grasp, finger_move(ref, quarter_because=why)

    def plan_motions(self, cand: Candidate, g: TableGrasp, moved: FingerMove | None, q_now: np.ndarray,
                     frame: RGBDFrame, rejected: list[Rejection], offset: float | None = None) -> GraspPlan | None:
        """The motions for the grasp ``g`` of candidate ``cand`` (in the frame's terms; raised by
        ``offset``, default the table the robot knows less the one the frame sees, onto the table
        the robot knows) from the joints ``q_now``; None (said in ``rejected``) where the grasp
        leaves the workspace or the arm cannot make it."""
        c, i = self.config, cand.index
        seen = g
        if offset is None:
            offset = self.table_z - cand.table_here
        if offset:
            g = dataclasses.replace(g, position=g.position + [0.0, 0.0, offset], top_z=g.top_z + offset)
        pre = g.position.copy()
        pre[2] = max(g.position[2] + c.approach_height, g.top_z + c.min_clearance)
        lift = g.position + [0.0, 0.0, c.lift_height]
        why = self._outside(g.position, pre, lift, moved)
        if why is not None:
            rejected.append(Rejection(i, RejectReason.OUTSIDE_WORKSPACE, why))
            return None
        options = self._pre_grasp_options(pre, g.yaw)
        if not options:
            rejected.append(Rejection(i, RejectReason.NO_IK,
                                      f"no IK solution for the pre-grasp {np.round(pre, 3).tolist()}"))
            return None
        for yaw, q_pre in options:
            planned = self._lines(g, pre, lift, yaw, q_pre, q_now, i, rejected)
            if planned is not None:
                return GraspPlan(i, cand.rect, g, yaw, *planned, moved, frame, seen, cand.table_here)
        return None

    def _outside(self, grasp: np.ndarray, pre: np.ndarray, lift: np.ndarray, moved) -> str | None:
        """Why the grasp, its pre-grasp or its lift point leaves the workspace (the lines between
        are straight: if both ends are in the box, so is everything between); None where none does."""
        if self.workspace is None:
            return None
        if not self.workspace.contains(grasp):
            return (f"grasp {np.round(grasp, 3).tolist()} outside the workspace"
                    + (" (moved by the finger check)" if moved else ""))
        for name, p in (("pre-grasp", pre), ("lift", lift)):
            if not self.workspace.contains(p):
                return f"the {name} point {np.round(p, 3).tolist()} is outside the workspace"
        return None

    def _pre_grasp_options(self, pre: np.ndarray, yaw0: float) -> list[tuple[float, np.ndarray]]:
        """(yaw, joints) at the pre-grasp for the closing direction and its opposite (the gripper
        is symmetric), the one nearer the wrist's rest first; those IK reaches."""
        rest = np.array(self.arm_cfg.neutral)
        options = []
        for yaw in (yaw0, yaw0 + math.pi):
            r = self.kin.ik(top_down_pose(pre, yaw), rest=rest)
            if r.success:
                options.append((abs(r.q[6] - rest[6]), yaw, r.q))
        return [(yaw, q) for _, yaw, q in sorted(options, key=lambda o: o[0])]

    def _lines(self, g: TableGrasp, pre: np.ndarray, lift: np.ndarray, yaw: float, q_pre: np.ndarray,
               q_now: np.ndarray, i: int, rejected: list[Rejection]):
        """(approach, descent, lift) trajectories for closing along ``yaw`` from the pre-grasp
        joints ``q_pre``; None (said in ``rejected``) where a line has no IK or no timing.

        A guarded descent slows down just above the object's top, where the fingers may land on
        it; an unguarded one is one straight line at full speed."""
        c = self.config
        guarded = c.guard_force is not None
        slow_z = float(np.clip(g.top_z + c.guard_height, g.position[2], pre[2])) if guarded else float(pre[2])
        split = np.array([pre[0], pre[1], slow_z])
        fast = straight_line(self.kin, c, pre, split, yaw, q_pre) if slow_z < pre[2] - MIN_FAST_STRETCH else [q_pre]
        slow = straight_line(self.kin, c, split, g.position, yaw, fast[-1]) if fast else None
        up = straight_line(self.kin, c, g.position, lift, yaw, slow[-1]) if slow else None
        if slow is None or up is None:
            rejected.append(Rejection(i, RejectReason.NO_IK,
                                      f"no IK along the straight {'descent' if slow is None else 'lift'}"))
            return None
        try:
            approach = plan_joint_motion(self.arm_cfg, q_now, q_pre, self.speed_scale)
            if guarded:
                descent = plan_guarded(self.arm_cfg, slow, split, g.position, c, self.speed_scale)
            else:
                descent = plan_path(self.arm_cfg, slow, self.speed_scale)
            if len(fast) > 1:
                fast_t = plan_path(self.arm_cfg, fast, self.speed_scale)
                # The guard takes its bias afresh where the slow stretch starts (the fast part's
                # motion, a changing pose, moves a torque-estimated wrench's offset).
                descent = dataclasses.replace(fast_t + descent, rebias_at=len(fast_t.positions) - 1)
            lift_t = plan_path(self.arm_cfg, up, self.speed_scale)
        except TrajectoryError as exc:
            rejected.append(Rejection(i, RejectReason.NO_TRAJECTORY, str(exc)))
            return None
        return approach, descent, lift_t
