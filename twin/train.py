"""Train a grasp network (dense or Edge-PopUp sparse) on Cornell, Jacquard or twin data.

    python -m twin.train --model sparse-grconvnet --k 0.1 --dataset cornell --path P \
        --split 0.9 --epochs 50 --batch-size 8 --out runs/sgr_k10

Each epoch: ``--batches-per-epoch`` training batches (default: one pass over the training side),
bf16 autocast where the CPU/GPU makes it fast (``--no-bf16`` turns it off), then the rectangle
metric on the held-out side (IoU > 0.25, angle < 30°, top-N). Written to ``--out`` as it goes:
``log.csv`` and ``log.json`` (one record per epoch, with the held-out misses by reason:
``val_miss_angle``, ``val_miss_iou``, ...; a map that collapses while the loss stays low shows
there first), ``last.pt`` (full state: model, optimizer,
schedule, epoch and RNG, for ``--resume``) and ``best.pt`` (best validation accuracy; compact for
sparse models). Both checkpoints are in the ``twin.nets.checkpoint`` format and store the command
line. ``--init CHECKPOINT`` fine-tunes: the run starts from that checkpoint's weights (e.g. a
shipped model, on data generated for your own objects) with a fresh optimizer and schedule. The
same command runs under ``torchrun --nproc-per-node N``: DDP over gloo (CPU) or NCCL
(CUDA), a DistributedSampler, validation shared across ranks, and only rank 0 writes.

``--train-crop C`` trains on native-scale C x C windows of the input that hold the labelled
grasps (``twin.datasets.augment.sample_train_window``), about (S / C)^2 times fewer pixels per
image; the networks are fully convolutional and validation still scores whole inputs.
The batch-norm statistics the steps gather are then those of windows, which hold more object and
less table than a whole input: after each epoch ``--bn-recalibrate N`` (default 32 with
``--train-crop``) recomputes them over N batches of whole training inputs before the epoch is
validated and saved (:func:`recalibrate_batch_norm`).
``--cache-samples`` keeps decoded (or, without augmentation, finished) samples in memory. On a CPU,
``--workers 0`` (the default) leaves both cores to the training step.

Defaults for the sparse models (chosen from the learning-curve probes in
experiments/results/learning_curves/README.md): see ``SPARSE_DEFAULTS``.
Bad input (missing dataset path, bad K, ...) prints a message and exits with status 2.

``python -m twin.train --recipe checkpoints/recipes/NAME.yaml [--data-root DIR] [--out DIR]``
runs a recipe file: the data, model, steps, schedule and seed of one shipped checkpoint, written
down once (``RECIPE_KEYS``; ``steps`` is ``epochs x batches_per_epoch``).  It runs into
``runs/NAME`` by default and continues where it stopped when run again (``--resume`` is implied
once the folder holds ``last.pt``; a recipe changed since is refused, as its run would no longer
be the recipe's), so a long training can be stopped and continued over several days.  ``data``
is relative to ``--data-root`` (default ``$DATA_ROOT``, else ``data/`` in the repository),
``init`` to the repository.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import torch

from twin import nets
from twin.perception.preprocess import CROP_CENTRES
from twin.grasp import MISS_REASONS

# Optimiser defaults per kind of model: name, learning rate, weight decay, schedule.
DENSE_DEFAULTS = {"optimizer": "adam", "lr": 1e-3, "weight_decay": 0.0, "schedule": "constant"}
SPARSE_DEFAULTS = {"optimizer": "adam", "lr": 1e-3, "weight_decay": 0.0, "schedule": "cosine"}
#: Batches of whole inputs ``--bn-recalibrate`` averages over by default with ``--train-crop``.
BN_RECALIBRATE_BATCHES = 32
# Model options the sparse models train with by default (see twin.nets.build).
SPARSE_MODEL_DEFAULTS: Dict[str, Any] = {}

#: Why the validation images missed (``twin.grasp.MISS_REASONS``), one column each: a decoded map
#: that collapses while the loss stays low (a width map near 0 gives "iou" misses) shows here.
VAL_MISS_FIELDS = [f"val_miss_{reason}" for reason in MISS_REASONS]
LOG_FIELDS = ["epoch", "step", "train_loss", "train_pos", "train_cos", "train_sin",
              "train_width", "train_distill", "val_loss", "val_accuracy", "val_correct", "val_images",
              *VAL_MISS_FIELDS, "lr", "epoch_seconds", "elapsed_seconds"]


class UsageError(Exception):
    """Bad command-line input; main() prints it and exits with status 2."""


# ---------------------------------------------------------------------------------- helpers

def parse_loss_weights(text) -> tuple:
    """'1,1,1,1' -> (1.0, 1.0, 1.0, 1.0) (pos, cos, sin, width); raises ValueError."""
    if isinstance(text, (tuple, list)):
        parts = [float(v) for v in text]
    else:
        parts = [float(v) for v in str(text).split(",")]
    if len(parts) != 4 or any(not math.isfinite(v) or v < 0 for v in parts):
        raise ValueError(f"loss weights must be 4 non-negative numbers pos,cos,sin,width; "
                         f"got {text!r}")
    return tuple(parts)


def parse_zoom_range(text) -> tuple:
    """'0.8,1' -> (0.8, 1.0): the augmentation's zoom range; raises ValueError."""
    try:
        parts = [float(v) for v in str(text).split(",")]
    except ValueError:
        parts = []
    if len(parts) != 2 or not all(math.isfinite(v) for v in parts) \
            or not 0 < parts[0] <= parts[1]:
        raise ValueError(f"--zoom-range must be MIN,MAX with 0 < MIN <= MAX (the fraction of "
                         f"the crop side kept); got {text!r}")
    return tuple(parts)


def default_settings(model) -> Dict[str, Any]:
    """The optimiser defaults for a model: SPARSE_DEFAULTS for a sparse one, else DENSE."""
    return dict(SPARSE_DEFAULTS if nets.is_sparse(model) else DENSE_DEFAULTS)


def make_optimizer(model, name: Optional[str] = None, lr: Optional[float] = None,
                   momentum: float = 0.9, weight_decay: Optional[float] = None):
    """Optimiser over the model's trainable tensors (for a sparse model: only the scores).

    Args:
        name: 'adam' or 'sgd' (momentum ``momentum``); default from :func:`default_settings`.
        lr, weight_decay: default from :func:`default_settings`.
    """
    d = default_settings(model)
    name = name or d["optimizer"]
    lr = d["lr"] if lr is None else float(lr)
    wd = d["weight_decay"] if weight_decay is None else float(weight_decay)
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise ValueError("the model has nothing to train")
    if name == "adam":
        # The fused kernel: one pass over all tensors instead of ~10 per tensor; on a 2-core CPU
        # it took Sparse-GRConvNet's Adam step (1.9 M scores) from ~750 to ~280 ms (2-core EPYC).
        fused = all(p.device.type in ("cpu", "cuda") for p in params)
        return torch.optim.Adam(params, lr=lr, weight_decay=wd, fused=fused or None)
    if name == "sgd":
        return torch.optim.SGD(params, lr=lr, momentum=momentum, weight_decay=wd)
    raise ValueError(f"unknown optimizer {name!r}; choose adam or sgd")


