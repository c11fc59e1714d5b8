"""Baxter's electric gripper as the robot runs it, on the twin's fingers: the state machine
behind ``/robot/end_effector/<arm>_gripper/{state,command}`` (no ROS here; the emulator
publishes ``GripperState`` and hands commands to ``ElectricGripper.command``).

Positions are percent of the stroke (0 closed, 100 open), forces percent of the finger's
maximal force; every command is acknowledged by echoing its sender and sequence (or 0:
``ack_zero``).  An error (``fault``) is cleared only by ``reset``.
"""
from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass

import numpy as np

from twin.config import ArmConfig
from twin.sim.world import World

log = logging.getLogger(__name__)

#: The electric gripper's hardware id the state reports (commands must carry it).
GRIPPER_ID = 65664

#: Finger speed at ``velocity`` 100 % (m/s per finger); the full stroke takes ~0.5 s at 50 %.
MAX_FINGER_SPEED = 0.08

CALIBRATION_TIME = 1.0  # s the calibration moves the fingers
CONTACT_MEMORY = 0.1    # s a finger contact counts after it was last seen
SLIP_TRAVEL = 0.003     # m the fingers close past the grip before the object counts as lost


@dataclass
class GripperState:
    """What ``EndEffectorState`` carries (flags 0 false, 1 true, 2 unknown)."""

    enabled: int = 1
    calibrated: int = 0
    ready: int = 0
    moving: int = 0
    gripping: int = 0
    missed: int = 0
    error: int = 0
    reverse: int = 0
    position: float = 0.0            # percent of the stroke, 0 closed
    force: float = 0.0               # percent of the maximal force
    state: str = ""                  # JSON of the settings, as the robot's
    command: str = ""                # the last command's name
    command_sender: str = ""
    command_sequence: int = 0


@dataclass
class GripperSettings:
    """``configure`` parameters, percent (the robot's defaults)."""

    velocity: float = 50.0
    moving_force: float = 40.0
    holding_force: float = 30.0
    dead_zone: float = 5.0


@dataclass
class _Motion:
    target: float                    # percent
    closing: bool
    stalled_for: float = 0.0         # s
    calibrating: float | None = None  # s left of a calibration, else None


