"""Does re-estimating a checkpoint's batch-norm statistics for its final mask change its accuracy?

    python -m experiments.bn_reestimate --checkpoint checkpoints/sparse-grconvnet-k10.pt \
        --train data/twin_train --eval data/twin_val --batches 16,64 \
        --json experiments/results/accuracy/bn_reestimate_sgr.json

Edge-PopUp changes the mask at every step, so the running batch-norm statistics a checkpoint
carries mix the last few dozen masks. This probe resets them, recomputes them as a plain average
over N batches of training images (``twin.train.recalibrate_batch_norm``: no augmentation, only
the batch norms in training mode, no gradient step, so the mask does not move) and scores the rectangle metric on every image of ``--eval``,
beside the checkpoint as shipped. Use images of objects the network was trained on for
``--train`` and data it never saw for ``--eval`` (the validation objects). The figures in
``experiments/results/accuracy/regenerated_data/bn_reestimate_*.json`` were made when the probe ran
the whole network in training mode (Sparse-GINNet's dropout on as well).
"""
from __future__ import annotations

import argparse
import json
import sys
import time


from twin.perception.precision import bf16_available, inference_model
from twin.datasets import make_dataset
from twin.evaluate import rectangle_accuracy, trained_input
from twin.nets import checkpoint as ckpt_io
from twin.train import recalibrate_batch_norm


def _score(model, dataset, bf16: bool) -> dict:
    r = rectangle_accuracy(inference_model(model), dataset, bf16=bf16)
    return {"accuracy": r.accuracy, "correct": r.correct, "n_images": r.n_images,
            "misses": r.misses}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bn_reestimate",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--train", required=True, help="twin data of training objects")
    ap.add_argument("--eval", required=True, help="twin data scored on every image")
    ap.add_argument("--batches", default="16,64", help="comma-separated batch counts")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="write the results here as well")
    args = ap.parse_args(argv)
    try:
        counts = [int(v) for v in args.batches.split(",")]
        if any(c < 1 for c in counts):
            raise ValueError
    except ValueError:
        ap.error(f"--batches must be positive integers separated by commas, got {args.batches!r}")
    try:
        ck = ckpt_io.read(args.checkpoint)
    except ckpt_io.CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    crop = trained_input(ck)
    ev = make_dataset("twin", args.eval, split=None, train=False, augment=None, **crop)
    tr = make_dataset("twin", args.train, split=None, train=True, augment=None, **crop)
    bf16 = bf16_available("cpu").bf16
    rows = [{"batches": 0, **_score(ckpt_io.model_from(ck, fold=False), ev, bf16)}]
    print(f"as shipped: {100 * rows[0]['accuracy']:.1f} % ({rows[0]['correct']}/{rows[0]['n_images']})",
          flush=True)
    for n in counts:
        t0 = time.perf_counter()
        model = recalibrate_batch_norm(ckpt_io.model_from(ck, fold=False), tr, n,
                                       args.batch_size, args.seed, bf16=bf16)
        row = {"batches": n, "seconds": time.perf_counter() - t0, **_score(model, ev, bf16)}
        rows.append(row)
        print(f"re-estimated on {n} batches: {100 * row['accuracy']:.1f} % "
              f"({row['correct']}/{row['n_images']})", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"checkpoint": args.checkpoint, "train": args.train, "eval": args.eval,
                       "precision": "bf16" if bf16 else "fp32", "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
