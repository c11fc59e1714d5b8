"""Joining a ROS master from this process: the master checked before ``rospy.init_node``
(which would otherwise wait for it forever), one node per process, and the first message of a
topic awaited with its publisher's type and md5sum checked (rospy only logs a mismatch).
"""
from __future__ import annotations

import http.client
import logging
import os
import threading
import xmlrpc.client

from twin.ros import RosError, import_ros

log = logging.getLogger(__name__)

#: How to point this machine at Baxter (docs/real_robot.md).
MASTER_HINT = ("start roscore for a rehearsal, or point ROS_MASTER_URI at Baxter's master "
               "(export ROS_MASTER_URI=http://<baxter-hostname>.local:11311) and set ROS_IP to this "
               "machine's address on the robot's network")


class RosMasterError(RosError):
    """The ROS master cannot be reached."""


class RosTopicError(RosError):
    """A topic has no publisher (or subscriber) in time, or speaks another message type."""


class _TimeoutTransport(xmlrpc.client.Transport):
    def __init__(self, timeout: float):
        super().__init__()
        self.timeout = timeout

    def make_connection(self, host):
        conn = super().make_connection(host)
        conn.timeout = self.timeout
        return conn


def master_uri() -> str:
    """``ROS_MASTER_URI``, or ROS's default ``http://localhost:11311/`` when it is unset."""
    return os.environ.get("ROS_MASTER_URI") or "http://localhost:11311/"


def check_master(uri: str | None = None, timeout: float = 3.0) -> str:
    """Ask the master at ``uri`` (default ``master_uri()``) for its pid, giving up after
    ``timeout`` seconds (host name resolution included).

    Returns:
        the URI checked.

    Raises:
        RosMasterError: naming the URI, what went wrong and what to do.
    """
    uri = uri or master_uri()
    answer: dict = {}

    def ask():
        try:
            proxy = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout))
            answer["pid"] = proxy.getPid("/baxter_grasp_twin_check")
        except (OSError, ValueError, xmlrpc.client.Error, http.client.HTTPException) as exc:
            answer["error"] = f"{type(exc).__name__}: {exc}"

    # A daemon thread: getaddrinfo does not honour the socket timeout.
    t = threading.Thread(target=ask, name="ros-master-check", daemon=True)
    t.start()
    t.join(timeout + 0.5)
    if "pid" not in answer:
        why = answer.get("error", f"no answer within {timeout:g} s")
        raise RosMasterError(f"the ROS master at {uri} cannot be reached ({why}): {MASTER_HINT}")
    return uri


def init_node(name: str, master_timeout: float = 3.0) -> str:
    """Make this process a ROS node (once: rospy allows one node per process; later calls
    return the existing node's name).  Signals stay Python's, so Ctrl-C raises
    ``KeyboardInterrupt`` in the control loop, which stops the arm.

    Returns:
        the node's full name.

    Raises:
        RosNotInstalledError: rospy is missing.
        RosMasterError: the master cannot be reached (checked first, within ``master_timeout`` s).
    """
    rospy = import_ros().rospy
    if rospy.core.is_initialized():
        return rospy.get_name()
    uri = check_master(timeout=master_timeout)
    if not (os.environ.get("ROS_IP") or os.environ.get("ROS_HOSTNAME")) and "localhost" not in uri \
            and "127.0.0.1" not in uri:
        log.warning("ROS_IP is not set: the robot may not reach this node's topics (export ROS_IP=<this "
                    "machine's address>)")
    rospy.init_node(name, anonymous=True, disable_signals=True)
    return rospy.get_name()


def advertised_type(topic: str) -> str | None:
    """The type the master lists for ``topic`` (None: nobody publishes it)."""
    import rosgraph

    rospy = import_ros().rospy
    try:
        topics = rosgraph.Master(rospy.get_name()).getPublishedTopics("")
    except Exception:  # noqa: BLE001 - a diagnosis only
        return None
    return dict(topics).get(rospy.resolve_name(topic))


def first_message(topic: str, data_class, timeout: float):
    """Wait for one message on ``topic`` and check that its publisher speaks ``data_class``.

    The subscription takes any type (``rospy.AnyMsg``), so a publisher of another definition
    still connects and its connection header says what it sends; a typed subscriber would get
    nothing and rospy would only log the mismatch.

    Returns:
        the message, deserialised as ``data_class``.

    Raises:
        RosTopicError: no message within ``timeout`` s (naming the topic, the timeout and what the
            master lists for it), or a publisher of another type or md5sum.
    """
    rospy = import_ros().rospy
    got = threading.Event()
    box: list = []

    def callback(msg):
        if not box:
            box.append(msg)
            got.set()

    sub = rospy.Subscriber(topic, rospy.AnyMsg, callback)
    try:
        if not got.wait(timeout):
            listed = advertised_type(topic)
            said = f"the master lists a publisher of {listed}" if listed else "the master lists no publisher"
            if listed and listed != data_class._type:
                raise RosTopicError(f"{topic} is published as {listed}, but Baxter's is {data_class._type}")
            raise RosTopicError(f"no message on {topic} within {timeout:g} s ({said}); is the robot (or the "
                                "twin emulator) running and is ROS_IP set?")
    finally:
        sub.unregister()
    raw = box[0]
    if not hasattr(raw, "_buff"):
        # This node subscribed to the topic typed before: rospy shares that connection, whose
        # md5sum was checked when it connected, and hands over its typed messages.
        if getattr(raw, "_type", None) == data_class._type and getattr(raw, "_md5sum", None) == data_class._md5sum:
            return raw
        raise RosTopicError(f"{topic}: this process already subscribes to it as {getattr(raw, '_type', '?')}, "
                            f"not {data_class._type}")
    header = getattr(raw, "_connection_header", {}) or {}
    typ, md5 = header.get("type"), header.get("md5sum")
    if typ != data_class._type or md5 != data_class._md5sum:
        raise RosTopicError(f"{topic}: the publisher ({header.get('callerid', '?')}) sends {typ} with md5sum "
                            f"{md5}, but this driver speaks {data_class._type} with md5sum {data_class._md5sum}; "
                            "the message definitions differ, so the topic would never connect")
    msg = data_class()
    msg.deserialize(raw._buff)
    return msg


def wait_for_subscriber(publisher, timeout: float, sleep, clock) -> None:
    """Wait until ``publisher`` has a subscriber (the robot's side of a command topic).

    Raises:
        RosTopicError: none within ``timeout`` s, naming the topic.
    """
    t0 = clock()
    while publisher.get_num_connections() == 0:
        if clock() - t0 > timeout:
            raise RosTopicError(f"nothing subscribes to {publisher.resolved_name} within {timeout:g} s: the "
                                "robot would not hear this command; is the robot (or the twin emulator) running?")
        sleep(0.01)
