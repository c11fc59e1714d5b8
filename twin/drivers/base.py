"""The driver interface: the verbs a grasp executive needs from a robot, simulated or real.

Scene-only verbs (placing objects, resetting the world) are not part of it; they belong to
``twin.sim.world.World``.  Every motion a driver sends passes ``twin.safety.check_command``, here in
the base class, so no implementation can skip it.
"""
from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, Mapping

import numpy as np

from twin import safety
from twin.camera import RGBDFrame
from twin.config import ArmConfig, RobotConfig
from twin.outcomes import Contact
from twin.trajectory import JointTrajectory

if TYPE_CHECKING:
    from twin.config import SetupConfig
    from twin.ik import Kinematics

#: A trajectory must start this close to the arm's measured joint positions (rad, every joint).
START_TOLERANCE = 0.05
#: A motion ends once the arm tracks its last setpoint this closely (rad, every joint): until
#: then the driver keeps commanding it (Baxter's driver, the twin's with an arm model alike).
SETTLE_TOLERANCE = 0.01

#: m: the batched forward kinematics (``Kinematics.tcp_positions``) agrees with PyBullet's own
#: (``tcp_position``) to far better than this (about 6e-8 m on Baxter).  A setpoint whose TCP it
#: puts this near a face of the workspace, or the height the way back into it may not go below,
#: is checked with PyBullet's, so that every decision is the one PyBullet's FK would make.
FK_AGREEMENT = 1e-6


def setpoint_tcp_positions(kin, positions, workspace: safety.Workspace) -> np.ndarray:
    """The TCP positions (N, 3, m) of a trajectory's setpoints ``positions`` (N, 7, rad) for its
    workspace check: ``kin.tcp_positions`` at once, PyBullet's ``kin.tcp_position`` for the first
    (the path's start) and for any within ``FK_AGREEMENT`` of a threshold the check compares with."""
    if not len(positions):             # every setpoint refused (``check_setpoints``): none to place
        return np.zeros((0, 3))
    Q = np.asarray(positions, dtype=float)
    P = kin.tcp_positions(Q)
    P[0] = kin.tcp_position(Q[0])
    lo, hi = np.asarray(workspace.min, dtype=float), np.asarray(workspace.max, dtype=float)
    near = (np.abs(P - lo) < FK_AGREEMENT).any(axis=1) | (np.abs(P - hi) < FK_AGREEMENT).any(axis=1)
    floor = safety.WorkspacePath(workspace, P[0]).floor - safety.WorkspacePath.FLOOR_SLACK   # the way back's
    near |= np.abs(P[:, 2] - floor) < FK_AGREEMENT
    for i in np.flatnonzero(near):
        P[i] = kin.tcp_position(Q[i])
    return P


class DriverError(RuntimeError):
    """The robot could not do what was asked (not connected, fault, timeout)."""


@dataclass
class ExecutionResult:
    """What happened while a trajectory ran."""

    completed: bool                       # every setpoint was sent
    duration: float                       # s, robot time spent
    setpoints: int                        # number of setpoints sent
    max_tracking_error: float             # rad, largest |commanded - measured| at the end of a step
    collisions: list[Contact] = field(default_factory=list)   # what the arm hit (if the robot can tell)
    message: str = ""
    stopped_by_contact: bool = False      # the motion was stopped early: contact force above stop_force
    peak_force: float = 0.0               # N, largest contact force on the arm and gripper while it ran
    contact_wrench: tuple[float, ...] | None = None   # a guarded stop: the contact's force (N) and
                                          # its torque about the TCP (N m), base frame, as the stop
                                          # fired (fx, fy, fz, tx, ty, tz), as the scene pushes on
                                          # the arm; None where not known
    contact_readings: float | None = None # how many readings' worth of noise averaging that
                                          # wrench carries (``twin.fidelity.ForceGuard.touch``);
                                          # None: what the driver's ``wrench_noise`` states


