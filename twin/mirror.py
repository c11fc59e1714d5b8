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
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

log = logging.getLogger(__name__)


def sync_twin(world, driver, arms=None) -> dict[str, np.ndarray]:
    """Set the twin's arm joints and fingers to the driver's measured state.

    Args:
        world: the twin (``twin.world.World``).
        driver: any connected driver; its ``joint_positions`` (rad) and ``gripper_opening`` (m)
            are read.
        arms: which arms (default all).

    Returns:
        ``{side: joint positions (7, rad)}`` as set.
    """
    robot = world.robot_config
    out = {}
    for side in arms or list(robot.arms):
        cfg = robot.arm(side)
        q = np.asarray(driver.joint_positions(side), dtype=float)
        world.reset_joints(cfg.joints, q)
        g = cfg.gripper
        travel = g.travel_from_gap(float(driver.gripper_opening(side)))
        world.reset_joints(g.joints, [travel, g.mimic.multiplier * travel])
        out[side] = q
    return out


@dataclass
class MirrorStats:
    """How the mirror kept up."""

    updates: int
    duration: float          # s
    achieved_rate_hz: float
    max_interval: float      # s, longest gap between two updates


class Mirror:
    """Follow ``driver``'s joints in ``world`` at a fixed rate.

    Args:
        driver: a connected driver (read-only is enough).
        world: the twin.
        clock: monotonic time (s); ``sleep``: waits that many seconds (injectable for tests).
    """

    def __init__(self, driver, world, arms=None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        self.driver, self.world, self.arms = driver, world, arms
        self.clock, self.sleep = clock, sleep
        self.last: dict[str, np.ndarray] = {}

    def step(self) -> dict[str, np.ndarray]:
        """One update: read the robot, set the twin."""
        self.last = sync_twin(self.world, self.driver, self.arms)
        return self.last

    def run(self, rate_hz: float = 30.0, duration: float | None = None,
            should_stop: Callable[[], bool] | None = None) -> MirrorStats:
        """Update at ``rate_hz`` until ``duration`` (s) passes, ``should_stop()`` is true, or
        Ctrl-C (which ends the loop cleanly)."""
        if not rate_hz > 0:
            raise ValueError(f"rate must be positive, got {rate_hz}")
        period = 1.0 / rate_hz
        t0 = self.clock()
        times = []
        try:
            while True:
                now = self.clock()
                if duration is not None and now - t0 >= duration:
                    break
                if should_stop is not None and should_stop():
                    break
                self.step()
                times.append(self.clock())
                wait = t0 + len(times) * period - self.clock()
                if wait > 0:
                    self.sleep(wait)
        except KeyboardInterrupt:
            log.info("mirror stopped by the operator")
        iv = np.diff(times)
        return MirrorStats(len(times), (times[-1] - times[0]) if times else 0.0,
                           float(1.0 / iv.mean()) if len(iv) else 0.0, float(iv.max()) if len(iv) else 0.0)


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
    from twin.config import SetupConfig
    from twin.drivers import driver_class
    from twin.world import SceneConfig, World

    setup = SetupConfig.from_yaml(args.config)
    if setup.driver.type == "sim":
        print(f"{args.config}: the sim driver is the twin itself; mirror a real-robot config "
              "(e.g. configs/real.yaml)", file=sys.stderr)
        return 2
    world = World(setup.robot, SceneConfig.from_dict(dict(setup.scene), f"{setup.source}: scene"), gui=args.gui)
    driver = driver_class(setup.driver.type).from_setup(setup, world=world, read_only=True,
                                                        use_camera=False, preview=False)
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
