"""The twin's physics step with one of its speed options on (the default) and off, in turn.

    python -m experiments.physics_speed [--option merge_fixed_links|freeze_parked|weld_parked] [--blocks 40]
                                        [--steps 250] [--out FILE]

Two twins of ``configs/sim.yaml``'s scene, alike but for ``--option``: ``merge_fixed_links``
(the robot's fixed-joint links folded into their parents, ``twin.sim.merged_urdf``) or
``freeze_parked`` (the arm that is not grasping and the head stand still kinematically,
``twin.sim.world.World.freeze_joints``; off, their motors hold them) or ``weld_parked`` (in a
twin that commands one arm, ``World``'s ``one_arm``, those joints are fixed joints; off, they are
frozen), true on one and false on
the other, each with a set1 object on the table and the grasping arm swinging over it and back
(the same commands on both).  ``--blocks`` blocks of ``--steps`` physics steps (``World.step``,
the kinematic hold included) run on each in turn, so that the machine's slow spells fall on both
alike; the median ms per step of each side, their ratio, and the largest difference of the
grasping arm's joints between the two (rad: the solver's rounding and its early stop below its
residual threshold) go into ``--out`` (JSON; default
``experiments/results/quickstart/physics_speed_<option>.json``) with the machine and commit.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np

from experiments import headline as hl
from twin.config import SetupConfig
from twin.objects import load_object_set
from twin.sim.world import World

OBJECT = "toy_cube"


#: The scene options it compares (``twin.config.SceneConfig``).
OPTIONS = ("merge_fixed_links", "freeze_parked", "weld_parked")


def make_twin(setup: SetupConfig, option: str, on: bool) -> World:
    """A twin of ``setup``'s scene with ``option`` on or off, an object placed.  Only the
    welding's twins are the trial's (``one_arm``): the other options' are compared unwelded."""
    one_arm = setup.driver.arm if option == "weld_parked" else None
    w = World(setup.robot, dataclasses.replace(setup.scene, **{option: on}), one_arm=one_arm)
    w.add_object(load_object_set("set1").get(OBJECT), (0.68, -0.22), 0.0)
    w.settle()
    return w


def block(w: World, k0: int, steps: int) -> tuple[float, np.ndarray]:
    """``steps`` physics steps with the grasping arm commanded along its swing from step ``k0``:
    (s per step, the arm's joints at the end)."""
    arm = w.robot_config.arm()
    q0 = np.asarray(arm.neutral, dtype=float)
    t = time.perf_counter()
    for k in range(k0, k0 + steps):
        if k % 2 == 0:                               # a 100 Hz setpoint, two steps each
            w.hold_joints(arm.joints, q0 + 0.25 * np.sin(k / 200.0), arm.max_effort)
        w.step()
    return (time.perf_counter() - t) / steps, w.joint_states(arm.joints)[0]


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.physics_speed", description=__doc__.split("\n\n")[0])
    p.add_argument("--blocks", type=int, default=40, help="blocks per side, in turn (default 40)")
    p.add_argument("--steps", type=int, default=250, help="physics steps per block (default 250)")
    p.add_argument("--option", choices=OPTIONS, default="merge_fixed_links",
                   help="the scene option compared on and off (default merge_fixed_links)")
    p.add_argument("--out", type=Path, default=None,
                   help="JSON (default experiments/results/quickstart/physics_speed_<option>.json)")
    args = p.parse_args(argv)
    if args.blocks < 1 or args.steps < 2:
        p.error(f"--blocks must be >= 1 and --steps >= 2, got {args.blocks} and {args.steps}")
    out = args.out or hl.ROOT / "experiments" / "results" / "quickstart" / f"physics_speed_{args.option}.json"
    setup = SetupConfig.from_yaml(None)
    worlds = {"on": make_twin(setup, args.option, True), "off": make_twin(setup, args.option, False)}
    times = {side: [] for side in worlds}
    largest = 0.0
    try:
        for b in range(args.blocks):
            q = {}
            for side in (("on", "off") if b % 2 == 0 else ("off", "on")):
                dt, q[side] = block(worlds[side], b * args.steps, args.steps)
                times[side].append(dt * 1e3)
            largest = max(largest, float(np.abs(q["on"] - q["off"]).max()))
    finally:
        for w in worlds.values():
            w.close()
    med = {side: statistics.median(v) for side, v in times.items()}
    result = {"command": " ".join(["python -m experiments.physics_speed", *(argv if argv is not None else sys.argv[1:])]),
              "machine": hl.machine(), "commit": hl.commit(out), "option": args.option,
              "blocks": args.blocks, "steps": args.steps,
              "ms_per_step": {side: round(v, 4) for side, v in med.items()},
              "ratio_on_to_off": round(med["on"] / med["off"], 3),
              "largest_joint_difference_rad": largest}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"ms per physics step, {args.option}: on {med['on']:.4f}, off {med['off']:.4f}, "
          f"ratio {result['ratio_on_to_off']}; the grasping arm's joints within {largest:.2e} rad; {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
