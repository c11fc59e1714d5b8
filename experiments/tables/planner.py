"""What a table runs: its cells (model, K, split), where and at what scale (``Plan``), which
cells one invocation selects, and the ``twin.train`` / ``twin.evaluate`` command of each cell.
Nothing here touches the disk or imports torch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Tuple

from experiments.tables.schema import DISPLAY, Scale, Table


def split_label(fraction: float) -> str:
    """Train fraction -> the paper's split name: 0.1 -> '10-90' (10 % train, 90 % test)."""
    train = round(fraction * 100)
    return f"{train}-{100 - train}"


@dataclass(frozen=True)
class Cell:
    """One training + evaluation: model, K (None for dense), split (train fraction)."""

    model: str
    k: Optional[float]
    split: float

    @property
    def name(self) -> str:
        """The cell's folder name, e.g. 'sparse-ginnet_k50_90-10' or 'grconvnet_10-90'."""
        k = "" if self.k is None else f"_k{round(self.k * 100):02d}"
        return f"{self.model}{k}_{split_label(self.split)}"

    @property
    def label(self) -> str:
        """The cell's model as the paper names it, e.g. 'Sparse-GINNet K=50 %'."""
        k = "" if self.k is None else f" K={round(self.k * 100)} %"
        return f"{DISPLAY[self.model]}{k}"


def cells(table: Table) -> List[Cell]:
    """The table's cells in table order: model, then K, then split."""
    return [Cell(m.model, k, s) for m in table.models for k in m.ks for s in table.splits]


def parse_fractions(text: Optional[str], flag: str, allow_dense: bool = False):
    """A comma-separated filter of fractions in (0, 1]: '0.1,0.3' -> (0.1, 0.3); 'dense' ->
    a None entry where ``allow_dense``; None -> None (no filter).

    Raises:
        ValueError: naming ``flag`` and the entry that is not a fraction.
    """
    if text is None:
        return None
    out = []
    for part in text.split(","):
        part = part.strip()
        if allow_dense and part == "dense":
            out.append(None)
            continue
        try:
            v = float(part)
        except ValueError:
            raise ValueError(f"{flag}: {part!r} is not a number"
                             + (" or 'dense'" if allow_dense else "")) from None
        if not 0.0 < v <= 1.0:
            raise ValueError(f"{flag}: {v:g} is not a fraction in (0, 1]")
        out.append(v)
    return tuple(out)


@dataclass(frozen=True)
class Plan:
    """Where and how a table runs: dataset, scale and output folder."""

    table: Table
    dataset: str
    path: Optional[str]
    scale: Scale
    out: Path           # <out>/<table>/<dataset>/<scale>
    workers: int = 0
    bf16: bool = True
    cpu: bool = False
    only_splits: Optional[Tuple[float, ...]] = None   # run only these splits (None: all)
    only_ks: Optional[Tuple[Optional[float], ...]] = None  # only these K (None in it: dense)
    only_models: Optional[Tuple[str, ...]] = None  # only these model names

    def cell_dir(self, cell: Cell) -> Path:
        """The folder of the cell's run and results."""
        return self.out / cell.name

    def selects(self, cell: Cell) -> bool:
        """Whether this invocation runs the cell (--models / --splits / --k narrow a table)."""
        if self.only_models is not None and cell.model not in self.only_models:
            return False
        if self.only_splits is not None and not any(
                math.isclose(cell.split, s) for s in self.only_splits):
            return False
        if self.only_ks is not None and not any(
                (k is None and cell.k is None) or (k is not None and cell.k is not None
                                                   and math.isclose(k, cell.k))
                for k in self.only_ks):
            return False
        return True


def train_argv(plan: Plan, cell: Cell) -> List[str]:
    """The ``python -m twin.train`` arguments of a cell (without --resume)."""
    p, s = plan.table.base.protocol, plan.scale
    argv = ["--model", cell.model, *([] if cell.k is None else ["--k", repr(cell.k)]),
            "--dataset", plan.dataset, *([] if plan.path is None else ["--path", plan.path]),
            "--split", repr(cell.split), "--epochs", str(s.epochs_for(cell.model)),
            "--batch-size", str(p.batch_size), "--optimizer", p.optimizer, "--lr", repr(p.lr),
            "--schedule", p.schedule, "--seed", str(p.seed), "--top-n", str(p.top_n),
            "--input-size", str(s.input_size), "--workers", str(plan.workers),
            "--out", str(plan.cell_dir(cell))]
    if p.object_wise:
        argv.append("--object-wise")
    if s.batches_per_epoch is not None:
        argv += ["--batches-per-epoch", str(s.batches_per_epoch)]
    if s.val_batches is not None:
        argv += ["--val-batches", str(s.val_batches)]
    if plan.dataset == "synthetic" and s.synthetic_images is not None:
        argv += ["--synthetic-images", str(s.synthetic_images)]
    if not plan.bf16:
        argv.append("--no-bf16")
    if plan.cpu:
        argv.append("--cpu")
    return argv


def evaluate_argv(plan: Plan, cell: Cell) -> List[str]:
    """The ``python -m twin.evaluate`` arguments of a cell (split etc. from the checkpoint)."""
    p = plan.table.base.protocol
    ck = plan.cell_dir(cell) / f"{p.checkpoint}.pt"
    argv = ["--checkpoint", str(ck), "--dataset", plan.dataset,
            *([] if plan.path is None else ["--path", plan.path]),
            "--top-n", str(p.top_n), "--batch-size", str(p.batch_size),
            "--workers", str(plan.workers), "--json"]
    if not plan.bf16:
        argv.append("--no-bf16")
    return argv