def make_scheduler(opt, name: str = "cosine", total_steps: int = 1, warmup_steps: int = 0):
    """Per-step learning-rate schedule: linear warm-up over ``warmup_steps``, then cosine decay
    to 0 at ``total_steps`` ('cosine') or flat ('constant')."""
    if name not in ("cosine", "constant"):
        raise ValueError(f"unknown schedule {name!r}; choose cosine or constant")
    total_steps = max(int(total_steps), 1)
    warmup_steps = max(int(warmup_steps), 0)

    def factor(step: int) -> float:
        if warmup_steps and step < warmup_steps:
            return (step + 1) / warmup_steps
        if name == "constant":
            return 1.0
        t = min(max(step - warmup_steps, 0) / max(total_steps - warmup_steps, 1), 1.0)
        return 0.5 * (1.0 + math.cos(math.pi * t))

    return torch.optim.lr_scheduler.LambdaLR(opt, factor)


# ---------------------------------------------------------------------------- distributed

@dataclass
class Dist:
    """Process group facts: rank, world size and device of this process."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: str = "cpu"

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.enabled:
            torch.distributed.barrier()

    def sum(self, values: List[float]) -> List[float]:
        """Element-wise sum over ranks (identity when not distributed)."""
        if not self.enabled:
            return list(values)
        t = torch.tensor(values, dtype=torch.float64,
                         device=self.device if self.device.startswith("cuda") else "cpu")
        torch.distributed.all_reduce(t)
        return t.tolist()


def setup_distributed(cpu: bool = False) -> Dist:
    """Join the torchrun process group when WORLD_SIZE > 1 (NCCL on CUDA, gloo on CPU)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available() and not cpu
    device = f"cuda:{local}" if cuda else "cpu"
    if cuda:
        torch.cuda.set_device(local)
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group(backend="nccl" if cuda else "gloo")
    return Dist(rank=rank, world_size=world, local_rank=local, device=device)


# ------------------------------------------------------------------------------------ config

