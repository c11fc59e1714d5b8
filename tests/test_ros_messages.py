"""Baxter's message types generated at run time: their md5sums are the robot's, or nothing connects."""
import pytest

from twin.ros import RosError, import_ros
from twin.ros.messages import DEFINITIONS, MD5SUMS, STANDARD_MD5SUMS, check_md5, message_class

try:
    ROS = import_ros()
    MISSING = None
except RosError as exc:
    ROS, MISSING = None, str(exc)

requires_ros = pytest.mark.skipif(MISSING is not None, reason=f"ROS is not available: {MISSING}")

#: The sums baxter_core_msgs 1.2 and the standard packages advertise (RethinkRobotics' baxter_common).
ROBOT_MD5SUMS = {
    "baxter_core_msgs/JointCommand": "19bfec8434dd568ab3c633d187c36f2e",
    "baxter_core_msgs/AssemblyState": "356d9dd237ce73b2667da9235f541933",
    "baxter_core_msgs/EndEffectorCommand": "c003234e90416f2ca02ac7837c42cbb7",
    "baxter_core_msgs/EndEffectorState": "ade777f069d738595bc19e246b8ec7a0",
    "baxter_core_msgs/EndEffectorProperties": "21b83773ab9a35216d11e427573c76cc",
    "baxter_core_msgs/EndpointState": "44bea01d596ff699fa1447bec34167ac",
    "baxter_core_msgs/CollisionDetectionState": "7bde38c182b4d08fdc0635b116f65d04",
    "baxter_core_msgs/CollisionAvoidanceState": "30f5cb8ae019f1ffe8b599e6d2e589c7",
    "baxter_core_msgs/DigitalIOState": "29d0be3859dae81a66b28f167ecec98c",
    "sensor_msgs/JointState": "3066dcd76a6cfaef579bd0f34173e9fd",
    "sensor_msgs/Image": "060021388200f6f0f447d0fcd9c64743",
    "sensor_msgs/CameraInfo": "c9a58c1b0b154e0e6da7578cb991d214",
}


def test_the_tables_hold_the_robot_sums():
    for name, md5 in MD5SUMS.items():
        assert ROBOT_MD5SUMS[f"baxter_core_msgs/{name}"] == md5, name
    for name, md5 in STANDARD_MD5SUMS.items():
        assert ROBOT_MD5SUMS[name] == md5, name
    assert set(DEFINITIONS) == set(MD5SUMS)


@requires_ros
@pytest.mark.parametrize("name", sorted(DEFINITIONS))
def test_each_generated_type_has_the_robot_md5sum(name):
    cls = message_class(name)
    assert cls._type == f"baxter_core_msgs/{name}"
    assert cls._md5sum == ROBOT_MD5SUMS[cls._type]


@requires_ros
def test_the_installed_standard_types_have_the_robot_md5sums():
    for cls in (ROS.sensor_msgs.JointState, ROS.sensor_msgs.Image, ROS.sensor_msgs.CameraInfo):
        assert cls._md5sum == ROBOT_MD5SUMS[cls._type]


@requires_ros
def test_generated_messages_round_trip_their_fields():
    import io

    cls = message_class("EndEffectorCommand")
    m = cls(id=65664, command=cls.CMD_GO, args='{"position": 40.0}', sender="/me", sequence=7)
    buf = io.BytesIO()
    m.serialize(buf)
    back = cls()
    back.deserialize(buf.getvalue())
    assert (back.id, back.command, back.args, back.sender, back.sequence) == (65664, "go", '{"position": 40.0}',
                                                                          "/me", 7)
    assert message_class("JointCommand").POSITION_MODE == 1


def test_a_different_sum_or_name_is_refused():
    with pytest.raises(RosError, match="has md5sum 0+, but Baxter's is 19bf.*would never connect"):
        check_md5("baxter_core_msgs/JointCommand", "0" * 32, MD5SUMS["JointCommand"])
    with pytest.raises(RosError, match="no definition of baxter_core_msgs/HeadPanCommand"):
        message_class("HeadPanCommand")
