"""Train / test splits: image-wise or object-wise, deterministic from a seed, saved as JSON.

The paper's tables use train fractions 0.1, 0.3, 0.5, 0.7 and 0.9 (:data:`PAPER_FRACTIONS`).
Image-wise: the images are shuffled and the first round(fraction x N) go to training. Object-wise:
the *objects* are shuffled and split by the same rule, and every image follows its object, so no
object appears on both sides (the image fraction then only approximates the object fraction).
Shuffling uses ``numpy.random.default_rng(seed)`` over the sorted unit names, so a split depends only
on (names, object ids, fraction, mode, seed). It depends on *all* the names: add or lose one sample
(a dataset extended by ``twin.datagen``, or regenerated on another machine where a scene found no
grasp) and every image may change sides. A trained model's split therefore travels with it: the
training run saves its split file and the checkpoint records :func:`split_fingerprint`, which
``twin.evaluate`` compares before it reports a held-out figure.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from twin.datasets.errors import DatasetFormatError, DatasetNotFoundError

__all__ = ["PAPER_FRACTIONS", "Split", "make_split", "save_split", "load_split", "split_fingerprint"]

PAPER_FRACTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
SPLIT_FORMAT = "twin-split-v1"


@dataclass(frozen=True)
class Split:
    """A train / test partition of sample names.

    Attributes:
        train, test: sample names (sorted), disjoint.
        train_fraction: requested fraction of units (images or objects) for training.
        object_wise: whether the units are objects.
        seed: the shuffling seed.
    """

    train: tuple[str, ...]
    test: tuple[str, ...]
    train_fraction: float
    object_wise: bool
    seed: int


def make_split(
    names: Sequence[str],
    object_ids: Sequence[str] | None,
    train_fraction: float,
    object_wise: bool = False,
    seed: int = 0,
) -> Split:
    """Split sample names into train and test.

    Args:
        names: unique sample names.
        object_ids: object of each sample (same length), needed when ``object_wise``.
        train_fraction: in (0, 1]; fraction of units for training. With 2+ units and a fraction
            below 1, each side gets at least one unit.
        object_wise: split by objects instead of images.
        seed: shuffling seed.

    Raises:
        ValueError: bad fraction, duplicate names, or object ids missing / of the wrong length.
    """
    if not 0.0 < train_fraction <= 1.0:
        raise ValueError(f"train_fraction must be in (0, 1], got {train_fraction}")
    names = list(names)
    if len(set(names)) != len(names):
        raise ValueError("sample names must be unique")
    if object_wise:
        if object_ids is None or len(object_ids) != len(names):
            raise ValueError("object-wise splits need one object id per sample")
        unit_of = dict(zip(names, object_ids))
    else:
        unit_of = {n: n for n in names}
    units = sorted(set(unit_of.values()))
    order = np.random.default_rng(seed).permutation(len(units))
    n_train = int(round(train_fraction * len(units)))
    if train_fraction < 1.0 and len(units) >= 2:
        n_train = min(max(n_train, 1), len(units) - 1)
    train_units = {units[k] for k in order[:n_train]}
    train = tuple(sorted(n for n in names if unit_of[n] in train_units))
    test = tuple(sorted(n for n in names if unit_of[n] not in train_units))
    return Split(train, test, float(train_fraction), bool(object_wise), int(seed))


def split_fingerprint(split: Split) -> dict:
    """A short record that identifies ``split``: its side sizes and a digest of both sides' names
    (JSON-friendly; two splits with the same fingerprint put every name on the same side)."""
    h = hashlib.sha256()
    for side in (split.train, split.test):
        h.update(json.dumps(sorted(side)).encode("utf-8"))
    return {"train": len(split.train), "test": len(split.test), "digest": h.hexdigest()[:16]}


def save_split(split: Split, path: str | os.PathLike, **meta) -> None:
    """Write ``split`` as JSON (creating parent folders); ``meta`` (e.g. kind, root) is stored too."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "format": SPLIT_FORMAT,
        "train_fraction": split.train_fraction,
        "object_wise": split.object_wise,
        "seed": split.seed,
        **{k: v for k, v in meta.items()},
        "train": list(split.train),
        "test": list(split.test),
    }
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, p)  # never leave a half-written split behind


def load_split(path: str | os.PathLike) -> Split:
    """Read a split written by :func:`save_split`.

    Raises:
        DatasetNotFoundError: no such file.
        DatasetFormatError: not JSON, wrong format tag, missing keys, or overlapping train / test.
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetNotFoundError(p, "split file")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetFormatError(p, f"not valid JSON: {exc.msg}", exc.lineno) from None
    if not isinstance(doc, dict) or doc.get("format") != SPLIT_FORMAT:
        raise DatasetFormatError(p, f"not a split file (expected \"format\": \"{SPLIT_FORMAT}\")")
    for key in ("train", "test", "train_fraction", "object_wise", "seed"):
        if key not in doc:
            raise DatasetFormatError(p, f"missing key {key!r}")
    train, test = doc["train"], doc["test"]
    if not (isinstance(train, list) and isinstance(test, list)
            and all(isinstance(n, str) for n in train + test)):
        raise DatasetFormatError(p, "'train' and 'test' must be lists of sample names")
    both = set(train) & set(test)
    if both:
        raise DatasetFormatError(p, f"{len(both)} sample(s) in both train and test, e.g. {sorted(both)[0]!r}")
    return Split(tuple(train), tuple(test), float(doc["train_fraction"]), bool(doc["object_wise"]),
                 int(doc["seed"]))
