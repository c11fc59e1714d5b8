"""Speaking Baxter's ROS 1 interface from Python 3: ROS's client library found where it is
installed, and Baxter's message types generated at run time (``twin.ros.messages``).

Nothing here is imported by the rest of the project until a ROS driver, camera or the
emulator is selected, so the project imports and runs its twin without ROS.
"""
from __future__ import annotations

import importlib
import types

#: What to install when rospy cannot be imported (docs/real_robot.md has the details).
ROS_INSTALL_HINT = ("install ROS 1's Python client: on Debian `apt-get install ros-core python3-rospy "
                    "python3-genpy python3-std-msgs python3-sensor-msgs python3-geometry-msgs` and make "
                    "/usr/lib/python3/dist-packages importable from this Python (docs/real_robot.md); "
                    "on Ubuntu 20.04 source /opt/ros/noetic/setup.bash; or use RoboStack")


class RosError(RuntimeError):
    """ROS is missing, unreachable or speaks another message type; the message says which."""


class RosNotInstalledError(RosError, ImportError):
    """rospy (or a message package it needs) cannot be imported."""


def import_ros() -> types.SimpleNamespace:
    """``rospy``, ``genpy`` and the standard message modules this project uses.

    Raises:
        RosNotInstalledError: one of them cannot be imported, naming it and what to install.
    """
    names = {"rospy": "rospy", "genpy": "genpy", "std_msgs": "std_msgs.msg",
             "sensor_msgs": "sensor_msgs.msg", "geometry_msgs": "geometry_msgs.msg"}
    found = {}
    for key, module in names.items():
        try:
            found[key] = importlib.import_module(module)
        except Exception as exc:  # noqa: BLE001 - a broken install raises more than ImportError
            raise RosNotInstalledError(f"ROS is not installed here ({module} cannot be imported: "
                                       f"{type(exc).__name__}: {exc}): {ROS_INSTALL_HINT}") from None
    return types.SimpleNamespace(**found)
