"""``python -m twin.nets --table``: active parameters of the sparse models per K, beside the
paper's figures (K x base count).

``python -m twin.nets --set-tta MODE --checkpoint FILE`` records in a checkpoint the test-time
averaging mode (``twin.nets.tta``) that ``twin.evaluate``, ``twin.trial`` and the grasp detector
use with it by default; ``--set-tta none`` goes back to one pass.

``python -m twin.nets --fold SPARSE.pt --out DENSE.pt`` writes a sparse checkpoint's folded model
(the base architecture holding the kept weights, every weight free) as a dense checkpoint: the
start of a dense baseline fine-tuned with the sparse model's recipe (``twin.train --model
grconvnet --init DENSE.pt``)."""
from __future__ import annotations

import argparse
import json
import sys

from twin import nets
from twin.nets import checkpoint
from twin.nets.tta import TTA_MODES

PAPER_BASE = {"grconvnet": 1_900_900, "ginnet": 592_300}
KS = (0.1, 0.3, 0.5, 0.7, 0.9)


def parameter_table(ks=KS, in_channels: int = 4):
    """Rows {k, model, total, maskable, active, paper} for each sparse model and K.

    ``paper`` is the paper's parameter column: K x the base model's count.
    """
    rows = []
    for base in ("grconvnet", "ginnet"):
        for k in ks:
            m = nets.build("sparse-" + base, k=k, in_channels=in_channels)
            c = nets.count_parameters(m)
            rows.append({"k": k, "model": "sparse-" + base, "total": c.total,
                         "maskable": c.maskable, "active": c.active,
                         "paper": int(round(k * PAPER_BASE[base]))})
    return rows


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``python -m twin.nets``."""
    ap = argparse.ArgumentParser(prog="python -m twin.nets", description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--table", action="store_true", help="print the parameter table")
    ap.add_argument("--json", action="store_true", help="print the table as JSON")
    ap.add_argument("--in-channels", type=int, default=4)
    ap.add_argument("--set-tta", choices=list(TTA_MODES), default=None, metavar="MODE",
                    help=f"record a test-time averaging mode in --checkpoint ({', '.join(TTA_MODES)})")
    ap.add_argument("--checkpoint", default=None, help="checkpoint file for --set-tta")
    ap.add_argument("--fold", default=None, metavar="SPARSE", help="sparse checkpoint to write folded, as a "
                    "dense checkpoint (--out)")
    ap.add_argument("--out", default=None, help="where --fold writes the dense checkpoint")
    return ap


def _error(message: str) -> int:
    print(f"python -m twin.nets: error: {message}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.set_tta is not None:
        if not args.checkpoint:
            return _error("--set-tta needs --checkpoint FILE")
        try:
            ck = checkpoint.read(args.checkpoint)
            inference = dict(ck.metadata.get("inference") or {})
            inference["tta"] = args.set_tta
            checkpoint.update_metadata(args.checkpoint, {"inference": inference})
        except checkpoint.CheckpointError as e:
            return _error(str(e))
        print(f"{args.checkpoint}: test-time averaging {args.set_tta} "
              f"({len(TTA_MODES[args.set_tta])} network pass(es) per image)")
        return 0
    if args.fold is not None:
        if not args.out:
            return _error("--fold needs --out FILE")
        try:
            ck = checkpoint.read(args.fold)
            if not ck.config.name.startswith("sparse-"):
                return _error(f"{args.fold} holds the dense {ck.config.name}, not a sparse model to fold")
            dense = checkpoint.model_from(ck, fold=True)
            tta = checkpoint.inference_tta(ck)
        except checkpoint.CheckpointError as e:
            return _error(str(e))
        checkpoint.save(dense, args.out, metadata={"folded_from_checkpoint": str(args.fold),
                                                   "inference": {"tta": tta}})
        c = nets.count_parameters(dense)
        print(f"{args.out}: {dense.config.name}, {c.total:,d} parameters (folded from {args.fold}, "
              f"{ck.config.name} K = {ck.config.k:g})")
        return 0
    if not (args.table or args.json):
        build_parser().print_help()
        return 0
    if args.in_channels < 1:
        build_parser().error(f"--in-channels must be >= 1, got {args.in_channels}")
    rows = parameter_table(in_channels=args.in_channels)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'model':18s} {'K':>5s} {'active':>10s} {'paper (Kxbase)':>15s} {'diff %':>7s} "
          f"{'total':>10s}")
    for r in rows:
        diff = 100.0 * (r["active"] - r["paper"]) / r["paper"]
        print(f"{r['model']:18s} {100 * r['k']:4.0f}% {r['active']:10,d} {r['paper']:15,d} "
              f"{diff:+7.2f} {r['total']:10,d}")
    print("active = kept conv/deconv weights + biases (non-affine batch norms have none); "
          "the paper's column is K x the base count, which includes the base's BN affine terms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
