"""The real Rethink Baxter: the driver interface over Baxter's own ROS topics, spoken from
Python 3 with rospy (``twin.ros.baxter.BaxterLink``): no ``baxter_interface``, no catkin workspace.

ROS is imported only when this driver is selected (``from_setup`` / ``connect``), so the rest of
the project, and this module, import without it.  Joint trajectories are checked by
``Driver.execute_trajectory`` (the safety layer) and streamed here as position-mode
JointCommands at the trajectory's rate (100 Hz), on a monotonic clock, with a watchdog behind
the loop.  What the SDK does on top of the topics (wait for ``enabled``, gripper
acknowledgements, ``go`` done within the dead zone) is done here, the same way.

Safety behaviour (docs/real_robot.md):

* ``connect`` resets a stopped robot and enables it; ``disconnect`` holds the arms and leaves
  motor power as it was found (it disables only a robot this driver enabled); ``disable`` turns
  motor power off on the operator's request.
* Every streaming cycle checks that ROS is up, the joint states are fresh, ``/robot/state`` says
  enabled, not stopped, no error, e-stop released, and that every joint tracks its last setpoint
  within ``tracking_tolerance``.
* A fault (any of those, the watchdog, a gripper error, any exception or interrupt while a
  command runs) holds the arms at their measured joints, leaves the gripper as it is and motor
  power on, and raises; the driver then refuses commands until the operator calls ``resume()``
  (which, after an e-stop, needs the button released) or reconnects.
* Baxter's own collision detection, or a contact force above a guarded move's ``stop_force``,
  stops a trajectory; the result reports it.
* ``raw`` (RAW_POSITION_MODE) is refused: it bypasses Baxter's own safety and collision avoidance.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from twin import safety, validation
from twin import transforms as tf
from twin.camera import RGBDFrame
from twin.config import REAL_ROBOT_SPEED_SCALE, ArmConfig, ConfigError, RobotConfig, SetupConfig
from twin.drivers.base import SETTLE_TOLERANCE, START_TOLERANCE, Driver, DriverError, ExecutionResult
from twin.fidelity import ForceGuard, GuardSettings, TouchWrench, WrenchNoise
from twin.outcomes import Contact
from twin.watchdog import Watchdog

log = logging.getLogger(__name__)

#: EndEffectorState flag values.
STATE_TRUE = 1
#: AssemblyState.estop_button: pressed.
ESTOP_PRESSED = 1
ESTOP_SOURCES = {0: "none", 1: "user", 2: "unknown", 3: "fault", 4: "brain"}
UI_TYPES = {0: "no gripper", 1: "a suction cup", 2: "an electric gripper", 3: "a passive gripper"}
#: Default tracking tolerance: rad of static error (sag) plus s of lag at the joint's top speed.
TRACKING_STATIC = 0.05
TRACKING_LAG = 0.15
#: A start this close to the measured joints (rad) needs no blend onto the trajectory.
BLEND_THRESHOLD = 1e-4
#: Camera types this driver can run (``camera.type`` of the setup file).
CAMERA_TYPES = ("realsense", "ros", "none")
#: rad: an arm whose s1 is at or below this is tucked (as baxter_tools tuck_arms.py tests it).
TUCKED_S1 = -1.6
#: What the operator runs to untuck the arms (collision avoidance off while they move).
UNTUCK_COMMAND = "rosrun baxter_tools tuck_arms.py -u"
#: Baxter's position-mode speed ratio when nobody set one (baxter_interface limb.py's
#: ``set_joint_position_speed`` default): what the driver leaves behind at disconnect.
BAXTER_SPEED_RATIO = 0.3
#: The major version of Baxter's software this driver speaks (baxter_core_msgs 1.2).
SUPPORTED_SOFTWARE = "1"
#: s between re-publications of a gripper command not yet acknowledged (baxter_interface
#: gripper.py's ``command`` re-publishes while it waits).
GRIPPER_RESEND = 0.1
#: DigitalIOState.state of a squeezed cuff.
CUFF_PRESSED = 1


class HandsOnError(DriverError):
    """A person has the arm (a squeezed cuff, zero-G): the driver stops commanding it, holding
    nothing, so the arm stays where the person leaves it."""


@dataclass
class BaxterExecutionResult(ExecutionResult):
    """``ExecutionResult`` with the streaming statistics of the real robot."""

    achieved_rate_hz: float = 0.0         # setpoints per second actually sent
    max_interval: float = 0.0             # s, longest gap between two setpoints
    late_setpoints: int = 0               # setpoints sent more than half a period late
    settle_time: float = 0.0              # s spent holding the last setpoint until tracked


@dataclass(frozen=True)
class RobotStatus:
    """``/robot/state`` (AssemblyState), as last received."""

    enabled: bool
    stopped: bool
    error: bool                           # a non-fatal error may be true while enabled (robot_enable.py)
    estop_button: int                     # 0 unpressed, 1 pressed, 2 unknown, 3 released
    estop_source: int                     # 0 none, 1 user, 2 unknown, 3 fault, 4 brain
    ready: bool = True                    # false while the robot homes, just after enable

    @property
    def ok(self) -> bool:
        """Enabled and running: not stopped, e-stop not pressed.  ``error`` does not count: as
        robot_enable.py has it, a non-fatal error may be true while the robot runs."""
        return self.enabled and not self.stopped and self.estop_button != ESTOP_PRESSED

    def __str__(self) -> str:
        words = ["enabled" if self.enabled else "disabled"]
        if self.enabled and not self.ready:
            words.append("homing (not ready)")
        if self.stopped:
            words.append("stopped")
        if self.error:
            words.append("in error")
        if self.estop_button == ESTOP_PRESSED:
            words.append("e-stop pressed")
        if self.estop_source:
            words.append(f"stop source {ESTOP_SOURCES.get(self.estop_source, self.estop_source)}")
        return ", ".join(words)


@dataclass(frozen=True)
class BaxterOptions:
    """The ``driver`` section's options for ``type: baxter`` (``configs/real.yaml``).

    Seconds, percent of the gripper's range or force, radians.
    """

    node_name: str = "baxter_grasp_twin"
    master_timeout: float = 3.0           # s, give up on an unreachable ROS master after this long
    topic_timeout: float = 5.0            # s, wait for each robot topic's first message / subscriber
    state_timeout: float = 0.5            # s, joint states older than this stop a motion
    enable_timeout: float = 5.0           # s, wait for /robot/state to follow enable / disable / reset
    command_timeout: float = 0.2          # s, Baxter holds position when commands stop this long
    watchdog_timeout: float = 0.1         # s, the twin holds the arm when setpoints stop this long
    position_speed: float | None = None   # Baxter's position-mode speed ratio (default 1.5 x speed_scale)
    raw: bool = False                     # RAW_POSITION_MODE: refused (bypasses Baxter's safety, collision avoidance)
    tracking_tolerance: float | None = None   # rad, |setpoint - measured| that faults (default: tracking_limits)
    settle_timeout: float = 1.0           # s, hold the last setpoint at most this long
    settle_tolerance: float = SETTLE_TOLERANCE   # rad, final tracking error that ends the hold
    gripper_timeout: float = 5.0          # s, wait for gripper calibrate / open / close
    gripper_velocity: float = 50.0        # percent of the gripper's speed
    gripper_dead_zone: float = 5.0        # percent of the stroke: a go is done this close to its target
    # baxter_interface gripper.py's defaults: 40 % closing, 30 % holding.  A configure whose holding
    # force is above holding_force_max is refused (a DriverError, nothing sent), not clamped: a
    # squeeze the operator did not set is a program error to look at, not to round off.
    moving_force: float = 40.0            # percent of the gripper's force, closing (a close's force in N overrides)
    holding_force: float = 30.0           # percent, force kept on a held object (at most the moving force)
    holding_force_max: float = 50.0       # percent, the cap: a higher holding force is refused
    # Baxter pauses ~2 s after its collision detection trips, the flag held, then resumes toward
    # the latest command: a trajectory waits until collision_state has been false collision_clear s,
    # at most collision_wait s, and counts only a flag raised after it started.
    collision_clear: float = 0.5          # s
    collision_wait: float = 3.0           # s
    tcp_warning: float = 0.005            # m, FK and Baxter's endpoint further apart than this at connect: warn
    wrench: str = "on_arm"                # endpoint_state's wrench: the force on the arm ("on_arm") or the
                                          # force the arm exerts ("by_arm"); reported on_arm either way
    # The force guard (twin.fidelity.ForceGuard): a guarded move stops once the force less its bias
    # (taken at the start and again where the slow stretch starts) stays over the limit for
    # guard_samples readings in a row; an endpoint_state older than wrench_max_age faults a guarded
    # move; at a stop the touch's wrench is the mean of wrench_average readings; at connect the
    # wrench's noise is measured over noise_window s standing still (0: not measured, and no
    # recovery then trusts the wrench's direction).
    guard_samples: int = 2
    wrench_max_age: float = 0.05          # s: five of Baxter's 100 Hz messages
    wrench_average: int = 25
    noise_window: float = 1.0             # s

    def __post_init__(self):
        if not self.node_name:
            raise ConfigError("node_name must be a non-empty string")
        if self.master_timeout > 4.5:
            raise ConfigError(f"master_timeout {self.master_timeout} s is too long: an unreachable master "
                              "must be reported within 5 s")
        if self.watchdog_timeout > self.command_timeout:
            raise ConfigError(f"watchdog_timeout {self.watchdog_timeout} s must not exceed "
                              f"Baxter's command_timeout {self.command_timeout} s")
        if self.position_speed is not None and self.position_speed > 1:
            raise ConfigError(f"position_speed is a ratio in (0, 1], got {self.position_speed}")
        if self.raw:
            raise ConfigError("raw: true (RAW_POSITION_MODE) is refused: it bypasses Baxter's own safety and "
                              "collision avoidance, which must stay on next to people; use position mode (raw: false)")
        if self.wrench not in ("on_arm", "by_arm"):
            raise ConfigError(f"wrench must be 'on_arm' (endpoint_state's wrench is the force on the arm) or "
                              f"'by_arm' (the force the arm exerts), got {self.wrench!r}")
        for k in ("gripper_velocity", "gripper_dead_zone", "moving_force", "holding_force", "holding_force_max"):
            v = getattr(self, k)
            if v is not None and v > 100:
                raise ConfigError(f"{k} is a percentage in (0, 100], got {v}")
        if self.holding_force > self.holding_force_max:
            raise ConfigError(f"holding_force {self.holding_force:g} % is above holding_force_max "
                              f"{self.holding_force_max:g} %: lower it (baxter_interface's default is 30 %) "
                              "or raise the cap knowingly")

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any], where: str = "driver") -> "BaxterOptions":
        """Validate the options mapping (``SetupConfig.driver.options``).

        Raises:
            ConfigError: an unknown key or a value of the wrong kind or range.
        """
        numbers = [f.name for f in dataclasses.fields(cls)
                   if f.name not in ("node_name", "raw", "wrench", "noise_window")]
        return validation.from_mapping(cls, d, where, owner="the baxter driver", positive=numbers)

    def tracking_limits(self, arm: ArmConfig, speed_scale: float) -> np.ndarray:
        """Per joint (7, rad): the tracking error that faults a motion.

        ``tracking_tolerance`` when set, else 0.05 rad plus 0.15 s of the joint's fastest allowed
        motion (``speed_scale`` times its velocity limit): Baxter's series-elastic joints trail a
        moving position command by roughly 0.1 s and sag a few hundredths of a radian under
        load; a joint further behind than that is blocked or being held back.
        """
        if self.tracking_tolerance is not None:
            return np.full(len(arm.joints), float(self.tracking_tolerance))
        return TRACKING_STATIC + TRACKING_LAG * speed_scale * np.asarray(arm.max_velocity, dtype=float)


class BaxterDriver(Driver):
    """Baxter through its ROS topics (``link``: ``twin.ros.baxter.BaxterLink``).

    Args:
        robot: the robot description (joint names, limits, gripper gaps).
        link: Baxter's topics (``BaxterLink``; a fake with the same methods in the tests).
        camera: a started-on-connect camera with ``start()``, ``stop()``, ``capture()``
            (``RealSenseCamera`` or ``RosCamera``), or None.
        speed_scale: fraction (0, 1] of the velocity limits (0.3 on the real robot).
        workspace: TCP box every setpoint must keep to.
        kinematics: ``{side: twin.ik.Kinematics}`` for the workspace check; built on connect
            when not given.
        options: ``BaxterOptions``.
        read_only: connect without enabling the robot (mirror mode); every command is refused.
        rate_hz: rate (Hz) at which ``wait`` repeats the held position commands; trajectories
            stream at their own rate.
        clock: monotonic time source (s), the link's receive stamps' too; ``sleep``: waits that
            many seconds.  Injectable so tests stream on simulated time.
    """

    def __init__(self, robot: RobotConfig, link, camera=None, speed_scale: float = REAL_ROBOT_SPEED_SCALE,
                 workspace: safety.Workspace | None = safety.DEFAULT_WORKSPACE, kinematics: dict | None = None,
                 options: BaxterOptions | None = None, read_only: bool = False, rate_hz: float = 100.0,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep):
        super().__init__(robot, speed_scale, workspace, kinematics)
        if not 5 < rate_hz <= 1000:
            raise ValueError(f"rate_hz must be in (5, 1000] (Baxter times out below 5 Hz), got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.link = link
        self.camera = camera
        self.options = options or BaxterOptions()
        if 2.0 / self.rate_hz > self.options.watchdog_timeout:
            # wait() re-sends held positions at rate_hz; the watchdog must not trip between two.
            raise ValueError(f"rate_hz {rate_hz:g} is too slow for the {self.options.watchdog_timeout:g} s watchdog: "
                             f"held positions must be re-sent at least twice per watchdog period "
                             f"(rate_hz >= {2.0 / self.options.watchdog_timeout:g})")
        self.read_only = read_only
        self.clock = clock
        self.sleep = sleep
        self.enabled = False              # the driver enabled the robot and may command it
        self.fault: str | None = None     # why the driver stopped and refuses commands (until resume())
        self.tcp_mismatch: dict[str, float] = {}   # side -> m between FK and Baxter's endpoint at connect
        self._found_enabled: bool | None = None    # /robot/state's enabled when the driver connected
        self._last_command: dict[str, np.ndarray] = {}     # side -> last joint positions sent (rad)
        self._own_kinematics = False
        self._camera_started = False
        self._link_open = False
        self._enable_requested = False    # set_super_enable(True) was sent since connect
        self._speed_set = False           # set_speed_ratio was sent since connect (restored at disconnect)
        self._error_warned = False        # /robot/state's non-fatal error was logged

    @classmethod
    def from_setup(cls, setup: SetupConfig, *, read_only: bool = False, kinematics: dict | None = None,
                   clock: Callable[[], float] | None = None,
                   sleep: Callable[[float], None] | None = None) -> "BaxterDriver":
        """Build from a setup file (``configs/real.yaml``); ``twin.drivers.create_driver`` wraps
        it in the twin preview.

        Reads ``setup.driver`` (arm, speed scale, options: ``BaxterOptions``) and
        ``setup.camera`` (``type: realsense`` or ``ros``, their settings in its options, the
        hand-eye calibration in ``extrinsics``; no camera when ``read_only``).  ``kinematics``,
        ``clock`` and ``sleep`` replace the driver's own.

        Raises:
            RosNotInstalledError: rospy is missing (says what to install).
            ConfigError: invalid options or a camera type this driver cannot use.
        """
        from twin.ros import import_ros
        from twin.ros.baxter import BaxterLink

        opts = BaxterOptions.from_mapping(setup.driver.options, f"{setup.source}: driver")
        camera = None
        if setup.camera.type not in CAMERA_TYPES:
            raise ConfigError(f"{setup.source}: camera: the baxter driver needs camera type "
                              f"{' or '.join(repr(t) for t in CAMERA_TYPES)}, got {setup.camera.type!r}")
        if not read_only and setup.camera.type == "realsense":
            from twin.drivers.realsense import RealSenseCamera
            camera = RealSenseCamera.from_setup(setup)
        elif not read_only and setup.camera.type == "ros":
            from twin.drivers.ros_camera import RosCamera
            camera = RosCamera.from_setup(setup, node_name=opts.node_name, master_timeout=opts.master_timeout)
        hooks = {k: v for k, v in (("clock", clock), ("sleep", sleep)) if v is not None}
        link = BaxterLink(setup.robot.arms, node_name=opts.node_name, topic_timeout=opts.topic_timeout,
                          master_timeout=opts.master_timeout, **({"clock": clock} if clock else {}))
        try:
            driver = cls(setup.robot, link, camera=camera, speed_scale=setup.driver.speed_scale,
                         workspace=setup.workspace, kinematics=kinematics, options=opts, read_only=read_only,
                         rate_hz=setup.driver.rate_hz, **hooks)
        except ValueError as exc:
            raise ConfigError(f"{setup.source}: driver: {exc}") from None
        import_ros()              # after the config checks, which hold without ROS too
        return driver

    # ------------------------------------------------------------------ lifecycle
    def _connect(self):
        from twin.ros import RosError, RosNotInstalledError

        try:
            try:
                self.link.open(read_only=self.read_only)
            except RosNotInstalledError:
                raise
            except RosError as exc:
                raise DriverError(f"cannot connect to Baxter: {exc}") from None
            self._link_open = True
            self._check_robot_description()
            if not self.kinematics:
                from twin.ik import Kinematics
                self.kinematics = {side: Kinematics(self.robot, side) for side in self.robot.arms}
                self._own_kinematics = True
            self._check_tcp()
            self._check_version()
            self._found_enabled = self._status().enabled
            if not self.read_only:
                self._check_untucked()
                ratio = self.options.position_speed or min(1.0, 1.5 * self.speed_scale)
                for side in self.robot.arms:
                    self.link.set_command_timeout(side, self.options.command_timeout)
                    self.link.set_speed_ratio(side, ratio)
                self._speed_set = True
                self._enable()
                self._noise = self._measure_wrench_noise()
                if self.camera is not None:
                    self.camera.start()
                    self._camera_started = True
        except BaseException:
            self._release("connect failed")
            raise

    def _check_robot_description(self):
        """The robot reports every joint of the arms, and each gripper is electric."""
        names = set(self.link.joint_states().msg.name)
        for side in self.robot.arms:
            missing = set(self.robot.arm(side).joints) - names
            if missing:
                raise DriverError(f"/robot/joint_states has no joints {sorted(missing)} of the {side} arm; "
                                  f"it reports {sorted(names)}")
            ui = int(self.link.gripper_properties(side).msg.ui_type)
            if ui != 2:
                raise DriverError(f"the {side} gripper is not electric: /robot/end_effector/{side}_gripper/"
                                  f"properties says ui_type {ui} ({UI_TYPES.get(ui, 'unknown')}); this driver "
                                  "needs Baxter's electric parallel gripper (ui_type 2)")

    def _check_tcp(self):
        """Compare the twin's TCP (forward kinematics of the measured joints) with the pose Baxter
        reports as its endpoint; warn when they are more than ``tcp_warning`` apart (a different
        gripper or endpoint offset configured on the robot, or a miscalibrated joint)."""
        for side in self.robot.arms:
            p_fk = self.kinematics[side].tcp_position(self._measured(side, "position"))
            p = self.link.endpoint_state(side).msg.pose.position
            d = float(np.linalg.norm(p_fk - np.array([p.x, p.y, p.z], dtype=float)))
            self.tcp_mismatch[side] = d
            if d > self.options.tcp_warning:
                log.warning("the %s TCP of the twin's kinematics (%s) is %.1f mm from Baxter's endpoint_state "
                            "(more than %.1f mm): check the gripper and its endpoint offset on the robot; "
                            "tcp_pose and every workspace check use the twin's", side,
                            self.robot.arm(side).tcp_link, d * 1e3, self.options.tcp_warning * 1e3)

    def _check_version(self):
        """Baxter's software is 1.x (the ``/rethink/software_version`` rosparam, which
        robot_enable.py's ``version_check`` reads); a robot that does not say is warned about.

        Raises:
            DriverError: another major version.
        """
        v = self.link.software_version()
        if v is None:
            log.warning("Baxter does not report its software version (rosparam /rethink/software_version): "
                        "this driver speaks the %s.x interface (baxter_core_msgs 1.2); check the robot's",
                        SUPPORTED_SOFTWARE)
        elif v.strip().split(".")[0] != SUPPORTED_SOFTWARE:
            raise DriverError(f"Baxter runs software {v!r} (rosparam /rethink/software_version); this driver "
                              f"speaks the {SUPPORTED_SOFTWARE}.x interface (baxter_core_msgs 1.2) only")
        else:
            log.info("Baxter software %s", v)

    def _check_untucked(self):
        """Refuse to enable from the tucked pose: Baxter's collision avoidance would jerk the arms
        out of it (baxter_tools tuck_arms.py disables avoidance before it enables there, and
        counts s1 <= -1.6 rad as tucked).

        Raises:
            DriverError: naming the joint, its angle and the untuck command.
        """
        js = self.link.joint_states().msg
        q = dict(zip(js.name, js.position))
        for side in ("right", "left"):
            s1 = q.get(f"{side}_s1")
            if s1 is not None and float(s1) <= TUCKED_S1:
                raise DriverError(f"the {side} arm is tucked ({side}_s1 = {float(s1):.2f} rad <= {TUCKED_S1} rad on "
                                  f"/robot/joint_states): enabling there makes Baxter's collision avoidance jerk "
                                  f"the arms; untuck them first with `{UNTUCK_COMMAND}`, then connect again")

    def _disconnect(self):
        self._release(None)

    def _release(self, fault: str | None):
        """Hold the arms, leave motor power as it was found (disable only a robot this driver
        enabled), stop the camera, close the topics; each step even if another fails."""
        if self.enabled and self.fault is None:
            self._hold_all()
        if self._enable_requested and not self._found_enabled:
            self._disable()
        if self._speed_set and self._link_open:
            # Later programs run at Baxter's own speed ratio, not this driver's (the robot keeps
            # the last one it was sent; it cannot be read back).
            with _logged("restoring Baxter's speed ratio"):
                for side in self.robot.arms:
                    self.link.set_speed_ratio(side, BAXTER_SPEED_RATIO)
                self.sleep(0.1)           # delivered before the publishers go
            self._speed_set = False
        if fault is not None:
            self.fault = fault
        self.enabled = False
        self._enable_requested = False
        if self._camera_started:
            with _logged("stopping the camera"):
                self.camera.stop()
            self._camera_started = False
        if self._own_kinematics:
            for k in self.kinematics.values():
                k.close()
            self.kinematics, self._own_kinematics = {}, False
        if self._link_open:
            with _logged("closing Baxter's topics"):
                self.link.close()
            self._link_open = False
        self._last_command.clear()

    def robot_status(self) -> RobotStatus:
        """``/robot/state`` as last received."""
        self._require()
        return self._status()

    def _status(self) -> RobotStatus:
        st = self.link.robot_state().msg
        return RobotStatus(bool(st.enabled), bool(st.stopped), bool(st.error), int(st.estop_button),
                           int(st.estop_source), bool(getattr(st, "ready", True)))

    def _wait_state(self, test: Callable[[RobotStatus], bool], act: Callable[[], None], timeout: float) -> bool:
        """Send ``act`` every 0.1 s until ``test(robot_status)`` holds (as the SDK does); False
        after ``timeout`` s."""
        t0 = self.clock()
        next_act = t0
        while not test(self._status()):
            now = self.clock()
            if now - t0 > timeout:
                return False
            if now >= next_act:
                act()
                next_act = now + 0.1
            self.sleep(0.01)
        return True

    def _enable(self):
        """As robot_enable.py does: reset only a stopped robot (a reset disables it), tolerate a
        non-fatal ``error``, enable, wait for ``/robot/state`` to say enabled and then ``ready``
        (false while the robot homes).

        Raises:
            DriverError: the e-stop is pressed, or the robot does not follow within enable_timeout.
        """
        st = self._status()
        if st.estop_button == ESTOP_PRESSED:
            raise DriverError(f"cannot enable Baxter: its e-stop is pressed ({st}); release it and connect again")
        t = self.options.enable_timeout
        if st.stopped:
            log.info("resetting Baxter (%s)", st)
            if not self._wait_state(lambda s: not s.stopped, self.link.set_super_reset, t):
                raise DriverError(f"Baxter did not reset within {t:g} s (/robot/state: {self._status()})")
        elif st.error:
            log.warning("/robot/state reports a non-fatal error while %s: not reset (a reset would disable "
                        "the robot), going on", "enabled" if st.enabled else "disabled")
            self._error_warned = True
        self._enable_requested = True
        if not self._wait_state(lambda s: s.enabled, lambda: self.link.set_super_enable(True), t):
            raise DriverError(f"Baxter did not enable within {t:g} s (/robot/state: {self._status()})")
        if not self._wait_state(lambda s: s.ready or not s.enabled, lambda: None, t) or not self._status().enabled:
            raise DriverError(f"Baxter did not become ready within {t:g} s of enabling (/robot/state's ready "
                              f"stayed false: homing; /robot/state: {self._status()})")
        self.enabled = True
        self.fault = None

    def _disable(self):
        with _logged("disabling the robot"):
            if not self._wait_state(lambda s: not s.enabled, lambda: self.link.set_super_enable(False),
                                    self.options.enable_timeout):
                log.error("Baxter did not report disabled within %g s", self.options.enable_timeout)
        self.enabled = False

    def resume(self) -> None:
        """The operator's go-ahead after a fault: clear it, reset a stopped robot (after an
        e-stop, once the button is released), enable it and accept commands again.  The arms hold
        where they are: nothing moves until the next command.

        Raises:
            DriverError: read-only, the e-stop is still pressed, or the robot does not follow.
        """
        self._require()
        if self.read_only:
            raise DriverError("cannot resume: the driver is connected read-only (mirror mode)")
        was = self.fault
        self._check_untucked()
        self._enable()
        self._hold_all()
        for side in self.robot.arms:
            if self.link.gripper_state(side).msg.error == STATE_TRUE:
                log.warning("resetting the %s gripper's error", side)
                self._gripper_reset(side)
        log.warning("resumed by the operator (after: %s)", was or "nothing")

    def disable(self) -> None:
        """Turn motor power off (the operator's request): hold the arms, disable, and refuse
        commands until ``resume()``.  Read-only it does nothing (the mirror never commands)."""
        self._require()
        if self.read_only:
            return
        if self.enabled:
            self._hold_all()
        self._disable()
        self.fault = "disabled by the operator"

    def _hold(self, side: str):
        """Command the measured joint angles once (what the SDK's exit_control_mode does)."""
        names = self.robot.arm(side).joints
        with _logged(f"holding the {side} arm"):
            self.link.command_joints(side, names, self._measured(side, "position"), raw=False)
        self._last_command.pop(side, None)

    def _hold_all(self):
        for side in self.robot.arms:
            self._hold(side)

    def _fault(self, reason: str, hold: bool = True) -> None:
        """Hold both arms at their measured joints (``hold``; else send nothing more: a person has
        the arm in zero-G) and refuse commands until ``resume()``.  Motor power stays as it is and
        the gripper is not commanded, so a held object stays held."""
        log.error("Baxter stopped (%s, motor power and gripper as they are): %s",
                  "holding its arms" if hold else "commanding nothing more", reason)
        self.fault = reason
        if hold:
            self._hold_all()
        else:
            for side in self.robot.arms:
                self._last_command.pop(side, None)

    @contextlib.contextmanager
    def _guard(self, what: str):
        """Run a command; on any exception or interrupt hold the arms (``_fault``), then re-raise."""
        self._require_enabled(what)
        try:
            yield
        except BaseException as exc:
            self._fault(f"{type(exc).__name__} during {what}: {exc}", hold=not isinstance(exc, HandsOnError))
            raise

    def _require_enabled(self, what: str):
        self._require()
        if self.read_only:
            raise DriverError(f"cannot {what}: the driver is connected read-only (mirror mode)")
        if self.fault is not None:
            raise DriverError(f"cannot {what}: the driver stopped the robot ({self.fault}); clear the cause "
                              "(release the e-stop), then resume() or connect again")
        if not self.enabled:
            raise DriverError(f"cannot {what}: the robot is not enabled; resume() or connect again")

    def _check_running(self, what: str):
        """ROS up, joint states fresh, the robot enabled and running.

        Raises:
            DriverError: naming what is wrong.
        """
        if self.link.is_shutdown():
            raise DriverError(f"ROS shut down before {what}")
        age = self.clock() - self.link.joint_states().stamp
        if age > self.options.state_timeout:
            raise DriverError(f"/robot/joint_states went silent: the last came {age:.2f} s ago "
                              f"(limit {self.options.state_timeout:g} s) before {what}")
        st = self._status()
        if not st.ok:
            raise DriverError(f"the robot stopped before {what}: /robot/state says {st}")
        if st.error and not self._error_warned:
            log.warning("/robot/state reports a non-fatal error while enabled (%s): going on, as Baxter does", st)
        self._error_warned = st.error
        for side in self.robot.arms:
            # The trajectory server of Baxter's SDK leaves control on a cuff squeeze; a motion
            # that went on would spring the arm back where the person moved it from.
            if int(self.link.cuff_state(side).msg.state) == CUFF_PRESSED:
                raise HandsOnError(f"the {side} cuff is squeezed (/robot/digital_io/{side}_lower_cuff/state: "
                                   f"pressed, zero-G) before {what}: the driver stops commanding the arms")
            av = self.link.avoidance_state(side).msg
            if av.other_arm or len(av.collision_object):
                objs = list(av.collision_object) or ["the other arm"]
                raise DriverError(f"Baxter's collision avoidance is pushing the {side} arm off {objs} "
                                  f"(/robot/limb/{side}/collision_avoidance_state) before {what}")

    # ------------------------------------------------------------------ arm
    def _measured(self, side: str, field: str) -> np.ndarray:
        js = self.link.joint_states().msg
        values = dict(zip(js.name, getattr(js, field)))
        names = self.robot.arm(side).joints
        try:
            return np.array([float(values[n]) for n in names])
        except KeyError as exc:
            raise DriverError(f"/robot/joint_states reports no {field} for {exc.args[0]}") from None

    def joint_positions(self, arm: str) -> np.ndarray:
        self._require()
        return self._measured(self.robot.arm(arm).side, "position")

    def joint_velocities(self, arm: str) -> np.ndarray:
        self._require()
        return self._measured(self.robot.arm(arm).side, "velocity")

    def _collision(self, side: str, since: float) -> Contact | None:
        """Baxter's collision detection tripped on ``side`` after ``since`` (s, driver clock): a
        flag raised before then (held through Baxter's pause) does not count."""
        c = self.link.collision_state(side)
        if c.msg.collision_state and self.link.collision_rise(side) >= since:
            return Contact(link=f"{side}_arm", other="unknown", finger=False)
        return None

    def _await_collision_clear(self, side: str) -> None:
        """After a detected collision Baxter stops the arm for about 2 s, the flag held, then
        resumes toward the latest command: wait until ``collision_state`` has been false for
        ``collision_clear`` s, at most ``collision_wait`` s, sending nothing meanwhile."""
        o = self.options
        t0 = self.clock()
        if not self.link.collision_state(side).msg.collision_state and t0 - self.link.collision_rise(side) > o.collision_wait:
            return
        clear_since = None
        while self.clock() - t0 < o.collision_wait:
            self._check_running(f"waiting for the {side} arm's collision pause to end")
            now = self.clock()
            if self.link.collision_state(side).msg.collision_state:
                clear_since = None
            elif clear_since is None:
                clear_since = now
            elif now - clear_since >= o.collision_clear:
                log.info("the %s arm's collision_state cleared: going on after %.2f s", side, now - t0)
                return
            self.sleep(0.01)
        log.warning("the %s arm's collision_state did not stay clear for %g s within %g s: going on, counting only "
                    "a collision raised from now", side, o.collision_clear, o.collision_wait)

    def execute_trajectory(self, arm, trajectory, *, stop_force=None):
        """``Driver.execute_trajectory``, refused at once when read-only or stopped by a fault.

        A trajectory that starts within ``START_TOLERANCE`` of the measured joints (but not on
        them: the arm lags or sagged) is led in by a jerk-limited move from the measured joints
        onto its first point, so the first setpoint sent is where the arm is.
        """
        self._require_enabled(f"run a trajectory on the {arm} arm")
        return super().execute_trajectory(arm, self._onto_start(arm, trajectory), stop_force=stop_force)

    def _onto_start(self, arm: str, trajectory):
        """``trajectory`` with a lead-in from the measured joints when it starts off them by more
        than ``BLEND_THRESHOLD`` and at most ``START_TOLERANCE`` rad (the base class refuses more)."""
        from twin.trajectory import JointTrajectory, plan_joint_motion

        here = self.joint_positions(arm)
        q0 = np.asarray(trajectory.positions[0], dtype=float)
        gap = float(np.max(np.abs(here - q0)))
        if gap <= BLEND_THRESHOLD or gap > START_TOLERANCE or tuple(trajectory.names) != self.joint_names(arm):
            return trajectory
        lead = plan_joint_motion(self.arm_config(arm), here, q0, self.speed_scale, dt=trajectory.dt)
        lead = JointTrajectory(lead.names, lead.dt, np.vstack([lead.positions[:-1], q0[None]]), lead.velocities,
                               lead.accelerations)
        log.info("the %s arm is %.4f rad off the trajectory's start: leading in over %.2f s", arm, gap,
                 lead.duration)
        joined = lead + trajectory
        joined.rebias_at = len(lead.positions) - 1 + trajectory.rebias_at
        return joined

    def _stream(self, arm, setpoints, dt, stop_force=None, rebias_at=0) -> BaxterExecutionResult:
        if not dt < self.options.command_timeout:
            raise DriverError(f"setpoint period {dt} s is too long: Baxter times out after "
                              f"{self.options.command_timeout} s without a command")
        with self._guard(f"a trajectory on the {arm} arm"):
            return self._stream_guarded(self.robot.arm(arm).side, setpoints, dt, stop_force, rebias_at)

    def _on_arm(self, msg) -> np.ndarray:
        """An EndpointState's wrench (6,: N, N m, about Baxter's endpoint) as the force the scene
        exerts on the arm, whichever way the robot reports it (``BaxterOptions.wrench``)."""
        w = msg.wrench
        v = np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z], dtype=float)
        return -v if self.options.wrench == "by_arm" else v

    def _guard_settings(self):
        o = self.options
        return GuardSettings(samples=int(o.guard_samples), max_age=o.wrench_max_age,
                             average_samples=int(o.wrench_average))

    def _wrench_reader(self, side: str, guard, check_age: bool):
        """A function that feeds ``guard`` each endpoint_state not seen before, and faults on a
        stale one (``check_age``: a guarded move does not press on with a wrench it cannot read)."""
        seen = [self.link.endpoint_state(side)]
        guard.start([self._on_arm(seen[0].msg)])

        def read() -> bool:
            st = self.link.endpoint_state(side)
            age = self.clock() - st.stamp
            if check_age and age > self.options.wrench_max_age:
                raise DriverError(f"the {side} arm's endpoint_state is {age * 1e3:.0f} ms old (wrench_max_age "
                                  f"{self.options.wrench_max_age * 1e3:.0f} ms): a guarded move does not go on without "
                                  "a fresh wrench")
            if st is not seen[0]:
                seen[0] = st
                guard.feed(self._on_arm(st.msg))
            return guard.tripped
        return read

    def _still_wrench(self, side: str, guard: ForceGuard) -> TouchWrench:
        """The touch's force (N) and torque about the TCP (N m), base frame, as the scene pushes
        on the arm (``twin.fidelity.TouchWrench``): ``wrench_average`` fresh endpoint wrenches
        with the arm held and the ones that pressed before the stop, less the guard's bias
        (``ForceGuard.touch``); the torque moved from Baxter's endpoint to the TCP."""
        n, out, last = int(self.options.wrench_average), [], None
        deadline = self.clock() + max(0.5, 4 * n / 100.0)
        while len(out) < n and self.clock() < deadline:
            st = self.link.endpoint_state(side)
            if st is not last:
                last = st
                out.append(self._on_arm(st.msg))
            self.sleep(0.005)
        touch = guard.touch(out)
        w = touch.wrench
        p = last.msg.pose.position
        p_tcp = self.kinematics[side].fk(self._measured(side, "position"))[:3, 3]
        t = w[3:] + np.cross(np.array([p.x, p.y, p.z], dtype=float) - p_tcp, w[:3])
        return TouchWrench(np.concatenate([w[:3], t]), touch.readings)

    def wrench_readings(self, arm: str, seconds: float) -> np.ndarray:
        """Every fresh endpoint wrench of ``arm`` over ``seconds`` (n x 6: N, and N m about the
        TCP; base frame; as the scene pushes on the arm, ``BaxterOptions.wrench``), the arm left
        as it is: what ``python -m twin.wrenchcheck`` reads while the operator pushes."""
        side = self.robot.arm(arm).side
        return self._wrench_window([side], seconds)[side]

    def _wrench_window(self, sides, seconds: float) -> dict[str, np.ndarray]:
        """``wrench_readings`` of several arms over one window."""
        out = {side: [] for side in sides}
        last = dict.fromkeys(sides)
        end = self.clock() + seconds
        while self.clock() < end:
            for side in sides:
                st = self.link.endpoint_state(side)
                if st is not last[side]:
                    last[side] = st
                    w = self._on_arm(st.msg)
                    p = st.msg.pose.position
                    p_tcp = self.kinematics[side].fk(self._measured(side, "position"))[:3, 3]
                    w[3:] += np.cross(np.array([p.x, p.y, p.z], dtype=float) - p_tcp, w[:3])
                    out[side].append(w)
            self.sleep(0.005)
        return {side: np.array(v, dtype=float).reshape(-1, 6) for side, v in out.items()}

    def _measure_wrench_noise(self) -> dict:
        """Each arm's endpoint wrench standing still over one ``noise_window`` s: its noise (None:
        not measured, or too few messages came), its bias logged, as ``python -m twin.wrenchcheck``
        reports them."""
        window = self.options.noise_window
        sides = list(self.robot.arms)
        if window <= 0:
            return dict.fromkeys(sides)
        found, noise = self._wrench_window(sides, window), {}
        for side, out in found.items():
            if len(out) < 10:
                log.warning("only %d endpoint_state messages of the %s arm in %.1f s: its wrench noise is not measured, "
                            "and no recovery will trust the wrench's direction", len(out), side, window)
                noise[side] = None
                continue
            noise[side] = WrenchNoise.of(out, averaged=int(self.options.wrench_average),
                                          bias_averaged=self._guard_settings().bias_samples)
            bias = out.mean(axis=0)
            log.info("%s arm standing still, %d endpoint wrenches in %.1f s: bias %s N, %s N m (about the TCP); noise "
                     "%.2f N, %.3f N m (1 sigma, worst axis)", side, len(out), window,
                     np.round(bias[:3], 2).tolist(), np.round(bias[3:], 3).tolist(), noise[side].force,
                     noise[side].torque)
        return noise

    def wrench_noise(self, arm: str):
        """The endpoint wrench's noise measured standing still at connect (None: not measured)."""
        return getattr(self, "_noise", {}).get(self.robot.arm(arm).side)

    def _track(self, side: str, measured: np.ndarray, commanded: np.ndarray, limits: np.ndarray, what: str):
        """Raise when a joint trails its last setpoint by more than its tracking limit."""
        err = np.abs(measured - commanded)
        over = err > limits
        if np.any(over):
            k = int(np.argmax(err - limits))
            raise DriverError(f"tracking error on {self.robot.arm(side).joints[k]}: {err[k]:.3f} rad behind its "
                              f"setpoint (tracking_tolerance {limits[k]:.3f} rad) at {what}: the joint is blocked "
                              "or held back")

    def _stream_guarded(self, side, setpoints, dt, stop_force=None, rebias_at=0) -> BaxterExecutionResult:
        names = self.robot.arm(side).joints
        o = self.options
        limits = o.tracking_limits(self.robot.arm(side), self.speed_scale)

        def watchdog_stop(elapsed):
            self._hold(side)

        wd = Watchdog(o.watchdog_timeout, watchdog_stop, clock=self.clock)
        sent_at, late, err, contact, pushed = [], 0, 0.0, None, False
        # The wrench's bias from the reading before the move (the arm at rest), again where the
        # slow stretch starts; a stop on guard_samples readings in a row (twin.fidelity.ForceGuard).
        guard = ForceGuard(stop_force, self._guard_settings())
        read = self._wrench_reader(side, guard, check_age=stop_force is not None)
        peak = 0.0

        def touched() -> bool:
            nonlocal contact, peak, pushed
            contact = self._collision(side, t_start)
            pushed = read() and stop_force is not None
            peak = guard.peak
            return contact is not None or pushed

        self._await_collision_clear(side)
        t_start = self.clock()
        with wd:
            due = t_start
            for i, sp in enumerate(setpoints):
                if i == rebias_at and i > 0:
                    guard.rebias()
                wait = due - self.clock()
                if wait > 0:
                    self.sleep(wait)
                if self.clock() - due > dt / 2:
                    late += 1
                if touched():
                    break
                measured = self._measured(side, "position")
                if i:
                    prev = setpoints[i - 1].positions
                    err = max(err, float(np.max(np.abs(measured - prev))))
                    self._track(side, measured, prev, limits, f"setpoint {i} of {len(setpoints)}")
                self._send(side, wd, names, sp.positions, f"setpoint {i} of {len(setpoints)}")
                now = self.clock()
                sent_at.append(now)
                due += dt
                if due < now:
                    # More than a period behind: shift the rest of the schedule rather than burst
                    # setpoints to catch up, so consecutive setpoints are never closer than planned.
                    due = now + dt
            t_end = self.clock()
            final = setpoints[-1].positions
            e = float(np.max(np.abs(self._measured(side, "position") - final)))
            k = 0
            stopped = contact is not None or pushed
            # Keep commanding the last setpoint until the arm tracks it, so the motion really ends
            # there (and Baxter's command timeout never fires mid-motion).
            while not stopped and e > o.settle_tolerance and self.clock() - t_end < o.settle_timeout:
                k += 1
                wait = t_end + k * dt - self.clock()
                if wait > 0:
                    self.sleep(wait)
                stopped = touched()
                if not stopped:
                    measured = self._measured(side, "position")
                    self._track(side, measured, final, limits, "the final setpoint")
                    self._send(side, wd, names, final, "the final setpoint")
                    e = float(np.max(np.abs(self._measured(side, "position") - final)))
            settle = self.clock() - t_end
        if stopped:
            self._hold(side)
        wrench = self._still_wrench(side, guard) if pushed else None
        intervals = np.diff(sent_at)
        rate = float(1.0 / np.mean(intervals)) if len(intervals) else 0.0
        max_iv = float(np.max(intervals)) if len(intervals) else 0.0
        if contact is not None:
            msg = (f"Baxter's collision detection stopped the {side} arm after {len(sent_at)} of "
                   f"{len(setpoints)} setpoints")
            log.warning(msg)
        elif pushed:
            msg = (f"contact force {peak:.1f} N above stop_force {stop_force:g} N stopped the {side} arm after "
                   f"{len(sent_at)} of {len(setpoints)} setpoints")
            log.info(msg)
        else:
            msg = (f"streamed {len(setpoints)} setpoints at {rate:.1f} Hz (planned {1 / dt:.0f} Hz, longest gap "
                   f"{max_iv * 1e3:.1f} ms, {late} late); final error {e:.4f} rad after {settle:.2f} s hold")
            log.info(msg)
        return BaxterExecutionResult(not stopped, sent_at[-1] - sent_at[0] if sent_at else 0.0, len(sent_at),
                                     max(err, e), [contact] if contact else [], msg, stopped_by_contact=pushed,
                                     peak_force=peak,
                                     contact_wrench=None if wrench is None else tuple(float(x) for x in wrench.wrench),
                                     contact_readings=None if wrench is None else wrench.readings,
                                     achieved_rate_hz=rate,
                                     max_interval=max_iv,
                                     late_setpoints=late, settle_time=settle)

    def _send(self, side: str, wd: Watchdog, names, q, what: str):
        self._check_running(what)
        with wd.lock:
            if wd.check():
                raise DriverError(f"the watchdog stopped the arm: no setpoint for {wd.elapsed * 1e3:.0f} ms "
                                  f"(limit {wd.timeout * 1e3:.0f} ms) before {what}")
            self.link.command_joints(side, names, q)
            wd.feed()
        self._last_command[side] = np.array(q, dtype=float)

    def stop(self, arm: str | None = None) -> None:
        """Hold the arm(s) where they are: one position command at the measured angles.

        Read-only (mirror mode) it sends nothing: that driver never moves the arm."""
        self._require()
        if self.read_only:
            return
        for side in ([self.robot.arm(arm).side] if arm else list(self.robot.arms)):
            self._hold(side)

    def wait(self, seconds: float) -> None:
        """Hold still for ``seconds``: the last position command of each arm is repeated at
        ``rate_hz``, so the arm keeps holding it actively (with a load in the gripper) instead
        of dropping to Baxter's command-timeout hold.  Every cycle checks what a motion's does
        (``/robot/state``, fresh joint states, the cuff, collision avoidance) and that each arm
        tracks its held position within its tracking limit; a fault holds and raises."""
        self._require()
        seconds = max(float(seconds), 0.0)
        held = dict(self._last_command)
        if not held or not self.enabled:
            self.sleep(seconds)
            return
        dt = 1.0 / self.rate_hz
        limits = {side: self.options.tracking_limits(self.robot.arm(side), self.speed_scale) for side in held}
        with self._guard("holding the arms"):
            wd = Watchdog(self.options.watchdog_timeout, lambda e: self._hold_all(), clock=self.clock)
            with wd:
                t0 = self.clock()
                k = 0
                while True:
                    for side, q in held.items():
                        self._track(side, self._measured(side, "position"), q, limits[side], "holding")
                        self._send(side, wd, self.robot.arm(side).joints, q, "holding")
                    k += 1
                    # The cycle count ends the hold: a clock compared with t0 + seconds may stay a
                    # rounding error short of it and never end.
                    last = k * dt >= seconds - 1e-9
                    wait = (t0 + min(k * dt, seconds)) - self.clock()
                    if wait > 0:
                        self.sleep(wait)
                    if last:
                        break

    def tcp_pose(self, arm: str) -> np.ndarray:
        """``T_base_tcp``: the twin's forward kinematics (``twin.ik.Kinematics``, the URDF's
        ``tcp_link``) of the measured joints, the TCP that IK and the workspace check use too.
        Baxter's own ``endpoint_pose`` is compared with it at connect (``tcp_mismatch``)."""
        self._require()
        side = self.robot.arm(arm).side
        return self.kinematics[side].fk(self._measured(side, "position"))

    def endpoint_pose(self, arm: str) -> np.ndarray:
        """``T_base_endpoint`` as Baxter reports it (``endpoint_state``), for comparison only."""
        self._require()
        pose = self.link.endpoint_state(self.robot.arm(arm).side).msg.pose
        p, q = pose.position, pose.orientation
        quat = np.array([q.x, q.y, q.z, q.w], dtype=float)
        n = float(np.linalg.norm(quat))
        if not np.isfinite(n) or n < 1e-6:
            raise DriverError(f"the robot reported an invalid endpoint orientation {quat.tolist()}")
        return tf.from_pos_quat(np.array([p.x, p.y, p.z], dtype=float), quat / n)

    def endpoint_wrench(self, arm: str) -> np.ndarray:
        """Force (N) and torque (Nm) at the endpoint, base frame, from Baxter's endpoint state: (6,),
        as Baxter reports it (``options.wrench`` says which way; guarded stops' ``contact_wrench``
        is the force on the arm either way)."""
        self._require()
        w = self.link.endpoint_state(self.robot.arm(arm).side).msg.wrench
        return np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z], dtype=float)

    # ------------------------------------------------------------------ gripper
    def _gstate(self, arm: str):
        self._require()
        return self.link.gripper_state(self.robot.arm(arm).side).msg

    def _gripper_fault(self, arm: str, st) -> None:
        if st.error == STATE_TRUE:
            raise DriverError(f"the {arm} gripper reports an error (state {st.state!r}, last command "
                              f"{st.command!r}); reset or reboot it")

    def _gripper_do(self, arm: str, command: str, args: dict | None = None, done=None, abort=None) -> Any:
        """Send a gripper command and wait until the state acknowledges it and ``done(state)``
        holds, as baxter_interface gripper.py's ``command`` does: acknowledged when the state
        echoes this node as ``command_sender`` and a ``command_sequence`` equal to the command's
        or 0; the command is re-published every ``GRIPPER_RESEND`` s until then.

        ``abort()`` (when given) is asked at every poll; True ends the wait at once.  ``reset``
        and ``clear_calibration`` are sent to a gripper in error (they are what clears it).

        Returns:
            the state that satisfied it (or the last one, after an abort), or None after
            ``gripper_timeout`` s.

        Raises:
            DriverError: the gripper reports an error.
        """
        side = self.robot.arm(arm).side
        st = self._gstate(arm)
        clears = command in ("reset", "clear_calibration")
        if not clears:
            self._gripper_fault(arm, st)
        gid = st.id
        seq = self.link.gripper_command(side, gid, command, args)
        t0 = self.clock()
        resend = t0 + GRIPPER_RESEND
        acked = False
        while True:
            st = self._gstate(arm)
            # Sequence 0 counts only with this command's name: a 0 left from the last command is no ack.
            acked = acked or (st.command_sender == self.link.sender and
                              (st.command_sequence == seq or (st.command_sequence == 0 and st.command == command)))
            if acked:
                if not clears:
                    self._gripper_fault(arm, st)
                if done is None or done(st):
                    return st
            if abort is not None and abort():
                return st
            now = self.clock()
            if now - t0 > self.options.gripper_timeout:
                return None
            if not acked and now >= resend:
                self.link.gripper_command(side, gid, command, args, sequence=seq)
                resend = now + GRIPPER_RESEND
            self.sleep(0.01)

    def _gripper_reset(self, arm: str) -> None:
        """``reset`` and wait for the error to clear (baxter_interface gripper.py's ``reset``).

        Raises:
            DriverError: the error stays after ``gripper_timeout`` s.
        """
        if self._gripper_do(arm, "reset", None, lambda s: s.error != STATE_TRUE) is None:
            raise DriverError(f"the {arm} gripper's error did not clear within {self.options.gripper_timeout} s "
                              f"of a reset (/robot/end_effector/{self.robot.arm(arm).side}_gripper/state: error); "
                              "reboot the gripper")

    def _go(self, arm: str, position: float, what: str, fault_on_timeout: bool = True, abort=None) -> None:
        """``go`` to ``position`` (percent open); done within the dead zone or when gripping."""
        if self._gstate(arm).calibrated != STATE_TRUE:
            raise DriverError(f"the {arm} gripper did not {what}: it is not calibrated (gripper_calibrate)")
        dz = self.options.gripper_dead_zone
        st = self._gripper_do(arm, "go", {"position": float(position)},
                              lambda s: abs(s.position - position) < dz or s.gripping == STATE_TRUE, abort)
        if st is None:
            if fault_on_timeout:
                raise DriverError(f"the {arm} gripper did not {what} within {self.options.gripper_timeout} s")
            log.warning("the %s gripper had not finished (%s) after %s s", arm, what, self.options.gripper_timeout)

    def _configure(self, arm: str, moving_force: float, holding_force: float) -> None:
        cap = self.options.holding_force_max
        if holding_force > cap:
            raise DriverError(f"holding force {holding_force:g} % for the {arm} gripper is above holding_force_max "
                              f"{cap:g} % (the driver options): refused, nothing sent")
        args = {"velocity": self.options.gripper_velocity, "moving_force": float(moving_force),
                "holding_force": float(holding_force), "dead_zone": self.options.gripper_dead_zone}
        if self._gripper_do(arm, "configure", args) is None:
            raise DriverError(f"the {arm} gripper did not acknowledge its configuration within "
                              f"{self.options.gripper_timeout} s")

    def gripper_calibrate(self, arm: str) -> None:
        """As baxter_interface gripper.py's ``calibrate``: clear the calibration and any error
        (``clear_calibration``, ``reset``), then ``calibrate`` and wait for calibrated and ready."""
        t = self.options.gripper_timeout
        with self._guard(f"calibrating the {arm} gripper"):
            if self._gripper_do(arm, "clear_calibration", None, lambda s: s.calibrated != STATE_TRUE) is None:
                raise DriverError(f"the {arm} gripper did not clear its calibration within {t} s")
            self._gripper_reset(arm)
            if self._gripper_do(arm, "calibrate", None,
                                lambda s: s.calibrated == STATE_TRUE and s.ready == STATE_TRUE) is None:
                raise DriverError(f"the {arm} gripper did not calibrate within {t} s")

    def gripper_open(self, arm: str) -> None:
        """Open fully; a gripper that does not open (uncalibrated, timed out) is a fault: the
        executive must not descend with closed fingers."""
        with self._guard(f"opening the {arm} gripper"):
            self._go(arm, 100.0, "open")

    def gripper_close(self, arm: str, force: float | None = None, *, stop_force: float | None = None) -> bool:
        """Close, first configuring the gripper's moving and holding force (percent of its
        maximum): the moving force is ``force`` N per finger as a percentage of the robot file's
        ``force_limit`` (``force_percent``), or the options' ``moving_force`` when no force is
        given; the holding force is the options' ``holding_force`` (baxter_interface's 30 % by
        default), at most the moving force; one above ``holding_force_max`` is refused.
        Still moving at the timeout (e.g. squeezing something soft) is not a fault:
        ``gripper_is_holding`` says what it holds.

        With ``stop_force`` (N) the fingers are stopped (``stop``) as soon as the endpoint force,
        less its value when the close began, exceeds it; returns True when that happened."""
        if stop_force is not None and not (np.isfinite(stop_force) and stop_force > 0):
            raise ValueError(f"stop_force must be a positive force (N), got {stop_force!r}")
        pct = self.options.moving_force if force is None else self.force_percent(arm, self._grip_force(arm, force))
        side = self.robot.arm(arm).side
        pushed = False
        with self._guard(f"closing the {arm} gripper"):
            self._configure(arm, pct, min(self.options.holding_force, pct))
            stop_when = None
            if stop_force is not None:
                guard = ForceGuard(stop_force, self._guard_settings())
                read = self._wrench_reader(side, guard, check_age=True)

                def stop_when() -> bool:
                    nonlocal pushed
                    pushed = read()
                    return pushed
            self._go(arm, 0.0, "close", fault_on_timeout=False, abort=stop_when)
            if pushed:
                log.info("the %s gripper stopped: contact force above stop_force %g N", arm, stop_force)
                self._gripper_do(arm, "stop", None, lambda s: s.moving != STATE_TRUE)
        return pushed

    def gripper_command(self, arm: str, opening: float) -> None:
        """Move the fingers to a pad gap of ``opening`` (m), clipped to the gripper's range."""
        cfg = self.robot.arm(arm).gripper
        if not np.isfinite(opening):
            raise safety.SafetyError(f"gripper opening {opening!r} m must be finite")
        pct = float(np.clip(100.0 * (opening - cfg.gap_closed) / (cfg.gap_open - cfg.gap_closed), 0, 100))
        with self._guard(f"moving the {arm} gripper"):
            self._go(arm, pct, f"move to {opening * 1e3:.1f} mm")

    def gripper_stop(self, arm: str) -> None:
        """Stop the fingers where they are; done once ``moving`` is false (gripper.py's ``stop``)."""
        with self._guard(f"stopping the {arm} gripper"):
            if self._gripper_do(arm, "stop", None, lambda s: s.moving != STATE_TRUE) is None:
                raise DriverError(f"the {arm} gripper did not stop (moving false) within "
                                  f"{self.options.gripper_timeout} s")

    def gripper_opening(self, arm: str) -> float:
        """Pad gap (m) from Baxter's gripper position (0 closed .. 100 open)."""
        cfg = self.robot.arm(arm).gripper
        pos = float(np.clip(self._gstate(arm).position, 0.0, 100.0))
        return cfg.gap_closed + (cfg.gap_open - cfg.gap_closed) * pos / 100.0

    def force_percent(self, arm: str, newtons: float) -> float:
        """A finger force (N) as Baxter's percent of the gripper's maximum force.

        Assumes the electric gripper's 100 % is the robot file's ``force_limit`` (20 N per finger,
        the URDF's finger effort) and that force scales linearly with the percentage; Rethink
        documents neither, so read N values derived from it as nominal, not measured.
        """
        return 100.0 * float(newtons) / self.robot.arm(arm).gripper.force_limit

    def gripper_force(self, arm: str) -> float:
        """The force the gripper reports (``EndEffectorState.force``): percent (0-100) of its
        maximum, not newtons; ``force_percent`` gives the nominal mapping."""
        return float(self._gstate(arm).force)

    def gripper_is_holding(self, arm: str) -> bool:
        """The gripper says ``gripping`` and not ``missed``.

        Raises:
            DriverError: the gripper reports an error (a fault: the arms hold, the gripper keeps its
                grip and motor power stays on; commands are refused until ``resume()``).
        """
        st = self._gstate(arm)
        if st.error == STATE_TRUE and self.enabled and not self.read_only:
            with self._guard(f"reading the {arm} gripper"):
                self._gripper_fault(arm, st)
        self._gripper_fault(arm, st)
        return st.gripping == STATE_TRUE and st.missed != STATE_TRUE

    # ------------------------------------------------------------------ camera
    def capture(self) -> RGBDFrame:
        self._require()
        if self.camera is None:
            raise DriverError("no camera is configured for the baxter driver (camera type 'none')")
        return self.camera.capture()


@contextlib.contextmanager
def _logged(what: str):
    """Do a clean-up step; log its failure instead of masking the error that caused the clean-up."""
    try:
        yield
    except Exception as exc:  # noqa: BLE001 - clean-up must go on
        log.error("%s failed: %s: %s", what, type(exc).__name__, exc)
