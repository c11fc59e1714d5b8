"""Check that generated images look like the trial's frames.

Renders set1's toy cube on the table twice: as a trial frame (``twin.sim.world.World`` with Baxter,
``twin.sim.driver.SimBaxter.capture``, cropped with ``twin.perception.crop.workspace_crop``) and as the
data generator renders it (no robot, randomisation off).  Prints the pixel difference and writes
the two crops and 4x their difference side by side.

    python experiments/datagen/compare_trial_render.py [--out experiments/datagen/trial_vs_generated.png]
"""
from __future__ import annotations

import argparse

import cv2
import numpy as np

from twin.config import SetupConfig
from twin.datagen.objects import SceneObject
from twin.datagen.scene import GenerationScene, Randomisation
from twin.sim.driver import SimBaxter
from twin.objects import load_object_set
from twin.perception.crop import workspace_crop
from twin.sim.world import World

NO_RANDOMISATION = Randomisation(camera_translation=0.0, camera_rotation_deg=0.0, light_jitter=0.0,
                                 brightness=(1.0, 1.0), channel_gain=(1.0, 1.0), pixel_noise=0.0,
                                 table_color_jitter=0.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="experiments/datagen/trial_vs_generated.png")
    args = ap.parse_args(argv)
    setup = SetupConfig.from_yaml()
    world = World(setup.robot)
    spec = load_object_set("set1").get("toy_cube")
    world.add_object(spec, (0.68, -0.22), 0.3)
    world.settle()
    driver = SimBaxter.from_setup(setup, world=world)
    driver.connect()
    frame = driver.capture()
    u0, v0, s = workspace_crop(frame.intrinsics, frame.T_base_camera, world.scene.object_x_range,
                               world.scene.object_y_range, world.table_top_z)
    trial = frame.rgb[v0:v0 + s, u0:u0 + s]
    obj = SceneObject(name="toy_cube", kind="urdf", urdf=str(spec.urdf), mass=spec.mass, friction=spec.friction)
    scene = GenerationScene(obj, np.random.default_rng(0))
    scene.set_object_pose(world.object_pose("toy_cube"))
    view = scene.render(NO_RANDOMISATION)
    diff = np.abs(trial.astype(int) - view.rgb.astype(int))
    print(f"trial crop {(u0, v0, s)}, generated crop {view.crop}")
    print(f"RGB difference: mean {diff.mean():.4f}, pixels differing by > 10: {(diff.max(axis=2) > 10).mean():.5f}")
    tile = np.hstack([trial, view.rgb, np.clip(diff * 4, 0, 255).astype(np.uint8)])
    cv2.imwrite(args.out, cv2.cvtColor(tile, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out}")
    scene.close()
    world.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