@dataclass
class TrainConfig:
    """A validated training run, built from the command line by :func:`config_from_args`."""

    model: str
    k: Optional[float]
    dataset: str
    path: Optional[str]
    out: str
    split: float = 0.9
    object_wise: bool = False
    split_file: Optional[str] = None
    object_map: Optional[str] = None
    epochs: int = 50
    batch_size: int = 8
    lr: Optional[float] = None
    optimizer: Optional[str] = None
    weight_decay: Optional[float] = None
    momentum: float = 0.9
    schedule: Optional[str] = None
    warmup_steps: int = 0
    batches_per_epoch: Optional[int] = None
    val_batches: Optional[int] = None
    top_n: int = 1
    bf16: bool = True
    seed: int = 0
    workers: int = 0
    resume: bool = False
    init: Optional[str] = None
    augment: Optional[bool] = None
    zoom_range: Optional[tuple] = None
    loss_weights: Optional[tuple] = None
    model_options: Dict[str, Any] = field(default_factory=dict)
    synthetic_images: int = 64
    input_size: int = 224
    crop_centre: str = "image"
    crop_side: Optional[int] = None
    train_crop: Optional[int] = None
    bn_recalibrate: int = 0
    cache_samples: bool = False
    threads: Optional[int] = None
    cpu: bool = False
    teacher: Optional[str] = None       # a checkpoint whose maps are extra targets (distillation)
    distill_weight: float = 1.0         # the weight of the teacher's maps' loss beside the labels'


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``python -m twin.train``."""
    ap = argparse.ArgumentParser(prog="python -m twin.train",
                                 description="Train GR-ConvNet / GI-NNet, dense or Edge-PopUp "
                                             "sparse, with rectangle-metric validation.")
    ap.add_argument("--model", required=True, choices=nets.MODEL_NAMES)
    ap.add_argument("--k", type=float, default=None,
                    help="fraction of weights kept, 0 < k <= 1 (sparse models only)")
    ap.add_argument("--dataset", required=True,
                    choices=("cornell", "jacquard", "twin", "synthetic"))
    ap.add_argument("--path", default=None, help="dataset root (not for synthetic)")
    ap.add_argument("--split", type=float, default=0.9,
                    help="train fraction (0, 1]; 1 = train on everything and validate on the "
                         "training images (an overfitting check)")
    ap.add_argument("--object-wise", action="store_true", help="split by objects, not images")
    ap.add_argument("--object-map", default=None, metavar="FILE",
                    help="Cornell: the image -> object file (twin.datasets.cornell) an object-wise split "
                         "needs")
    ap.add_argument("--split-file", default=None,
                    help="JSON split file: used if it exists, else written (by rank 0); "
                         "default RUN_DIR/split.json, so a resumed run keeps its split")
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--batch-size", type=int, default=8, help="per process")
    ap.add_argument("--lr", type=float, default=None,
                    help=f"learning rate (default dense {DENSE_DEFAULTS['lr']}, sparse "
                         f"{SPARSE_DEFAULTS['lr']})")
    ap.add_argument("--optimizer", choices=("adam", "sgd"), default=None,
                    help=f"default dense {DENSE_DEFAULTS['optimizer']}, sparse "
                         f"{SPARSE_DEFAULTS['optimizer']}")
    ap.add_argument("--weight-decay", type=float, default=None)
    ap.add_argument("--momentum", type=float, default=0.9, help="SGD momentum")
    ap.add_argument("--schedule", choices=("cosine", "constant"), default=None,
                    help=f"per-step LR schedule (default dense {DENSE_DEFAULTS['schedule']}, "
                         f"sparse {SPARSE_DEFAULTS['schedule']})")
    ap.add_argument("--warmup-steps", type=int, default=0, help="linear LR warm-up steps")
    ap.add_argument("--batches-per-epoch", type=int, default=None,
                    help="training batches per epoch (default: one pass over the data)")
    ap.add_argument("--val-batches", type=int, default=None,
                    help="validate on at most this many batches (default: the whole test side)")
    ap.add_argument("--top-n", type=int, default=1, help="validation: correct if one of the N "
                                                         "best grasps matches")
    ap.add_argument("--no-bf16", action="store_true", help="fp32 even where bf16 is fast")
    ap.add_argument("--seed", type=int, default=0, help="seeds split, init, order, augmentation")
    ap.add_argument("--workers", type=int, default=0,
                    help="DataLoader worker processes (default 0: on a CPU, workers take cores "
                         "from the training step)")
    ap.add_argument("--threads", type=int, default=None,
                    help="torch threads per process (default: torch's, one per core; under "
                         "torchrun its OMP_NUM_THREADS). On a CPU shared with other jobs, 1 can "
                         "be faster: the threads wait for each other at every small operation")
    ap.add_argument("--out", required=True, help="run folder (logs and checkpoints)")
    ap.add_argument("--resume", action="store_true", help="continue from RUN_DIR/last.pt")
    ap.add_argument("--init", default=None, metavar="CHECKPOINT",
                    help="fine-tune: start from this checkpoint's weights (full or compact; same "
                         "--model and --k) with a fresh optimizer and schedule")
    ap.add_argument("--teacher", default=None, metavar="CHECKPOINT",
                    help="distillation: a trained network (e.g. a dense GR-ConvNet) whose four maps on "
                         "each training input are extra targets beside the labels' (same input)")
    ap.add_argument("--distill-weight", type=float, default=1.0, metavar="W",
                    help="--teacher: the teacher's maps' loss is weighted W beside the labels' (default 1)")
    aug = ap.add_mutually_exclusive_group()
    aug.add_argument("--augment", dest="augment", action="store_true", default=None,
                     help="random rotation/zoom/shift (default: on for cornell only)")
    aug.add_argument("--no-augment", dest="augment", action="store_false")
    ap.add_argument("--zoom-range", default=None, metavar="MIN,MAX",
                    help="augmentation zoom: the fraction of the crop side kept, uniform in "
                         "[MIN, MAX] (< 1 zooms in; default 0.5,1 as GR-ConvNet)")
    ap.add_argument("--loss-weights", default=None,
                    help="per-map loss weights pos,cos,sin,width (default 1,1,1,1; with --init: the "
                         "checkpoint's)")
    ap.add_argument("--model-option", action="append", default=[], metavar="KEY=JSON",
                    help="extra twin.nets.build option, e.g. init=\"kaiming_normal\"")
    ap.add_argument("--synthetic-images", type=int, default=64,
                    help="images of the synthetic dataset (tests)")
    ap.add_argument("--input-size", type=int, default=224,
                    help="network input side in pixels (224 in the paper; smaller for tests)")
    ap.add_argument("--crop-centre", choices=CROP_CENTRES, default="image",
                    help="where the square crop sits: the image centre, the mean centre of the "
                         "labels (uses labels, also at test time) or the object found in the depth "
                         "image (what the grasp detector does on the robot; needs --crop-side)")
    ap.add_argument("--crop-side", type=int, default=None,
                    help="crop side in image pixels (default: the image's shorter side)")
    ap.add_argument("--train-crop", type=int, default=None, metavar="C",
                    help="train on C x C windows (pixels, a multiple of 4, <= --input-size) of "
                         "the preprocessed input and its targets that hold the grasp centres: "
                         "native scale, no resizing; validation sees whole inputs")
    ap.add_argument("--bn-recalibrate", type=int, default=None, metavar="N",
                    help="after each epoch, recompute the batch-norm running statistics as the "
                         "average over N batches of whole training inputs (no augmentation, no "
                         "step) before validating and saving: windows of --train-crop give other "
                         "statistics than the whole inputs the robot runs (default 32 with "
                         "--train-crop, else 0 = keep the steps' running statistics)")
    ap.add_argument("--cache-samples", action="store_true",
                    help="keep samples in memory between epochs: finished inputs and targets "
                         "without augmentation (~1.6 MB each at 224), decoded images with it")
    ap.add_argument("--cpu", action="store_true", help="stay on the CPU even if CUDA is there")
    return ap


def augmenting(augment: Optional[bool], dataset: str) -> bool:
    """Whether a run augments: ``--augment`` / ``--no-augment``, else only for Cornell."""
    return augment if augment is not None else dataset == "cornell"


def _parsed(parse, text):
    """``parse(text)``, None for None; its ValueError becomes a UsageError."""
    if text is None:
        return None
    try:
        return parse(text)
    except ValueError as e:
        raise UsageError(str(e)) from e


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """Validate parsed arguments; raises UsageError with a message naming the problem."""
    sparse = args.model.startswith("sparse-")
    if sparse:
        if args.k is None:
            raise UsageError(f"--k is required for {args.model} (fraction kept, e.g. 0.1)")
        try:
            nets.check_k(args.k, "--k")
        except ValueError as e:
            raise UsageError(str(e)) from e
    elif args.k is not None:
        raise UsageError(f"--k is for the sparse models; {args.model} is dense")
    if args.dataset != "synthetic":
        if args.path is None:
            raise UsageError(f"--path is required for --dataset {args.dataset}")
        if not Path(args.path).exists():
            raise UsageError(f"dataset path not found: {args.path}")
    if not 0.0 < args.split <= 1.0:
        raise UsageError(f"--split must be in (0, 1], got {args.split}")
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise UsageError(f"--out {args.out} is a file, not a folder")
    from twin.datasets import object_map_problem

    problem = object_map_problem(args.dataset, args.object_wise, args.object_map)
    if problem:
        raise UsageError(problem)
    for name in ("epochs", "batch_size", "top_n", "input_size", "synthetic_images"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1")
    if args.crop_side is not None and args.crop_side < 8:
        raise UsageError(f"--crop-side must be >= 8 pixels, got {args.crop_side}")
    if args.crop_centre == "object" and args.crop_side is None:
        raise UsageError("--crop-centre object needs --crop-side (pixels)")
    if args.train_crop is not None:
        # The nets halve the input twice and double it back: their maps are 4 * floor(side / 4)
        # pixels, the window's size only for a multiple of 4.
        if not 8 <= args.train_crop <= args.input_size or args.train_crop % 4:
            raise UsageError(f"--train-crop must be a multiple of 4 in [8, --input-size "
                             f"{args.input_size}], got {args.train_crop}")
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads must be >= 1, got {args.threads}")
    if args.bn_recalibrate is not None and args.bn_recalibrate < 0:
        raise UsageError(f"--bn-recalibrate must be >= 0 batches, got {args.bn_recalibrate}")
    bn_recalibrate = args.bn_recalibrate
    if bn_recalibrate is None:
        bn_recalibrate = BN_RECALIBRATE_BATCHES if args.train_crop is not None else 0
    for name in ("batches_per_epoch", "val_batches"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1")
    if args.lr is not None and not args.lr > 0:
        raise UsageError(f"--lr must be > 0, got {args.lr}")
    if args.workers < 0 or args.warmup_steps < 0:
        raise UsageError("--workers and --warmup-steps must be >= 0")
    if args.weight_decay is not None and not args.weight_decay >= 0:
        raise UsageError(f"--weight-decay must be >= 0, got {args.weight_decay}")
    if not 0 <= args.momentum < 1:
        raise UsageError(f"--momentum must be in [0, 1), got {args.momentum}")
    loss_weights = _parsed(parse_loss_weights, args.loss_weights)
    zoom_range = _parsed(parse_zoom_range, args.zoom_range)
    if zoom_range is not None:
        if not augmenting(args.augment, args.dataset):
            raise UsageError(f"--zoom-range sets the augmentation, which is off for --dataset "
                             f"{args.dataset} without --augment")
    options = {}
    for kv in args.model_option:
        key, sep, val = kv.partition("=")
        if not sep:
            raise UsageError(f"--model-option needs KEY=VALUE, got {kv!r}")
        try:
            options[key] = json.loads(val)
        except json.JSONDecodeError as e:
            raise UsageError(f"--model-option {key}: value is not JSON: {val!r}") from e
    if args.init is not None:
        if args.resume:
            raise UsageError("--init starts a new run from a checkpoint's weights; --resume continues "
                             "a run: give one of them")
        if not Path(args.init).is_file():
            raise UsageError(f"--init: checkpoint not found: {args.init}")
        if args.model_option:
            raise UsageError("--init takes the model's settings from the checkpoint; drop "
                             "--model-option (--loss-weights may change: it is not architecture)")
    if args.teacher is not None and not Path(args.teacher).is_file():
        raise UsageError(f"--teacher: checkpoint not found: {args.teacher}")
    if not args.distill_weight > 0:
        raise UsageError(f"--distill-weight must be > 0, got {args.distill_weight}")
    if args.teacher is None and args.distill_weight != 1.0:
        raise UsageError("--distill-weight weights --teacher's maps: give --teacher")
    out = Path(args.out)
    if args.resume and not (out / "last.pt").is_file():
        raise UsageError(f"--resume: no checkpoint to resume at {out / 'last.pt'}")
    if not args.resume and (out / "last.pt").exists():
        raise UsageError(f"{out} already holds a run (last.pt); pass --resume to continue it "
                         "or choose another --out")
    return TrainConfig(
        model=args.model, k=args.k, dataset=args.dataset, path=args.path, out=str(out),
        split=args.split, object_wise=args.object_wise, split_file=args.split_file,
        object_map=None if args.object_map is None else str(Path(args.object_map).resolve()),
        epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, optimizer=args.optimizer,
        weight_decay=args.weight_decay, momentum=args.momentum, schedule=args.schedule,
        warmup_steps=args.warmup_steps, batches_per_epoch=args.batches_per_epoch,
        val_batches=args.val_batches, top_n=args.top_n, bf16=not args.no_bf16, seed=args.seed,
        workers=args.workers, resume=args.resume, init=args.init, augment=args.augment,
        zoom_range=zoom_range, loss_weights=loss_weights, model_options=options,
        synthetic_images=args.synthetic_images, input_size=args.input_size,
        crop_centre=args.crop_centre, crop_side=args.crop_side, train_crop=args.train_crop,
        bn_recalibrate=bn_recalibrate, cache_samples=args.cache_samples, threads=args.threads,
        cpu=args.cpu, teacher=None if args.teacher is None else str(Path(args.teacher).resolve()),
        distill_weight=args.distill_weight)


# ------------------------------------------------------------------------------------- data

def run_split_file(cfg: TrainConfig) -> Optional[Path]:
    """The split file of a run: ``--split-file``, else RUN_DIR/split.json (None: no split)."""
    if cfg.split >= 1.0:
        return None
    return Path(cfg.split_file) if cfg.split_file is not None else Path(cfg.out) / "split.json"


def data_metadata(cfg: TrainConfig, split=None) -> Dict[str, Any]:
    """What twin.evaluate needs to rebuild the same split (stored in the checkpoints): the split's
    settings, its file, and the fingerprint of the split this run used (``split``)."""
    from twin.datasets import split_fingerprint

    split_file = run_split_file(cfg)
    meta = {"dataset": cfg.dataset, "path": cfg.path, "split": cfg.split,
            "object_wise": cfg.object_wise, "seed": cfg.seed,
            "split_file": None if split_file is None else str(split_file.resolve()),
            "split_fingerprint": None if split is None else split_fingerprint(split),
            "input_size": cfg.input_size, "crop_centre": cfg.crop_centre, "crop_side": cfg.crop_side,
            "object_map": cfg.object_map}
    if cfg.dataset == "synthetic":
        meta["source_options"] = {"n_images": cfg.synthetic_images}
    return meta


def check_init_split(init_metadata: Optional[dict], cfg: TrainConfig, split) -> Optional[str]:
    """A warning when ``--init``'s checkpoint was trained on the same data with another split: its
    held-out images may then be on this run's training side (None when there is nothing to say)."""
    from twin.datasets import split_fingerprint

    data = (init_metadata or {}).get("data") or {}
    before = data.get("split_fingerprint")
    if split is None or not before or data.get("dataset") != cfg.dataset:
        return None
    if cfg.path is not None and data.get("path") is not None and \
            Path(data["path"]).resolve() != Path(cfg.path).resolve():
        return None
    now = split_fingerprint(split)
    if now == before:
        return None
    return (f"--init {cfg.init} was trained on this dataset with another split "
            f"({before['train']} train / {before['test']} held-out images then, {now['train']} / "
            f"{now['test']} now): some of its held-out images may be on this run's training side, "
            f"so a held-out figure of this run would not be clean. Pass --split-file with the first "
            f"run's split.json ({data.get('split_file') or 'its run folder'}) to keep its split.")


