"""Fake ``rospy``: node start-up, shutdown hooks and rates, on the fake clock.  Records every call."""
from __future__ import annotations

import types

HW = None    # the FakeHardware, set by fakes.install


class ROSException(Exception):
    pass


def init_node(name, anonymous=False, disable_signals=False, **kwargs):
    HW.log.record("rospy", "init_node", name, anonymous=anonymous, disable_signals=disable_signals, **kwargs)
    if HW.node is not None:
        raise ROSException("rospy.init_node() has already been called")
    HW.node = name


def _is_initialized():
    return HW.node is not None


core = types.SimpleNamespace(is_initialized=_is_initialized)


def on_shutdown(hook):
    HW.log.record("rospy", "on_shutdown", hook)
    HW.shutdown_hooks.append(hook)


def is_shutdown():
    return HW.shutdown


def signal_shutdown(reason):
    """Shut ROS down: run the hooks, as rospy does."""
    HW.log.record("rospy", "signal_shutdown", reason)
    HW.shutdown = True
    for hook in HW.shutdown_hooks:
        hook()


def get_time():
    return HW.clock()


class Rate:
    def __init__(self, hz):
        HW.log.record("rospy", "Rate", hz)
        self.period = 1.0 / hz
        self.last = HW.clock()

    def sleep(self):
        wait = self.last + self.period - HW.clock()
        if wait > 0:
            HW.clock.sleep(wait)
        self.last = HW.clock()


def loginfo(msg, *args):
    HW.log.record("rospy", "loginfo", msg, *args)


logwarn = logerr = loginfo
