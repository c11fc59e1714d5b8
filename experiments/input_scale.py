"""Rectangle-metric accuracy of a checkpoint at several input scales and decoded-width factors.

    python -m experiments.input_scale --checkpoint checkpoints/sparse-grconvnet-k10.pt \
        --data data/twin_select_dense --sizes 224,252,280,320 --modes none,rot4 \
        --width-factors 1,0.9,0.8 --json experiments/results/accuracy/input_scale/sgr_select.json

The networks are fully convolutional, so the same crop can be fed at more pixels than they were
trained on: ``--sizes 280`` shows the workspace crop at 280 x 280 pixels, the objects 1.25 times
larger than at the trained 224. Training zooms in by 1 / U, U uniform in [0.5, 1]
(``twin.datasets.augment``), so the trained network has seen objects at 1-2 times (1.39 on
average) the scale of an un-augmented view. ``--width-factors`` multiplies each decoded
opening (and jaw) before scoring. Every image of ``--data`` is scored at every size, mode
(``twin.nets.tta``) and factor, from one set of network passes per size; the rectangles are
scored in the frame of that size (IoU and angle do not depend on the scale). The JSON also
holds, per setting, the median ratio of the top grasp's opening to the openings of the labels
next to it (centre within 6 px at the trained input size, angle within 30 degrees): the
width head's scale bias. The JSON is written after every size, so a stopped run keeps the
sizes it finished.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
import torch

from experiments.scoring import INPUT_ERRORS, scoring_parser, tally, twin_data
from twin.perception.precision import autocast, bf16_available, inference_model
from twin.perception.decode import decode
from twin.grasp import GraspRectangle, angle_difference, miss_reason
from twin.evaluate import trained_input
from twin.nets import checkpoint as ckpt_io
from twin.nets.tta import TTA_MODES, maps_per_transform


def _csv(kind, text: str):
    try:
        values = [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
    if not values:
        raise argparse.ArgumentTypeError("expected at least one value")
    return values


def scaled(rect: GraspRectangle, factor: float) -> GraspRectangle:
    """``rect`` with its opening and jaw multiplied by ``factor`` (same centre and angle)."""
    if factor == 1.0:
        return rect
    return GraspRectangle.from_params(rect.center[0], rect.center[1], rect.angle,
                                      rect.opening * factor, rect.jaw * factor,
                                      quality=rect.quality)


def width_ratio(pred: GraspRectangle, gts, radius_px: float) -> float | None:
    """Opening of ``pred`` over the median opening of the labels whose centre lies within
    ``radius_px`` of it and whose angle is within 30 degrees; None when there are none."""
    near = [g.opening for g in gts
            if math.hypot(g.center[0] - pred.center[0], g.center[1] - pred.center[1]) < radius_px
            and math.degrees(angle_difference(pred.angle, g.angle)) < 30.0]
    return pred.opening / float(np.median(near)) if near else None


def score_size(model, dataset, modes, factors, size: int, trained_size: int = 224,
               batch_size: int = 4, bf16: bool = False) -> dict:
    """{mode: {factor: {"correct", "n_images", "accuracy", "misses", "width_ratio_median"}}}
    for ``dataset`` fed at ``size`` pixels to a network trained at ``trained_size``."""
    transforms = tuple(dict.fromkeys(t for m in modes for t in TTA_MODES[m]))
    res = {m: {f: {"correct": 0, "n_images": 0, "misses": {}, "_ratios": []} for f in factors}
           for m in modes}
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False)
    radius = 6.0 * size / trained_size
    for batch in loader:
        with torch.inference_mode(), autocast("cpu", bf16):
            parts = maps_per_transform(model, batch["x"], transforms)
        parts = {t: torch.cat([m.float() for m in p], dim=1) for t, p in zip(transforms, parts)}
        for mode in modes:
            sel = TTA_MODES[mode]
            maps = (sum(parts[t] for t in sel) / len(sel)).numpy()
            for j, idx in enumerate(batch["index"].tolist()):
                gts = dataset.rectangles(idx)
                preds = decode(maps[j][0], maps[j][1], maps[j][2], maps[j][3], n=1)
                for f in factors:
                    r = res[mode][f]
                    p = [scaled(g, f) for g in preds]
                    tally(r, miss_reason(p, gts, top_n=1))
                    if p:
                        ratio = width_ratio(p[0], gts, radius)
                        if ratio is not None:
                            r["_ratios"].append(ratio)
    for per_mode in res.values():
        for r in per_mode.values():
            ratios = r.pop("_ratios")
            r["accuracy"] = r["correct"] / r["n_images"] if r["n_images"] else 0.0
            r["width_ratio_median"] = float(np.median(ratios)) if ratios else None
    return res


def main(argv=None) -> int:
    ap = scoring_parser("python -m experiments.input_scale", __doc__, batch_size=4)
    ap.add_argument("--sizes", type=lambda s: _csv(int, s), default=[224, 252, 280, 320],
                    help="network input sides, pixels (comma-separated)")
    ap.add_argument("--modes", type=lambda s: _csv(str, s), default=["none"],
                    help=f"test-time averaging modes, from {', '.join(TTA_MODES)}")
    ap.add_argument("--width-factors", type=lambda s: _csv(float, s), default=[1.0])
    args = ap.parse_args(argv)
    bad = [m for m in args.modes if m not in TTA_MODES]
    if bad:
        ap.error(f"unknown mode(s) {', '.join(bad)}; choose from {', '.join(TTA_MODES)}")
    if any(s < 32 or s % 4 for s in args.sizes):
        ap.error(f"--sizes must be multiples of 4 and at least 32, got {args.sizes}")
    if any(f <= 0 for f in args.width_factors):
        ap.error(f"--width-factors must be positive, got {args.width_factors}")
    try:
        ck = ckpt_io.read(args.checkpoint)
        trained_size = trained_input(ck)["out_size"]
        datasets = {s: twin_data(args.data, ck, out_size=s) for s in args.sizes}
    except INPUT_ERRORS as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    bf16 = False if args.no_bf16 else bf16_available("cpu").bf16
    model = inference_model(ckpt_io.model_from(ck, fold=True))
    out = {"checkpoint": args.checkpoint, "data": args.data,
           "precision": "bf16" if bf16 else "fp32", "trained_size": trained_size,
           "sizes": {}}
    for size in args.sizes:
        t0 = time.perf_counter()
        res = score_size(model, datasets[size], args.modes, args.width_factors, size,
                         trained_size=trained_size, batch_size=args.batch_size, bf16=bf16)
        out["sizes"][str(size)] = res
        for mode, per in res.items():
            for f, r in per.items():
                ratio = r["width_ratio_median"]
                print(f"size {size} ({size / trained_size:.3f}x) {mode:5s} width x{f:g}: "
                      f"{100 * r['accuracy']:5.1f} % ({r['correct']}/{r['n_images']})  "
                      f"width ratio {ratio if ratio is None else round(ratio, 2)}  "
                      f"misses {r['misses']}", flush=True)
        print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