def make_datasets(cfg: TrainConfig, dist: Dist):
    """(train dataset, validation dataset, the training side as whole inputs without augmentation
    for ``--bn-recalibrate``, else None); rank 0 writes a new split file first."""
    from twin.datasets import AugmentConfig, make_dataset

    source_options = {"n_images": cfg.synthetic_images} if cfg.dataset == "synthetic" else {}
    if cfg.object_map is not None:
        source_options["object_map"] = cfg.object_map
    augment = augmenting(cfg.augment, cfg.dataset)
    if augment and cfg.zoom_range is not None:
        augment = AugmentConfig(zoom_range=tuple(cfg.zoom_range))
    everything = cfg.split >= 1.0
    common = dict(split=None if everything else cfg.split, object_wise=cfg.object_wise,
                  seed=cfg.seed, split_file=run_split_file(cfg),
                  out_size=cfg.input_size, crop_centre=cfg.crop_centre, crop_side=cfg.crop_side,
                  **source_options)
    # Only rank 0 may create the split file; the others read it after the barrier.
    if not dist.is_main:
        dist.barrier()
    train = make_dataset(cfg.dataset, cfg.path, train=True, augment=augment or None,
                         rng=np.random.default_rng([cfg.seed, dist.rank]),
                         train_crop=cfg.train_crop, cache=cfg.cache_samples, **common)
    if dist.is_main:
        dist.barrier()
    # Validation scores whole inputs, as evaluation and the robot run them.
    val = make_dataset(cfg.dataset, cfg.path, train=False,
                       augment=None, cache=cfg.cache_samples, **common)
    whole = None
    if cfg.bn_recalibrate > 0:
        whole = make_dataset(cfg.dataset, cfg.path, train=True, augment=None,
                             cache=cfg.cache_samples, **common)
    return train, val, whole


def recalibrate_batch_norm(model: torch.nn.Module, dataset, batches: int, batch_size: int = 8,
                           seed: int = 0, device="cpu", bf16: bool = False) -> torch.nn.Module:
    """Reset every batch norm's running statistics and recompute them as the plain average over
    ``batches`` batches of ``dataset`` drawn in a ``seed``-ed order (once through and round
    again if it is smaller). Only the batch norms run in training mode, without gradients: an
    Edge-PopUp mask stays as it is, and dropout is off. Returns ``model`` in eval mode (also when
    there is no batch norm or nothing to average, the statistics then untouched)."""
    from torch.utils.data import DataLoader

    from twin.perception.precision import autocast

    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if not bns or batches < 1 or len(dataset) == 0:
        return model.eval()
    momenta = [m.momentum for m in bns]
    model.eval()
    for m in bns:
        m.reset_running_stats()
        m.momentum = None                       # cumulative average over the batches below
        m.train()
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=True,
                        generator=torch.Generator().manual_seed(seed))
    done = 0
    try:
        with torch.no_grad():
            while done < batches:
                for batch in loader:
                    x = batch["x"].to(device).contiguous(memory_format=torch.channels_last)
                    with autocast(torch.device(device).type, bf16):
                        model(x)
                    done += 1
                    if done >= batches:
                        break
    finally:
        for m, mom in zip(bns, momenta):
            m.momentum = mom
        model.eval()
    return model


