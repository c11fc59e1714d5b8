"""Baxter's own message types (``baxter_core_msgs``), generated at run time from their
definitions with ``genpy.dynamic``: no catkin workspace, no ``baxter_core_msgs`` package.

A ROS 1 subscriber and publisher connect only when their types' md5sums match, so each
definition here is the robot's own (types, names, order and constant values exactly as
declared; comments do not count) and ``MD5SUMS`` holds the sums the robot advertises.
"""
from __future__ import annotations

import functools

from twin.ros import RosError, import_ros

PACKAGE = "baxter_core_msgs"

DEFINITIONS = {
    "JointCommand": """\
int32 mode
float64[] command
string[] names
int32 POSITION_MODE=1
int32 VELOCITY_MODE=2
int32 TORQUE_MODE=3
int32 RAW_POSITION_MODE=4
""",
    "AssemblyState": """\
bool ready
bool enabled
bool stopped
bool error
uint8 estop_button
uint8 estop_source
uint8 ESTOP_BUTTON_UNPRESSED=0
uint8 ESTOP_BUTTON_PRESSED=1
uint8 ESTOP_BUTTON_UNKNOWN=2
uint8 ESTOP_BUTTON_RELEASED=3
uint8 ESTOP_SOURCE_NONE=0
uint8 ESTOP_SOURCE_USER=1
uint8 ESTOP_SOURCE_UNKNOWN=2
uint8 ESTOP_SOURCE_FAULT=3
uint8 ESTOP_SOURCE_BRAIN=4
""",
    "EndEffectorCommand": """\
uint32 id
string command
string CMD_NO_OP=no_op
string CMD_SET=set
string CMD_CONFIGURE=configure
string CMD_REBOOT=reboot
string CMD_RESET=reset
string CMD_CALIBRATE=calibrate
string CMD_CLEAR_CALIBRATION=clear_calibration
string CMD_PREPARE_TO_GRIP=prepare_to_grip
string CMD_GRIP=grip
string CMD_RELEASE=release
string CMD_GO=go
string CMD_STOP=stop
string args
string sender
uint32 sequence
""",
    "EndEffectorState": """\
time timestamp
uint32 id
uint8 STATE_FALSE=0
uint8 STATE_TRUE=1
uint8 STATE_UNKNOWN=2
uint8 enabled
uint8 calibrated
uint8 ready
uint8 moving
uint8 gripping
uint8 missed
uint8 error
uint8 reverse
float32 position
float32 POSITION_CLOSED=0.0
float32 POSITION_OPEN=100.0
float32 force
float32 FORCE_MIN=0.0
float32 FORCE_MAX=100.0
string state
string command
string command_sender
uint32 command_sequence
""",
    "EndEffectorProperties": """\
uint32 id
uint8 NO_GRIPPER=0
uint8 SUCTION_CUP_GRIPPER=1
uint8 ELECTRIC_GRIPPER=2
uint8 PASSIVE_GRIPPER=3
uint8 ui_type
string manufacturer
string product
string serial_number
string hardware_rev
string firmware_rev
string firmware_date
bool has_calibration
bool controls_grip
bool senses_grip
bool reverses_grip
bool controls_force
bool senses_force
bool controls_position
bool senses_position
string properties
""",
    "EndpointState": """\
Header header
geometry_msgs/Pose pose
geometry_msgs/Twist twist
geometry_msgs/Wrench wrench
""",
    "CollisionDetectionState": """\
std_msgs/Header header
bool collision_state
""",
    # /robot/limb/<arm>/collision_avoidance_state: what the avoidance "force field" pushes off.
    "CollisionAvoidanceState": """\
std_msgs/Header header
bool other_arm
string[] collision_object
""",
    # /robot/digital_io/<arm>_lower_cuff/state: the cuff's squeeze (zero-G), among others.
    "DigitalIOState": """\
int8 state
bool isInputOnly
int8 OFF=0
int8 ON=1
int8 PRESSED=1
int8 UNPRESSED=0
""",
}

#: The md5sums Baxter's own ``baxter_core_msgs`` 1.2 advertise.
MD5SUMS = {
    "JointCommand": "19bfec8434dd568ab3c633d187c36f2e",
    "AssemblyState": "356d9dd237ce73b2667da9235f541933",
    "EndEffectorCommand": "c003234e90416f2ca02ac7837c42cbb7",
    "EndEffectorState": "ade777f069d738595bc19e246b8ec7a0",
    "EndEffectorProperties": "21b83773ab9a35216d11e427573c76cc",
    "EndpointState": "44bea01d596ff699fa1447bec34167ac",
    "CollisionDetectionState": "7bde38c182b4d08fdc0635b116f65d04",
    "CollisionAvoidanceState": "30f5cb8ae019f1ffe8b599e6d2e589c7",
    "DigitalIOState": "29d0be3859dae81a66b28f167ecec98c",
}

#: Standard types Baxter and realsense2_camera use, with their md5sums.
STANDARD_MD5SUMS = {
    "sensor_msgs/JointState": "3066dcd76a6cfaef579bd0f34173e9fd",
    "sensor_msgs/Image": "060021388200f6f0f447d0fcd9c64743",
    "sensor_msgs/CameraInfo": "c9a58c1b0b154e0e6da7578cb991d214",
}


def _dependencies(text: str, package: str) -> list[str]:
    """Full names of the message types a definition (of ``package``) uses in its fields."""
    deps = []
    for line in text.splitlines():
        line = line.split("#")[0].strip()
        typ = line.split()[0].split("[")[0] if line else ""
        if "=" in line or not typ or typ in _PRIMITIVES:
            continue
        deps.append("std_msgs/Header" if typ == "Header" else typ if "/" in typ else f"{package}/{typ}")
    return deps


_PRIMITIVES = {"bool", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32",
               "float64", "string", "time", "duration", "byte", "char"}


def _definition_of(full_name: str) -> str:
    """The definition text of a standard message type, from its installed Python class."""
    ros = import_ros()
    pkg, name = full_name.split("/")
    module = {"std_msgs": ros.std_msgs, "geometry_msgs": ros.geometry_msgs}[pkg]
    return getattr(module, name)._full_text.split("\n================")[0]


@functools.lru_cache(maxsize=None)
def message_class(name: str):
    """The Python class of ``baxter_core_msgs/<name>``, generated from ``DEFINITIONS``.

    Raises:
        RosError: an unknown name, ROS missing (``import_ros``), or a generated md5sum that
            differs from the robot's (such a type would never connect).
    """
    if name not in DEFINITIONS:
        raise RosError(f"no definition of {PACKAGE}/{name}; known are {sorted(DEFINITIONS)}")
    from genpy import dynamic

    text = DEFINITIONS[name]
    catalogue = [text]
    seen: set[str] = set()
    pending = _dependencies(text, PACKAGE)
    while pending:
        dep = pending.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dtext = _definition_of(dep)
        catalogue.append("=" * 80 + f"\nMSG: {dep}\n{dtext}")
        pending.extend(_dependencies(dtext, dep.split('/')[0]))
    full = f"{PACKAGE}/{name}"
    cls = dynamic.generate_dynamic(full, "\n".join(catalogue))[full]
    check_md5(full, cls._md5sum, MD5SUMS[name])
    return cls


def check_md5(full_name: str, generated: str, expected: str) -> None:
    """Refuse a message type whose md5sum differs from the one the other side uses.

    Raises:
        RosError: naming the type and both sums.
    """
    if generated != expected:
        raise RosError(f"message type {full_name} has md5sum {generated}, but Baxter's is {expected}: "
                       "its definition differs from the robot's, so it would never connect")
