"""The real Rethink Baxter: the driver interface implemented with the Baxter SDK
(``baxter_interface`` over ROS ``rospy``).

The SDK is imported only when this driver is selected (``from_setup`` / ``connect``), so the
rest of the project, and this module, import without ROS.  Joint trajectories are checked by
``Driver.execute_trajectory`` (the safety layer) and streamed here as joint position setpoints
at the trajectory's rate (100 Hz), on a monotonic clock, with a watchdog behind the loop.

Safety behaviour:

* ``connect`` enables the robot; ``disconnect`` stops the arms and disables it.
* Any exception or interrupt (``KeyboardInterrupt``) while a command runs stops the arms and
  disables the robot before it propagates; the driver then refuses commands until reconnected.
* ROS shutting down (``rospy.on_shutdown``) disables the robot.
* A watchdog stops the arm if setpoints stop arriving for ``watchdog_timeout`` seconds, and
  Baxter's own command timeout (``command_timeout``) makes the arm hold position on its side.
"""
from __future__ import annotations

import contextlib
import importlib
import logging
import time
import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from twin import safety, validation
from twin import transforms as tf
from twin.camera import RGBDFrame
from twin.config import REAL_ROBOT_SPEED_SCALE, ConfigError, RobotConfig, SetupConfig
from twin.drivers.base import Driver, DriverError, ExecutionResult
from twin.watchdog import Watchdog

log = logging.getLogger(__name__)

SDK_INSTALL_HINT = ("install ROS (rospy) and baxter_interface from "
                    "https://github.com/RethinkRobotics/baxter_interface (source your ROS workspace, "
                    "e.g. `source ~/ros_ws/devel/setup.bash`, so Python finds both)")


class SDKNotInstalledError(DriverError, ImportError):
    """``rospy`` or ``baxter_interface`` cannot be imported; the message says what to install."""


def import_sdk() -> tuple[Any, Any]:
    """Import and return ``(rospy, baxter_interface)``.

    Raises:
        SDKNotInstalledError: either module is missing, naming it and what to install.
    """
    modules = []
    for name in ("rospy", "baxter_interface"):
        try:
            modules.append(importlib.import_module(name))
        except ImportError as exc:
            raise SDKNotInstalledError(f"the Baxter SDK is not installed ({name} cannot be imported: "
                                       f"{exc}): {SDK_INSTALL_HINT}") from exc
    return modules[0], modules[1]


@dataclass
class BaxterExecutionResult(ExecutionResult):
    """``ExecutionResult`` with the streaming statistics of the real robot."""

    achieved_rate_hz: float = 0.0         # setpoints per second actually sent
    max_interval: float = 0.0             # s, longest gap between two setpoints
    late_setpoints: int = 0               # setpoints sent more than half a period late
    settle_time: float = 0.0              # s spent holding the last setpoint until tracked


@dataclass(frozen=True)
class BaxterOptions:
    """The ``driver`` section's options for ``type: baxter`` (``configs/real.yaml``).

    Seconds, percent of the gripper's maximum force, radians.
    """

    node_name: str = "baxter_grasp_twin"
    command_timeout: float = 0.2          # s, Baxter holds position when commands stop this long
    watchdog_timeout: float = 0.1         # s, the twin stops the arm when setpoints stop this long
    position_speed: float | None = None   # Baxter's joint position speed ratio (default 1.5 x speed_scale)
    raw: bool = False                     # Baxter's raw position mode (bypasses its smoothing filter)
    settle_timeout: float = 1.0           # s, hold the last setpoint at most this long
    settle_tolerance: float = 0.01        # rad, final tracking error that ends the hold
    gripper_timeout: float = 5.0          # s, wait for calibrate / open / close
    holding_force_threshold: float = 5.0  # percent, force above which the gripper holds something
    holding_force: float | None = None    # percent, force kept on a held object (default: close force)
    def __post_init__(self):
        if not self.node_name:
            raise ConfigError("node_name must be a non-empty string")
        if self.watchdog_timeout > self.command_timeout:
            raise ConfigError(f"watchdog_timeout {self.watchdog_timeout} s must not exceed "
                              f"Baxter's command_timeout {self.command_timeout} s")
        if self.position_speed is not None and self.position_speed > 1:
            raise ConfigError(f"position_speed is a ratio in (0, 1], got {self.position_speed}")
        for k in ("holding_force_threshold", "holding_force"):
            v = getattr(self, k)
            if v is not None and v > 100:
                raise ConfigError(f"{k} is a percentage in (0, 100], got {v}")

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any], where: str = "driver") -> "BaxterOptions":
        """Validate the options mapping (``SetupConfig.driver.options``).

        Raises:
            ConfigError: an unknown key or a value of the wrong kind or range.
        """
        numbers = [f.name for f in dataclasses.fields(cls) if f.name not in ("node_name", "raw")]
        return validation.from_mapping(cls, d, where, owner="the baxter driver", positive=numbers)


