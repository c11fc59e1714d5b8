"""Touch-off: measure the real table's height in Baxter's base frame and write it into the setup
file's ``scene`` section, so the twin (preview, executive, workspace) uses the measured table
instead of the pedestal's nominal height.

The operator jogs the gripper (Baxter's cuff: zero-g mode) until the finger tips rest on the
table, then presses Enter; the driver, connected read-only (it never enables or commands the
robot, so it does not close the gripper either), reads ``tcp_pose``.  The table top is
``FINGER_TIP_BELOW_TCP`` below the TCP: the parallel fingers' tips are that far below it however
wide they are open, so the fingers may stay as they are.

    python -m twin.touchoff --config configs/real.yaml [--arm right] [--samples 3]
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Callable

import numpy as np

from twin.config import ConfigError, SetupConfig, write_setting

log = logging.getLogger(__name__)

#: m, how far the finger pads reach below the TCP (``twin.grasp_geometry``: 5.3 mm).
FINGER_TIP_BELOW_TCP = 0.0053
#: m, touches that differ by more than this are refused (the fingers were not on the table).
MAX_SPREAD = 0.003


def table_z_from_touches(tcp_z: list[float]) -> float:
    """Table top z (m, base frame) from the TCP heights (m, base frame) of several touches.

    Raises:
        ValueError: no touches, or touches more than ``MAX_SPREAD`` apart.
    """
    if not tcp_z:
        raise ValueError("no touch was measured")
    z = np.asarray(tcp_z, dtype=float)
    if z.max() - z.min() > MAX_SPREAD:
        raise ValueError(f"the touches differ by {1e3 * (z.max() - z.min()):.1f} mm (more than "
                         f"{1e3 * MAX_SPREAD:.0f} mm): were the finger tips on the table each time?")
    return float(np.mean(z)) - FINGER_TIP_BELOW_TCP


def write_table_height(path: str | Path, table_height: float) -> str:
    """Set ``scene.table_height`` (m above the floor, as ``SceneConfig`` reads it) in the YAML
    file at ``path``, keeping its other lines and comments; the new text.

    Raises:
        ConfigError: the file has no ``scene`` section.
    """
    return write_setting(path, "scene", "table_height", f"{table_height:.4f}",
                         "m, measured by python -m twin.touchoff")


def touch_off(driver, arm: str, samples: int, ask: Callable[[str], str] = input) -> float:
    """Ask the operator for ``samples`` touches and return the table top z (m, base frame)."""
    z = []
    for i in range(samples):
        ask(f"touch {i + 1} of {samples}: jog the finger tips onto the table (zero-g: hold the cuff; open or "
            "shut, their tips are at the same height), let go, then press Enter ")
        z.append(float(driver.tcp_pose(arm)[2, 3]))
        print(f"  TCP z = {z[-1]:.4f} m (base frame)")
    return table_z_from_touches(z)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.touchoff", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="the setup file (configs/real.yaml); its scene is updated")
    p.add_argument("--arm", default=None, help="the arm that touches (default: the driver's)")
    p.add_argument("--samples", type=int, default=3, help="touches to average")
    p.add_argument("--dry-run", action="store_true", help="measure and print, do not write the file")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from twin.drivers import driver_class
    from twin.drivers.base import DriverError
    from twin.ros import RosError

    try:
        setup = SetupConfig.from_yaml(args.config)
        arm = args.arm or setup.driver.arm
        if setup.driver.type != "baxter":
            raise ConfigError(f"{args.config}: the touch-off measures a real robot's table; this setup's "
                              f"driver is {setup.driver.type!r}, not 'baxter'")
        driver = driver_class(setup.driver.type).from_setup(setup, read_only=True)
        with driver:
            table_z = touch_off(driver, arm, args.samples)
    except (ConfigError, DriverError, RosError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    height = table_z + setup.robot.base_xyz[2]
    print(f"table top: z = {table_z:.4f} m in the base frame, table_height = {height:.4f} m above the floor")
    if not args.dry_run:
        write_table_height(args.config, height)
        print(f"wrote scene.table_height: {height:.4f} to {args.config}; set workspace min z to at least "
              f"{table_z + 0.008:.3f} m (8 mm above the table)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