class Driver(abc.ABC):
    """A robot with arms, electric grippers and a camera.

    Lifecycle: ``connect()`` before use, ``disconnect()`` after; or ``with driver: ...``.

    Args:
        robot: the robot description (limits, joint names).
        speed_scale: fraction (0, 1] of the velocity limits that commands may use.
        workspace: TCP box every setpoint must keep to.
        kinematics: arm side -> forward kinematics (``twin.ik.Kinematics``) for the workspace
            check; a driver builds its own on connect when none are given.

    Construction from a setup file is ``from_setup``; ``twin.drivers.create_driver`` is the one
    place that calls it and wraps the result.
    """

    #: The driver is the twin itself: it runs on a ``twin.sim.world.World`` handed to
    #: ``from_setup`` and needs no preview.
    is_twin: ClassVar[bool] = False

    def __init__(self, robot: RobotConfig, speed_scale: float = 1.0,
                 workspace: safety.Workspace | None = safety.DEFAULT_WORKSPACE,
                 kinematics: Mapping[str, "Kinematics"] | None = None):
        if not 0 < speed_scale <= 1:
            raise ValueError(f"speed_scale must be in (0, 1], got {speed_scale}")
        self.robot = robot
        self.speed_scale = speed_scale
        self.workspace = workspace
        self.kinematics: dict[str, Kinematics] = dict(kinematics or {})
        self._connected = False

    @classmethod
    @abc.abstractmethod
    def from_setup(cls, setup: "SetupConfig", **kwargs) -> "Driver":
        """Build from a setup file's ``driver`` and ``camera`` sections (``create_driver``)."""

    # ------------------------------------------------------------------ lifecycle
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        """Connect to (and enable) the robot."""
        if not self._connected:
            self._connect()
            self._connected = True

    def disconnect(self) -> None:
        """Stop and disable the robot and release it.  Safe to call twice."""
        if self._connected:
            try:
                self._disconnect()
            finally:
                self._connected = False

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.disconnect()

    def _require(self):
        if not self._connected:
            raise DriverError(f"{type(self).__name__} is not connected: call connect() first")

    # ------------------------------------------------------------------ safety
    def _kinematics(self, arm: str):
        """The forward kinematics of ``arm`` for the workspace check (None: no workspace set).

        Raises:
            safety.SafetyError: a workspace is set but the driver has no kinematics for the arm
                (the check would otherwise be skipped without a word).
        """
        if self.workspace is None:
            return None
        side = self.robot.arm(arm).side
        kin = self.kinematics.get(side)
        if kin is None:
            raise safety.SafetyError(f"no forward kinematics for the {side} arm: its workspace check "
                                     "cannot run, so the command is refused")
        return kin

    def check(self, arm: str, positions, velocities=None, previous=None, dt=None) -> safety.SafeCommand:
        """Pass one command through the safety layer (``twin.safety.check_command``), the
        workspace check included."""
        kin = self._kinematics(arm)
        return safety.check_command(self.robot.arm(arm), positions, velocities, previous=previous, dt=dt,
                                    speed_scale=self.speed_scale, workspace=self.workspace,
                                    tcp_position=kin.tcp_position if kin is not None else None)

    # ------------------------------------------------------------------ arm
    def joint_names(self, arm: str) -> tuple[str, ...]:
        """Names of the arm's 7 joints, in the order every array here uses."""
        return self.robot.arm(arm).joints

    def arm_config(self, arm: str) -> ArmConfig:
        return self.robot.arm(arm)

    @abc.abstractmethod
    def joint_positions(self, arm: str) -> np.ndarray:
        """Measured joint positions (7, rad)."""

    @abc.abstractmethod
    def joint_velocities(self, arm: str) -> np.ndarray:
        """Measured joint velocities (7, rad/s)."""

    def execute_trajectory(self, arm: str, trajectory: JointTrajectory, *,
                           stop_force: float | None = None) -> ExecutionResult:
        """Run ``trajectory`` on ``arm``, streaming its setpoints at its rate (100 Hz).

        A guarded move: with ``stop_force`` (N) the motion stops where it is as soon as the
        contact force on the arm and gripper exceeds it; the result then has
        ``stopped_by_contact`` set and ``completed`` false.  Its ``peak_force`` is the largest
        contact force measured while the trajectory ran (guarded or not).

        The whole trajectory is checked by the safety layer before the first setpoint leaves,
        and it must start at the arm's current position (within ``START_TOLERANCE`` rad).  Every
        setpoint's TCP must be in the workspace, except on the way back into it from outside
        (``twin.safety.WorkspacePath``).

        Raises:
            safety.SafetyError: a setpoint violates a limit or the workspace (nothing is sent).
            DriverError: the driver is not connected or the robot faulted.
            ValueError: ``stop_force`` is not a positive finite force.
        """
        self._require()
        if stop_force is not None and not (np.isfinite(stop_force) and stop_force > 0):
            raise ValueError(f"stop_force must be a positive force (N), got {stop_force!r}")
        if tuple(trajectory.names) != tuple(self.joint_names(arm)):
            raise DriverError(f"trajectory joints {trajectory.names} do not match the {arm} arm")
        here = self.joint_positions(arm)
        gap = np.abs(here - trajectory.positions[0])
        if gap.max() > START_TOLERANCE:
            k = int(np.argmax(gap))
            raise safety.SafetyError(f"trajectory starts {gap[k]:.3f} rad away from {trajectory.names[k]}'s "
                                     "current position")
        cfg, kin, count = self.robot.arm(arm), self._kinematics(arm), len(trajectory.positions)
        checked, refused = safety.check_setpoints(cfg, trajectory.positions, trajectory.velocities, start=here,
                                                  dt=trajectory.dt, speed_scale=self.speed_scale)
        path = None
        if kin is not None:
            for i, p in enumerate(setpoint_tcp_positions(kin, [sp.positions for sp in checked], self.workspace)):
                if path is None:      # the first setpoint: where the arm is (START_TOLERANCE)
                    path = safety.WorkspacePath(self.workspace, p)
                path.check(p, f"setpoint {i} of {count}")
        if refused is not None:   # the first refused setpoint, after the workspace of those before it
            previous = here if refused == 0 else trajectory.positions[refused - 1]
            safety.check_command(cfg, trajectory.positions[refused], trajectory.velocities[refused],
                                 previous=previous, dt=trajectory.dt, speed_scale=self.speed_scale)
            raise AssertionError(f"check_setpoints refused setpoint {refused} and check_command did not")
        if path is not None:
            path.finish()
        return self._stream(arm, checked, trajectory.dt, stop_force=stop_force, rebias_at=trajectory.rebias_at)

    @abc.abstractmethod
    def _stream(self, arm: str, setpoints: list[safety.SafeCommand], dt: float,
                stop_force: float | None = None, rebias_at: int = 0) -> ExecutionResult:
        """Send checked setpoints every ``dt`` seconds; with ``stop_force`` (N), stop the arm
        where it is as soon as the contact force on it exceeds that (``stopped_by_contact``),
        the force read against a bias taken at the start and again at setpoint ``rebias_at``
        (the trajectory's slow stretch)."""

    @abc.abstractmethod
    def stop(self, arm: str | None = None) -> None:
        """Stop the arm(s) where they are."""

    def wait(self, seconds: float) -> None:
        """Hold the current commands for ``seconds`` (robot time: simulated time in the twin)."""
        self._require()
        time.sleep(max(float(seconds), 0.0))

    @abc.abstractmethod
    def tcp_pose(self, arm: str) -> np.ndarray:
        """``T_base_tcp`` (4x4, m) of the arm's tool centre point, measured."""

    def wrench_noise(self, arm: str):
        """The endpoint wrench's noise on ``arm`` as measured standing still at connect
        (``twin.fidelity.WrenchNoise``), which says whether a touch's wrench can be read; None
        where it was not measured (then no recovery trusts the wrench's direction)."""
        return None

    # ------------------------------------------------------------------ gripper
    @abc.abstractmethod
    def gripper_calibrate(self, arm: str) -> None:
        """Calibrate the electric gripper (needed once after power-up on Baxter)."""

    @abc.abstractmethod
    def gripper_open(self, arm: str) -> None:
        """Open fully and wait until open."""

    @abc.abstractmethod
    def gripper_close(self, arm: str, force: float | None = None, *,
                      stop_force: float | None = None) -> bool:
        """Close with at most ``force`` (N per finger; default and maximum the gripper's limit)
        and wait until the fingers stop.

        A guarded close: with ``stop_force`` (N) the fingers stop where they are as soon as the
        gripper pushes the scene harder than that (the fingers' squeeze on what they hold, which
        the two pads balance, does not count).  Returns True when it stopped for that."""

    @abc.abstractmethod
    def gripper_opening(self, arm: str) -> float:
        """Current gap between the finger pads (m)."""

    @abc.abstractmethod
    def gripper_is_holding(self, arm: str) -> bool:
        """True if the fingers stopped on something (not fully closed, squeezing)."""

    def _grip_force(self, arm: str, force: float | None) -> float:
        limit = self.robot.arm(arm).gripper.force_limit
        f = limit if force is None else float(force)
        if not np.isfinite(f) or f <= 0 or f > limit:
            raise safety.SafetyError(f"gripper force {force!r} N must be in (0, {limit}] N")
        return f

    # ------------------------------------------------------------------ camera
    @abc.abstractmethod
    def capture(self) -> RGBDFrame:
        """One aligned RGB-D frame from the workspace camera."""


