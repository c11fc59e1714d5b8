"""The camera's frames drawn without the robot (``twin.sim.picture``) over random arm poses: which
frames the picture takes, that each taken one is the frame with the robot to the bit, and what a
frame costs each way.

    python -m experiments.robotless_picture [--poses 40] [--seed 5] [--out FILE]

The twin of ``configs/sim.yaml`` with a set1 object on the table; the grasping arm put at
``--poses`` poses in turn (every other one near neutral, joint noise of 0.5 rad, the others
anywhere within the limits), each rendered (noiseless) with the picture and with the robot in the
scene.  For each pose: why the picture took the frame or not, whether the two frames are the same
(rgb, depth, segmentation), whether the copy without the robot would have been (the check's
answer against the truth: a frame declined that the copy would have got right is a needless
decline), and both render times.  Medians and counts go into ``--out`` (JSON; default
``experiments/results/quickstart/robotless_picture/poses.json``) with the machine and commit.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Optional

import numpy as np

from experiments import headline as hl
from twin.config import SetupConfig
from twin.objects import load_object_set
from twin.sim.driver import SimBaxter
from twin.sim.world import World


def _same(a, b) -> bool:
    return (np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
            and np.array_equal(a.segmentation, b.segmentation))


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.robotless_picture", description=__doc__.split("\n\n")[0])
    p.add_argument("--poses", type=int, default=40, help="arm poses (default 40)")
    p.add_argument("--seed", type=int, default=5, help="the poses' generator (default 5)")
    p.add_argument("--out", type=Path, default=None,
                   help="JSON (default experiments/results/quickstart/robotless_picture/poses.json)")
    args = p.parse_args(argv)
    if args.poses < 1:
        p.error(f"--poses must be >= 1, got {args.poses}")
    out = args.out or hl.ROOT / "experiments" / "results" / "quickstart" / "robotless_picture" / "poses.json"
    setup = SetupConfig.from_yaml(None)
    w = World(setup.robot, setup.scene)
    try:
        cam = SimBaxter.from_setup(setup, world=w).camera
        pic = cam.picture
        w.add_object(load_object_set("set1").get("lego_brick"), (0.68, -0.22), 0.3)
        w.settle()
        arm = setup.robot.arm(setup.robot.default_arm)
        lo, hi = np.array([j.lower for j in arm.limits]), np.array([j.upper for j in arm.limits])
        rng = np.random.default_rng(args.seed)
        cam.render(noise=False)                     # the copies made, outside the timings
        rows = []
        for i in range(args.poses):
            q = (np.array(arm.neutral) + rng.normal(0.0, 0.5, len(lo))) if i % 2 else rng.uniform(lo, hi)
            w.reset_joints(arm.joints, np.clip(q, lo, hi))
            t = time.perf_counter()
            taken = cam.render(noise=False)
            t_picture = time.perf_counter() - t
            why = pic.last
            cam.use_picture(None)
            t = time.perf_counter()
            with_robot = cam.render(noise=False)
            t_world = time.perf_counter() - t
            cam.use_picture(pic)
            rgba = pic._render_copy(cam, cam.light().render_kwargs())[0]
            copy_rgb = np.asarray(rgba, dtype=np.uint8).reshape(with_robot.rgb.shape[0], -1, 4)[..., :3]
            rows.append({"pose": i, "joints": [round(float(x), 4) for x in np.clip(q, lo, hi)], "why": why,
                         "same_frame": _same(taken, with_robot),
                         "robotless_would_be_same": bool(np.array_equal(copy_rgb, with_robot.rgb)),
                         "ms": {"picture": round(t_picture * 1e3, 1), "with_robot": round(t_world * 1e3, 1)}})
            print(f"pose {i}: {why}; same frame {rows[-1]['same_frame']}; "
                  f"{rows[-1]['ms']['picture']:.0f} against {rows[-1]['ms']['with_robot']:.0f} ms")
    finally:
        w.close()
    taken = [r for r in rows if r["why"] == "taken"]
    declined = [r for r in rows if r["why"] != "taken"]
    result = {"command": " ".join(["python -m experiments.robotless_picture", *(argv if argv is not None else sys.argv[1:])]),
              "machine": hl.machine(), "commit": hl.commit(out), "poses": args.poses, "seed": args.seed,
              "taken": len(taken), "declined": dict(Counter(r["why"] for r in declined)),
              "taken_and_not_the_same": sum(not r["same_frame"] for r in taken),
              "declined_though_the_copy_was_right": sum(r["robotless_would_be_same"] for r in declined),
              "median_ms": {"taken_picture": statistics.median(r["ms"]["picture"] for r in taken) if taken else None,
                            "taken_with_robot": statistics.median(r["ms"]["with_robot"] for r in taken) if taken else None,
                            "declined_picture": (statistics.median(r["ms"]["picture"] for r in declined)
                                                 if declined else None),
                            "declined_with_robot": (statistics.median(r["ms"]["with_robot"] for r in declined)
                                                    if declined else None)},
              "rows": rows}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"{len(taken)} of {len(rows)} frames taken, {result['taken_and_not_the_same']} of them not the frame with "
          f"the robot; {len(declined)} declined, {result['declined_though_the_copy_was_right']} of them needlessly; "
          f"median ms taken {result['median_ms']['taken_picture']} against {result['median_ms']['taken_with_robot']}; {out}")
    return 0 if result["taken_and_not_the_same"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
