"""Dense vs Edge-PopUp learning curves on a small synthetic grasp task (fast probes).

    python -m experiments.learning_curves --model sparse-grconvnet --k 0.1 --steps 400 \
        --optimizer sgd --lr 0.1 --out experiments/results/learning_curves/x.csv

Task: ``twin.datasets`` synthetic scenes (one elongated box per image on a flat table, RGB-D,
ground-truth rectangles across the box's short axis), targets from ``twin.perception.decode.make_targets``
(Q = 1 in the centre third of each rectangle, full jaw width) or, with ``--target band``, the thin
band along the box's long axis that an early learnability probe used. Training: batches drawn
with a seeded generator from ``--n-train`` images held in memory, bf16 autocast, channels-last.
Every ``--eval-every`` steps: loss on ``--n-test`` held-out images, the loss of predicting zero
everywhere (the collapse level), the top-1 rectangle-metric accuracy and the largest Q predicted.
One CSV row per evaluation.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from twin import nets
from twin.perception.precision import autocast, bf16_available
from twin.train import make_optimizer, make_scheduler, parse_loss_weights


def make_band_targets(rects, shape, band_px: float = 3.0) -> np.ndarray:
    """Thin-band targets: Q = 1 on a ``band_px`` wide line through the rectangle centres of one
    box (its long axis), from the first to the last centre; angle and width of the rectangles."""
    from twin.perception.decode import WIDTH_NORM, rectangle_mask
    from twin.grasp import GraspRectangle

    out = np.zeros((4,) + tuple(shape), dtype=np.float32)
    if not rects:
        return out
    c = np.array([r.center for r in rects])
    a, b = c[0], c[-1]
    length = float(np.hypot(*(b - a))) + band_px
    axis = rects[0].angle + math.pi / 2  # the box's long axis is across the opening
    band = GraspRectangle.from_params(float((a[0] + b[0]) / 2), float((a[1] + b[1]) / 2), axis,
                                      length, band_px)
    m = rectangle_mask(band, tuple(shape))
    r = rects[0]
    out[0][m] = 1.0
    out[1][m] = math.cos(2 * r.angle)
    out[2][m] = math.sin(2 * r.angle)
    out[3][m] = r.opening / WIDTH_NORM
    return out


def load_task(n_train: int, n_test: int, size: int, target: str, seed: int = 0):
    """(x_train, y_train, x_test, y_test, test_dataset) as tensors in memory (x fp32 NCHW)."""
    from twin.datasets import make_dataset

    def tensors(ds):
        xs, ys = [], []
        for i in range(len(ds)):
            item = ds[i]
            xs.append(item["x"])
            if target == "band":
                _, rects = ds.prepare(i, augment=False)
                ys.append(torch.from_numpy(make_band_targets(rects, (size, size))))
            else:
                ys.append(item["y"])
        return torch.stack(xs), torch.stack(ys)

    train = make_dataset("synthetic", None, split=None, n_images=n_train,
                         synthetic_seed=1000 + seed, out_size=size)
    test = make_dataset("synthetic", None, split=None, n_images=n_test,
                        synthetic_seed=2000 + seed, out_size=size)
    return (*tensors(train), *tensors(test), test)


@torch.no_grad()
def evaluate(model, x, y, ds, bf16: bool, batch: int = 16):
    """Test loss, its per-map parts, accuracy (top-1) and the largest predicted Q."""
    from twin.perception.decode import decode
    from twin.grasp import is_correct

    model.eval()
    losses, parts_sum, correct, qmax = [], {n: 0.0 for n in nets.MAP_NAMES}, 0, -1e9
    for s in range(0, len(x), batch):
        xb = x[s:s + batch].contiguous(memory_format=torch.channels_last)
        with autocast("cpu", bf16):
            out = model(xb)
        out = [o.float() for o in out]
        loss, parts = model.compute_loss(out, y[s:s + batch])
        losses.append(float(loss) * len(xb))
        for n in parts:
            parts_sum[n] += float(parts[n]) * len(xb)
        qmax = max(qmax, float(out[0].max()))
        for j in range(len(xb)):
            preds = decode(out[0][j, 0], out[1][j, 0], out[2][j, 0], out[3][j, 0], n=1)
            correct += bool(preds) and is_correct(preds, ds.rectangles(s + j))
    model.train()
    n = len(x)
    return sum(losses) / n, {k: v / n for k, v in parts_sum.items()}, correct / n, qmax


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    ap = argparse.ArgumentParser(prog="python -m experiments.learning_curves",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="sparse-grconvnet", choices=nets.MODEL_NAMES)
    ap.add_argument("--k", type=float, default=None)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--size", type=int, default=224, help="network input side (fully conv.)")
    ap.add_argument("--n-train", type=int, default=256)
    ap.add_argument("--n-test", type=int, default=32)
    ap.add_argument("--eval-on-train", action="store_true",
                    help="evaluate on the training images (an optimisation/overfitting probe)")
    ap.add_argument("--target", choices=("third", "band"), default="third")
    ap.add_argument("--optimizer", choices=("adam", "sgd"), default=None,
                    help="default: the model's (twin.train.default_optimizer)")
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--momentum", type=float, default=0.9)
    ap.add_argument("--weight-decay", type=float, default=None)
    ap.add_argument("--schedule", choices=("cosine", "constant"), default="cosine")
    ap.add_argument("--warmup", type=int, default=0, help="linear warm-up steps")
    ap.add_argument("--loss-weights", default=None, help="pos,cos,sin,width")
    ap.add_argument("--option", action="append", default=[],
                    help="model option key=value (JSON value), e.g. bias_init=\"zero\"")
    ap.add_argument("--eval-every", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="CSV file")
    ap.add_argument("--save", default=None, help="write the final model here (checkpoint)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    torch.manual_seed(args.seed)
    bf16 = bf16_available("cpu").bf16
    options = {}
    for kv in args.option:
        key, _, val = kv.partition("=")
        options[key] = json.loads(val)
    if args.loss_weights:
        options["loss_weights"] = parse_loss_weights(args.loss_weights)
    model = nets.build(args.model, k=args.k, seed=args.seed, **options)
    model = model.to(memory_format=torch.channels_last).train()
    opt = make_optimizer(model, args.optimizer, args.lr, momentum=args.momentum,
                         weight_decay=args.weight_decay)
    sched = make_scheduler(opt, args.schedule, total_steps=args.steps, warmup_steps=args.warmup)
    t0 = time.perf_counter()
    xtr, ytr, xte, yte, test_ds = load_task(args.n_train, args.n_test, args.size, args.target,
                                            args.seed)
    if args.eval_on_train:
        from twin.datasets import make_dataset
        xte, yte = xtr, ytr
        test_ds = make_dataset("synthetic", None, split=None, n_images=args.n_train,
                               synthetic_seed=1000 + args.seed, out_size=args.size)
    sparse = nets.is_sparse(model)
    prev_masks = [m.masks()[0].clone() for _, m in nets.masked_layers(model)] if sparse else None
    zero_loss = float(model.compute_loss([torch.zeros_like(yte[:, i:i + 1]) for i in range(4)],
                                         yte)[0])
    print(f"data {time.perf_counter() - t0:.1f}s; zero-prediction test loss {zero_loss:.3e}",
          flush=True)
    rng = np.random.default_rng(args.seed)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fields = ["step", "train_loss", "test_loss", "zero_loss", "pos", "cos", "sin", "width",
              "accuracy", "q_max", "mask_change", "lr", "seconds"]
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        run_loss, n_run, t_train = 0.0, 0, time.perf_counter()
        for step in range(1, args.steps + 1):
            idx = torch.from_numpy(rng.integers(0, len(xtr), args.batch_size))
            xb = xtr[idx].contiguous(memory_format=torch.channels_last)
            with autocast("cpu", bf16):
                pred = model(xb)
            loss, _ = model.compute_loss(pred, ytr[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            run_loss += float(loss.detach())
            n_run += 1
            if step % args.eval_every == 0 or step == args.steps:
                tl, parts, acc, qmax = evaluate(model, xte, yte, test_ds, bf16)
                change = ""
                if sparse:  # fraction of kept weights that were not kept at the last evaluation
                    masks = [m.masks()[0] for _, m in nets.masked_layers(model)]
                    kept = sum(int(m.sum()) for m in masks)
                    new = sum(int((m & ~p).sum()) for m, p in zip(masks, prev_masks))
                    change, prev_masks = new / kept, [m.clone() for m in masks]
                row = {"step": step, "train_loss": run_loss / n_run, "test_loss": tl,
                       "zero_loss": zero_loss, **parts, "accuracy": acc, "q_max": qmax, "mask_change": change,
                       "lr": opt.param_groups[0]["lr"],
                       "seconds": time.perf_counter() - t_train}
                w.writerow({k: (f"{v:.5g}" if isinstance(v, float) else v)
                            for k, v in row.items()})
                f.flush()
                print(f"step {step:5d} train {run_loss / n_run:.3e} test {tl:.3e} "
                      f"(zero {zero_loss:.3e}) pos {parts['pos']:.2e} acc {acc:.3f} "
                      f"qmax {qmax:.2f} churn {change if change == '' else f'{change:.3f}'} "
                      f"{time.perf_counter() - t_train:.0f}s", flush=True)
                run_loss, n_run = 0.0, 0
    if args.save:
        from twin.nets import checkpoint
        checkpoint.save(model, args.save, metadata={"probe": vars(args)})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
