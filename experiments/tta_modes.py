"""Rectangle-metric accuracy of a checkpoint under every test-time averaging mode, in one run.

    python -m experiments.tta_modes --checkpoint checkpoints/sparse-ginnet-k50-isolated.pt \
        --data data/twin_val_dense --json experiments/results/accuracy/tta/sgi_val.json

Every image of ``--data`` is scored (no split: give data the network never trained on). The
network runs once on each of the eight rotated / mirrored copies of a batch
(``twin.nets.tta.maps_per_transform``); each mode of ``twin.nets.tta.TTA_MODES`` averages its
subset of those maps, so the modes are compared on exactly the same network outputs, and each
one scores as ``python -m twin.evaluate --tta MODE --all`` does.
"""
from __future__ import annotations

import json
import sys
import time

import torch

from twin.perception.precision import autocast, bf16_available, inference_model
from experiments.scoring import INPUT_ERRORS, scoring_parser, tally, twin_data
from twin.evaluate import score_maps
from twin.nets import checkpoint as ckpt_io
from twin.nets.tta import TTA_MODES, maps_per_transform

ALL = TTA_MODES["d4"]


def score_modes(model: torch.nn.Module, dataset, batch_size: int = 8, bf16: bool = False,
                progress: bool = True) -> dict:
    """{mode: {"correct", "n_images", "accuracy", "misses"}} over every image of ``dataset``."""
    res = {m: {"correct": 0, "n_images": 0, "misses": {}} for m in TTA_MODES}
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False)
    model.eval()
    t0 = time.perf_counter()
    for batch in loader:
        with torch.inference_mode(), autocast("cpu", bf16):
            parts = maps_per_transform(model, batch["x"], ALL)
        parts = {t: torch.cat([m.float() for m in p], dim=1) for t, p in zip(ALL, parts)}
        for mode, transforms in TTA_MODES.items():
            maps = (sum(parts[t] for t in transforms) / len(transforms)).numpy()
            r = res[mode]
            for j, idx in enumerate(batch["index"].tolist()):
                tally(r, score_maps(maps[j], dataset.rectangles(idx))[1])
        if progress:
            done = res["none"]["n_images"]
            print(f"{done}/{len(dataset)} images, {time.perf_counter() - t0:.0f} s: "
                  + ", ".join(f"{m} {r['correct']}" for m, r in res.items()), flush=True)
    for r in res.values():
        r["accuracy"] = r["correct"] / r["n_images"] if r["n_images"] else 0.0
    return res


def main(argv=None) -> int:
    args = scoring_parser("python -m experiments.tta_modes", __doc__).parse_args(argv)
    try:
        ck = ckpt_io.read(args.checkpoint)
        ds = twin_data(args.data, ck)
    except INPUT_ERRORS as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    bf16 = False if args.no_bf16 else bf16_available("cpu").bf16
    model = inference_model(ckpt_io.model_from(ck, fold=True))
    res = score_modes(model, ds, batch_size=args.batch_size, bf16=bf16)
    for mode, r in res.items():
        print(f"{mode:5s} {100 * r['accuracy']:5.1f} % ({r['correct']}/{r['n_images']})  "
              f"misses {r['misses']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"checkpoint": args.checkpoint, "data": args.data,
                       "precision": "bf16" if bf16 else "fp32",
                       "recorded_tta": ckpt_io.inference_tta(ck), "modes": res}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
