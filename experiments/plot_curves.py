"""Plot learning-curve CSVs (from experiments.learning_curves) side by side.

    python -m experiments.plot_curves experiments/results/learning_curves/overfit112/*.csv \
        --out experiments/results/learning_curves/overfit112.png

Left: test loss relative to the zero-prediction loss (1.0 = the collapse level, lower = learned);
right: top-1 rectangle-metric accuracy.
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path


def read_curve(path):
    """Rows of one CSV as dicts of floats (empty cells dropped)."""
    with open(path) as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)}
                for r in csv.DictReader(f)]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.plot_curves")
    ap.add_argument("csv", nargs="+")
    ap.add_argument("--out", required=True, help="PNG file")
    ap.add_argument("--title", default=None)
    return ap


def main(argv=None) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args = build_parser().parse_args(argv)
    fig, (ax_l, ax_a) = plt.subplots(1, 2, figsize=(12, 4.5))
    for p in args.csv:
        rows = read_curve(p)
        if not rows:
            continue
        steps = [r["step"] for r in rows]
        label = Path(p).stem
        style = "-" if "sparse" in label else "--"
        ax_l.plot(steps, [r["test_loss"] / r["zero_loss"] for r in rows], style, label=label)
        ax_a.plot(steps, [r["accuracy"] for r in rows], style, label=label)
    ax_l.axhline(1.0, color="k", lw=0.8)
    ax_l.set_xlabel("step")
    ax_l.set_ylabel("test loss / zero-prediction loss")
    ax_a.set_xlabel("step")
    ax_a.set_ylabel("top-1 rectangle accuracy")
    ax_a.set_ylim(-0.02, 1.02)
    ax_a.legend(fontsize=7)
    if args.title:
        fig.suptitle(args.title)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
