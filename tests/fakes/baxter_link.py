"""An in-process stand-in for ``twin.ros.baxter.BaxterLink`` on a fake clock, for tests that
need a connected ``BaxterDriver`` but no ROS (the driver contract, the preview).

It has the link's methods and nothing more, and plays the robot as its topics do: joint
commands are followed at once while the robot is enabled; ``set_super_stop`` stops and
disables it until ``set_super_reset``; joints in ``blocked`` do not follow (a fault injected); a gripper command is acknowledged with its sender and
sequence, ``go`` moves only once calibrated and stops on an object.  Messages are plain records
with the fields of the real ones; every call is recorded (``link.<method>``).
"""
from __future__ import annotations

import types
from typing import Callable

GRIPPER_ID = 65664


def _msg(**fields):
    return types.SimpleNamespace(**fields)


class FakeBaxterLink:
    """Baxter's topics for ``robot``'s arms.

    Args:
        robot: ``twin.config.RobotConfig`` (joint names; the default arm starts at neutral, the
            other parked).
        clock: the fake clock (receive stamps); ``log``: the ``Recorder`` of calls.
        fk: ``side, {joint: angle} -> (xyz, quat_xyzw)`` for the endpoint pose (None: a fixed pose).
    """

    def __init__(self, robot, clock, log, fk: Callable | None = None):
        self.robot, self.clock, self.log, self.fk = robot, clock, log, fk
        self.sides = tuple(robot.arms)
        self.sender = "/baxter_grasp_twin_fake"
        self.joints: dict[str, float] = {}
        for side, arm in robot.arms.items():
            pose = arm.neutral if side == robot.default_arm else arm.parked
            self.joints.update(zip(arm.joints, map(float, pose)))
        self.state = {"enabled": False, "stopped": False, "error": False, "estop_button": 0}
        self.grippers = {s: {"calibrated": 0, "position": 0.0, "gripping": 0, "missed": 0, "error": 0,
                             "sender": "", "sequence": 0, "object": None, "stuck": False} for s in self.sides}
        self.collision = {s: False for s in self.sides}
        self.collision_rises = {s: float("-inf") for s in self.sides}   # clock when collision went true
        self._collided = {s: False for s in self.sides}
        self.cuff = {s: 0 for s in self.sides}                           # 1: squeezed (zero-G)
        self.avoidance = {s: [] for s in self.sides}                     # collision_object
        self.version: str | None = "1.2.0"                              # /rethink/software_version
        self.shutdown = False
        self.joint_states_age = 0.0     # s, how old /robot/joint_states' last message is
        self.blocked: set[str] = set()  # joints that do not follow commands (held back)
        self.ui_type = {s: 2 for s in self.sides}              # EndEffectorProperties.ui_type
        self.force = {s: (0.0, 0.0, 0.0) for s in self.sides}  # N, endpoint wrench force, base frame
        self.torque = {s: (0.0, 0.0, 0.0) for s in self.sides}  # N m, about the endpoint, base frame
        self.endpoint_offset = (0.0, 0.0, 0.0)                 # m, added to the endpoint pose
        self.open_calls = 0
        self._sequence = 0

    def _record(self, name, *args, **kwargs):
        self.log.record("link", name, *args, **kwargs)

    # ------------------------------------------------------------------ lifecycle
    def open(self, read_only: bool = False) -> None:
        self._record("open", read_only=read_only)
        self.open_calls += 1

    def close(self) -> None:
        self._record("close")

    def is_shutdown(self) -> bool:
        return self.shutdown

    # ------------------------------------------------------------------ what the robot says
    def _stamped(self, msg):
        return _msg(msg=msg, stamp=self.clock())

    def joint_states(self):
        names = sorted(self.joints)
        msg = _msg(name=names, position=[self.joints[n] for n in names], velocity=[0.0] * len(names),
                   effort=[0.0] * len(names))
        return _msg(msg=msg, stamp=self.clock() - self.joint_states_age)

    def robot_state(self):
        s = self.state
        return self._stamped(_msg(ready=True, enabled=s["enabled"], stopped=s["stopped"], error=s["error"],
                                  estop_button=s["estop_button"], estop_source=0))

    def endpoint_state(self, side):
        xyz, q = self.fk(side, self.joints) if self.fk else ((0.7, -0.2, 0.1), (1.0, 0.0, 0.0, 0.0))
        xyz = [a + b for a, b in zip(xyz, self.endpoint_offset)]
        pose = _msg(position=_msg(x=xyz[0], y=xyz[1], z=xyz[2]), orientation=_msg(x=q[0], y=q[1], z=q[2], w=q[3]))
        zero = _msg(x=0.0, y=0.0, z=0.0)
        f, t = self.force[side], self.torque[side]
        return self._stamped(_msg(pose=pose, twist=_msg(linear=zero, angular=zero),
                                  wrench=_msg(force=_msg(x=f[0], y=f[1], z=f[2]),
                                              torque=_msg(x=t[0], y=t[1], z=t[2]))))

    def collision_state(self, side):
        self._rise(side)
        return self._stamped(_msg(collision_state=self.collision[side]))

    def _rise(self, side):
        """A flag set since it was last read turned true now."""
        if self.collision[side] and not self._collided[side]:
            self.collision_rises[side] = self.clock()
        self._collided[side] = self.collision[side]

    def collision_rise(self, side):
        self._rise(side)
        return self.collision_rises[side]

    def cuff_state(self, side):
        return self._stamped(_msg(state=self.cuff[side], isInputOnly=True))

    def avoidance_state(self, side):
        return self._stamped(_msg(other_arm=False, collision_object=list(self.avoidance[side])))

    def software_version(self):
        return self.version

    def gripper_state(self, side):
        g = self.grippers[side]
        return self._stamped(_msg(id=GRIPPER_ID, enabled=1, calibrated=g["calibrated"],
                                  ready=int(bool(g["calibrated"]) and not g["error"]), moving=0,
                                  gripping=g["gripping"], missed=g["missed"], error=g["error"], reverse=0,
                                  position=g["position"], force=30.0 if g["gripping"] else 0.0, state="",
                                  command="", command_sender=g["sender"], command_sequence=g["sequence"]))

    def gripper_properties(self, side):
        return self._stamped(_msg(id=GRIPPER_ID, ui_type=self.ui_type[side]))

    # ------------------------------------------------------------------ commands
    def command_joints(self, side, names, positions, raw=False):
        self._record("command_joints", side, dict(zip(names, map(float, positions))), raw=raw)
        if self.state["enabled"] and not self.state["stopped"]:
            self.joints.update((n, float(v)) for n, v in zip(names, positions) if n not in self.blocked)

    def set_command_timeout(self, side, seconds):
        self._record("set_command_timeout", side, seconds)

    def set_speed_ratio(self, side, ratio):
        self._record("set_speed_ratio", side, ratio)

    def set_super_enable(self, enable):
        self._record("set_super_enable", enable)
        if not self.state["stopped"] and not self.state["error"]:
            self.state["enabled"] = bool(enable)

    def set_super_reset(self):
        self._record("set_super_reset")
        self.state.update(stopped=False, error=False)

    def set_super_stop(self):
        self._record("set_super_stop")
        self.state.update(stopped=True, enabled=False)

    def gripper_command(self, side, gripper_id, command, args=None, sequence=None):
        if sequence is None:
            self._sequence += 1
            sequence = self._sequence
        self._record("gripper_command", side, command, args, sequence=sequence)
        g = self.grippers[side]
        if g["stuck"]:
            return sequence
        g["sender"], g["sequence"] = self.sender, sequence
        if command == "reset":
            g["error"] = 0
        elif command == "clear_calibration":
            g["calibrated"] = 0
        elif command == "calibrate":
            g["calibrated"] = 1
        elif command == "go" and g["calibrated"]:
            target = float(args["position"])
            g["gripping"] = g["missed"] = 0
            if g["object"] is not None and target < g["object"] < g["position"]:
                g["position"], g["gripping"] = g["object"], 1
            else:
                g["position"] = target
                g["missed"] = int(target <= 0.5)
        return sequence
