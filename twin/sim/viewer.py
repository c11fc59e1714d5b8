"""What the scene viewer (``python -m twin.scene``) shows: false-colour depth and segmentation,
contact sheets of object sets, and the twin's physics / render speed."""
from __future__ import annotations

import time

import cv2
import numpy as np

from twin.sim.camera import SimCamera
from twin.sim.driver import camera_for_setup
from twin.config import SetupConfig
from twin.sim.world import World


def colour_depth(depth: np.ndarray) -> np.ndarray:
    """Colour-map a depth image (m, 0 = invalid) to BGR uint8; invalid pixels black."""
    valid = depth > 0
    out = np.zeros(depth.shape + (3,), np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        norm = np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)
        out = cv2.applyColorMap((255 * (1 - norm)).astype(np.uint8), cv2.COLORMAP_JET)
        out[~valid] = 0
    return out


def colour_segmentation(seg: np.ndarray) -> np.ndarray:
    """Each body id its own colour (BGR uint8); background black."""
    rng = np.random.default_rng(12345)
    lut = rng.integers(40, 255, size=(max(int(seg.max()) + 2, 2), 3), dtype=np.uint8)
    out = lut[np.clip(seg, -1, None) + 1]
    out[seg < 0] = 0
    return out


def make_camera(world: World, setup: SetupConfig, rng: np.random.Generator) -> SimCamera:
    """The twin's camera as its driver has it (``twin.sim.camera.camera_for_setup``)."""
    return camera_for_setup(setup, world, rng=rng)


def contact_sheet(world: World, camera: SimCamera, objects, columns: int = 4, tile: int = 240) -> np.ndarray:
    """Render each object alone at the centre of the object region, crop around it, tile them."""
    s = world.scene
    centre = ((s.object_x_range[0] + s.object_x_range[1]) / 2, (s.object_y_range[0] + s.object_y_range[1]) / 2)
    tiles = []
    for spec in objects:
        world.remove_objects()
        world.add_object(spec, centre, 0.5)
        world.settle()
        f = camera.render(noise=False)
        ys, xs = np.nonzero(f.segmentation == world.objects[spec.name].body)
        cu, cv = (int(xs.mean()), int(ys.mean())) if len(xs) else (f.rgb.shape[1] // 2, f.rgb.shape[0] // 2)
        half = 70
        crop = f.rgb[max(cv - half, 0):cv + half, max(cu - half, 0):cu + half]
        img = cv2.resize(crop, (tile, tile), interpolation=cv2.INTER_AREA)[..., ::-1].copy()
        cv2.putText(img, spec.name, (6, tile - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, spec.name, (6, tile - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    world.remove_objects()
    rows = int(np.ceil(len(tiles) / columns))
    sheet = np.full((rows * tile, columns * tile, 3), 255, np.uint8)
    for i, t in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * tile:(r + 1) * tile, c * tile:(c + 1) * tile] = t
    return sheet


def bench(world: World, camera: SimCamera, steps: int = 2000, frames: int = 10) -> dict:
    """Physics steps per second with the scene loaded, and ms per rendered frame."""
    t = time.perf_counter()
    world.step(steps)
    sps = steps / (time.perf_counter() - t)
    camera.render()
    times = []
    for _ in range(frames):
        t = time.perf_counter()
        camera.render()
        times.append(time.perf_counter() - t)
    i = camera.intrinsics
    return {"physics_steps_per_s": round(sps, 1), "time_step_s": world.scene.time_step,
            "realtime_factor": round(sps * world.scene.time_step, 2),
            "frame_ms_median": round(1e3 * float(np.median(times)), 1),
            "frame_size": f"{i.width}x{i.height}", "objects": len(world.objects),
            "renderer": "TinyRenderer"}
