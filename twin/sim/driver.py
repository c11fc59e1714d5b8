"""The simulated Baxter: the driver interface implemented on a ``twin.sim.world.World``.

A PyBullet failure in any of its verbs (``pybullet.error``: the world's client disconnected, a
body gone) comes out as ``DriverError``, as a real robot's fault does.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from twin import bullet, safety
from twin.camera import DepthArtefacts, RGBDFrame
from twin.sim.camera import SimCamera
from twin.config import ConfigError, SetupConfig
from twin.drivers.base import FORWARDED_VERBS, SETTLE_TOLERANCE, Driver, DriverError, ExecutionResult
from twin.fidelity import Fidelity, ForceGuard, GuardSettings, Sag, TouchWrench, WrenchNoise, WrenchSensor
from twin.ik import Kinematics
from twin.outcomes import Contact
from twin.sim.world import World
from twin.trajectory import JointTrajectory


def camera_for_setup(setup: SetupConfig, world: World, *, noise: bool | None = None,
                     rng: np.random.Generator | None = None) -> SimCamera:
    """The setup's D435 in ``world`` (``twin.sim.world.World``), as the twin's driver renders it:
    at the true mount (``SetupConfig.true_extrinsics``) with its housing (added to the world if
    it has none), the robot's links out of view left out and the frames drawn without the robot
    where it cannot change them (not in a GUI world: it would flicker), and the D435's invalid
    pixels and depth steps where the fidelity has them.  The driver, the emulator's camera and
    the scene viewer all see through it.

    Args:
        setup: a ``twin.config.SetupConfig``.
        noise: whether frames are noisy (the artefacts come with the noise); default the setup's
            ``camera: noise``.  Pass it on to ``SimCamera.render``.
        rng: the generator of the noise (default seeded 0; the driver passes its world's at capture).
    """
    noise = setup.camera.noise if noise is None else noise
    intr, depth_noise = setup.intrinsics()
    if setup.fidelity.camera_artefacts:
        # the D435's invalid pixels and depth steps come from its artefact model instead
        depth_noise = dataclasses.replace(depth_noise, edge_dropout=0.0, quantisation=0.0)
    T_base_camera = setup.true_extrinsics().matrix
    cam = SimCamera(world.client, intr, world.T_world_base, T_base_camera, depth_noise, rng=rng)
    if not world.gui:
        cam.hide_unseen(world.robot, world.visual_bounds)
        if world.scene.robotless_picture:
            from twin.sim.picture import RobotlessPicture

            cam.use_picture(RobotlessPicture(world))
    if world.camera_body is None:           # the camera's housing: in the arm's way, or measured only
        world.add_camera_body(T_base_camera, collide=setup.camera.housing)
    if setup.fidelity.camera_artefacts and noise:
        cam.artefacts = DepthArtefacts.d435()
    return cam


class SimBaxter(Driver):
    """Baxter in the twin.  Setpoints are applied as PyBullet position targets (with the
    trajectory's velocities as feed-forward) and the physics advances by the setpoint period,
    so streaming 100 Hz setpoints takes 10 ms of simulated time each.

    Args:
        world: the scene holding the robot.
        camera: the simulated D435.
        noise: add depth noise to captured frames.
        T_base_camera: the calibration captured frames report (4x4, m), when it differs from
            the pose the camera renders from (a hand-eye result); default the render pose.
        fidelity: how much of Baxter as it is the twin plays (``twin.fidelity``): with a wrench
            model the guards read the wrench Baxter would publish; with a gripper model the
            fingers are coupled; with an arm model the joints lag their commands and report
            noisy positions.  Default ideal (the exact contact force, every physics step).
        guard: how a guarded move reads a modelled wrench.
    """

    def __init__(self, world: World, camera: SimCamera, speed_scale: float = 1.0,
                 workspace: safety.Workspace | None = safety.DEFAULT_WORKSPACE, noise: bool = True,
                 kinematics: dict | None = None, T_base_camera: np.ndarray | None = None,
                 fidelity: Fidelity | None = None, guard: GuardSettings = GuardSettings()):
        super().__init__(world.robot_config, speed_scale, workspace, kinematics)
        self.world = world
        self.camera = camera
        self.noise = noise
        self.fidelity = fidelity if fidelity is not None else Fidelity.ideal()
        self.guard_settings = guard
        f = self.fidelity
        self._sensors = ({side: WrenchSensor(f.wrench, lambda: self.world.rng) for side in self.robot.arms}
                         if f.wrench is not None else {})
        self._noise: dict[str, WrenchNoise] = {}
        self._reference: dict[str, np.ndarray] = {}     # the lagged joint reference per arm (arm model)
        self._sag_now: dict[str, np.ndarray] = {}       # rad, the sag under the arm's own weight now
        if f.gripper is not None and f.gripper.coupled:
            for side in self.robot.arms:
                world.couple_fingers(side, f.gripper.coupling_force)
        if f.contact is not None:
            world.set_contact_model(f.contact)
        self.T_base_camera = None if T_base_camera is None else np.asarray(T_base_camera, dtype=float)
        #: m, the closest any executed setpoint brought an arm link to the camera's housing
        #: (``World.camera_body``; inf: none within ``CAMERA_WATCH_DISTANCE``).  Twin only.
        self.camera_clearance = np.inf

    is_twin = True

    @classmethod
    @bullet.errors_as(DriverError)
    def from_setup(cls, setup: SetupConfig, *, world: World) -> "SimBaxter":
        """Build from a setup file's settings on ``world`` (the twin; its owner closes it).
        Captured frames draw their depth noise from ``world.rng``."""
        # A key the twin does not read would otherwise be ignored without a word (a typo).
        if setup.driver.options:
            raise ConfigError(f"{setup.source}: driver: unknown keys {sorted(setup.driver.options)} for the sim "
                              "driver; it reads type, arm, speed_scale and rate_hz")
        if setup.camera.type != "sim":
            raise ConfigError(f"{setup.source}: camera: the sim driver renders its own camera: type must be "
                              f"'sim', got {setup.camera.type!r}")
        if setup.camera.options:
            raise ConfigError(f"{setup.source}: camera: unknown keys {sorted(setup.camera.options)} for the sim "
                              "camera; it reads type, intrinsics, extrinsics, true_extrinsics, noise and housing")
        cam = camera_for_setup(setup, world)      # renders from the true mount; frames report the calibration
        return cls(world, cam, speed_scale=setup.driver.speed_scale, workspace=setup.workspace,
                   noise=setup.camera.noise, T_base_camera=setup.extrinsics().matrix,
                   fidelity=setup.fidelity)

    # ------------------------------------------------------------------ lifecycle
    def _connect(self):
        if not self.kinematics:
            self.kinematics = {side: Kinematics(self.robot, side) for side in self.robot.arms}
        for side in self.robot.arms:
            self.stop(side)
        for side in self._sensors:
            self._noise[side] = self._measure_noise(side)

    #: s the arm stands still at connect while the wrench's noise is measured
    NOISE_WINDOW = 0.5

    def _measure_noise(self, arm: str) -> WrenchNoise:
        """The wrench's noise standing still (``wrench_noise``), as ``twin.wrenchcheck`` measures
        it on the robot."""
        readings = []
        for _ in range(int(round(self.NOISE_WINDOW / self.world.scene.time_step))):
            self.world.step()
            if self._sense(arm):
                readings.append(self._sensors[arm].on_arm(self._sensors[arm].latest))
        return WrenchNoise.of(readings, averaged=self.guard_settings.average_samples,
                              bias_averaged=self.guard_settings.bias_samples)

    def wrench_noise(self, arm: str) -> WrenchNoise:
        """Measured at connect with a wrench model; exactly zero in the ideal twin."""
        return self._noise.get(arm) or WrenchNoise(0.0, 0.0, 0)

    # ------------------------------------------------------------------ the e-stop input
    _estop_at: float | None = None       # s of the world's clock: when the e-stop is pressed
    estopped = False                     # pressed: the arms held where they were, commands refused

    def press_estop(self, after: float = 0.0) -> None:
        """The twin's e-stop button, pressed ``after`` s of physics from now (0: at once; a
        motion under way is stopped where it is, as Baxter's e-stop stops it).  Until
        ``release_estop``, every arm is held and a trajectory is refused (``DriverError``)."""
        if not (math.isfinite(after) and after >= 0):
            raise ValueError(f"press_estop: after must be a finite number of seconds >= 0, got {after!r}")
        self._estop_at = self.world.time + after
        if after == 0:
            self._check_estop()

    def release_estop(self) -> None:
        """Release the e-stop: the arms take commands again from where they stand."""
        self._estop_at, self.estopped = None, False

    def _check_estop(self) -> bool:
        """Whether the e-stop is pressed now (pressing it, holding the arms, when its time came)."""
        if not self.estopped and self._estop_at is not None and self.world.time >= self._estop_at - 1e-9:
            self.estopped = True
            for side in self.robot.arms:
                self._hold_still(side, self._true_q(side))
        return self.estopped

    def _refuse_when_estopped(self) -> None:
        if self._check_estop():
            raise DriverError("the e-stop is pressed: the arm takes no commands until it is released "
                              "(release_estop)")

    def _refuse_welded(self, arm: str) -> None:
        """Refuse to move an arm, or its gripper, that the twin welded where it is parked
        (``World.welded``)."""
        cfg = self.robot.arm(arm)
        if self.world.welded and not self.world.welded.keys().isdisjoint(cfg.joints + cfg.gripper.joints):
            raise DriverError(
                f"the twin's {arm} arm is welded where it is parked: this twin commands the "
                f"{self.robot.default_arm} arm alone (scene.weld_parked); set scene.weld_parked: false in "
                "the setup file to command both arms")

    def _disconnect(self):
        for side in self.robot.arms:
            self.stop(side)

    # ------------------------------------------------------------------ arm
    #: s, how often the robot publishes its joint states (each read in between gives the same)
    JOINT_STATE_PERIOD = 0.01

    def joint_positions(self, arm: str) -> np.ndarray:
        q = self._true_q(arm)
        a = self.fidelity.arm
        if a is not None and a.joint_noise > 0:
            # the encoders' noise, one draw per joint-state message (100 Hz), as the robot reads it
            tick = int(self.world.time / self.JOINT_STATE_PERIOD + 1e-9)
            noise = getattr(self, "_joint_noise", {})
            if noise.get(arm, (None,))[0] != tick:
                noise[arm] = (tick, self.world.rng.normal(0.0, a.joint_noise, q.shape))
                self._joint_noise = noise
            q = q + noise[arm][1]
        return q

    def joint_velocities(self, arm: str) -> np.ndarray:
        return self.world.joint_states(self.robot.arm(arm).joints)[1]

    def _true_q(self, arm: str) -> np.ndarray:
        return self.world.joint_states(self.robot.arm(arm).joints)[0]

    def _finger_links(self, arm: str) -> set[int]:
        cfg, w = self.robot.arm(arm), self.world
        fingers = {w.joint_index[j] for j in cfg.gripper.joints}
        return fingers | {w.link_index[n] for n in w.link_index
                          if n.startswith(cfg.gripper.joints[0][:2]) and n.endswith("_tip")}

    def _estopped_result(self, sent: int, dt: float, err: float, collisions, peak: float) -> ExecutionResult:
        return ExecutionResult(False, sent * dt, sent, err, sorted(collisions, key=str),
                               f"e-stop pressed after {sent} setpoints: the arm is held where it was",
                               peak_force=peak)

    def execute_trajectory(self, arm: str, trajectory: JointTrajectory, *,
                           stop_force: float | None = None) -> ExecutionResult:
        """``Driver.execute_trajectory``; an arm welded where it is parked (``World.welded``) is
        refused first, before the checks, whose refusals (the parked arm is outside the
        workspace) would not say why."""
        self._refuse_welded(arm)
        return super().execute_trajectory(arm, trajectory, stop_force=stop_force)

    def _stream(self, arm, setpoints, dt, stop_force=None, rebias_at=0) -> ExecutionResult:
        self._refuse_when_estopped()
        if arm in self._sensors:
            return self._stream_read(arm, setpoints, dt, stop_force, rebias_at)
        n_sub = max(int(round(dt / self.world.scene.time_step)), 1)
        fingers = self._finger_links(arm)
        collisions: set[Contact] = set()
        err, peak, sent = 0.0, 0.0, 0
        guarded = stop_force is not None
        # The arm's last pose without contact, where a guarded stop goes back to (only a guarded
        # move needs it).
        q_free = self._true_q(arm) if guarded else None
        for sp in setpoints:
            self._command(arm, sp.positions, sp.velocities)
            sent += 1
            for _ in range(n_sub):
                self._physics_step(arm)
                if self.estopped:
                    return self._estopped_result(sent, dt, err, collisions, peak)
                q_now = None                   # the joints read after this physics step
                f = self.contact_force(arm)
                peak = max(peak, f)
                if f == 0.0 and guarded:
                    q_free = q_now = self._true_q(arm)
                if guarded and f > stop_force:
                    collisions |= self._unexpected_contacts(fingers)
                    touched = ", ".join(sorted(self._touching(arm)))
                    wrench = self.contact_wrench(arm)
                    peak = max(peak, self._halt(arm, q_free))
                    return ExecutionResult(False, sent * dt, sent, err, sorted(collisions, key=str),
                                           f"stopped by contact: {f:.1f} N > {stop_force:g} N ({touched})",
                                           stopped_by_contact=True, peak_force=peak,
                                           contact_wrench=tuple(float(x) for x in wrench))
            if q_now is None:
                q_now = self._true_q(arm)
            err = max(err, float(np.max(np.abs(q_now - sp.positions))))
            collisions |= self._unexpected_contacts(fingers)
            self._watch_camera(arm)
        return ExecutionResult(True, len(setpoints) * dt, len(setpoints), err, sorted(collisions, key=str),
                               peak_force=peak)

    def _stream_read(self, arm, setpoints, dt, stop_force, rebias_at) -> ExecutionResult:
        """``_stream`` with the guard reading the wrench Baxter publishes (``twin.fidelity``):
        its bias taken at the start and again at ``rebias_at``, a stop on ``GuardSettings.samples``
        readings in a row over the limit, the touch's wrench averaged with the arm held still.
        With an arm model the last setpoint is held, as Baxter's driver holds it, until the arm
        tracks it within ``SETTLE_TOLERANCE`` (at most ``_settling``'s three time constants)."""
        n_sub = max(int(round(dt / self.world.scene.time_step)), 1)
        fingers = self._finger_links(arm)
        collisions: set[Contact] = set()
        err, sent = 0.0, 0
        guarded = stop_force is not None
        guard, sensor = ForceGuard(stop_force, self.guard_settings), self._sensors[arm]
        guard.start(self._at_rest_readings(arm))
        q_free = self._true_q(arm) if guarded else None
        todo = list(setpoints) + self._settling(arm, setpoints, dt)
        n_planned, settled = len(setpoints), False
        for i, sp in enumerate(todo):
            if i >= n_planned and settled:
                break
            if i == rebias_at and i > 0:
                guard.rebias()
            self._command(arm, sp.positions, sp.velocities)
            sent += 1
            for _ in range(n_sub):
                self._physics_step(arm)
                if self.estopped:
                    return self._estopped_result(min(sent, len(setpoints)), dt, err, collisions, guard.peak)
                q = None                       # the joints after this step, read once where needed
                if guarded and self.contact_force(arm) == 0.0:
                    q_free = q = self._true_q(arm)
                if q is None and sensor.due(self.world.time):
                    q = self._true_q(arm)
                if not self._sense(arm, q):
                    continue
                if guard.feed(sensor.on_arm(sensor.latest)) and guarded:
                    collisions |= self._unexpected_contacts(fingers)
                    touched = ", ".join(sorted(self._touching(arm))) or "nothing the twin sees"
                    level = guard.peak
                    # Stopped where it is, as the robot stops, the wrench read standing at the
                    # touch (pressing at about the guard's force), then (the twin's stand-in for a
                    # compliant arm that gives way) off the contact to the last pose without it.
                    self._hold_still(arm, self._true_q(arm))
                    touch = self._still_wrench(arm, guard)
                    self._halt(arm, q_free, guard)
                    n = min(sent, len(setpoints))
                    return ExecutionResult(False, n * dt, n, err, sorted(collisions, key=str),
                                           f"stopped by contact: {level:.1f} N > {stop_force:g} N ({touched})",
                                           stopped_by_contact=True, peak_force=guard.peak,
                                           contact_wrench=tuple(float(x) for x in touch.wrench),
                                           contact_readings=touch.readings)
            q = self._true_q(arm) if q is None else q
            off = float(np.max(np.abs(q - sp.positions)))
            if i < n_planned:
                err = max(err, off)
            settled = i >= n_planned - 1 and off <= SETTLE_TOLERANCE
            collisions |= self._unexpected_contacts(fingers)
            self._watch_camera(arm)
        return ExecutionResult(True, len(setpoints) * dt, len(setpoints), err, sorted(collisions, key=str),
                               peak_force=guard.peak)

    def _settling(self, arm: str, setpoints, dt: float) -> list:
        """Setpoints holding the last one while a lagging arm (the arm model) settles onto it:
        three time constants."""
        a = self.fidelity.arm
        if a is None or a.lag <= 0 or not setpoints:
            return []
        last = setpoints[-1]
        hold = safety.SafeCommand(last.names, last.positions, np.zeros_like(last.positions))
        return [hold] * int(np.ceil(3 * a.lag / dt))

    def _command(self, arm: str, positions, velocities=None) -> None:
        """The joint command: straight to PyBullet's position control, or, with an arm model,
        into the lagging reference that ``_physics_step`` moves on."""
        cfg = self.robot.arm(arm)
        a = self.fidelity.arm
        if a is None or a.lag <= 0:
            self.world.hold_joints(cfg.joints, positions, cfg.max_effort,
                                   velocities=velocities if velocities is not None else None)
            return
        self._target = getattr(self, "_target", {})
        self._target[arm] = np.asarray(positions, dtype=float)
        if arm not in self._reference:
            self._reference[arm] = self._true_q(arm)
        self._sag_now[arm] = self._sag(arm, self._target[arm])

    def _sag(self, arm: str, q: np.ndarray) -> np.ndarray:
        """rad the arm settles away from a command ``q`` under its own weight (the arm model)."""
        sags = self.__dict__.setdefault("_sags", {})
        if arm not in sags:
            joints = self.robot.arm(arm).joints
            sags[arm] = Sag(self.fidelity.arm, lambda q: self.world.gravity_torques(joints, q))
        return sags[arm](q)

    def _ratio(self) -> float:
        """The position-mode speed ratio (the arm model's, or the real driver's default)."""
        a = self.fidelity.arm
        return a.speed_ratio if a.speed_ratio is not None else min(1.0, 1.5 * self.speed_scale)

    def _physics_step(self, arm: str | None = None) -> None:
        """One physics step; with an arm model each arm's reference first moves toward its
        command (first order, time constant ``ArmModel.lag``); an e-stop pressed for this moment
        takes effect (``press_estop``)."""
        a = self.fidelity.arm
        if a is not None and a.lag > 0:
            h = self.world.scene.time_step
            gain = h / (a.lag + h)
            for side, target in getattr(self, "_target", {}).items():
                r = self._reference[side]
                d = target - r
                if abs(d).max() < 1e-7:
                    continue
                joints, cap, effort = self._lag_limits(side, h)
                new = r + np.minimum(np.maximum(gain * d, -cap), cap)
                self._reference[side] = new
                self.world.hold_joints(joints, new + self._sag_now.get(side, 0.0), effort, velocities=(new - r) / h)
        self.world.step()
        if self._estop_at is not None:
            self._check_estop()                # the e-stop's press, when its time has come

    def _lag_limits(self, side: str, h: float) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
        """An arm's joints, the most its reference moves in one step of ``h`` s (Baxter's speed
        ratio of the velocity limits) and its efforts: computed once per speed ratio (every
        physics step reads them)."""
        ratio = self._ratio()
        cache = self.__dict__.setdefault("_lag_limits_of", {})
        key = (side, ratio, h)
        if key not in cache:
            cfg = self.robot.arm(side)
            cache[key] = (tuple(cfg.joints), ratio * cfg.max_velocity * h, cfg.max_effort)
        return cache[key]

    def _at_rest_readings(self, arm: str) -> list[np.ndarray]:
        """The wrench's last few readings (as the force on the arm) if they are fresh, for a
        guard's bias at the start of a move; none where they are stale (the move then takes its
        bias from its own first readings)."""
        s = self._sensors[arm]
        fresh = [r for r in s.recent if self.world.time - r.stamp <= self.guard_settings.max_age + s.model.delay
                 + 5 * s.model.period]
        return [s.on_arm(r) for r in fresh]

    def _sense(self, arm: str, q: np.ndarray | None = None) -> bool:
        """Let the wrench model take a reading if one is due (``q``: the arm's joints now, if
        read already); True when a new one is out."""
        s = self._sensors[arm]
        if not s.due(self.world.time):
            return False
        return s.update(self.world.time, self.contact_wrench(arm), self._true_q(arm) if q is None else q)

    def _still_wrench(self, arm: str, guard: ForceGuard) -> TouchWrench:
        """The contact's wrench: ``average_samples`` readings with the arm held still and the
        ones that pressed before the stop, less the guard's bias (``ForceGuard.touch``)."""
        sensor, readings = self._sensors[arm], []
        limit = 4 * self.guard_settings.average_samples * int(round(1 / (sensor.model.rate_hz * self.world.scene.time_step)) or 1)
        for _ in range(limit):
            self.world.step()
            if self._sense(arm):
                readings.append(sensor.on_arm(sensor.latest))
                if len(readings) >= self.guard_settings.average_samples:
                    break
        return guard.touch(readings)

    #: m, clearances to the camera's housing up to this are tracked (``camera_clearance``).
    CAMERA_WATCH_DISTANCE = 0.5

    def _watch_camera(self, arm: str) -> None:
        w = self.world
        if w.camera_body is None:
            return
        links = self._arm_links(arm)
        # only points nearer than the smallest clearance so far can change it: asked for those
        # alone, PyBullet tests fewer of the arm's links
        near = min(self.CAMERA_WATCH_DISTANCE, self.camera_clearance)
        for p in w.client.getClosestPoints(w.robot, w.camera_body, near):
            if p[3] in links:
                self.camera_clearance = min(self.camera_clearance, float(p[8]))

    #: s of physics the arm is given to come to rest after a guarded stop (its peak force counts).
    HALT_TIME = 0.05

    def _halt(self, arm: str, q_back: np.ndarray | None = None, guard: ForceGuard | None = None) -> float:
        """Stop ``arm`` (at ``q_back``, its last pose before the contact, where given: a
        position-controlled arm held where it is would keep pressing) and let it come to rest;
        the largest contact force (N) meanwhile (with ``guard``: as read, fed to it)."""
        if q_back is None:
            self.stop(arm)
        else:
            self._hold_still(arm, q_back)
        peak = 0.0
        for _ in range(max(int(round(self.HALT_TIME / self.world.scene.time_step)), 1)):
            self.world.step()
            if guard is None:
                peak = max(peak, self.contact_force(arm))
            elif self._sense(arm):
                guard.feed(self._sensors[arm].on_arm(self._sensors[arm].latest))
                peak = guard.peak
        return peak

    def _hold_still(self, arm: str, q: np.ndarray) -> None:
        """Hold ``arm`` at ``q`` now (a stop: the lagging reference, if any, jumps to the command
        that keeps the sagging arm at ``q``)."""
        cfg = self.robot.arm(arm)
        self.world.hold_joints(cfg.joints, q, cfg.max_effort, velocities=[0.0] * 7)
        if arm in self._reference:
            sag = self._sag(arm, q)
            self._sag_now[arm] = sag
            self._reference[arm] = np.asarray(q, dtype=float) - sag
            self._target[arm] = self._reference[arm].copy()

    def _touching(self, arm: str) -> set[str]:
        """"link->other" for every contact of the arm with the scene now."""
        w, links = self.world, self._arm_links(arm)
        names = {i: n for n, i in w.link_index.items()}
        out = set()
        for cp in w.client.getContactPoints(bodyA=w.robot):
            if cp[3] in links and cp[2] not in (w.robot, w.floor):
                other = "table" if cp[2] == w.table else "camera" if cp[2] == w.camera_body else w.object_name(cp[2])
                out.add(f"{names.get(cp[3], cp[3])}->{other}")
        return out

    def contact_force(self, arm: str) -> float:
        """The contact force (N) of ``arm``'s links and fingers on the scene (the table, objects,
        the camera), as a wrist force sensor would feel it (twin only).

        The normal forces are summed as vectors per body touched, and their magnitudes added
        over the bodies: fingers squeezing an object press it from both sides and cancel, while
        a gripper pressing down on an object's top or on the table adds up.
        """
        w = self.world
        arm_links = self._arm_links(arm)
        per_body: dict[int, np.ndarray] = {}
        for cp in w.client.getContactPoints(bodyA=w.robot):
            other, link = cp[2], cp[3]
            if other in (w.robot, w.floor) or link not in arm_links:
                continue
            # contactNormalOnB points from B to A: the force on the robot (A) along it.
            f = cp[9] * np.asarray(cp[7])
            per_body[other] = per_body.get(other, 0.0) + f
        return float(sum(np.linalg.norm(f) for f in per_body.values()))

    def contact_wrench(self, arm: str) -> np.ndarray:
        """The scene's force (N) and torque about the TCP (N m) on ``arm``'s links and fingers,
        base frame, (6,): what a wrist force-torque sensor would read (twin only)."""
        w = self.world
        contacts = w.arm_contacts(self._arm_links(arm))
        if not contacts:
            return np.zeros(6)              # nothing touches the arm (most of the time): no need to sum
        # read right after a physics step (the wrench model's readings, a guarded stop)
        tcp = w.link_position(self.robot.arm(arm).tcp_link)
        f, t = w.contact_wrench(self._arm_links(arm), tcp, contacts)
        return np.concatenate([f, t])

    def _arm_links(self, arm: str) -> frozenset[int]:
        """The links ``arm``'s joints move (from its first joint down to the finger tips)."""
        cache = self.__dict__.setdefault("_arm_links_of", {})
        if arm not in cache:
            cache[arm] = self._links_below(self.robot.arm(arm).joints[0])
        return cache[arm]

    def _links_below(self, joint: str) -> frozenset[int]:
        w = self.world
        root = w.joint_index[joint]
        parents = {i: w.client.getJointInfo(w.robot, i)[16] for i in range(w.client.getNumJoints(w.robot))}

        def below(link):
            while link != -1:
                if link == root:
                    return True
                link = parents[link]
            return False

        return frozenset(i for i in parents if below(i))

    def _unexpected_contacts(self, finger_links: set[int]) -> set[Contact]:
        """Contacts of the arm with the table or objects, other than fingers touching objects."""
        w = self.world
        out = set()
        for cp in w.client.getContactPoints(bodyA=w.robot):
            other, link = cp[2], cp[3]
            if other == w.robot or other == w.floor:
                continue
            if link in finger_links and other != w.table:
                continue
            lname = next((n for n, i in w.link_index.items() if i == link), str(link))
            oname = ("table" if other == w.table else "camera" if other == w.camera_body
                     else (w.object_name(other) or f"body{other}"))
            out.add(Contact(lname, oname, link in self._all_finger_links))
        return out

    @functools.cached_property
    def _all_finger_links(self) -> frozenset[int]:
        """Both arms' finger links: the links the gripper's finger joints move, and their tips."""
        w = self.world
        fingers = {w.joint_index[j] for side in self.robot.arms for j in self.robot.arm(side).gripper.joints}
        tips = {i for i in range(w.client.getNumJoints(w.robot)) if w.client.getJointInfo(w.robot, i)[16] in fingers}
        return frozenset(fingers | tips)

    def stop(self, arm: str | None = None) -> None:
        for side in ([arm] if arm else list(self.robot.arms)):
            self._hold_still(side, self._true_q(side))

    def wait(self, seconds: float) -> None:
        self._require()
        steps = int(round(max(seconds, 0.0) / self.world.scene.time_step))
        if not self._sensors and not self._reference:
            self.world.step(steps)
            return
        for _ in range(steps):          # the sensors and the lagging arms go on meanwhile
            self._physics_step()
            for side in self._sensors:
                self._sense(side)

    def tcp_pose(self, arm: str) -> np.ndarray:
        a = self.fidelity.arm
        if a is not None and a.joint_noise > 0 and self.kinematics.get(arm) is not None:
            # as the robot computes its endpoint: from the joints it reads
            return self.kinematics[arm].fk(self.joint_positions(arm))
        return self.world.link_pose(self.robot.arm(arm).tcp_link)

    # ------------------------------------------------------------------ gripper
    def _finger_travel(self, arm) -> float:
        q, _ = self.world.joint_states(self.robot.arm(arm).gripper.joints)
        return float((q[0] - q[1]) / 2.0)

    def _drive_fingers(self, arm, travel: float, force: float, max_time: float = 1.0,
                       stop_force: float | None = None) -> bool:
        """Drive the fingers to ``travel`` until they stop; True if ``stop_force`` stopped them.

        The guard holds until the fingers grip (both touch one object), as on the robot, whose
        close ends when the gripper reports ``gripping``: from then on the force is the grasp's
        own squeeze, which on a rounded object wedges the wrist with up to twice the grip force
        (set1's rubber duck: ~25-30 N) without pushing the scene anywhere."""
        g = self.robot.arm(arm).gripper
        self._refuse_welded(arm)
        forces = self._finger_forces(force)
        self.world.hold_joints(g.joints, [travel, g.mimic.multiplier * travel], forces)
        steps = int(max_time / self.world.scene.time_step)
        last = self._finger_travel(arm)
        guard = None
        if stop_force is not None and arm in self._sensors:
            guard = ForceGuard(stop_force, self.guard_settings)
            guard.start(self._at_rest_readings(arm))
        for i in range(steps):
            self.world.step()
            if guard is not None:
                pushed = (self._sense(arm) and guard.feed(self._sensors[arm].on_arm(self._sensors[arm].latest))
                          and self.held_object(arm) is None)
            else:
                pushed = (stop_force is not None and self.contact_force(arm) > stop_force
                          and self.held_object(arm) is None)
            if pushed:
                here = self._finger_travel(arm)
                self.world.hold_joints(g.joints, [here, g.mimic.multiplier * here], forces)
                self.world.step(max(int(round(self.HALT_TIME / self.world.scene.time_step)), 1))
                return True
            if i % 10 == 9:
                now = self._finger_travel(arm)
                if i > 30 and abs(now - last) < 2e-5:
                    break
                last = now
        return False

    def gripper_calibrate(self, arm: str) -> None:
        self._require()
        self.gripper_open(arm)

    def gripper_open(self, arm: str) -> None:
        self._require()
        g = self.robot.arm(arm).gripper
        self._drive_fingers(arm, g.finger_travel, g.force_limit)

    def gripper_close(self, arm: str, force: float | None = None, *, stop_force: float | None = None) -> bool:
        self._require()
        return self._drive_fingers(arm, 0.0, self._grip_force(arm, force), stop_force=stop_force)

    def _finger_forces(self, force: float) -> list[float]:
        """The two finger joints' force limits: the driven finger's alone where the linkage
        couples them (the gripper model), each its own otherwise."""
        g = self.fidelity.gripper
        return [force, 0.0] if g is not None and g.coupled else [force, force]

    def gripper_opening(self, arm: str) -> float:
        g = self.robot.arm(arm).gripper
        travel = self._finger_travel(arm)
        if self.fidelity.gripper is not None:        # as the robot reports it: in its steps
            travel = self.fidelity.gripper.quantise(travel / g.finger_travel) * g.finger_travel
        return g.gap_from_travel(travel)

    def held_object(self, arm: str) -> str | None:
        """Name of the object touched by both fingers, if any (twin only)."""
        w, g = self.world, self.robot.arm(arm).gripper
        touching = []
        for j in g.joints:
            link = w.joint_index[j]
            tip_name = w.client.getJointInfo(w.robot, link)[12].decode() + "_tip"
            links = [link] + ([w.link_index[tip_name]] if tip_name in w.link_index else [])
            bodies = set()
            for li in links:
                bodies |= {cp[2] for cp in w.client.getContactPoints(bodyA=w.robot, linkIndexA=li)}
            touching.append({b for b in bodies if b not in (w.robot, w.table, w.floor)})
        both = touching[0] & touching[1]
        return w.object_name(next(iter(both))) if both else None

    def gripper_is_holding(self, arm: str) -> bool:
        g = self.robot.arm(arm).gripper
        return self.gripper_opening(arm) > g.gap_closed + 0.0015 and self.held_object(arm) is not None

    # ------------------------------------------------------------------ camera
    def capture(self) -> RGBDFrame:
        self._require()
        frame = self.camera.render(noise=self.noise, timestamp=self.world.time, rng=self.world.rng)
        if self.T_base_camera is not None:
            frame.T_base_camera = self.T_base_camera.copy()
        return frame


#: The verbs whose ``pybullet.error`` comes out as ``DriverError``: the whole driver interface
#: (those inherited from ``Driver`` too: ``execute_trajectory`` streams on the world) and the
#: twin's own sensing verbs.  (The arm's kinematics raise their own ``twin.ik.KinematicsError``.)
SIM_VERBS = FORWARDED_VERBS + ("held_object", "contact_force", "contact_wrench", "press_estop", "release_estop")
for _name in SIM_VERBS:
    setattr(SimBaxter, _name, bullet.errors_as(DriverError)(getattr(SimBaxter, _name)))
del _name
