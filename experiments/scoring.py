"""What the scoring probes (``tta_modes``, ``input_scale``) share: their command line and the
reading of a checkpoint with the data it is scored on."""
from __future__ import annotations

import argparse

from twin.datasets import make_dataset
from twin.datasets.errors import DatasetError
from twin.evaluate import trained_input
from twin.nets import checkpoint as ckpt_io

#: The errors of bad input (a file that is not a checkpoint, data that is not twin data, ...).
INPUT_ERRORS = (ckpt_io.CheckpointError, DatasetError, OSError, ValueError)


def scoring_parser(prog: str, doc: str, batch_size: int = 8) -> argparse.ArgumentParser:
    """A parser with --checkpoint, --data, --batch-size, --no-bf16 and --json; the first line of
    ``doc`` is its description."""
    ap = argparse.ArgumentParser(prog=prog, description=doc.split("\n")[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True, help="twin data, every image scored")
    ap.add_argument("--batch-size", type=int, default=batch_size)
    ap.add_argument("--no-bf16", action="store_true", help="fp32 even where bf16 is fast")
    ap.add_argument("--json", default=None, help="write the results here as well")
    return ap


def twin_data(data, ck, out_size: int | None = None):
    """Every image of the twin data at ``data`` (no split, no augmentation), cropped as the
    checkpoint ``ck`` was trained, at ``out_size`` pixels (default: the trained size)."""
    opts = trained_input(ck)
    if out_size is not None:
        opts["out_size"] = out_size
    return make_dataset("twin", data, split=None, train=False, augment=None, **opts)


def tally(counts: dict, reason) -> None:
    """Count one scored image into ``counts`` ({"correct", "n_images", "misses"}); ``reason`` is
    None for a correct image, else its miss reason."""
    counts["n_images"] += 1
    if reason is None:
        counts["correct"] += 1
    else:
        counts["misses"][reason] = counts["misses"].get(reason, 0) + 1
