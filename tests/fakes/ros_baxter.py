"""A small Baxter at the topic level, for the driver's wire tests: a real rospy node that plays
the robot's side of Baxter's topics (no physics: joints go where they are commanded).

    python tests/fakes/ros_baxter.py --record OUT.json [--ui-type 1] [--silent TOPIC]
        [--bad-md5 /robot/state] [--collide-after N] [--stopped] [--gripper-error] [--object 40]

It publishes at 100 Hz; on SIGINT it writes what it received to ``--record`` (JSON): the joint
commands (receive time, mode, names, positions), the latched settings, enable/reset/stop
requests and gripper commands.
"""
from __future__ import annotations

import argparse
import json
import threading
import time

from twin.config import RobotConfig
from twin.ros import import_ros
from twin.ros.baxter import arm_topic, cuff_topic, gripper_topic
from twin.ros.messages import DEFINITIONS, message_class

GRIPPER_ID = 65664


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--record", required=True)
    p.add_argument("--ui-type", type=int, default=2)
    p.add_argument("--silent", action="append", default=[], help="a topic never published")
    p.add_argument("--bad-md5", action="append", default=[], help="/robot/state with another definition")
    p.add_argument("--collide-after", type=int, default=0, help="collision_state after N right-arm commands")
    p.add_argument("--stopped", action="store_true", help="start stopped (needs a reset)")
    p.add_argument("--gripper-error", action="store_true")
    p.add_argument("--sticky-gripper-error", action="store_true", help="a gripper error that reset does not clear")
    p.add_argument("--object", type=float, default=None, help="percent at which the right fingers meet an object")
    a = p.parse_args()

    ros = import_ros()
    rospy, std, sensor = ros.rospy, ros.std_msgs, ros.sensor_msgs
    robot = RobotConfig.from_yaml()
    m = {n: message_class(n) for n in DEFINITIONS}
    if a.bad_md5:
        from genpy import dynamic

        # The robot's AssemblyState without its last field: same name, another md5sum.
        text = DEFINITIONS["AssemblyState"].replace("uint8 estop_source\n", "")
        m["BadAssemblyState"] = dynamic.generate_dynamic("baxter_core_msgs/AssemblyState", text)[
            "baxter_core_msgs/AssemblyState"]

    lock = threading.Lock()
    joints: dict[str, float] = {}
    for side, arm in robot.arms.items():
        pose = arm.neutral if side == robot.default_arm else arm.parked
        joints.update(zip(arm.joints, map(float, pose)))
    state = {"enabled": False, "stopped": a.stopped, "error": False}
    grip = {s: {"calibrated": 0, "position": 0.0, "target": None, "gripping": 0, "missed": 0,
                "error": 1 if a.gripper_error else 0, "sender": "", "sequence": 0, "command": ""} for s in robot.arms}
    rec = {"joint_command": {s: [] for s in robot.arms}, "command_timeout": {}, "speed_ratio": {},
           "enable": [], "reset": 0, "stop": 0, "gripper": {s: [] for s in robot.arms}}
    right_commands = [0]

    rospy.init_node("fake_baxter", disable_signals=False)

    def on_joint_command(msg, side):
        with lock:
            rec["joint_command"][side].append([time.monotonic(), int(msg.mode), list(msg.names), list(msg.command)])
            if state["enabled"] and not state["stopped"]:
                joints.update(zip(msg.names, msg.command))
            if side == "right":
                right_commands[0] += 1

    def on_gripper(msg, side):
        g = grip[side]
        with lock:
            args = json.loads(msg.args) if msg.args else {}
            rec["gripper"][side].append([msg.command, args, msg.sender, int(msg.sequence), int(msg.id)])
            if msg.id != GRIPPER_ID:
                return
            g["sender"], g["sequence"], g["command"] = msg.sender, int(msg.sequence), msg.command
            if msg.command == "reset" and not a.sticky_gripper_error:
                g["error"] = 0
            elif msg.command == "clear_calibration":
                g["calibrated"] = 0
            elif msg.command == "calibrate" and not g["error"]:
                g["calibrated"] = 1
            elif msg.command == "go" and g["calibrated"] and not g["error"]:
                g["target"], g["gripping"], g["missed"] = float(args["position"]), 0, 0
            elif msg.command == "stop":
                g["target"] = None

    subs = []
    for side in robot.arms:
        subs.append(rospy.Subscriber(arm_topic(side, "joint_command"), m["JointCommand"], on_joint_command, side,
                                     tcp_nodelay=True, queue_size=1))
        subs.append(rospy.Subscriber(arm_topic(side, "joint_command_timeout"), std.Float64,
                                     lambda msg, s=side: rec["command_timeout"].__setitem__(s, msg.data)))
        subs.append(rospy.Subscriber(arm_topic(side, "set_speed_ratio"), std.Float64,
                                     lambda msg, s=side: rec["speed_ratio"].__setitem__(s, msg.data)))
        subs.append(rospy.Subscriber(gripper_topic(side, "command"), m["EndEffectorCommand"], on_gripper, side))

    def on_enable(msg):
        with lock:
            rec["enable"].append(bool(msg.data))
            if not state["stopped"] and not state["error"]:
                state["enabled"] = bool(msg.data)

    def on_reset(msg):
        with lock:
            rec["reset"] += 1
            state["stopped"] = state["error"] = False

    def on_stop(msg):
        with lock:
            rec["stop"] += 1
            state["stopped"], state["enabled"] = True, False

    subs += [rospy.Subscriber("/robot/set_super_enable", std.Bool, on_enable),
             rospy.Subscriber("/robot/set_super_reset", std.Empty, on_reset),
             rospy.Subscriber("/robot/set_super_stop", std.Empty, on_stop)]

    def pub(topic, cls, **kw):
        return None if topic in a.silent else rospy.Publisher(topic, cls, queue_size=1, **kw)

    bad = "/robot/state" in a.bad_md5
    p_js = pub("/robot/joint_states", sensor.JointState)
    p_state = pub("/robot/state", m["BadAssemblyState"] if bad else m["AssemblyState"])
    p_end = {s: pub(arm_topic(s, "endpoint_state"), m["EndpointState"]) for s in robot.arms}
    p_coll = {s: pub(arm_topic(s, "collision_detection_state"), m["CollisionDetectionState"]) for s in robot.arms}
    p_gs = {s: pub(gripper_topic(s, "state"), m["EndEffectorState"]) for s in robot.arms}
    p_cuff = {s: pub(cuff_topic(s), m["DigitalIOState"]) for s in robot.arms}
    p_avoid = {s: pub(arm_topic(s, "collision_avoidance_state"), m["CollisionAvoidanceState"]) for s in robot.arms}
    for s in robot.arms:
        pp = pub(gripper_topic(s, "properties"), m["EndEffectorProperties"], latch=True)
        if pp is not None:
            pp.publish(m["EndEffectorProperties"](id=GRIPPER_ID, ui_type=a.ui_type, manufacturer="Rethink Robotics",
                                                  product="Electric Parallel Gripper", controls_position=True))

    rate = rospy.Rate(100)
    dt = 0.01
    try:
        while not rospy.is_shutdown():
            with lock:
                names = sorted(joints)
                if p_js:
                    p_js.publish(sensor.JointState(name=names, position=[joints[n] for n in names],
                                                   velocity=[0.0] * len(names), effort=[0.0] * len(names)))
                if p_state:
                    fields = dict(ready=True, enabled=state["enabled"], stopped=state["stopped"],
                                  error=state["error"], estop_button=0)
                    if not bad:
                        fields["estop_source"] = 0
                    p_state.publish(p_state.data_class(**fields))
                for s in robot.arms:
                    if p_end[s]:
                        e = m["EndpointState"]()
                        e.pose.position.x, e.pose.position.y, e.pose.position.z = 0.7, -0.2, 0.1
                        e.pose.orientation.x, e.pose.orientation.w = 1.0, 0.0
                        e.wrench.force.z = -4.5
                        p_end[s].publish(e)
                    if p_cuff[s]:
                        p_cuff[s].publish(m["DigitalIOState"](state=0, isInputOnly=True))
                    if p_avoid[s]:
                        p_avoid[s].publish(m["CollisionAvoidanceState"]())
                    if p_coll[s]:
                        hit = s == "right" and a.collide_after and right_commands[0] >= a.collide_after
                        p_coll[s].publish(m["CollisionDetectionState"](collision_state=bool(hit)))
                    g = grip[s]
                    if g["target"] is not None:
                        step = 200.0 * dt
                        delta = g["target"] - g["position"]
                        new = g["position"] + max(-step, min(step, delta))
                        if a.object is not None and s == "right" and delta < 0 and new <= a.object:
                            new, g["gripping"], g["target"] = a.object, 1, None
                        elif abs(new - g["target"]) < 1e-6:
                            g["target"] = None
                            if new <= 0.5 and delta < 0:
                                g["missed"] = 1
                        g["position"] = new
                    if p_gs[s]:
                        p_gs[s].publish(m["EndEffectorState"](
                            id=GRIPPER_ID, enabled=1, calibrated=g["calibrated"], ready=1,
                            moving=int(g["target"] is not None), gripping=g["gripping"], missed=g["missed"],
                            error=g["error"], position=g["position"], force=30.0 if g["gripping"] else 0.0,
                            command=g["command"], command_sender=g["sender"], command_sequence=g["sequence"]))
            rate.sleep()
    except rospy.ROSInterruptException:
        pass
    finally:
        with lock:
            with open(a.record, "w") as f:
                json.dump(rec, f)


if __name__ == "__main__":
    main()