def _batches(loader, sampler, n_batches: Optional[int], epoch: int):
    """Up to ``n_batches`` batches (default: one pass), passing over the data again if needed."""
    n = len(loader) if n_batches is None else n_batches
    done, rnd = 0, 0
    while done < n:
        if hasattr(sampler, "set_epoch"):
            sampler.set_epoch(epoch * 1000 + rnd)
        for batch in loader:
            yield batch
            done += 1
            if done >= n:
                return
        rnd += 1
        if len(loader) == 0:
            return


# ------------------------------------------------------------------------------------ train

#: Settings ``--resume`` may change: how the run is computed, and how long it runs.
RESUMABLE_CHANGES = frozenset({"resume", "workers", "bf16", "cpu", "init", "epochs",
                               "cache_samples", "threads", "bn_recalibrate"})


def resume_conflicts(log_json: Path, cfg: "TrainConfig") -> List[str]:
    """The settings in which ``cfg`` differs from the run's ``log.json`` (other than
    ``RESUMABLE_CHANGES``): a resumed run keeps its optimizer, schedule and data as they were,
    so a changed ``--lr`` (say) would be recorded but not used."""
    if not log_json.is_file():
        return []
    try:
        before = json.loads(log_json.read_text()).get("config") or {}
    except (json.JSONDecodeError, AttributeError):
        return []
    now = json.loads(json.dumps(asdict(cfg)))
    return [f"{k} {before[k]!r}, now {now[k]!r}" for k in sorted(now)
            if k in before and k not in RESUMABLE_CHANGES and before[k] != now[k]
            and not (k == "loss_weights" and now[k] is None)]     # None: the run's own (logged)


