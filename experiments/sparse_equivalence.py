"""Does the sparse inference path give the folded dense model's answers?

    python -m experiments.sparse_equivalence [--checkpoint FILE] [--objects set1] [--trials 5]
                                             [--data DIR] [--json]

For each frame the set1 trial sees (the twin stages every attempt as the trial does: same
seed, same placements, same camera noise) and for each image of a twin dataset (``--data``,
written by ``python -m twin.datagen``), the checkpoint's maps are computed twice, on the dense
kernels and on the sparse path (``twin.perception.precision.inference_model``), and compared:
the largest absolute difference of the four maps and whether the decoded best grasp is the
same (centre within 0.001 px, angle within 1e-4 rad, opening within 0.01 px).  Exit code 1 when a frame
differs by more than ``--tolerance`` (default 1e-4) or a best grasp changes.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from twin import paths
from twin.config import SetupConfig
from twin.drivers import create_driver
from twin.nets import checkpoint
from twin.objects import load_object_set
from twin.perception.decode import decode
from twin.perception.detector import GraspDetector
from twin.perception.crop import workspace_crop
from twin.perception.preprocess import CropBox
from twin.sim.stage import TwinStage


def same_grasp(a, b) -> bool:
    """The decoded best grasps of two map sets agree (both empty counts as agreeing)."""
    if not a or not b:
        return not a and not b
    # Centres are centroids of the peak's plateau: equal up to float rounding of the sums.
    return (abs(a[0].x - b[0].x) <= 1e-3 and abs(a[0].y - b[0].y) <= 1e-3
            and abs(a[0].angle - b[0].angle) <= 1e-4 and abs(a[0].opening - b[0].opening) <= 1e-2)


def compare_maps(dense: np.ndarray, sparse: np.ndarray) -> tuple[float, bool]:
    """(max |dense - sparse| over the four maps, whether the best grasp is the same)."""
    diff = float(np.max(np.abs(dense - sparse)))
    return diff, same_grasp(decode(*dense, n=1), decode(*sparse, n=1))


def trial_frames(ck_path, objects: str, trials: int, seed: int = 0):
    """(name, dense maps, sparse maps) of every frame a ``--seed`` trial of ``objects`` sees."""
    setup = SetupConfig.from_yaml(None)
    intr, _ = setup.intrinsics()
    table_z = setup.scene.table_height - setup.robot.base_xyz[2]
    box = CropBox(*workspace_crop(intr, setup.extrinsics().matrix, setup.scene.object_x_range,
                                  setup.scene.object_y_range, table_z))
    dense = GraspDetector.from_checkpoint(ck_path, box, bf16=False, sparse_kernel=False)
    sparse = GraspDetector.from_checkpoint(ck_path, box, bf16=False, sparse_kernel=True)
    stage = TwinStage(setup, seed)
    try:
        with create_driver(setup, world=stage.world) as driver:
            for i, spec in enumerate(load_object_set(objects)):
                for t in range(trials):
                    stage.prepare(spec, i, t)
                    frame = driver.capture()
                    yield f"{spec.name}/{t}", dense.detect(frame).maps, sparse.detect(frame).maps
    finally:
        stage.close()


def dataset_images(ck_path, data: str):
    """(name, dense maps, sparse maps) of every image of the twin dataset in ``data``."""
    from twin.datasets.dataset import make_dataset
    from twin.perception.precision import inference_model

    ck = checkpoint.read(ck_path)
    dense = inference_model(checkpoint.model_from(ck, fold=True), sparse_kernel=False)
    sparse = inference_model(checkpoint.model_from(ck, fold=True), sparse_kernel=True)
    ds = make_dataset("twin", data, split=None, train=False, augment=None)
    for i in range(len(ds)):
        x = ds[i]["x"][None]
        with torch.inference_mode():
            a = torch.cat(dense(x.contiguous(memory_format=torch.channels_last)), 1)[0].numpy()
            b = torch.cat(sparse(x), 1)[0].numpy()
        yield f"image {i}", a, b


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.sparse_equivalence", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=str(paths.CHECKPOINTS_DIR / "sparse-grconvnet-k10.pt"))
    p.add_argument("--objects", default="set1")
    p.add_argument("--trials", type=int, default=5, help="attempts per object, as the trial's default")
    p.add_argument("--data", default=None, help="a twin dataset folder to compare on as well")
    p.add_argument("--tolerance", type=float, default=1e-4)
    p.add_argument("--json", action="store_true")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    sources = {"trial_frames": trial_frames(args.checkpoint, args.objects, args.trials)}
    if args.data:
        sources["dataset_images"] = dataset_images(args.checkpoint, args.data)
    report = {"checkpoint": args.checkpoint, "tolerance": args.tolerance}
    ok = True
    for key, frames in sources.items():
        diffs, changed = [], []
        for name, a, b in frames:
            d, same = compare_maps(a, b)
            diffs.append(d)
            if not same:
                changed.append(name)
        report[key] = {"n": len(diffs), "max_abs_diff": max(diffs) if diffs else None,
                       "best_grasp_changed": changed}
        ok &= bool(diffs) and max(diffs) <= args.tolerance and not changed
    report["ok"] = ok
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        for key in sources:
            r = report[key]
            print(f"{key}: {r['n']} frames, max |dense - sparse| {r['max_abs_diff']:.2e}, "
                  f"best grasp changed on {len(r['best_grasp_changed'])} {r['best_grasp_changed'][:5]}")
        print("same answers" if ok else "DIFFERENT answers")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
