"""Scene viewer: build the twin's lab and look at it through the torso camera.

    python -m twin.scene --objects set1 [--seed S] [--gui] [--snapshot DIR]
    python -m twin.scene --objects set1 --contact-sheet objects/set1_contact_sheet.png
    python -m twin.scene --objects set1 --bench
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from twin.config import ConfigError, SetupConfig
from twin.objects import load_object_set
from twin.sim.viewer import bench, colour_depth, colour_segmentation, contact_sheet, make_camera
from twin.sim.world import World


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.scene", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="set1", help="object set name or YAML path (default set1)")
    p.add_argument("--config", default=None, help="setup file (default configs/sim.yaml)")
    p.add_argument("--seed", type=int, default=0, help="seed of the object placement and noise")
    p.add_argument("--count", type=int, default=6, help="how many objects of the set to place")
    p.add_argument("--gui", action="store_true", help="open the PyBullet GUI")
    p.add_argument("--snapshot", type=Path, help="write rgb.png, depth.png, segmentation.png here")
    p.add_argument("--contact-sheet", type=Path, help="render every object of the set into one image")
    p.add_argument("--bench", action="store_true", help="print physics steps/s and ms per frame (JSON)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.count < 1:
            raise ConfigError(f"--count must be >= 1, got {args.count}")
        setup = SetupConfig.from_yaml(args.config)
        objects = load_object_set(args.objects)
        scene = setup.scene
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    with World(setup.robot, scene, gui=args.gui) as world:
        camera = make_camera(world, setup, rng)
        if args.contact_sheet:
            sheet = contact_sheet(world, camera, list(objects))
            args.contact_sheet.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(args.contact_sheet), sheet)
            print(f"wrote {args.contact_sheet} ({len(objects)} objects)")
            return 0
        chosen = list(objects)
        rng.shuffle(chosen)
        chosen = chosen[:args.count]
        world.place_objects(chosen, rng, min_separation=0.06)
        for name in world.objects:
            p = world.object_pose(name)[:3, 3]
            print(f"{name:14s} at x={p[0]:.3f} y={p[1]:.3f} z={p[2]:.3f} m (base frame)")
        if args.bench:
            print(json.dumps(bench(world, camera)))
        if args.snapshot:
            f = camera.render()
            args.snapshot.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(args.snapshot / "rgb.png"), f.rgb[..., ::-1])
            cv2.imwrite(str(args.snapshot / "depth.png"), colour_depth(f.depth))
            cv2.imwrite(str(args.snapshot / "segmentation.png"), colour_segmentation(f.segmentation))
            cv2.imwrite(str(args.snapshot / "depth_m.tiff"), f.depth)
            print(f"wrote rgb.png, depth.png, segmentation.png, depth_m.tiff to {args.snapshot}")
        if args.gui:
            print("GUI open: Ctrl-C to quit")
            try:
                while True:
                    world.step()
                    time.sleep(world.scene.time_step)
            except KeyboardInterrupt:
                pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