def _write_logs(out: Path, records: List[dict], run_info: dict) -> None:
    with open(out / "log.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
        w.writeheader()
        for r in records:
            w.writerow({k: r.get(k) for k in LOG_FIELDS})
    tmp = out / "log.json.tmp"
    tmp.write_text(json.dumps({**run_info, "epochs": records}, indent=2))
    os.replace(tmp, out / "log.json")


def _init_model(cfg: TrainConfig):
    """(model, the checkpoint's metadata) of ``--init``: the checkpoint's architecture and weights
    (a sparse model's scores too; a compact checkpoint's are regenerated so that top-K gives its
    mask), in training form, with ``--loss-weights`` in place of the checkpoint's loss weights when
    given."""
    from twin.nets import checkpoint as ckpt_io

    try:
        ck = ckpt_io.read(cfg.init)
        ckpt_io.check_expected(ck, expect_name=cfg.model, expect_k=cfg.k, expect_in_channels=4)
        model = ckpt_io.model_from(ck, fold=False)
    except ckpt_io.CheckpointError as e:
        raise UsageError(f"--init: {e}") from e
    if cfg.loss_weights is not None:
        # The loss is a training choice: the new run (and the checkpoints it writes) use these.
        model.loss_weights = tuple(float(v) for v in cfg.loss_weights)
        model.config.options["loss_weights"] = model.loss_weights
    return model, ck.metadata


class Trainer:
    """One training run of a :class:`TrainConfig`, in named steps.

    Construction joins the process group and builds the data, model, optimizer, loader and
    schedule; then :meth:`restore` (``--resume`` only) and :meth:`fit`, which per epoch runs
    :meth:`train_epoch`, :meth:`validate`, :meth:`save` and :meth:`log`. The global RNG is seeded
    first and drawn from in this fixed order, so one seed gives one run, bit for bit.

    Attributes (besides the built parts): ``start_epoch``, ``step`` (optimiser steps so far),
    ``best`` (best ``[accuracy, -loss]`` so far) and ``records`` (one log record per epoch): the
    run state that ``last.pt`` keeps.
    """

    def __init__(self, cfg: TrainConfig, argv: List[str]):
        """``argv``: the command line (without ``python -m twin.train``), stored in the logs and
        checkpoints. Raises UsageError for an empty training side or bad model options."""
        from twin.perception.precision import bf16_available

        self.cfg, self.argv = cfg, list(argv)
        if cfg.threads is not None:
            torch.set_num_threads(cfg.threads)
        self.dist = setup_distributed(cfg.cpu)
        self.device = torch.device(self.dist.device)
        torch.manual_seed(cfg.seed * 1000 + self.dist.rank)
        self.precision = bf16_available(self.device.type)
        self.use_bf16 = cfg.bf16 and self.precision.bf16
        self.out = Path(cfg.out)
        if self.dist.is_main:
            self.out.mkdir(parents=True, exist_ok=True)

        self.train_ds, self.val_ds, self.whole_ds = make_datasets(cfg, self.dist)
        if len(self.train_ds) == 0:
            raise UsageError("the training side of the split is empty")
        self.sparse = cfg.model.startswith("sparse-")
        self.model = self._build_model()
        self.teacher = self._build_teacher()
        # DDP wraps it in fit(): after restore(), so that rank 0 broadcasts the restored weights.
        self.net: torch.nn.Module = self.model
        self.defaults = default_settings(self.model)
        self.schedule = cfg.schedule or self.defaults["schedule"]
        self.opt = make_optimizer(self.model, cfg.optimizer, cfg.lr, momentum=cfg.momentum,
                                  weight_decay=cfg.weight_decay)
        self.sampler, self.sampler_gen, self.loader = self._build_loader()
        self.n_batches = cfg.batches_per_epoch or len(self.loader)
        self.sched = make_scheduler(self.opt, self.schedule,
                                    total_steps=cfg.epochs * self.n_batches,
                                    warmup_steps=cfg.warmup_steps)
        self.start_epoch, self.step, self.best = 1, 0, None
        self.records: List[dict] = []
        self.run_info: Dict[str, Any] = {}
        self.metadata_base: Dict[str, Any] = {}

    # ------------------------------------------------------------------------------- building

    def _build_model(self) -> torch.nn.Module:
        """``--init``'s checkpoint or a fresh ``nets.build``, on the device, channels-last."""
        cfg = self.cfg
        options = dict(SPARSE_MODEL_DEFAULTS) if self.sparse else {}
        options.update(cfg.model_options)
        if cfg.loss_weights is not None:
            options["loss_weights"] = cfg.loss_weights
        options.setdefault("seed", cfg.seed)
        if cfg.init is not None:
            model, init_metadata = _init_model(cfg)
            warning = check_init_split(init_metadata, cfg, self.train_ds.split)
            if warning and self.dist.is_main:
                print(f"warning: {warning}", file=sys.stderr)
        else:
            try:
                model = nets.build(cfg.model, k=cfg.k, in_channels=4, **options)
            except ValueError as e:
                raise UsageError(str(e)) from e
        return model.to(self.device).to(memory_format=torch.channels_last)

    def _build_teacher(self) -> Optional[torch.nn.Module]:
        """``--teacher``'s network, frozen, in eval mode, on the device (None without one).

        Raises:
            UsageError: the checkpoint cannot be read, or takes other inputs than the student.
        """
        from twin.nets import checkpoint as ckpt_io

        if self.cfg.teacher is None:
            return None
        try:
            teacher = ckpt_io.model_from(ckpt_io.read(self.cfg.teacher), fold=True)
        except ckpt_io.CheckpointError as e:
            raise UsageError(f"--teacher: {e}") from None
        mine = getattr(getattr(self.model, "config", None), "in_channels", 4)
        theirs = getattr(getattr(teacher, "config", None), "in_channels", 4)
        if mine != theirs:
            raise UsageError(f"--teacher {self.cfg.teacher} takes {theirs} input channels, the student {mine}")
        for p in teacher.parameters():
            p.requires_grad_(False)
        return teacher.eval().to(self.device).to(memory_format=torch.channels_last)

    def _build_loader(self):
        """(sampler, its generator or None under DDP, training DataLoader)."""
        from torch.utils.data import DataLoader, DistributedSampler, RandomSampler

        from twin.datasets import worker_init_fn

        cfg, dist = self.cfg, self.dist
        if dist.enabled:
            sampler = DistributedSampler(self.train_ds, num_replicas=dist.world_size,
                                         rank=dist.rank, shuffle=True, seed=cfg.seed,
                                         drop_last=True)
            sampler_gen = None
        else:
            # Its own generator: the order then resumes from last.pt ("sampler_rng").
            sampler_gen = torch.Generator().manual_seed(cfg.seed)
            sampler = RandomSampler(self.train_ds, generator=sampler_gen)
        loader = DataLoader(self.train_ds, batch_size=cfg.batch_size, sampler=sampler,
                            num_workers=cfg.workers, worker_init_fn=worker_init_fn,
                            drop_last=len(self.train_ds) >= cfg.batch_size * dist.world_size,
                            persistent_workers=False)
        return sampler, sampler_gen, loader

    def _run_info(self) -> Dict[str, Any]:
        """The run's header in log.json: command, settings, model, optimizer, precision, sizes."""
        cfg, model, opt = self.cfg, self.model, self.opt
        return {"command": " ".join(shlex.quote(a) for a in ["python", "-m", "twin.train",
                                                             *self.argv]),
                "config": {**asdict(cfg), "loss_weights": list(model.loss_weights)},
                "model": model.config.to_dict(),
                "optimizer": {"name": cfg.optimizer or self.defaults["optimizer"],
                              "lr": opt.param_groups[0]["initial_lr"],
                              "weight_decay": opt.param_groups[0]["weight_decay"],
                              "schedule": self.schedule},
                "precision": "bf16" if self.use_bf16 else "fp32",
                "precision_reason": self.precision.reason,
                "world_size": self.dist.world_size, "torch_threads": torch.get_num_threads(),
                "parameters": nets.count_parameters(model)._asdict(),
                "train_images": len(self.train_ds), "val_images": len(self.val_ds),
                "batches_per_epoch": self.n_batches}

    # ---------------------------------------------------------------------------------- steps

    def restore(self) -> None:
        """Continue the run in ``--out`` from its ``last.pt``: weights, optimizer, schedule,
        epoch and step, best score, log records and the RNG states (torch, sampler, data).

        Raises UsageError when the command line asks for settings the run was not started with
        (:func:`resume_conflicts`) or the checkpoint is of another model; CheckpointError for an
        unreadable one.
        """
        from twin.nets import checkpoint as ckpt_io

        out = self.out
        changed = resume_conflicts(out / "log.json", self.cfg)
        if changed:
            raise UsageError(f"{out}: the run was started with other settings ({'; '.join(changed)}); "
                             "--resume continues it as it was: repeat its settings (more --epochs are "
                             "fine), or start a new run with --init")
        ck = ckpt_io.read(out / "last.pt")
        try:
            ckpt_io.check_expected(ck, expect_name=self.cfg.model, expect_k=self.cfg.k,
                                   expect_in_channels=4)
        except ckpt_io.CheckpointError as e:
            raise UsageError(str(e)) from e
        self.model.load_state_dict(ck.payload)
        ex = ck.extra
        self.opt.load_state_dict(ex["optimizer"])
        self.sched.load_state_dict(ex["scheduler"])
        self.start_epoch, self.step = int(ex["epoch"]) + 1, int(ex["step"])
        self.best = ex.get("best")
        self.records = list(ex.get("records", []))
        torch.set_rng_state(ex["torch_rng"][self.dist.rank % len(ex["torch_rng"])])
        if self.sampler_gen is not None and "sampler_rng" in ex:
            self.sampler_gen.set_state(ex["sampler_rng"])
        if "data_rng" in ex:
            self.train_ds.rng.bit_generator.state = ex["data_rng"]

    def train_epoch(self, epoch: int) -> Dict[str, float]:
        """``n_batches`` optimiser steps (bf16 autocast when on); returns the losses averaged over
        every rank's batches: ``train_loss`` and ``train_<map>`` for each of ``nets.MAP_NAMES``.

        Raises FloatingPointError as soon as the loss is not finite.
        """
        from twin.perception.precision import autocast

        cfg, dist, device, model = self.cfg, self.dist, self.device, self.model
        n_batches = self.n_batches
        t_epoch = time.perf_counter()
        self.net.train()
        sums = {"loss": 0.0, "distill": 0.0, **{n: 0.0 for n in nets.MAP_NAMES}}
        seen = 0
        it = _batches(self.loader, self.sampler, n_batches, epoch)
        if dist.is_main:
            from tqdm import tqdm
            it = tqdm(it, total=n_batches, desc=f"epoch {epoch}/{cfg.epochs}", unit="batch",
                      dynamic_ncols=True, file=sys.stderr)
        for batch in it:
            x = batch["x"].to(device, non_blocking=True).contiguous(
                memory_format=torch.channels_last)
            y = batch["y"].to(device, non_blocking=True)
            with autocast(device.type, self.use_bf16):
                pred = self.net(x)
            # Outside autocast: compute_loss works in fp32; self.model, as the DDP wrapper has none.
            loss, parts = model.compute_loss(pred, y)
            if self.teacher is not None:
                # Distillation: the teacher's maps on the same input are targets too (its Q map
                # is graded where the labels are 0 or 1, its angle and width are there off the
                # labelled rectangles).  The teacher's four maps, as its forward returns them.
                with torch.no_grad(), autocast(device.type, self.use_bf16):
                    taught = self.teacher(x)
                distill, _ = model.compute_loss(pred, [t.float() for t in taught])
                loss = loss + cfg.distill_weight * distill
                sums["distill"] += float(distill.detach())
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss became {float(loss)} at epoch {epoch}, "
                                         f"step {self.step}")
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.sched.step()
            self.step += 1
            seen += 1
            sums["loss"] += float(loss.detach())
            for n in nets.MAP_NAMES:
                sums[n] += float(parts[n].detach())
            if dist.is_main:
                epochs_left = cfg.epochs - epoch + (n_batches - seen) / n_batches
                per_epoch = (time.perf_counter() - t_epoch) / max(seen / n_batches, 1e-9)
                it.set_postfix(loss=f"{sums['loss'] / seen:.4f}",
                               run_eta=f"{epochs_left * per_epoch / 60:.1f}min")
        totals = dist.sum([sums["loss"], *[sums[n] for n in nets.MAP_NAMES], sums["distill"], float(seen)])
        n_seen = max(totals[-1], 1.0)
        return {"train_loss": totals[0] / n_seen,
                **{f"train_{n}": totals[1 + i] / n_seen for i, n in enumerate(nets.MAP_NAMES)},
                "train_distill": totals[-2] / n_seen if self.teacher is not None else None}

    def validate(self) -> Dict[str, Any]:
        """The rectangle metric on the held-out side (at most ``--val-batches`` batches); each
        rank scores its share of the images and the counts are summed.

        Returns ``val_loss`` (mean per image), ``val_accuracy`` (fraction correct; both None
        without images), ``val_correct``, ``val_images`` and ``val_miss_<reason>`` per
        ``MISS_REASONS``, in log.json's order.
        """
        from twin.evaluate import rectangle_accuracy

        cfg, dist = self.cfg, self.dist
        n_val = len(self.val_ds) if cfg.val_batches is None else min(
            len(self.val_ds), cfg.val_batches * cfg.batch_size)
        shard = list(range(dist.rank, n_val, dist.world_size))
        eval_model = nets.fold(self.model.eval()) if self.sparse else self.model.eval()
        eval_model = eval_model.to(self.device).to(memory_format=torch.channels_last)
        res = rectangle_accuracy(eval_model, self.val_ds, top_n=cfg.top_n,
                                 batch_size=cfg.batch_size, bf16=self.use_bf16, indices=shard)
        v = dist.sum([float(res.correct), float(res.n_images),
                      (res.loss or 0.0) * res.n_images,
                      *[float(res.misses.get(reason, 0)) for reason in MISS_REASONS]])
        val_correct, val_images = int(v[0]), int(v[1])
        return {"val_loss": v[2] / val_images if val_images else None,
                "val_accuracy": val_correct / val_images if val_images else None,
                "val_correct": val_correct, "val_images": val_images,
                **{f"val_miss_{reason}": int(n) for reason, n in zip(MISS_REASONS, v[3:])}}

    def _improved(self, record: Dict[str, Any]) -> bool:
        """Whether the epoch of ``record`` is the best so far (updates ``best``): by validation
        accuracy, then loss; by training loss where there was nothing to validate."""
        val_acc, val_loss = record["val_accuracy"], record["val_loss"]
        score = (val_acc if val_acc is not None else -record["train_loss"],
                 -(val_loss if val_loss is not None else record["train_loss"]))
        improved = self.best is None or tuple(score) > tuple(self.best)
        if improved:
            self.best = list(score)
        return improved

    def save(self, record: Dict[str, Any], improved: bool) -> None:
        """``best.pt`` (when ``improved``; compact for sparse models) and ``last.pt`` (full, with
        everything :meth:`restore` needs). Collective under DDP (every rank's RNG state is
        gathered); only rank 0 writes."""
        from twin.nets import checkpoint as ckpt_io

        dist = self.dist
        rngs = [torch.get_rng_state()]
        if dist.enabled:
            gathered = [None] * dist.world_size
            torch.distributed.all_gather_object(gathered, rngs[0])
            rngs = gathered
        if not dist.is_main:
            return
        epoch = record["epoch"]
        metrics = {k: record[k] for k in ("train_loss", "val_loss", "val_accuracy")}
        meta = {**self.metadata_base, "epoch": epoch, "step": self.step, "metrics": metrics}
        if self.whole_ds is not None:
            meta["bn_recalibrated"] = {"batches": self.cfg.bn_recalibrate,
                                       "batch_size": self.cfg.batch_size,
                                       "seed": self.cfg.seed * 1000 + epoch,
                                       "images": len(self.whole_ds)}
        if improved:
            ckpt_io.save(self.model, self.out / "best.pt", metadata=meta)
        extra = {"optimizer": self.opt.state_dict(), "scheduler": self.sched.state_dict(),
                 "epoch": epoch, "step": self.step, "best": self.best, "records": self.records,
                 "torch_rng": rngs, "data_rng": self.train_ds.rng.bit_generator.state}
        if self.sampler_gen is not None:
            extra["sampler_rng"] = self.sampler_gen.get_state()
        ckpt_io.save(self.model, self.out / "last.pt", metadata=meta, extra=extra, compact=False)

    def log(self, record: Dict[str, Any], improved: bool) -> None:
        """Rank 0: rewrite log.csv and log.json with all records, and print the epoch's line."""
        if not self.dist.is_main:
            return
        _write_logs(self.out, self.records, self.run_info)
        val_acc, val_loss = record["val_accuracy"], record["val_loss"]
        acc_txt = "n/a" if val_acc is None else f"{100 * val_acc:.1f}%"
        missed = ", ".join(f"{reason.replace('_', ' ')} {record[f'val_miss_{reason}']}"
                           for reason in MISS_REASONS if record[f"val_miss_{reason}"])
        print(f"epoch {record['epoch']}: train loss {record['train_loss']:.4g}, val loss "
              f"{'n/a' if val_loss is None else f'{val_loss:.4g}'}, val accuracy {acc_txt} "
              f"({record['val_correct']}/{record['val_images']}"
              f"{'; missed: ' + missed if missed else ''})"
              f"{' *best*' if improved else ''}",
              file=sys.stderr)

    def fit(self) -> Dict[str, Any]:
        """Epochs ``start_epoch`` .. ``--epochs``: train, validate, save, log; then leaves the
        process group. Returns the last epoch's record (the restored last one, or {}, when no
        epoch was left to run)."""
        cfg, dist = self.cfg, self.dist
        if dist.enabled:
            self.net = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[dist.local_rank] if self.device.type == "cuda" else None)
        self.run_info = self._run_info()
        self.metadata_base = {"command": self.run_info["command"],
                              "data": data_metadata(cfg, self.train_ds.split)}
        if dist.is_main:
            info = self.run_info
            print(f"{cfg.model}{'' if cfg.k is None else f' k={cfg.k}'}: "
                  f"{info['parameters']['active']:,} active parameters; "
                  f"{len(self.train_ds)} train / {len(self.val_ds)} val images; "
                  f"{info['precision']}; {info['optimizer']}", file=sys.stderr)

        t_run = time.perf_counter()
        # A resumed run's clock goes on from where it stopped.
        elapsed_before = self.records[-1]["elapsed_seconds"] if self.records else 0.0
        record: Dict[str, Any] = self.records[-1] if self.records else {}
        for epoch in range(self.start_epoch, cfg.epochs + 1):
            t_epoch = time.perf_counter()
            trained = self.train_epoch(epoch)
            if self.whole_ds is not None:
                # Every rank draws the same batches, so the ranks keep the same statistics.
                recalibrate_batch_norm(self.model, self.whole_ds, cfg.bn_recalibrate,
                                       batch_size=cfg.batch_size, seed=cfg.seed * 1000 + epoch,
                                       device=self.device, bf16=self.use_bf16)
            validated = self.validate()
            record = {"epoch": epoch, "step": self.step, **trained, **validated,
                      "lr": self.opt.param_groups[0]["lr"],
                      "epoch_seconds": time.perf_counter() - t_epoch,
                      "elapsed_seconds": elapsed_before + time.perf_counter() - t_run}
            self.records.append(record)
            improved = self._improved(record)
            self.save(record, improved)
            self.log(record, improved)
            dist.barrier()
        if dist.enabled:
            torch.distributed.destroy_process_group()
        return record


