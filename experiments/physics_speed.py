"""The twin's physics step with the parked arm frozen and with it held by its motors, in turn.

    python -m experiments.physics_speed [--blocks 40] [--steps 250] [--out FILE]

Two twins of ``configs/sim.yaml``'s scene, one with ``scene: {freeze_parked: true}`` (the
default: the arm that is not grasping and the head stand still kinematically,
``twin.sim.world.World.freeze_joints``) and one with ``false`` (their motors hold them), each
with a set1 object on the table and the grasping arm swinging over it and back (the same
commands on both).  ``--blocks`` blocks of ``--steps`` physics steps (``World.step``, the
kinematic hold included) run on each in turn, so that the machine's slow spells fall on both
alike; the median ms per step of each side, their ratio, and the largest difference of the
grasping arm's joints between the two (rad; only the solver's early stop, below its residual
threshold, separates them) go into ``--out`` (JSON) with the machine and commit.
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


def make_twin(setup: SetupConfig, freeze: bool) -> World:
    """A twin of ``setup``'s scene with the parked arm frozen or motor-held, an object placed."""
    w = World(setup.robot, dataclasses.replace(setup.scene, freeze_parked=freeze))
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
    p.add_argument("--out", type=Path, default=hl.ROOT / "experiments" / "results" / "quickstart" / "physics_speed.json")
    args = p.parse_args(argv)
    if args.blocks < 1 or args.steps < 2:
        p.error(f"--blocks must be >= 1 and --steps >= 2, got {args.blocks} and {args.steps}")
    setup = SetupConfig.from_yaml(None)
    worlds = {"frozen": make_twin(setup, True), "motors": make_twin(setup, False)}
    times = {side: [] for side in worlds}
    largest = 0.0
    try:
        for b in range(args.blocks):
            q = {}
            for side in (("frozen", "motors") if b % 2 == 0 else ("motors", "frozen")):
                dt, q[side] = block(worlds[side], b * args.steps, args.steps)
                times[side].append(dt * 1e3)
            largest = max(largest, float(np.abs(q["frozen"] - q["motors"]).max()))
    finally:
        for w in worlds.values():
            w.close()
    med = {side: statistics.median(v) for side, v in times.items()}
    result = {"command": " ".join(["python -m experiments.physics_speed", *(argv if argv is not None else sys.argv[1:])]),
              "machine": hl.machine(), "commit": hl.commit(args.out), "blocks": args.blocks, "steps": args.steps,
              "ms_per_step": {side: round(v, 4) for side, v in med.items()},
              "ratio_frozen_to_motors": round(med["frozen"] / med["motors"], 3),
              "largest_joint_difference_rad": largest}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"ms per physics step: frozen {med['frozen']:.4f}, motors {med['motors']:.4f}, "
          f"ratio {result['ratio_frozen_to_motors']}; the grasping arm's joints within {largest:.2e} rad; {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
