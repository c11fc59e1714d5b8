"""Baxter's ROS topics from Python 3 (those of RethinkRobotics' baxter_core_msgs 1.2): what the robot
publishes, kept as the latest message of each topic, and what it listens to, as publishers.

``BaxterLink`` is the wire only: no timing policy, no SDK behaviour (waiting for ``enabled``,
gripper acknowledgements); that is ``twin.drivers.baxter.BaxterDriver``'s.  A fake with the same
methods stands in for it in the tests that need no ROS.
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from twin.ros import import_ros
from twin.ros.messages import message_class
from twin.ros.node import first_message, init_node, wait_for_subscriber

#: JointCommand modes this project sends.
POSITION_MODE = 1
RAW_POSITION_MODE = 4
#: EndEffectorProperties.ui_type of Baxter's electric gripper.
ELECTRIC_GRIPPER = 2


def arm_topic(side: str, leaf: str) -> str:
    return f"/robot/limb/{side}/{leaf}"


def gripper_topic(side: str, leaf: str) -> str:
    return f"/robot/end_effector/{side}_gripper/{leaf}"


def cuff_topic(side: str) -> str:
    """The arm's lower cuff (squeezed: zero-G), as baxter_interface digital_io.py names it."""
    return f"/robot/digital_io/{side}_lower_cuff/state"


#: The rosparam Baxter's software version is under (baxter_interface settings.py's ``SDK_VERSION``
#: is checked against it by robot_enable.py's ``version_check``).
SOFTWARE_VERSION_PARAM = "/rethink/software_version"


@dataclass
class Stamped:
    """A message as received: ``msg`` and the receiving clock's time (s)."""

    msg: Any
    stamp: float