def train(cfg: TrainConfig, argv: List[str]) -> Dict[str, Any]:
    """Run the training described by ``cfg`` (``argv``: its command line, for the logs); returns
    the final log record (rank 0)."""
    trainer = Trainer(cfg, argv)
    if cfg.resume:
        trainer.restore()
    return trainer.fit()


#: What a recipe file may hold: the command line's options (underscores for dashes), and
#: ``data`` (the dataset root, under the data root), ``steps`` (instead of ``epochs``), ``bf16``,
#: ``model_options`` (a mapping), ``ships_as`` and ``description`` (documentation only).
RECIPE_KEYS = ("model", "k", "dataset", "data", "split", "object_wise", "split_file", "epochs", "steps",
               "batch_size", "lr", "optimizer", "weight_decay", "momentum", "schedule", "warmup_steps",
               "batches_per_epoch", "val_batches", "top_n", "bf16", "seed", "init", "augment", "zoom_range",
               "loss_weights", "model_options", "input_size", "crop_centre", "crop_side", "train_crop",
               "bn_recalibrate", "cache_samples", "threads", "synthetic_images", "teacher", "distill_weight",
               "ships_as", "description")
_RECIPE_DOCS = ("ships_as", "description")


def load_recipe(path) -> dict:
    """A recipe file's mapping, checked.

    Raises:
        UsageError: the file is missing, not a mapping, or holds an unknown or inconsistent key.
    """
    from twin.config import ConfigError, load_yaml

    path = Path(path)
    if not path.is_file():
        raise UsageError(f"--recipe: no recipe file {path}")
    try:
        doc = load_yaml(path)                 # YAML, and a mapping of settings
    except ConfigError as e:
        raise UsageError(str(e)) from None
    unknown = sorted(set(doc) - set(RECIPE_KEYS))
    if unknown:
        raise UsageError(f"{path}: unknown recipe key(s) {', '.join(unknown)} (known: {', '.join(RECIPE_KEYS)})")
    for need in ("model", "dataset"):
        if need not in doc:
            raise UsageError(f"{path}: a recipe needs '{need}'")
    if "steps" in doc:
        if "epochs" in doc:
            raise UsageError(f"{path}: give 'steps' or 'epochs', not both")
        if not doc.get("batches_per_epoch"):
            raise UsageError(f"{path}: 'steps' needs 'batches_per_epoch' (steps = epochs x batches_per_epoch)")
        if int(doc["steps"]) % int(doc["batches_per_epoch"]):
            raise UsageError(f"{path}: steps {doc['steps']} is not a whole number of epochs of "
                             f"{doc['batches_per_epoch']} batches")
    if doc["dataset"] != "synthetic" and "data" not in doc:
        raise UsageError(f"{path}: a recipe on {doc['dataset']} data needs 'data' (its folder under the data root)")
    return doc