class DriverDecorator(Driver):
    """A driver with behaviour added around another one (``inner``): every verb of the
    interface is forwarded to ``inner``; a subclass overrides the verbs it adds to.

    It holds no robot state: description, limits, kinematics and the connection are the
    inner driver's.  Verbs outside the interface (a driver's own extras) are reached through
    ``inner``.
    """

    def __init__(self, inner: Driver):  # noqa: D107 - no Driver.__init__: the state is inner's
        self.inner = inner

    @classmethod
    def from_setup(cls, setup, **kwargs):
        raise TypeError(f"{cls.__name__} wraps a driver: build it with twin.drivers.create_driver")

    robot = property(lambda self: self.inner.robot)
    speed_scale = property(lambda self: self.inner.speed_scale)
    workspace = property(lambda self: self.inner.workspace)
    kinematics = property(lambda self: self.inner.kinematics)
    is_connected = property(lambda self: self.inner.is_connected)

    def _stream(self, arm, setpoints, dt, stop_force=None, rebias_at=0):  # pragma: no cover - execute_trajectory is forwarded whole
        raise NotImplementedError(f"{type(self).__name__} forwards execute_trajectory to its inner driver")


def _forward(name: str):
    def verb(self, *args, **kwargs):
        return getattr(self.inner, name)(*args, **kwargs)

    verb.__name__ = verb.__qualname__ = name
    verb.__doc__ = getattr(Driver, name).__doc__
    return verb


#: The verbs a ``DriverDecorator`` forwards: the whole public interface of ``Driver``.
FORWARDED_VERBS = ("connect", "disconnect", "check", "joint_names", "arm_config", "joint_positions",
                   "joint_velocities", "execute_trajectory", "stop", "wait", "tcp_pose", "gripper_calibrate",
                   "gripper_open", "gripper_close", "gripper_opening", "gripper_is_holding", "capture",
                   "wrench_noise")
for _name in FORWARDED_VERBS:
    setattr(DriverDecorator, _name, _forward(_name))
DriverDecorator.__abstractmethods__ = frozenset()