class BaxterLink:
    """The topics of Baxter's ``sides`` arms, grippers and the robot itself.

    Args:
        sides: the arms ("right", "left").
        node_name: base name of this process's ROS node (made unique).
        topic_timeout: s to wait for each robot topic's first message and for the robot to
            subscribe to each command topic.
        master_timeout: s to wait for the master's answer before giving up.
        clock: receive stamps (s, monotonic).
    """

    def __init__(self, sides: Iterable[str], node_name: str = "baxter_grasp_twin", topic_timeout: float = 5.0,
                 master_timeout: float = 3.0, clock: Callable[[], float] = time.monotonic):
        self.sides = tuple(sides)
        self.node_name = node_name
        self.topic_timeout = float(topic_timeout)
        self.master_timeout = float(master_timeout)
        self.clock = clock
        self.sender = ""                    # the node's name: the gripper commands' ``sender``
        self._latest: dict[str, Stamped] = {}
        self._lock = threading.Lock()
        self._subs: list = []
        self._pubs: dict[str, Any] = {}
        self._sequence = 0
        self._rise: dict[str, float] = {}   # collision topic -> receive stamp of its last false -> true
        self._rospy = None
        self._msgs: dict[str, Any] = {}

    # ------------------------------------------------------------------ lifecycle
    def open(self, read_only: bool = False) -> None:
        """Join the master, subscribe to the robot's topics and wait for each one's first
        message (type and md5sum checked); unless ``read_only``, advertise the command topics
        and wait for the robot to subscribe to them.

        Raises:
            RosNotInstalledError, RosMasterError, RosTopicError: naming what is missing.
        """
        ros = import_ros()
        self._rospy = rospy = ros.rospy
        m = self._msgs = {name: message_class(name) for name in
                          ("JointCommand", "AssemblyState", "EndEffectorCommand", "EndEffectorState",
                           "EndEffectorProperties", "EndpointState", "CollisionDetectionState",
                           "CollisionAvoidanceState", "DigitalIOState")}
        m.update(JointState=ros.sensor_msgs.JointState, Float64=ros.std_msgs.Float64, Bool=ros.std_msgs.Bool,
                 Empty=ros.std_msgs.Empty)
        self.sender = init_node(self.node_name, self.master_timeout)
        try:
            inputs = [("/robot/joint_states", m["JointState"]), ("/robot/state", m["AssemblyState"])]
            for s in self.sides:
                inputs += [(arm_topic(s, "endpoint_state"), m["EndpointState"]),
                           (arm_topic(s, "collision_detection_state"), m["CollisionDetectionState"]),
                           (arm_topic(s, "collision_avoidance_state"), m["CollisionAvoidanceState"]),
                           (cuff_topic(s), m["DigitalIOState"]),
                           (gripper_topic(s, "properties"), m["EndEffectorProperties"]),
                           (gripper_topic(s, "state"), m["EndEffectorState"])]
            for topic, cls in inputs:
                self._keep(first_message(topic, cls, self.topic_timeout), topic)
                self._subs.append(rospy.Subscriber(topic, cls, self._keep, callback_args=topic,
                                                   queue_size=1, tcp_nodelay=True))
            if read_only:
                return
            pub = rospy.Publisher
            outputs = {"/robot/set_super_enable": pub("/robot/set_super_enable", m["Bool"], queue_size=10),
                       "/robot/set_super_reset": pub("/robot/set_super_reset", m["Empty"], queue_size=10),
                       "/robot/set_super_stop": pub("/robot/set_super_stop", m["Empty"], queue_size=10)}
            for s in self.sides:
                t = arm_topic(s, "joint_command")
                outputs[t] = pub(t, m["JointCommand"], tcp_nodelay=True, queue_size=1)
                for leaf in ("joint_command_timeout", "set_speed_ratio"):
                    t = arm_topic(s, leaf)
                    outputs[t] = pub(t, m["Float64"], latch=True, queue_size=1)
                t = gripper_topic(s, "command")
                outputs[t] = pub(t, m["EndEffectorCommand"], queue_size=10)
            self._pubs = outputs
            for topic in ("/robot/set_super_enable",) + tuple(arm_topic(s, "joint_command") for s in self.sides) \
                    + tuple(gripper_topic(s, "command") for s in self.sides):
                wait_for_subscriber(outputs[topic], self.topic_timeout, time.sleep, time.monotonic)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Unregister every subscriber and publisher (the node stays: one per process)."""
        for s in self._subs:
            s.unregister()
        for p in self._pubs.values():
            p.unregister()
        self._subs, self._pubs = [], {}
        with self._lock:
            self._latest.clear()

    def is_shutdown(self) -> bool:
        """ROS is shutting down (the node was killed, the master told it to go)."""
        return self._rospy is not None and self._rospy.is_shutdown()

    def _keep(self, msg, topic: str) -> None:
        now = self.clock()
        with self._lock:
            if topic.endswith("/collision_detection_state") and msg.collision_state:
                last = self._latest.get(topic)
                if last is None or not last.msg.collision_state:
                    self._rise[topic] = now
            self._latest[topic] = Stamped(msg, now)

    def latest(self, topic: str) -> Stamped:
        """The last message received on ``topic`` (one of the subscribed ones)."""
        with self._lock:
            return self._latest[topic]

    # ------------------------------------------------------------------ what the robot says
    def joint_states(self) -> Stamped:
        """``/robot/joint_states`` (sensor_msgs/JointState: name, position rad, velocity rad/s, effort Nm)."""
        return self.latest("/robot/joint_states")

    def robot_state(self) -> Stamped:
        """``/robot/state`` (AssemblyState: enabled, stopped, error, estop_button, estop_source)."""
        return self.latest("/robot/state")

    def endpoint_state(self, side: str) -> Stamped:
        """The arm's EndpointState: pose (m, quaternion), twist, wrench (N, Nm), base frame."""
        return self.latest(arm_topic(side, "endpoint_state"))

    def collision_state(self, side: str) -> Stamped:
        """The arm's CollisionDetectionState (``collision_state`` true on an impact)."""
        return self.latest(arm_topic(side, "collision_detection_state"))

    def collision_rise(self, side: str) -> float:
        """When (receive clock, s) the arm's ``collision_state`` last turned true (-inf: never):
        Baxter holds the flag through its pause, so a held flag keeps this stamp."""
        with self._lock:
            return self._rise.get(arm_topic(side, "collision_detection_state"), float("-inf"))

    def avoidance_state(self, side: str) -> Stamped:
        """The arm's CollisionAvoidanceState (``other_arm``, ``collision_object``: what the
        avoidance pushes the arm away from; empty when it does nothing)."""
        return self.latest(arm_topic(side, "collision_avoidance_state"))

    def cuff_state(self, side: str) -> Stamped:
        """The arm's lower cuff (DigitalIOState ``state`` 1: squeezed, the arm in zero-G)."""
        return self.latest(cuff_topic(side))

    def software_version(self) -> str | None:
        """Baxter's software version (the ``/rethink/software_version`` rosparam), or None when
        the robot does not say."""
        try:
            v = self._rospy.get_param(SOFTWARE_VERSION_PARAM, None)
        except Exception:  # noqa: BLE001 - a master that cannot answer says nothing
            return None
        return None if v is None else str(v)

    def gripper_state(self, side: str) -> Stamped:
        """The gripper's EndEffectorState (flags 0/1/2, position 0-100, force 0-100, the ack)."""
        return self.latest(gripper_topic(side, "state"))

    def gripper_properties(self, side: str) -> Stamped:
        """The gripper's EndEffectorProperties (``ui_type`` 2: electric)."""
        return self.latest(gripper_topic(side, "properties"))

    # ------------------------------------------------------------------ commands
    def command_joints(self, side: str, names, positions, raw: bool = False) -> None:
        """One position-mode JointCommand (``raw``: RAW_POSITION_MODE, no smoothing or safety)."""
        self._pubs[arm_topic(side, "joint_command")].publish(self._msgs["JointCommand"](
            mode=RAW_POSITION_MODE if raw else POSITION_MODE, command=[float(v) for v in positions],
            names=list(names)))

    def set_command_timeout(self, side: str, seconds: float) -> None:
        """Latched ``joint_command_timeout``: the robot holds position after this long without a command."""
        self._pubs[arm_topic(side, "joint_command_timeout")].publish(self._msgs["Float64"](float(seconds)))

    def set_speed_ratio(self, side: str, ratio: float) -> None:
        """Latched ``set_speed_ratio`` (0-1): the speed of position mode."""
        self._pubs[arm_topic(side, "set_speed_ratio")].publish(self._msgs["Float64"](float(ratio)))

    def set_super_enable(self, enable: bool) -> None:
        self._pubs["/robot/set_super_enable"].publish(self._msgs["Bool"](bool(enable)))

    def set_super_reset(self) -> None:
        self._pubs["/robot/set_super_reset"].publish(self._msgs["Empty"]())

    def set_super_stop(self) -> None:
        self._pubs["/robot/set_super_stop"].publish(self._msgs["Empty"]())

    def gripper_command(self, side: str, gripper_id: int, command: str, args: dict | None = None,
                        sequence: int | None = None) -> int:
        """Send an EndEffectorCommand (``args`` as JSON) with this node as ``sender`` and the next
        ``sequence`` (``sequence``: that one again, a re-publication of a command not yet acknowledged).

        Returns:
            the sequence number, to find in the state's ``command_sequence`` (the acknowledgement).
        """
        if sequence is None:
            self._sequence = self._sequence % 0x7FFFFFFF + 1    # as gripper.py's _inc_cmd_sequence
            sequence = self._sequence
        self._pubs[gripper_topic(side, "command")].publish(self._msgs["EndEffectorCommand"](
            id=int(gripper_id), command=command, args=json.dumps(args) if args else "", sender=self.sender,
            sequence=int(sequence)))
        return int(sequence)