def recipe_argv(recipe: dict, data_root: Path, out: Path) -> List[str]:
    """The command line a recipe stands for (``--out out``; ``--resume`` when ``out`` holds a run)."""
    from twin.paths import ROOT

    r = {k: v for k, v in recipe.items() if k not in _RECIPE_DOCS}
    if "steps" in r:
        r["epochs"] = int(r.pop("steps")) // int(r["batches_per_epoch"])
    argv: List[str] = []
    if "data" in r:
        argv += ["--path", str(Path(data_root) / r.pop("data"))]
    resume = (Path(out) / "last.pt").is_file()
    init = r.pop("init", None)
    if init is not None and not resume:          # a resumed run has its weights already
        argv += ["--init", str(ROOT / init)]
    teacher = r.pop("teacher", None)
    if teacher is not None:                      # a path in the repository, as init's
        argv += ["--teacher", str(ROOT / teacher)]
    if r.pop("bf16", True) is False:
        argv.append("--no-bf16")
    for key, val in (r.pop("model_options", None) or {}).items():
        argv += ["--model-option", f"{key}={json.dumps(val)}"]
    if "augment" in r:
        argv.append("--augment" if r.pop("augment") else "--no-augment")
    for key in ("zoom_range", "loss_weights"):
        if isinstance(r.get(key), (list, tuple)):
            r[key] = ",".join(str(v) for v in r[key])
    for key, val in r.items():
        flag = "--" + key.replace("_", "-")
        if isinstance(val, bool):
            if val:
                argv.append(flag)
        elif val is not None:
            argv += [flag, str(val)]
    argv += ["--out", str(out)]
    if resume:
        argv.append("--resume")
    return argv


def recipe_run(argv: List[str]) -> List[str]:
    """``--recipe FILE [--data-root DIR] [--out DIR]`` -> the training command line, the recipe
    recorded in the run folder (``recipe.yaml``) and checked against it on a resume."""
    import yaml

    from twin.paths import ROOT

    ap = argparse.ArgumentParser(prog="python -m twin.train --recipe")
    ap.add_argument("--recipe", required=True)
    ap.add_argument("--data-root", default=os.environ.get("DATA_ROOT") or str(ROOT / "data"))
    ap.add_argument("--out", default=None, help="run folder (default runs/<recipe name>)")
    a = ap.parse_args(argv)
    recipe = load_recipe(a.recipe)
    out = Path(a.out) if a.out else ROOT / "runs" / Path(a.recipe).stem
    saved = out / "recipe.yaml"
    run = {k: v for k, v in recipe.items() if k not in _RECIPE_DOCS}
    if saved.is_file():
        before = {k: v for k, v in (yaml.safe_load(saved.read_text()) or {}).items() if k not in _RECIPE_DOCS}
        if before != run:
            changed = sorted(k for k in set(before) | set(run) if before.get(k) != run.get(k))
            raise UsageError(f"{out} is a run of another recipe ({', '.join(changed)} differ from {a.recipe}); "
                             "continue it with the recipe it started from, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    saved.write_text(yaml.safe_dump(recipe, sort_keys=False))
    cmd = recipe_argv(recipe, Path(a.data_root), out)
    print("twin.train: recipe " + a.recipe + ": python -m twin.train " + " ".join(shlex.quote(c) for c in cmd))
    return cmd


def main(argv: Optional[List[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--recipe" in argv or any(a.startswith("--recipe=") for a in argv):
        try:
            argv = recipe_run(argv)
        except UsageError as e:
            print(f"twin.train: error: {e}", file=sys.stderr)
            return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args)
        train(cfg, argv)
    except UsageError as e:
        print(f"twin.train: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # dataset and checkpoint errors name their file: report them as bad input
        from twin.datasets.errors import DatasetError
        from twin.nets.checkpoint import CheckpointError
        if isinstance(e, (DatasetError, CheckpointError)):
            print(f"twin.train: error: {e}", file=sys.stderr)
            return 2
        raise
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
