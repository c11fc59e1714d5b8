"""The twin previews every motion before the real arm makes it.

``TwinPreview.check`` puts the twin's arm at each setpoint of a trajectory, kinematically (joint
resets, no physics step, the scene is restored afterwards), and asks PyBullet for the closest
points between the arm's links and the table, the floor, the camera's housing on the torso
(``World.add_camera_body``, where the world has it) and the robot's other links.  A
trajectory is refused with a ``PreviewError`` that names the setpoint time, the link and what it
would hit; or the TCP position if it would leave the workspace box.

Objects on the table are not checked: on the real robot their poses are unknown, and the
fingers are meant to reach them.

``PreviewDriver`` wraps any driver: ``execute_trajectory`` is previewed in the twin first and
forwarded only if the preview passes; after it the twin is set to the robot's measured joint
states (unless the twin *is* the robot, as with the simulated driver).  A PyBullet failure in
the twin comes out of its verbs as ``DriverError``.  ``preview_driver`` builds one from a setup
file; the driver composition (``twin.drivers.create_driver``, ``with_preview``) reaches it by
name (``twin.drivers.compose.PREVIEW``), so that the drivers import no simulator.

Which link pairs are never checked against each other (``TwinPreview.ignored_pairs``):

* links rigidly joined by fixed joints (a hand and its gripper base: their shapes overlap by
  construction);
* links on either side of one movable joint (each joint's parent and child shapes touch at the
  joint in every pose);
* links within ``chain_joint_span`` (3) movable joints of each other along one arm's chain,
  the body counting as its root: PyBullet collides the convex hulls of the link meshes, and
  near the root of the chain these are far larger than the links (the torso's hull spans
  0.7 x 0.7 x 1.1 m and swallows the upper elbow in ordinary reaching poses; the elbow's
  covers overlap when it bends past 2 rad; the two fingers touch at their base), while the
  joint limits keep the real links apart.  The forearm, wrist, hand and gripper are still
  checked against the upper arm, the shoulder and the body, and every link against the other
  arm;
* pairs already in contact with the arms at their neutral and parked poses (Baxter's coarse
  collision primitives overlap there, e.g. the shoulder and the torso, the forearm cover and the
  wrist); a pose the robot rests in cannot be a collision.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np

from twin import bullet, safety
from twin.config import ConfigError, SetupConfig
from twin.drivers.base import Driver, DriverDecorator, DriverError, ExecutionResult
from twin.trajectory import JointTrajectory


class PreviewError(safety.SafetyError):
    """The twin refused a trajectory; the message names the setpoint time, the link and what
    it would hit (or where the TCP would leave the workspace)."""


@dataclass
class PreviewReport:
    """What the preview found on a trajectory that passed."""

    arm: str
    setpoints: int                       # setpoints checked against the table, floor and workspace
    self_checks: int                     # setpoints checked for self-collision
    duration: float                      # s, trajectory duration
    min_table_clearance: float           # m, closest approach of a non-finger link to the table or
                                         # floor (inf: none within report_distance)
    min_finger_table_clearance: float    # m, negative = fingers pressed into the table top
    min_self_clearance: float            # m, closest approach between checked link pairs (inf: none
                                         # within report_distance)
    elapsed: float                       # s of wall time the check took
    closest: str = ""                    # what came closest, in words
    min_camera_clearance: float = np.inf # m, closest approach of any arm link to the camera's
                                         # housing (inf: none within report_distance, or no housing)


@dataclass(frozen=True)
class _ArmLinks:
    moving: tuple[int, ...]              # links that the arm's joints move, with collision shapes
    fingers: frozenset[int]              # finger links (and tips), allowed to graze the table
    joint_index: tuple[int, ...]         # the arm's 7 joints (PyBullet indices)
    finger_joints: tuple[int, ...]       # (driven, mimic)
    tcp: int
    self_queries: tuple = ()             # ((link, frozenset of links to check it against), ...)


class TwinPreview:
    """Kinematic collision and workspace check of trajectories in a ``twin.sim.world.World``.

    Args:
        world: the twin (its robot, table and floor are used).
        workspace: TCP box (m, base frame); None skips the workspace check.
        tolerance: m of penetration allowed between a link and the table or the floor (0:
            touching is allowed, overlap is not).
        self_tolerance: m of penetration allowed between two checked links of the robot (the
            convex hulls PyBullet makes of the link meshes are larger than the links, and graze
            in poses the real links clear, e.g. the upper elbow and the torso).
        finger_table_tolerance: m by which the finger links may press into the table top (the
            fingers may touch it; the executive keeps the TCP 10 mm above the table and the pads
            reach 5.3 mm below the TCP, so normal grasps clear it).
        self_check_step: rad of joint motion between two self-collision checks.
        report_distance: m, clearances up to this are reported (``PreviewReport``).
        chain_joint_span: links this many movable joints apart or fewer along one arm's chain
            (from the body) are not checked against each other.
        ignore_pairs: extra (link name, link name) pairs never to check.
    """

    def __init__(self, world, workspace: safety.Workspace | None = safety.DEFAULT_WORKSPACE,
                 tolerance: float = 0.0, finger_table_tolerance: float = 0.001, self_tolerance: float = 0.005,
                 self_check_step: float = 0.01, report_distance: float = 0.02, chain_joint_span: int = 3,
                 ignore_pairs: Iterable[tuple[str, str]] = ()):
        if min(tolerance, finger_table_tolerance, self_tolerance, report_distance, chain_joint_span) < 0:
            raise ValueError("preview tolerances must be non-negative")
        if not self_check_step > 0:
            raise ValueError(f"self_check_step must be positive, got {self_check_step}")
        self.world = world
        self.workspace = workspace
        self.tolerance = float(tolerance)
        self.finger_table_tolerance = float(finger_table_tolerance)
        self.self_tolerance = float(self_tolerance)
        self.chain_joint_span = int(chain_joint_span)
        self.self_check_step = float(self_check_step)
        self.report_distance = float(report_distance)
        c, body = world.client, world.robot
        self._link_name = {i: n for n, i in world.link_index.items()}
        parent, fixed = {}, {}
        for j in range(c.getNumJoints(body)):
            info = c.getJointInfo(body, j)
            parent[j] = info[16]
            # pybullet.JOINT_FIXED; a welded joint (``World.welded``) counts as the joint it was,
            # so that the pairs checked are those of the same robot unwelded
            fixed[j] = info[2] == 4 and info[1].decode() not in world.welded
        self._has_shape = {i for i in [-1, *parent] if c.getCollisionShapeData(body, i)}
        self._arms = {side: self._arm_links(side, parent) for side in world.robot_config.arms}
        self.ignored_pairs: set[frozenset[int]] = self._structural_pairs(parent, fixed)
        self.ignored_pairs |= self._resting_contacts()
        for a, b in ignore_pairs:
            try:
                # a link folded into another (``World.link_frames``) is checked as that one
                self.ignored_pairs.add(frozenset((world.carrier_index(a), world.carrier_index(b))))
            except KeyError as exc:
                raise ValueError(f"ignore_pairs: the robot has no link {exc.args[0]!r}") from None
        for side, al in self._arms.items():
            self._arms[side] = dataclasses.replace(al, self_queries=self._self_queries(al))

    def _self_queries(self, links: _ArmLinks) -> tuple:
        # One closest-points query per moving link returns its distances to every link; ask only
        # for links with a pair left to check, and each moving pair once.
        out = []
        for a in links.moving:
            partners = frozenset(b for b in self._has_shape if b != a
                                 and frozenset((a, b)) not in self.ignored_pairs
                                 and not (b in links.moving and b < a))
            if partners:
                out.append((a, partners))
        return tuple(out)

    # ------------------------------------------------------------------ set-up
    def _arm_links(self, side: str, parent: Mapping[int, int]) -> _ArmLinks:
        w = self.world
        cfg = w.robot_config.arm(side)
        root = w.joint_index[cfg.joints[0]]

        def below(link, top):
            while link != -1:
                if link == top:
                    return True
                link = parent[link]
            return False

        moving = tuple(i for i in parent if below(i, root) and i in self._has_shape)
        finger_roots = [w.joint_index[j] for j in cfg.gripper.joints]
        fingers = frozenset(i for i in parent if any(below(i, r) for r in finger_roots))
        return _ArmLinks(moving, fingers, tuple(w.joint_index[j] for j in cfg.joints),
                         tuple(finger_roots), w.link_index[cfg.tcp_link])

    def _structural_pairs(self, parent, fixed) -> set[frozenset[int]]:
        # Rigid groups: links joined by fixed joints move as one body; a group's id is the link
        # below its movable joint (-1 for the base).
        group = {-1: -1}
        for j in sorted(parent):
            group[j] = group[parent[j]] if fixed[j] else j

        def chain(link):                    # groups from the link's up to the base's
            out, g = [], group[link]
            while True:
                out.append(g)
                if g == -1:
                    return out
                g = group[parent[g]]

        def joints_between(a, b):           # movable joints on the tree path between two links
            ca, cb = chain(a), chain(b)
            common = next(g for g in ca if g in cb)
            return ca.index(common) + cb.index(common)

        arm_of = {link: side for side, al in self._arms.items() for link in al.moving}
        out = set()
        links = sorted(self._has_shape)
        for a in links:
            for b in links:
                if a >= b:
                    continue
                n = joints_between(a, b)
                sa, sb = arm_of.get(a), arm_of.get(b)
                # One chain: both on the same arm, or one on an arm and the other on the body.
                one_chain = (sa is not None or sb is not None) and (sa is None or sb is None or sa == sb)
                if n <= 1 or (one_chain and n <= self.chain_joint_span):
                    out.add(frozenset((a, b)))
        return out

    def _resting_contacts(self) -> set[frozenset[int]]:
        w, c = self.world, self.world.client
        out = set()
        with w.scratch():
            for pose in ("neutral", "parked"):
                for side, cfg in w.robot_config.arms.items():
                    if not any(j in w.welded for j in cfg.joints):       # a welded arm stays parked
                        w.reset_joints(cfg.joints, getattr(cfg, pose))
                for side, links in self._arms.items():
                    for a in links.moving:
                        for p in c.getClosestPoints(w.robot, w.robot, 0.0, linkIndexA=a):
                            if p[3] != p[4] and p[8] < 0:
                                out.add(frozenset((p[3], p[4])))
        return out

    def name(self, link: int) -> str:
        """The URDF name of a robot link index."""
        return self._link_name.get(link, f"link {link}")

    # ------------------------------------------------------------------ check
    def check(self, arm: str, trajectory: JointTrajectory, others: Mapping[str, np.ndarray] | None = None,
              finger_travel: Mapping[str, float] | None = None) -> PreviewReport:
        """Run ``trajectory`` kinematically in the twin and refuse it if it collides.

        Args:
            arm: the arm that moves.
            trajectory: its setpoints (rad), in the arm's joint order.
            others: joint positions (7, rad) of the other arms during the motion (default: as the
                twin holds them now).
            finger_travel: finger travel (m per finger, 0 = closed) per arm (default: as now).

        Returns:
            A ``PreviewReport`` of the clearances.

        Raises:
            PreviewError: naming the setpoint time, the link and what it would hit, or where the
                TCP would leave the workspace.
        """
        t_start = time.perf_counter()
        w, c = self.world, self.world.client
        cfg = w.robot_config.arm(arm)
        if tuple(trajectory.names) != tuple(cfg.joints):
            raise PreviewError(f"trajectory joints {trajectory.names} do not match the {arm} arm")
        if not w.welded.keys().isdisjoint(cfg.joints):
            raise PreviewError(f"twin preview: the {arm} arm is welded where it is parked in this twin "
                               "(scene.weld_parked): it cannot run a trajectory")
        links = self._arms[cfg.side]
        T_base_world = np.linalg.inv(w.T_world_base)
        n = len(trajectory.positions)
        self._min = {"table": np.inf, "finger": np.inf, "self": np.inf, "camera": np.inf}
        self._closest = ""
        self_checks, q_self, path = 0, None, None
        with w.scratch():
            for side, q in (others or {}).items():
                if side != cfg.side:
                    w.reset_joints(w.robot_config.arm(side).joints, q)
            for side, travel in (finger_travel or {}).items():
                g = w.robot_config.arm(side).gripper
                w.reset_joints(g.joints, [travel, g.mimic.multiplier * travel])
            for i, q in enumerate(trajectory.positions):
                for j, v in zip(links.joint_index, q):
                    c.resetJointState(w.robot, j, float(v))
                self._check_environment(arm, links, i, n, trajectory.dt)
                # Self-collision geometry changes slowly with the joints: check it every
                # ``self_check_step`` rad of motion (and at the end) rather than every setpoint.
                if q_self is None or i == n - 1 or np.max(np.abs(q - q_self)) >= self.self_check_step:
                    q_self = q
                    self_checks += 1
                    self._check_self(arm, links, i, n, trajectory.dt)
                if self.workspace is not None:
                    s = c.getLinkState(w.robot, links.tcp, computeForwardKinematics=True)
                    p_base = T_base_world[:3, :3] @ np.asarray(s[4]) + T_base_world[:3, 3]
                    # The trajectory starts where the arm is: from outside the box it may only
                    # come back (twin.safety.WorkspacePath), as on the driver.
                    if path is None:
                        path = safety.WorkspacePath(self.workspace, p_base)
                    try:
                        path.check(p_base)
                    except safety.SafetyError:
                        raise PreviewError(
                            f"twin preview refused the {arm}-arm trajectory: {_when(i, n, trajectory.dt)} the TCP "
                            f"would be at {np.round(p_base, 3).tolist()} m, outside the workspace "
                            f"{list(self.workspace.min)}..{list(self.workspace.max)}"
                            + ("" if path.inside else f" (on the way back into it, below z = {path.floor:.3f} m)")) from None
            if path is not None and not path.inside:
                raise PreviewError(f"twin preview refused the {arm}-arm trajectory: the arm starts outside the "
                                   f"workspace {list(self.workspace.min)}..{list(self.workspace.max)} and the "
                                   "trajectory does not bring it back inside")
        m = self._min
        return PreviewReport(arm, n, self_checks, trajectory.duration, float(m["table"]), float(m["finger"]),
                             float(m["self"]), time.perf_counter() - t_start, self._closest, float(m["camera"]))

    def _check_environment(self, arm: str, links: _ArmLinks, i: int, n: int, dt: float) -> None:
        w, c = self.world, self.world.client
        bodies = [(w.table, "the table"), (w.floor, "the floor")]
        if getattr(w, "camera_body", None) is not None and w.camera_body_collides:
            bodies.append((w.camera_body, "the camera"))
        for body, what in bodies:
            for p in c.getClosestPoints(w.robot, body, self.report_distance):
                link, d = p[3], p[8]
                if link not in links.moving:
                    continue
                if body == w.camera_body:
                    self._min["camera"] = min(self._min["camera"], d)
                finger = link in links.fingers and body == w.table
                allowed = self.finger_table_tolerance if finger else self.tolerance
                if finger:
                    self._min["finger"] = min(self._min["finger"], d)
                elif d < self._min["table"]:
                    self._min["table"] = d
                    self._closest = f"{self.name(link)} {d * 1e3:.1f} mm from {what} {_when(i, n, dt)}"
                if d < -allowed:
                    raise PreviewError(
                        f"twin preview refused the {arm}-arm trajectory: {_when(i, n, dt)} {self.name(link)} "
                        f"would hit {what} ({-d * 1e3:.1f} mm deep, {allowed * 1e3:.1f} mm allowed)")

    def _check_self(self, arm: str, links: _ArmLinks, i: int, n: int, dt: float) -> None:
        w, c = self.world, self.world.client
        for a, partners in links.self_queries:
            for p in c.getClosestPoints(w.robot, w.robot, self.report_distance, linkIndexA=a):
                b, d = p[4], p[8]
                if b not in partners:
                    continue
                self._min["self"] = min(self._min["self"], d)
                if d < -self.self_tolerance:
                    raise PreviewError(
                        f"twin preview refused the {arm}-arm trajectory: {_when(i, n, dt)} {self.name(a)} "
                        f"would hit the robot's own {self.name(b)} ({-d * 1e3:.1f} mm deep, "
                        f"{self.self_tolerance * 1e3:.1f} mm allowed)"
                        + (START_IN_CONTACT_HINT if i == 0 else ""))


#: Added when the very first setpoint, where the arm already is, is in self-contact.
START_IN_CONTACT_HINT = ("; the arm is already there at the start, e.g. in Baxter's tuck pose, where the "
                         "coarse collision model overlaps: untuck the arms first "
                         "(rosrun baxter_tools tuck_arms.py -u)")


def _when(i: int, n: int, dt: float) -> str:
    return f"at t={i * dt:.2f} s (setpoint {i + 1} of {n})"


class PreviewDriver(DriverDecorator):
    """Any driver, with every trajectory previewed in the twin before it is forwarded.

    Args:
        inner: the driver that moves the robot (e.g. ``BaxterDriver``).
        preview: the twin check.
        mirror: after connecting and after every trajectory, set the twin to the robot's
            measured joints (default: unless ``inner`` drives the preview's own world).
        owns_world: the preview's world was built for this driver: ``close`` closes it.
    """

    def __init__(self, inner: Driver, preview: TwinPreview, mirror: bool | None = None,
                 owns_world: bool = False):
        super().__init__(inner)
        self.preview = preview
        self.world = preview.world
        self.mirror = (getattr(inner, "world", None) is not preview.world) if mirror is None else mirror
        self.owns_world = owns_world
        self.last_report: PreviewReport | None = None

    @bullet.errors_as(DriverError)
    def connect(self) -> None:
        self.inner.connect()
        if self.mirror:
            try:
                self.sync_twin()
            except BaseException:
                self.inner.disconnect()     # a half-connected robot is left as it was found
                raise

    def __exit__(self, *exc):
        self.close()

    @bullet.errors_as(DriverError)
    def close(self) -> None:
        """Disconnect, and close the preview's world if it was built for this wrapper (the end
        of a ``with`` block does this)."""
        try:
            self.inner.disconnect()
        finally:
            if self.owns_world:
                self.world.close()

    @bullet.errors_as(DriverError)
    def sync_twin(self) -> None:
        """Set the twin's arms and fingers to the robot's measured state."""
        from twin.sim.mirror import sync_twin

        sync_twin(self.world, self.inner)

    # ------------------------------------------------------------------ the point of it
    @bullet.errors_as(DriverError)
    def execute_trajectory(self, arm: str, trajectory: JointTrajectory, *,
                           stop_force: float | None = None) -> ExecutionResult:
        """Preview ``trajectory`` in the twin; forward it to the robot only if it passes
        (with ``stop_force``, a guarded move: ``Driver.execute_trajectory``).

        Raises:
            PreviewError: the twin found a collision or a workspace exit (nothing is sent).
            safety.SafetyError, DriverError: from the inner driver.
            DriverError: PyBullet failed in the twin.
        """
        if not self.inner.is_connected:
            raise DriverError(f"{type(self.inner).__name__} is not connected: call connect() first")
        others, travel = {}, {}
        if self.mirror:
            g_of = {s: self.robot.arm(s).gripper for s in self.robot.arms}
            for side in self.robot.arms:
                others[side] = self.inner.joint_positions(side)
                travel[side] = g_of[side].travel_from_gap(self.inner.gripper_opening(side))
        self.last_report = self.preview.check(arm, trajectory, others=others, finger_travel=travel)
        try:
            return self.inner.execute_trajectory(arm, trajectory, stop_force=stop_force)
        finally:
            if self.mirror and self.inner.is_connected:
                self.sync_twin()


@bullet.errors_as(DriverError)
def preview_driver(setup: SetupConfig, inner: Driver, world=None) -> PreviewDriver:
    """``inner`` wrapped in a ``PreviewDriver``, checking on ``world`` (default: a hidden twin of
    ``setup``'s robot and scene, owned by the wrapper): what ``twin.drivers.with_preview`` builds.

    Raises:
        ConfigError: ``driver.preview_options`` that ``TwinPreview`` does not take.
        DriverError: PyBullet failed building the twin or its check.
    """
    from twin.sim.world import World

    own_world = world is None
    if own_world:
        world = World(setup.robot, setup.scene)
    if setup.camera.housing and world.camera_body is None:
        # The camera on its torso mount, where the calibration says it is: the preview refuses
        # trajectories that would run the arm into it.
        world.add_camera_body(setup.extrinsics().matrix, collide=True)
    try:
        check = TwinPreview(world, workspace=setup.workspace, **dict(setup.driver.preview_options))
    except (TypeError, ValueError) as exc:
        if own_world:
            world.close()
        raise ConfigError(f"{setup.source}: driver: preview_options: {exc}") from None
    return PreviewDriver(inner, check, owns_world=own_world)
