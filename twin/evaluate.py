"""Rectangle-metric evaluation of a grasp network on a dataset split.

    python -m twin.evaluate --checkpoint C --dataset cornell --path P [--split-file F] \
        [--overlays DIR] [--top-n N] --json

prints ``{"accuracy": ..., "correct": ..., "n_images": ..., "misses": {...}}`` (misses: how
many images missed for each reason of ``twin.grasp.miss_reason``). An image is correct when one of
the network's top-N grasps (decoded by ``twin.perception.decode.decode``) has IoU > 0.25 with some
ground-truth rectangle and an angle within 30° of it (``twin.grasp.is_correct``). Unless given on
the command line, the split (fraction, object-wise, seed, split file) is the one stored in the
checkpoint's training metadata, so a model is scored on the images it did not train on; so is
the crop (an object-centred one is found from the depth image, as on the robot), and so is the
test-time averaging mode (``--tta``, ``twin.nets.tta``; the output's ``"tta"``).

On twin data, ``--sgt`` also tries each image's best grasp in a fresh simulation of its scene
(Jacquard's simulated grasp trial) and adds ``"sgt": {"success_fraction", "success",
"attempted", "outcomes"}``: the physics' verdict, which does not depend on how completely the
scene's grasps were labelled.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

from twin.cluster import ClusterError, add_ray_argument, ray_problem
from twin.perception.precision import autocast, bf16_available, inference_model
from twin.nets.tta import TTA_MODES, with_tta

__all__ = ["EvalResult", "predict_maps", "trained_input", "score_maps", "rectangle_accuracy", "simulated_grasp_trial", "build_parser", "main"]


@dataclass
class EvalResult:
    """Rectangle-metric result on a set of images.

    accuracy: correct / n_images (0.0 for no images); loss: mean training loss on the images
    (None if the model has no ``compute_loss``); per_image: the correct flag of each image in
    dataset order (of the images evaluated); misses: how many images missed for each of
    ``twin.grasp.MISS_REASONS`` (no grasp, off target, wrong angle, too little overlap, both);
    best: each image's best grasp in network-input pixels (None where none was decoded), in the
    order of ``per_image``; indices: the dataset items of ``per_image``.
    """

    accuracy: float
    correct: int
    n_images: int
    loss: Optional[float] = None
    per_image: List[bool] = field(default_factory=list, repr=False)
    misses: Dict[str, int] = field(default_factory=dict)
    best: List[Optional[object]] = field(default_factory=list, repr=False)
    indices: List[int] = field(default_factory=list, repr=False)

    def to_json(self) -> dict:
        return {"accuracy": self.accuracy, "correct": self.correct, "n_images": self.n_images,
                "misses": dict(self.misses)}


@torch.no_grad()
def predict_maps(model: torch.nn.Module, x: torch.Tensor, bf16: bool = False,
                 as_tensor: bool = False):
    """Maps for a batch: x (B, C, H, W) float32 -> (B, 4, H, W) float32 (pos, cos, sin, width),
    numpy (or a CPU tensor with ``as_tensor``), computed in eval mode (the model's mode is
    restored)."""
    was_training = model.training
    model.eval()
    # A model on the sparse kernel may hold no parameters at all (its layers keep plain tensors).
    device = next(iter(model.parameters()), torch.empty(0)).device
    try:
        with torch.inference_mode(), autocast(device.type, bf16):
            out = model(x.to(device).contiguous(memory_format=torch.channels_last))
    finally:
        model.train(was_training)
    maps = torch.cat([o.float() for o in out], dim=1).cpu()
    return maps if as_tensor else maps.numpy()


def _overlay(x: np.ndarray, maps: np.ndarray, preds, gts, correct: bool, path: Path) -> None:
    """Save the input RGB with ground truth (blue) and predictions (green/red), beside Q."""
    import cv2

    rgb = np.transpose(x[1:4], (1, 2, 0))
    rgb = (rgb - rgb.min()) / max(float(rgb.max() - rgb.min()), 1e-6)
    img = np.ascontiguousarray((rgb[:, :, ::-1] * 255).astype(np.uint8))
    for g in gts:
        cv2.polylines(img, [np.round(g.corners).astype(np.int32)], True, (255, 0, 0), 1)
    for p in preds:
        cv2.polylines(img, [np.round(p.corners).astype(np.int32)], True,
                      (0, 200, 0) if correct else (0, 0, 255), 2)
    q = np.clip(maps[0], 0, 1)
    qimg = cv2.applyColorMap((q * 255).astype(np.uint8), cv2.COLORMAP_JET)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate([img, qimg], axis=1))


def trained_input(ck) -> dict:
    """The network input a checkpoint was trained on, as ``make_dataset`` options: out_size,
    crop_centre and crop_side from its data metadata (defaults: 224, the whole image)."""
    data = (ck.metadata or {}).get("data", {})
    return {"out_size": int(data.get("input_size", 224)),
            "crop_centre": data.get("crop_centre") or "image", "crop_side": data.get("crop_side")}


def score_maps(maps: np.ndarray, gts, top_n: int = 1, iou_threshold: float = 0.25,
               angle_threshold_deg: float = 30.0):
    """One image under the rectangle metric: its (4, H, W) maps decoded to the top-N grasps and
    compared with the ground truth ``gts``. Returns (grasps, reason), reason None when correct,
    else one of ``twin.grasp.MISS_REASONS``."""
    from twin.perception.decode import decode
    from twin.grasp import miss_reason

    preds = decode(maps[0], maps[1], maps[2], maps[3], n=top_n)
    return preds, miss_reason(preds, gts, iou_threshold=iou_threshold,
                              angle_threshold_deg=angle_threshold_deg, top_n=top_n)


def rectangle_accuracy(model: torch.nn.Module, dataset, top_n: int = 1, batch_size: int = 8,
                       bf16: Optional[bool] = None, workers: int = 0,
                       indices: Optional[Sequence[int]] = None,
                       iou_threshold: float = 0.25, angle_threshold_deg: float = 30.0,
                       overlays: Optional[os.PathLike] = None,
                       progress: bool = False) -> EvalResult:
    """Rectangle-metric accuracy of ``model`` on ``dataset``.

    Args:
        model: a grasp network (a sparse one may be passed as is; fold it first for speed).
        dataset: a ``twin.datasets`` dataset: items {"x", "y", "index"} and ``.rectangles(i)``
            (ground truth in network-input pixels). It should not augment.
        top_n: an image is correct if one of its N best grasps matches.
        batch_size, workers: DataLoader settings.
        bf16: bf16 autocast; default: where ``bf16_available`` says it is useful.
        indices: evaluate only these dataset items (e.g. one rank's share).
        iou_threshold, angle_threshold_deg: the rectangle metric's thresholds.
        overlays: folder for one PNG per image (input with grasps, and the Q map).
        progress: show a tqdm bar.

    Returns:
        an :class:`EvalResult`.
    """
    from twin.grasp import MISS_REASONS

    if top_n < 1:
        raise ValueError(f"top_n must be >= 1, got {top_n}")
    # A model on the sparse kernel may hold no parameters at all (its layers keep plain tensors).
    device = next(iter(model.parameters()), torch.empty(0)).device
    if bf16 is None:
        bf16 = bf16_available(device.type).bf16
    subset = dataset if indices is None else torch.utils.data.Subset(dataset, list(indices))
    loader = torch.utils.data.DataLoader(subset, batch_size=batch_size, shuffle=False,
                                         num_workers=workers)
    flags: List[bool] = []
    best, done = [], []
    misses = {reason: 0 for reason in MISS_REASONS}
    loss_sum = 0.0
    has_loss = hasattr(model, "compute_loss")
    it = loader
    if progress:
        from tqdm import tqdm
        it = tqdm(loader, desc="evaluate", unit="batch", leave=False)
    for batch in it:
        maps_t = predict_maps(model, batch["x"], bf16=bf16, as_tensor=True)
        if has_loss:
            loss, _ = model.compute_loss([m.unsqueeze(1) for m in maps_t.unbind(1)],
                                         batch["y"])
            loss_sum += float(loss) * len(maps_t)
        maps = maps_t.numpy()
        for j, idx in enumerate(batch["index"].tolist()):
            gts = dataset.rectangles(idx)
            preds, reason = score_maps(maps[j], gts, top_n=top_n, iou_threshold=iou_threshold,
                                       angle_threshold_deg=angle_threshold_deg)
            ok = reason is None
            if not ok:
                misses[reason] += 1
            flags.append(ok)
            best.append(preds[0] if preds else None)
            done.append(idx)
            if overlays is not None:
                _overlay(batch["x"][j].numpy(), maps[j], preds, gts, ok,
                         Path(overlays) / f"{idx:05d}_{'ok' if ok else 'miss'}.png")
    n = len(flags)
    correct = int(sum(flags))
    return EvalResult(accuracy=correct / n if n else 0.0, correct=correct, n_images=n,
                      loss=(loss_sum / n if n and has_loss else None), per_image=flags,
                      misses=misses, best=best, indices=done)


def simulated_grasp_trial(dataset, result: EvalResult, data_dir, seed: int = 0,
                          progress: bool = False, ray: Optional[str] = None, workers: int = 1) -> dict:
    """Try each evaluated image's best grasp in a fresh simulation of its twin scene.

    The rectangle metric only credits grasps near a recorded label; this asks the physics instead,
    as Jacquard's simulated grasp trial does: the object at its recorded pose, the Baxter gripper
    placed from the predicted rectangle and the scene's noisy depth (the trial executive's rule),
    then approach, close, lift and shake (``twin.datagen.check.execute_rectangle``). An image
    without a decoded grasp counts as a failure.  The grasps run in this process, in ``workers``
    processes, or as Ray tasks (``ray``: a ``--ray`` address), each returning its outcome's name.

    Returns:
        ``{"success_fraction", "success", "attempted", "outcomes": {outcome: count}}``.
    """
    import collections
    import contextlib

    from twin import cluster
    from twin.perception.preprocess import T_net_image_for

    outcomes = collections.Counter()
    root = str(Path(data_dir).resolve())        # absolute: a cluster's workers start elsewhere
    tasks = []
    for idx, rect in zip(result.indices, result.best):
        if rect is None:
            outcomes["no_grasp"] += 1
            continue
        T_image_net = np.linalg.inv(T_net_image_for(dataset.crop_box(idx), dataset.out_size))
        tasks.append((root, dataset.name(idx), rect.transformed(T_image_net), seed))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(tasks), desc="simulated grasps", unit="grasp", leave=False)
    try:
        with contextlib.closing(cluster.imap(_sgt_grasp, tasks, workers, ray=ray, shared=Path(root))) as results:
            for outcome in results:
                outcomes[outcome] += 1
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    n = sum(outcomes.values())
    return {"success_fraction": outcomes["success"] / n if n else 0.0, "success": outcomes["success"],
            "attempted": n, "outcomes": dict(outcomes)}


def _sgt_grasp(task) -> str:
    """One simulated grasp trial: its outcome's name ("invalid": no usable depth under it)."""
    from twin.datagen.check import execute_rectangle

    data_dir, name, rect, seed = task
    try:
        return execute_rectangle(Path(data_dir), name, rect, seed).value
    except ValueError:          # no usable depth under the grasp
        return "invalid"


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``python -m twin.evaluate``."""
    ap = argparse.ArgumentParser(prog="python -m twin.evaluate",
                                 description="Rectangle-metric accuracy of a checkpoint.")
    ap.add_argument("--checkpoint", required=True, help="checkpoint file (twin.nets.checkpoint)")
    ap.add_argument("--dataset", required=True, choices=("cornell", "jacquard", "twin",
                                                          "synthetic"))
    ap.add_argument("--path", default=None, help="dataset root (not needed for synthetic)")
    ap.add_argument("--split", type=float, default=None,
                    help="train fraction of the split; the test side is evaluated "
                         "(default: the checkpoint's, else 0.9)")
    ap.add_argument("--object-wise", action="store_true", default=None,
                    help="object-wise split (default: the checkpoint's)")
    ap.add_argument("--split-file", default=None, help="JSON split file (default: the "
                                                       "checkpoint's, if it used one)")
    ap.add_argument("--object-map", default=None, metavar="FILE",
                    help="Cornell: the image -> object file an object-wise split needs (default: the "
                         "checkpoint's, when it was trained on Cornell with one)")
    ap.add_argument("--all", action="store_true", help="evaluate every image, no split")
    ap.add_argument("--seed", type=int, default=None, help="split seed (default: the checkpoint's)")
    ap.add_argument("--synthetic-images", type=int, default=None,
                    help="synthetic dataset size (default: the checkpoint's, else 64)")
    ap.add_argument("--input-size", type=int, default=None,
                    help="network input side (default: the checkpoint's, else 224)")
    ap.add_argument("--top-n", type=int, default=1, help="correct if one of the N best matches")
    ap.add_argument("--overlays", default=None, help="folder for per-image overlay PNGs")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--no-bf16", action="store_true", help="fp32 even where bf16 is fast")
    ap.add_argument("--dense", action="store_true",
                    help="run a sparse model on the dense kernels (default: the sparse kernel where faster)")
    ap.add_argument("--tta", choices=list(TTA_MODES), default=None,
                    help="test-time averaging over rotated / mirrored copies of each image "
                         "(twin.nets.tta; default: what the checkpoint records, else none)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    ap.add_argument("--sgt-workers", type=int, default=None,
                    help="--sgt: processes for the simulated grasps (default 1; with --ray one per CPU of the cluster)")
    add_ray_argument(ap, "--sgt's simulated grasps")
    ap.add_argument("--sgt", action="store_true",
                    help="twin data: also try each image's best grasp in a fresh simulation of its "
                         "scene (Jacquard's simulated grasp trial) and report the success rate")
    return ap


def _fail(msg: str) -> int:
    print(f"twin.evaluate: error: {msg}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    from twin.datasets import make_dataset, object_map_problem
    from twin.datasets.errors import DatasetError
    from twin.nets import checkpoint as ckpt_io

    args = build_parser().parse_args(argv)
    if args.top_n < 1:
        return _fail("--top-n must be >= 1")
    if args.split is not None and not 0.0 < args.split <= 1.0:
        return _fail(f"--split must be in (0, 1], got {args.split}")
    if args.input_size is not None and args.input_size < 8:
        return _fail(f"--input-size must be >= 8 pixels, got {args.input_size}")
    if args.batch_size < 1 or args.workers < 0:
        return _fail(f"--batch-size must be >= 1 and --workers >= 0, got {args.batch_size} and {args.workers}")
    if args.overlays is not None and Path(args.overlays).exists() and not Path(args.overlays).is_dir():
        return _fail(f"--overlays {args.overlays} is a file, not a folder")
    if args.sgt and args.dataset != "twin":
        return _fail("--sgt needs --dataset twin (each scene is rebuilt from its metadata)")
    if (args.ray is not None or args.sgt_workers is not None) and not args.sgt:
        return _fail("--ray and --sgt-workers run --sgt's simulated grasps: add --sgt")
    if args.sgt_workers is not None and args.sgt_workers < 1:
        return _fail(f"--sgt-workers must be >= 1, got {args.sgt_workers}")
    problem = ray_problem(args.ray)
    if problem:
        return _fail(problem)
    try:
        ck = ckpt_io.read(args.checkpoint)
        model = ckpt_io.model_from(ck, fold=True)
    except ckpt_io.CheckpointError as e:
        return _fail(str(e))
    data_meta = (ck.metadata or {}).get("data", {})
    if args.dataset != "synthetic" and args.path is None:
        return _fail(f"--path is required for --dataset {args.dataset}")
    same_data = data_meta.get("dataset") == args.dataset
    split = None if args.all else (args.split if args.split is not None else
                                   (data_meta.get("split", 0.9) if same_data else 0.9))
    if split is not None and split >= 1.0:
        split = None  # trained on everything (an overfitting check): score every image
    object_wise = (args.object_wise if args.object_wise is not None else
                   bool(data_meta.get("object_wise", False)) if same_data else False)
    seed = args.seed if args.seed is not None else int(data_meta.get("seed", 0)) if same_data \
        else 0
    # The checkpoint's own split: its split file where that still exists (never written from
    # here), else rebuilt from its settings and compared with the fingerprint it recorded.
    own_split = (same_data and not args.all and split is not None and args.split is None
                 and args.object_wise is None and args.seed is None and args.split_file is None)
    split_file = args.split_file
    if split_file is None and same_data and data_meta.get("split_file") and \
            Path(data_meta["split_file"]).is_file():
        split_file = data_meta["split_file"]
    source_options = {}
    object_map = args.object_map
    if object_map is None and same_data and data_meta.get("object_map") and Path(data_meta["object_map"]).is_file():
        object_map = data_meta["object_map"]
    problem = object_map_problem(args.dataset, object_wise and split is not None, object_map)
    if problem:
        return _fail(problem)
    if object_map is not None:
        source_options["object_map"] = object_map
    if args.dataset == "synthetic":
        source_options = dict(data_meta.get("source_options", {})) if same_data else {}
        if args.synthetic_images is not None:
            source_options["n_images"] = args.synthetic_images
    trained = trained_input(ck)
    out_size = args.input_size if args.input_size is not None else (trained["out_size"] if same_data else 224)
    # The crop the network was trained with (an object-centred one is found from depth alone).
    crop = dict(crop_centre=trained["crop_centre"], crop_side=trained["crop_side"])
    if crop["crop_centre"] == "grasps" and not same_data:
        crop = dict(crop_centre="image", crop_side=None)
    try:
        ds = make_dataset(args.dataset, args.path, split=split, object_wise=object_wise,
                          train=False, seed=seed, split_file=split_file, augment=None,
                          out_size=out_size, **crop, **source_options)
    except (DatasetError, OSError, ValueError) as e:
        return _fail(str(e))
    if len(ds) == 0:
        return _fail("the evaluation split has no images")
    recorded = data_meta.get("split_fingerprint")
    if own_split and not recorded and split_file is None:
        print(f"twin.evaluate: warning: {args.checkpoint} does not record the split it was trained "
              f"with; the split rebuilt here is its split only if {args.path} still holds exactly "
              f"the images it was trained on (a split is a shuffle of all of them)", file=sys.stderr)
    if own_split and recorded and getattr(ds, "split", None) is not None:
        from twin.datasets import split_fingerprint
        now = split_fingerprint(ds.split)
        if now != recorded:
            return _fail(
                f"{args.path or 'the ' + args.dataset + ' data'} does not give the split {args.checkpoint} was trained with "
                f"({recorded['train']} train / {recorded['test']} held-out images then, "
                f"{now['train']} / {now['test']} now; the dataset gained or lost samples, and a "
                f"split is a shuffle of all of them), so some of these test images may be training "
                f"images of this network. Pass --split-file with its run's split.json "
                f"({data_meta.get('split_file') or 'not recorded'}), or score data it never saw "
                f"with --all.")
    bf16 = False if args.no_bf16 else bf16_available("cpu").bf16
    try:
        tta = args.tta or ckpt_io.inference_tta(ck)
    except ckpt_io.CheckpointError as e:
        return _fail(str(e))
    net = inference_model(model, sparse_kernel=not args.dense)
    model = with_tta(net, tta)
    try:    # images and grasp files are read (and their errors found) while scoring
        result = rectangle_accuracy(model, ds, top_n=args.top_n, batch_size=args.batch_size,
                                    bf16=bf16, workers=args.workers, overlays=args.overlays,
                                    progress=not args.json)
        out = result.to_json()
        out["tta"] = tta
        out["sparse_layers"] = sum(c.chosen == "sparse" for c in net.sparse_choices)
        if args.sgt:
            out["sgt"] = simulated_grasp_trial(ds, result, args.path, progress=not args.json, ray=args.ray,
                                               workers=args.sgt_workers or (0 if args.ray else 1))
    except (DatasetError, ClusterError) as e:
        return _fail(str(e))
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{ck.config.name} on {args.dataset} ({len(ds)} test images): "
              f"{100 * result.accuracy:.2f} % ({result.correct}/{result.n_images}), "
              f"top-{args.top_n}" + (f", test-time averaging {tta}" if tta != "none" else ""))
        missed = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in result.misses.items() if v)
        if missed:
            print(f"misses: {missed}")
        if args.sgt:
            sg = out["sgt"]
            print(f"simulated grasp trial: {100 * sg['success_fraction']:.2f} % ({sg['success']}/{sg['attempted']}); "
                  f"outcomes: {sg['outcomes']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