def _xyz(p) -> np.ndarray:
    return np.array([float(p.x), float(p.y), float(p.z)])


class BaxterDriver(Driver):
    """Baxter through ``baxter_interface``: ``Limb`` and ``Gripper`` per arm, ``RobotEnable``.

    Args:
        robot: the robot description (joint names, limits, gripper gaps).
        rospy, baxter_interface: the SDK modules (``import_sdk()``; fakes in the tests).
        camera: a started-on-connect camera with ``start()``, ``stop()``, ``capture()``
            (``twin.drivers.realsense.RealSenseCamera``), or None.
        speed_scale: fraction (0, 1] of the velocity limits (0.3 on the real robot).
        workspace: TCP box every setpoint must keep to.
        kinematics: ``{side: twin.ik.Kinematics}`` for the workspace check; built on connect
            when not given.
        options: ``BaxterOptions``.
        read_only: connect without enabling the robot (mirror mode); every command is refused.
        rate_hz: rate (Hz) at which ``wait`` repeats the held position commands; trajectories
            stream at their own rate.
        clock: monotonic time source (s); ``sleep``: waits that many seconds.  Injectable so
            tests stream on simulated time.
    """

    def __init__(self, robot: RobotConfig, rospy, baxter_interface, camera=None,
                 speed_scale: float = REAL_ROBOT_SPEED_SCALE,
                 workspace: safety.Workspace | None = safety.DEFAULT_WORKSPACE, kinematics: dict | None = None,
                 options: BaxterOptions | None = None, read_only: bool = False, rate_hz: float = 100.0,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep):
        super().__init__(robot, speed_scale, workspace, kinematics)
        if not 5 < rate_hz <= 1000:
            raise ValueError(f"rate_hz must be in (5, 1000] (Baxter times out below 5 Hz), got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.rospy = rospy
        self.sdk = baxter_interface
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
        self.enabled = False
        self.fault: str | None = None     # why the robot was last disabled by the driver
        self._robot_enable = None
        self._limbs: dict[str, Any] = {}
        self._side_of: dict[int, str] = {}                 # id(Limb) -> side
        self._grippers: dict[str, Any] = {}
        self._last_command: dict[str, np.ndarray] = {}     # side -> last joint positions sent (rad)
        self._own_kinematics = False
        self._camera_started = False

    @classmethod
    def from_setup(cls, setup: SetupConfig, *, read_only: bool = False, kinematics: dict | None = None,
                   clock: Callable[[], float] | None = None,
                   sleep: Callable[[float], None] | None = None) -> "BaxterDriver":
        """Build from a setup file (``configs/real.yaml``); ``twin.drivers.create_driver`` wraps
        it in the twin preview.

        Reads ``setup.driver`` (arm, speed scale, options: ``BaxterOptions``) and
        ``setup.camera`` (``type: realsense``, serial and stream settings in its options, the
        hand-eye calibration in ``extrinsics``; no camera when ``read_only``).  ``kinematics``,
        ``clock`` and ``sleep`` replace the driver's own (tests stream on simulated time).

        Raises:
            SDKNotInstalledError: rospy or baxter_interface is missing (says what to install).
            ConfigError: invalid options or a camera type this driver cannot use.
        """
        rospy, bi = import_sdk()
        opts = BaxterOptions.from_mapping(setup.driver.options, f"{setup.source}: driver")
        camera = None
        if not read_only:
            if setup.camera.type == "realsense":
                from twin.drivers.realsense import RealSenseCamera
                camera = RealSenseCamera.from_setup(setup)
            elif setup.camera.type != "none":
                raise ConfigError(f"{setup.source}: camera: the baxter driver needs camera type "
                                  f"'realsense' (or 'none'), got {setup.camera.type!r}")
        hooks = {k: v for k, v in (("clock", clock), ("sleep", sleep)) if v is not None}
        try:
            return cls(setup.robot, rospy, bi, camera=camera, speed_scale=setup.driver.speed_scale,
                       workspace=setup.workspace, kinematics=kinematics, options=opts, read_only=read_only,
                       rate_hz=setup.driver.rate_hz, **hooks)
        except ValueError as exc:
            raise ConfigError(f"{setup.source}: driver: {exc}") from None

    # ------------------------------------------------------------------ lifecycle
    def _connect(self):
        rospy, bi = self.rospy, self.sdk
        try:
            core = getattr(rospy, "core", None)
            if core is None or not core.is_initialized():
                # disable_signals: rospy would otherwise swallow Ctrl-C in its own handler; we want
                # the KeyboardInterrupt raised in the control loop, which stops and disables the arm.
                rospy.init_node(self.options.node_name, anonymous=True, disable_signals=True)
            if not self.read_only:
                rospy.on_shutdown(self._on_ros_shutdown)
            for side in self.robot.arms:
                limb = bi.Limb(side)
                missing = set(self.robot.arm(side).joints) - set(limb.joint_names())
                if missing:
                    raise DriverError(f"the robot's {side} limb has no joints {sorted(missing)}; "
                                      f"it reports {list(limb.joint_names())}")
                self._limbs[side] = limb
                self._side_of[id(limb)] = side
                self._grippers[side] = bi.Gripper(side)
            if not self.kinematics and not self.read_only:
                from twin.ik import Kinematics
                self.kinematics = {side: Kinematics(self.robot, side) for side in self.robot.arms}
                self._own_kinematics = True
            if not self.read_only:
                self._robot_enable = bi.RobotEnable()
                self._robot_enable.enable()
                self.enabled = True
                self.fault = None
                ratio = self.options.position_speed or min(1.0, 1.5 * self.speed_scale)
                for limb in self._limbs.values():
                    limb.set_command_timeout(self.options.command_timeout)
                    limb.set_joint_position_speed(ratio)
                if self.camera is not None:
                    self.camera.start()
                    self._camera_started = True
        except BaseException:
            self._release("connect failed")
            raise

    def _disconnect(self):
        self._release(None)

    def _release(self, fault: str | None):
        """Stop the arms, disable the robot, stop the camera; each step even if another fails."""
        if not self.read_only:
            for side in list(self._limbs):
                with _logged(f"stopping the {side} arm"):
                    self._limbs[side].exit_control_mode(self.options.command_timeout)
            self._disable(fault)
        if self._camera_started:
            with _logged("stopping the camera"):
                self.camera.stop()
            self._camera_started = False
        if self._own_kinematics:
            for k in self.kinematics.values():
                k.close()
            self.kinematics, self._own_kinematics = {}, False
        self._limbs, self._grippers, self._side_of = {}, {}, {}
        self._last_command.clear()

    def _disable(self, fault: str | None):
        if self._robot_enable is not None:
            with _logged("disabling the robot"):
                self._robot_enable.disable()
        if fault is not None:
            self.fault = fault
        self.enabled = False

    def _on_ros_shutdown(self):
        if self.enabled:
            self._stop_all()
            self._disable("ROS shut down")

    def _stop_all(self):
        for side, limb in self._limbs.items():
            with _logged(f"stopping the {side} arm"):
                limb.exit_control_mode(self.options.command_timeout)
        self._last_command.clear()

    def emergency_stop(self, reason: str) -> None:
        """Stop both arms and disable the robot; commands are refused until reconnected."""
        log.error("stopping and disabling Baxter: %s", reason)
        self._stop_all()
        self._disable(reason)

    @contextlib.contextmanager
    def _guard(self, what: str):
        """Run a command; on any exception or interrupt stop and disable the robot, then re-raise."""
        self._require_enabled(what)
        try:
            yield
        except BaseException as exc:
            self.emergency_stop(f"{type(exc).__name__} during {what}: {exc}")
            raise

    def _require_enabled(self, what: str):
        self._require()
        if self.read_only:
            raise DriverError(f"cannot {what}: the driver is connected read-only (mirror mode)")
        if not self.enabled:
            raise DriverError(f"cannot {what}: the robot is disabled ({self.fault or 'not enabled'}); "
                              "disconnect and connect again")

    def _limb(self, arm: str):
        self._require()
        side = self.robot.arm(arm).side
        return self._limbs[side]

    # ------------------------------------------------------------------ arm
    def _read(self, values: Mapping[str, float], arm: str, what: str) -> np.ndarray:
        names = self.robot.arm(arm).joints
        try:
            return np.array([float(values[n]) for n in names])
        except KeyError as exc:
            raise DriverError(f"the robot reports no {what} for {exc.args[0]}") from None

    def joint_positions(self, arm: str) -> np.ndarray:
        return self._read(self._limb(arm).joint_angles(), arm, "joint angle")

    def joint_velocities(self, arm: str) -> np.ndarray:
        return self._read(self._limb(arm).joint_velocities(), arm, "joint velocity")

    def _stream(self, arm, setpoints, dt) -> BaxterExecutionResult:
        if not dt < self.options.command_timeout:
            raise DriverError(f"setpoint period {dt} s is too long: Baxter times out after "
                              f"{self.options.command_timeout} s without a command")
        with self._guard(f"a trajectory on the {arm} arm"):
            return self._stream_guarded(arm, setpoints, dt)

    def _stream_guarded(self, arm, setpoints, dt) -> BaxterExecutionResult:
        limb = self._limb(arm)
        names = self.robot.arm(arm).joints
        o = self.options

        def watchdog_stop(elapsed):
            with _logged("watchdog stop"):
                limb.exit_control_mode(o.command_timeout)

        wd = Watchdog(o.watchdog_timeout, watchdog_stop, clock=self.clock)
        sent_at, late, err = [], 0, 0.0
        with wd:
            due = self.clock()
            for i, sp in enumerate(setpoints):
                wait = due - self.clock()
                if wait > 0:
                    self.sleep(wait)
                if self.clock() - due > dt / 2:
                    late += 1
                measured = self.joint_positions(arm)
                if i:
                    err = max(err, float(np.max(np.abs(measured - setpoints[i - 1].positions))))
                self._send(limb, wd, names, sp.positions, f"setpoint {i} of {len(setpoints)}")
                now = self.clock()
                sent_at.append(now)
                due += dt
                if due < now:
                    # More than a period behind: shift the rest of the schedule rather than burst
                    # setpoints to catch up, so consecutive setpoints are never closer than planned.
                    due = now + dt
            # Keep commanding the last setpoint until the arm tracks it, so the motion really ends
            # there (and Baxter's command timeout never fires mid-motion).
            t_end = self.clock()
            final = setpoints[-1].positions
            k = 0
            while True:
                e = float(np.max(np.abs(self.joint_positions(arm) - final)))
                if e <= o.settle_tolerance or self.clock() - t_end >= o.settle_timeout:
                    break
                k += 1
                wait = t_end + k * dt - self.clock()
                if wait > 0:
                    self.sleep(wait)
                self._send(limb, wd, names, final, "the final setpoint")
            settle = self.clock() - t_end
        intervals = np.diff(sent_at)
        rate = float(1.0 / np.mean(intervals)) if len(intervals) else 0.0
        max_iv = float(np.max(intervals)) if len(intervals) else 0.0
        msg = (f"streamed {len(setpoints)} setpoints at {rate:.1f} Hz (planned {1 / dt:.0f} Hz, longest gap "
               f"{max_iv * 1e3:.1f} ms, {late} late); final error {e:.4f} rad after {settle:.2f} s hold")
        log.info(msg)
        return BaxterExecutionResult(True, sent_at[-1] - sent_at[0] if sent_at else 0.0, len(setpoints),
                                     max(err, e), [], msg, achieved_rate_hz=rate, max_interval=max_iv,
                                     late_setpoints=late, settle_time=settle)

    def _send(self, limb, wd: Watchdog, names, q, what: str):
        if self.rospy.is_shutdown():
            raise DriverError(f"ROS shut down before {what}")
        with wd.lock:
            if wd.check():
                raise DriverError(f"the watchdog stopped the arm: no setpoint for {wd.elapsed * 1e3:.0f} ms "
                                  f"(limit {wd.timeout * 1e3:.0f} ms) before {what}")
            limb.set_joint_positions({n: float(v) for n, v in zip(names, q)}, raw=self.options.raw)
            wd.feed()
        self._last_command[self._side_of[id(limb)]] = np.array(q, dtype=float)

    def stop(self, arm: str | None = None) -> None:
        """Hold the arm(s) where they are (Baxter's position mode at the current angles).

        Read-only (mirror mode) it sends nothing: that driver never moves the arm, and
        ``exit_control_mode`` itself commands the joints.  Baxter's command timeout is set
        again to ``options.command_timeout`` (the SDK call would reset it to 0.2 s)."""
        self._require()
        if self.read_only:
            return
        for side in ([self.robot.arm(arm).side] if arm else list(self._limbs)):
            self._limbs[side].exit_control_mode(self.options.command_timeout)
            self._last_command.pop(side, None)

    def wait(self, seconds: float) -> None:
        """Hold still for ``seconds``: the last position command of each arm is repeated at
        ``rate_hz``, so the arm keeps holding it actively (with a load in the gripper) instead
        of dropping to Baxter's command-timeout hold."""
        self._require()
        seconds = max(float(seconds), 0.0)
        held = {side: q for side, q in self._last_command.items() if side in self._limbs}
        if not held or not self.enabled:
            self.sleep(seconds)
            return
        dt = 1.0 / self.rate_hz
        with self._guard("holding the arms"):
            wd = Watchdog(self.options.watchdog_timeout, lambda e: self._stop_all(), clock=self.clock)
            with wd:
                t0 = self.clock()
                k = 0
                while self.clock() - t0 < seconds:
                    for side, q in held.items():
                        self._send(self._limbs[side], wd, self.robot.arm(side).joints, q, "holding")
                    k += 1
                    wait = min(t0 + k * dt, t0 + seconds) - self.clock()
                    if wait > 0:
                        self.sleep(wait)

    def tcp_pose(self, arm: str) -> np.ndarray:
        """``T_base_tcp`` from Baxter's endpoint state (its endpoint is the gripper's TCP frame)."""
        pose = self._limb(arm).endpoint_pose()
        try:
            p, q = pose["position"], pose["orientation"]
            quat = np.array([q.x, q.y, q.z, q.w], dtype=float)
            return tf.from_pos_quat(_xyz(p), quat / np.linalg.norm(quat))
        except (KeyError, AttributeError, ValueError, ZeroDivisionError) as exc:
            raise DriverError(f"the robot reported an invalid endpoint pose {pose!r}: {exc}") from None

    # ------------------------------------------------------------------ gripper
    def _gripper(self, arm: str):
        self._require()
        return self._grippers[self.robot.arm(arm).side]

    def gripper_calibrate(self, arm: str) -> None:
        g = self._gripper(arm)
        with self._guard(f"calibrating the {arm} gripper"):
            g.calibrate(block=True, timeout=self.options.gripper_timeout)
            if _uncalibrated(g):
                raise DriverError(f"the {arm} gripper did not calibrate within "
                                  f"{self.options.gripper_timeout} s")

    def _gripper_done(self, g, arm: str, done, what: str) -> None:
        """Act on what a blocking SDK gripper command returned: False when the gripper is not
        calibrated (it did not move) or the motion did not finish within the timeout."""
        if done is not False:
            return
        if _uncalibrated(g):
            raise DriverError(f"the {arm} gripper did not {what}: it is not calibrated (gripper_calibrate)")
        raise DriverError(f"the {arm} gripper did not {what} within {self.options.gripper_timeout} s")

    def gripper_open(self, arm: str) -> None:
        """Open fully; a gripper that does not open (uncalibrated, timed out) is a fault: the
        executive must not descend with closed fingers."""
        g = self._gripper(arm)
        with self._guard(f"opening the {arm} gripper"):
            self._gripper_done(g, arm, g.open(block=True, timeout=self.options.gripper_timeout), "open")

    def gripper_close(self, arm: str, force: float | None = None) -> None:
        """Close with at most ``force`` N per finger, sent to Baxter as a percentage of the
        gripper's force limit (moving force and holding force)."""
        g = self._gripper(arm)
        f = self._grip_force(arm, force)
        pct = 100.0 * f / self.robot.arm(arm).gripper.force_limit
        with self._guard(f"closing the {arm} gripper"):
            g.set_moving_force(pct)
            g.set_holding_force(self.options.holding_force or pct)
            done = g.close(block=True, timeout=self.options.gripper_timeout)
            if done is False and not _uncalibrated(g):
                # Still moving at the timeout (e.g. squeezing something soft): whether it holds
                # is for gripper_is_holding to say, not a fault.
                log.warning("the %s gripper had not finished closing after %s s", arm,
                            self.options.gripper_timeout)
            else:
                self._gripper_done(g, arm, done, "close")

    def gripper_command(self, arm: str, opening: float) -> None:
        """Move the fingers to a pad gap of ``opening`` (m), clipped to the gripper's range."""
        g = self._gripper(arm)
        cfg = self.robot.arm(arm).gripper
        if not np.isfinite(opening):
            raise safety.SafetyError(f"gripper opening {opening!r} m must be finite")
        pct = float(np.clip(100.0 * (opening - cfg.gap_closed) / (cfg.gap_open - cfg.gap_closed), 0, 100))
        with self._guard(f"moving the {arm} gripper"):
            self._gripper_done(g, arm, g.command_position(pct, block=True, timeout=self.options.gripper_timeout),
                               f"move to {opening * 1e3:.1f} mm")

    def gripper_opening(self, arm: str) -> float:
        """Pad gap (m) from Baxter's gripper position (0 closed .. 100 open)."""
        cfg = self.robot.arm(arm).gripper
        pos = float(np.clip(self._gripper(arm).position(), 0.0, 100.0))
        return cfg.gap_closed + (cfg.gap_open - cfg.gap_closed) * pos / 100.0

    def gripper_force(self, arm: str) -> float:
        """Force the fingers apply, percent of the gripper's maximum (Baxter's ``force()``)."""
        return float(self._gripper(arm).force())

    def gripper_is_holding(self, arm: str) -> bool:
        """Not fully closed (1.5 mm above the closed gap, as in the twin) and squeezing with more
        than ``holding_force_threshold`` percent force."""
        cfg = self.robot.arm(arm).gripper
        return (self.gripper_opening(arm) > cfg.gap_closed + 0.0015
                and self.gripper_force(arm) > self.options.holding_force_threshold)

    # ------------------------------------------------------------------ camera
    def capture(self) -> RGBDFrame:
        self._require()
        if self.camera is None:
            raise DriverError("no camera is configured for the baxter driver (camera type 'none')")
        return self.camera.capture()


def _uncalibrated(gripper) -> bool:
    """The SDK gripper says it is not calibrated (older SDKs without ``calibrated()`` say nothing)."""
    return hasattr(gripper, "calibrated") and not gripper.calibrated()


@contextlib.contextmanager
def _logged(what: str):
    """Do a clean-up step; log its failure instead of masking the error that caused the clean-up."""
    try:
        yield
    except Exception as exc:  # noqa: BLE001 - clean-up must go on
        log.error("%s failed: %s: %s", what, type(exc).__name__, exc)