class ElectricGripper:
    """One arm's electric gripper on ``world``'s finger joints.

    Args:
        world: the twin holding the robot (its physics is stepped by the caller).
        arm: the arm's description (finger joints, travel, force limit).
        calibrated: start calibrated (the robot starts uncalibrated).
        error: start in error (cleared by ``reset``).
    """

    #: acknowledge with ``command_sequence`` 0 instead of the command's (a variant the SDK accepts:
    #: baxter_interface gripper.py's ``command`` takes its sequence or 0)
    ack_zero = False

    def __init__(self, world: World, arm: ArmConfig, calibrated: bool = False, error: bool = False):
        self.world, self.arm, self.g = world, arm, arm.gripper
        self.settings = GripperSettings()
        self.s = GripperState(calibrated=int(calibrated), error=int(error))
        self._motion: _Motion | None = None
        self._ref = self._travel()                  # m, the reference the finger servo follows
        self._finger_links = self._links()
        self._seen, self._seen_for = None, math.inf   # the body both fingers touched last, s since
        self._grip_travel = 0.0                       # m, finger travel when the grip closed
        self._refresh()

    # ------------------------------------------------------------------ the fingers
    def _links(self) -> list[set[int]]:
        w, c = self.world, self.world.client
        out = []
        for j in self.g.joints:
            link = w.joint_index[j]
            kids = {i for i in range(c.getNumJoints(w.robot)) if c.getJointInfo(w.robot, i)[16] == link}
            out.append({link} | kids)
        return out

    def _travel(self) -> float:
        q, _ = self.world.joint_states(self.g.joints)
        m = self.g.mimic.multiplier if self.g.mimic else 1.0
        return float((q[0] + q[1] / m) / 2.0)

    #: the gripper model (``twin.fidelity.GripperModel``: coupled fingers, the position in steps);
    #: None: each finger on its own, the position exact
    model = None

    def _percent(self, travel: float) -> float:
        frac = float(np.clip(travel / self.g.finger_travel, 0.0, 1.0))
        if self.model is not None:
            frac = self.model.quantise(frac)
        return 100.0 * frac

    def touching(self) -> tuple[int | None, float]:
        """The body both fingers touch (other than the robot, table, floor), or None, and the
        fingers' total normal force on it (N)."""
        w = self.world
        bodies, force = [], {}
        contacts = w.client.getContactPoints(bodyA=w.robot)
        for links in self._finger_links:
            found = set()
            for cp in contacts:
                if cp[3] in links and cp[2] not in (w.robot, w.table, w.floor):
                    found.add(cp[2])
                    force[cp[2]] = force.get(cp[2], 0.0) + cp[9]
            bodies.append(found)
        both = bodies[0] & bodies[1]
        body = min(both) if both else None
        return body, (force.get(body, 0.0) if body is not None else 0.0)

    def _drive(self, force_percent: float):
        f = self.g.force_limit * force_percent / 100.0
        m = self.g.mimic.multiplier if self.g.mimic else 1.0
        coupled = self.model is not None and self.model.coupled
        self.world.hold_joints(self.g.joints, [self._ref, m * self._ref], [f, 0.0] if coupled else [f, f])

    # ------------------------------------------------------------------ commands
    def command(self, name: str, args: str, sender: str, sequence: int, robot_enabled: bool) -> None:
        """Take one ``EndEffectorCommand`` (its ``id`` already checked); acknowledged at once."""
        s = self.s
        s.command, s.command_sender, s.command_sequence = name, sender, 0 if self.ack_zero else int(sequence)
        try:
            params = json.loads(args) if args.strip() else {}
            if not isinstance(params, dict):
                raise ValueError("args must be a JSON object")
        except ValueError as exc:
            log.warning("gripper %s: %s with bad args %r (%s): ignored", self.arm.tcp_link, name, args, exc)
            return
        if name in ("no_op", "set"):
            return
        if name == "reset":
            s.error, self._motion = 0, None
            self._refresh()
            return
        if name == "configure":
            self._configure(params)
            return
        if name == "clear_calibration":
            s.calibrated, self._motion = 0, None
            self._refresh()
            return
        if s.error:
            log.warning("gripper %s: in error, %r ignored until reset", self.arm.tcp_link, name)
            return
        if not robot_enabled:
            log.warning("gripper %s: the robot is disabled, %r ignored", self.arm.tcp_link, name)
            return
        if name == "calibrate":
            s.calibrated = 0
            self._motion = _Motion(100.0, closing=False, calibrating=CALIBRATION_TIME)
            self._ref = self._travel()
        elif name == "stop":
            self._motion = None
            self._ref = self._travel()
        elif name in ("go", "grip", "release"):
            if not s.calibrated:
                log.warning("gripper %s: %r before calibrate: ignored", self.arm.tcp_link, name)
                return
            target = {"grip": 0.0, "release": 100.0}.get(name, params.get("position"))
            if isinstance(target, bool) or not isinstance(target, (int, float)) or not np.isfinite(target):
                log.warning("gripper %s: go needs a numeric 'position' 0-100, got %r", self.arm.tcp_link, args)
                return
            target = float(np.clip(target, 0.0, 100.0))
            s.gripping, s.missed = 0, 0
            self._motion = _Motion(target, closing=target < s.position)
            self._ref = self._travel()      # the ramp starts where the fingers are (a grip squeezes past them)
        else:
            log.warning("gripper %s: command %r is not one the electric gripper runs: ignored",
                        self.arm.tcp_link, name)
        self._refresh()

    def _configure(self, params: dict):
        for k, v in params.items():
            if not hasattr(self.settings, k):
                log.warning("gripper %s: configure: unknown parameter %r ignored", self.arm.tcp_link, k)
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 100:
                log.warning("gripper %s: configure: %s must be 0-100, got %r", self.arm.tcp_link, k, v)
            else:
                setattr(self.settings, k, float(v))
        self._refresh()

    def fault(self, error: bool) -> None:
        """Inject (or clear) a gripper error: moving fingers stop where they are; a grip keeps
        squeezing with the holding force (the servo keeps its last command).  This is the twin's
        assumption of what the gripper's firmware does: check it on the real gripper
        (docs/real_robot.md)."""
        self.s.error = int(error)
        if error:
            self._motion = None
            if not self.s.gripping:
                self._ref = self._travel()
        self._refresh()

    def halt(self) -> None:
        """The robot was disabled or stopped: the fingers hold where they are."""
        self._motion = None             # an interrupted calibration leaves it uncalibrated
        self._ref = self._travel()
        self._refresh()

    # ------------------------------------------------------------------ time
    def update(self, dt: float) -> None:
        """Advance the state machine by ``dt`` s (before the physics step) and set the finger
        servo's target."""
        s, st, m = self.s, self.settings, self._motion
        travel = self._travel()
        s.position = self._percent(travel)
        body, normal = self.touching()
        if body is not None:
            self._seen, self._seen_for = body, 0.0
        else:
            self._seen_for += dt
        if self._seen_for < CONTACT_MEMORY:
            body = self._seen                       # contacts flicker from step to step
        if m is None:
            force = st.holding_force if s.gripping else st.moving_force
            if s.gripping and (body is None or travel < self._grip_travel - SLIP_TRAVEL):
                s.gripping, s.missed = 0, 1         # it slipped out
            self._drive(force)
            s.force = self._force_percent(normal) if s.gripping else 0.0
            self._refresh()
            return
        target_travel = self.g.finger_travel * m.target / 100.0
        step = MAX_FINGER_SPEED * st.velocity / 100.0 * dt
        self._ref += float(np.clip(target_travel - self._ref, -step, step))
        self._drive(st.moving_force)
        dead = st.dead_zone
        at_target = abs(s.position - m.target) < dead and abs(self._ref - target_travel) < 1e-9
        slow = abs(self._ref - travel) > 1e-3 and abs(self.world.joint_states(self.g.joints[:1])[1][0]) < 2e-3
        m.stalled_for = m.stalled_for + dt if slow else 0.0
        if m.calibrating is not None:
            m.calibrating -= dt
            if m.calibrating <= 0 and at_target:
                s.calibrated = 1
                self._motion = None
        elif m.closing and body is not None and m.stalled_for >= 0.05:
            s.gripping, s.missed, self._motion = 1, 0, None
            self._grip_travel = travel
            self._ref = target_travel               # squeeze with the holding force
        elif at_target or m.stalled_for >= 0.3:
            if m.closing:
                s.gripping, s.missed = (1, 0) if body is not None else (0, 1)
                self._grip_travel = travel
            self._motion = None
        s.force = self._force_percent(normal) if body is not None else 0.0
        self._refresh()

    def _force_percent(self, normal: float) -> float:
        return float(np.clip(100.0 * normal / (2.0 * self.g.force_limit), 0.0, 100.0))

    def _refresh(self) -> None:
        s = self.s
        s.moving = int(self._motion is not None)
        s.ready = int(bool(s.calibrated) and not s.error)
        s.state = json.dumps({k: getattr(self.settings, k) for k in ("velocity", "moving_force",
                                                                    "holding_force", "dead_zone")})
