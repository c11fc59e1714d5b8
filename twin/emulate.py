"""The twin as a Baxter on a ROS 1 master, for testing the real-robot driver hardware-in-the-loop.

    python -m twin.emulate [--config configs/sim.yaml] [--objects set1] [--seed 0]
                           [--start-disabled] [--gripper-calibrated] [--gripper-error] ...

Run a master first (``roscore``) and point ``ROS_MASTER_URI`` at it; then run the driver with
``configs/emulated.yaml``.  The emulator serves Baxter's topics (``/robot/...``) and the torso
D435's (``/camera/...``) from the twin stepping in real time, and its own under
``/twin/emulator/`` (the e-stop, fault injection, placing objects; ``twin.sim.emulator``).

Keys on standard input (then Enter): ``e`` press the e-stop, ``r`` release it (then reset and
enable, as on Baxter), ``p NAME`` place an object of the set (``p``: the next), ``c`` clear the
table, ``q`` quit.
"""
from __future__ import annotations

import argparse
import logging
import sys

from twin.sim.emulator import EMULATOR_TOPICS, GRIPPER_ACKS


def build_parser() -> argparse.ArgumentParser:
    topics = "\n".join(f"  {t} ({typ}): {what}" for t, (typ, what) in EMULATOR_TOPICS.items())
    p = argparse.ArgumentParser(prog="python -m twin.emulate", description=__doc__,
                                epilog="emulator topics:\n" + topics,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="the twin's setup file (default configs/sim.yaml)")
    p.add_argument("--objects", default=None, help="object set to place from (e.g. set1)")
    p.add_argument("--seed", type=int, default=0, help="seed of placement and depth noise (as twin.trial's)")
    p.add_argument("--real-time-factor", type=float, default=1.0, help="simulated s per wall-clock s (default 1)")
    p.add_argument("--lag", type=float, default=None,
                   help="s, joint controller time constant (default: the setup's fidelity.arm.lag, 0.05)")
    p.add_argument("--rate", type=float, default=100.0, help="Hz of the robot's state topics (default 100)")
    p.add_argument("--camera-fps", type=float, default=2.0, help="most camera frames rendered a second (default 2)")
    p.add_argument("--no-camera", action="store_true", help="do not publish the torso camera")
    p.add_argument("--no-camera-noise", action="store_true", help="no D435 depth noise")
    p.add_argument("--start-disabled", action="store_true", help="the robot starts disabled")
    p.add_argument("--gripper-calibrated", action="store_true", help="the grippers start calibrated")
    p.add_argument("--gripper-error", action="store_true", help="the grippers start in error")
    p.add_argument("--stall-joint-states", action="store_true", help="start with /robot/joint_states silent")
    p.add_argument("--homing-time", type=float, default=0.5, help="s /robot/state's ready stays false after an "
                   "enable (default 0.5)")
    p.add_argument("--collision-pause", type=float, default=2.0, help="s the arm stops after a detected collision, "
                   "the flag held (default 2)")
    p.add_argument("--robot-error", action="store_true", help="start with /robot/state's non-fatal error set")
    p.add_argument("--gripper-ack", choices=GRIPPER_ACKS, default="echo",
                   help="gripper acknowledgements: the sequence (echo), 0 (zero), late (delay), the first copy "
                   "lost (drop)")
    p.add_argument("--gripper-ack-delay", type=float, default=0.3, help="s, the 'delay' acknowledgement's (default 0.3)")
    p.add_argument("--stall-endpoint-state", action="store_true", help="start with endpoint_state silent")
    p.add_argument("--command-latency", type=float, default=0.0, help="s each joint and gripper command takes "
                   "to take effect (default 0)")
    p.add_argument("--command-jitter", type=float, default=0.0, help="s, up to this much more latency (default 0)")
    p.add_argument("--software-version", default="1.2.0", help="rosparam /rethink/software_version (default 1.2.0)")
    p.add_argument("--duration", type=float, default=None, help="quit after this many seconds")
    p.add_argument("--node-name", default="baxter_emulator", help="ROS node name (default baxter_emulator)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    # The twin's own logger: rospy's logging set-up later takes over the root logger.
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    twin_log = logging.getLogger("twin")
    twin_log.addHandler(handler)
    twin_log.setLevel(logging.INFO)
    twin_log.propagate = False
    from twin.config import ConfigError, SetupConfig
    from twin.objects import load_object_set
    from twin.ros import RosError
    from twin.sim.emulator import Emulator, EmulatorOptions

    try:
        setup = SetupConfig.from_yaml(args.config)
        objects = load_object_set(args.objects) if args.objects else None
        options = EmulatorOptions(seed=args.seed, real_time_factor=args.real_time_factor, lag=args.lag,
                                  rate_hz=args.rate, camera=not args.no_camera, camera_fps=args.camera_fps,
                                  camera_noise=not args.no_camera_noise, start_disabled=args.start_disabled,
                                  gripper_calibrated=args.gripper_calibrated, gripper_error=args.gripper_error,
                                  stall_joint_states=args.stall_joint_states, homing_time=args.homing_time,
                                  collision_pause=args.collision_pause, robot_error=args.robot_error,
                                  gripper_ack=args.gripper_ack, gripper_ack_delay=args.gripper_ack_delay,
                                  stall_endpoint_state=args.stall_endpoint_state,
                                  command_latency=args.command_latency, command_jitter=args.command_jitter,
                                  software_version=args.software_version)
    except (ConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    emulator = Emulator(setup, options, objects)
    try:
        emulator.start_ros(args.node_name)
        emulator.run(args.duration)
    except RosError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        emulator.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
