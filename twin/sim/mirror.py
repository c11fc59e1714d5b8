"""Mirror mode: the twin follows the real robot's joint states live (``python -m twin.mirror``).

The driver connects read-only (the robot is not enabled, nothing is commanded): joint angles of
both arms and the gripper openings are read and set on the twin's robot kinematically.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

log = logging.getLogger(__name__)


def sync_twin(world, driver, arms=None) -> dict[str, np.ndarray]:
    """Set the twin's arm joints and fingers to the driver's measured state.

    Args:
        world: the twin (``twin.sim.world.World``).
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
