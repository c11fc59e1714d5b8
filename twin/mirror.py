"""Mirror mode: the twin follows the real robot's joint states live.

    python -m twin.mirror --config configs/real.yaml [--gui] [--rate 30] [--duration S]

The driver connects read-only (the robot is not enabled, nothing is commanded): joint angles of
both arms and the gripper openings are read at ``--rate`` Hz and set on the twin's robot
kinematically, so the PyBullet GUI shows what the real robot does.
"""
from __future__ import annotations

import argparse
import logging
import sys

from twin.sim.mirror import Mirror


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.mirror", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="setup file of the real robot (configs/real.yaml)")
    p.add_argument("--gui", action="store_true", help="show the twin in the PyBullet GUI")
    p.add_argument("--rate", type=float, default=30.0, help="updates per second (default 30)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from twin.config import ConfigError, SetupConfig
    from twin.drivers import DriverError, create_driver, driver_class
    from twin.ros import RosError
    from twin.sim.world import World

    try:
        setup = SetupConfig.from_yaml(args.config)
        if driver_class(setup.driver.type).is_twin:
            raise ConfigError(f"{args.config}: the {setup.driver.type} driver is the twin itself; mirror a "
                              "real-robot config (e.g. configs/real.yaml)")
        driver = create_driver(setup, read_only=True)
        driver.connect()
    except (ConfigError, DriverError, RosError) as exc:   # ROS missing, the robot unreachable, ...
        print(f"error: {exc}", file=sys.stderr)
        return 2
    world = World(setup.robot, setup.scene, gui=args.gui)
    try:
        with driver:
            stats = Mirror(driver, world).run(args.rate, args.duration)
    finally:
        world.close()
    print(f"mirrored {stats.updates} updates in {stats.duration:.1f} s at {stats.achieved_rate_hz:.1f} Hz "
          f"(longest gap {stats.max_interval * 1e3:.0f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
