"""Re-run one of the paper's tables: train and evaluate every cell, then write CSV, Markdown, plots.

    python -m experiments.run TABLE [--dataset KIND] [--path ROOT] [--scale smoke|reduced|paper]
    python -m experiments.run all --dataset twin --path data/twin --scale reduced
    python -m experiments.run --list

TABLE is a config in ``experiments/configs`` (``sparse-grconvnet``, ``sparse-ginnet``,
``params-vs-accuracy``, ``base-vs-sparse``, ``base-vs-best-sparse``, ``jacquard``) or ``all``.
Every table config is built from the locked base config ``experiments/configs/base.yaml``
(protocol: batch 8, Adam 1e-3, seed 0, 224 px, top-1 rectangle metric IoU > 0.25 and angle < 30°;
scales: how many epochs and batches). A table config names only its layout, dataset, models with
their K values and splits; one that sets a locked key is refused.

A cell is one (model, K, split). Each runs through the project's own code: ``twin.train.main``
(the training run, into the cell's folder) then ``twin.evaluate.main --json`` on the test side of
the same split, whose result is written, with the parameter counts, to ``eval.json``. Layout::

    <out>/<table>/<dataset>/<scale>/
        <cell>/            cell.json, log.csv, log.json, last.pt, best.pt, eval.json
        results.csv        one row per cell
        table.md           laid out like the paper's table
        plots/split_<TT-EE>.png   accuracy bars, one plot per split

A cell with an ``eval.json`` is finished and skipped when the table is run again; one with a
``last.pt`` but no ``eval.json`` is resumed (``twin.train --resume``). Exit status: 0 done,
1 a cell failed (the finished ones are still tabulated), 2 bad input (unknown table, bad config,
missing dataset path).
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from twin.config import ConfigError, load_yaml

EXPERIMENTS_DIR = Path(__file__).resolve().parent
CONFIG_DIR = EXPERIMENTS_DIR / "configs"
BASE_CONFIG = "base.yaml"
DEFAULT_OUT = EXPERIMENTS_DIR / "runs"

SCALES = ("smoke", "reduced", "paper")
LAYOUTS = ("k_by_split", "k_by_model", "model_by_split", "base_vs_best")
DATASETS = ("cornell", "jacquard", "twin", "synthetic")
MODELS = ("grconvnet", "ginnet", "sparse-grconvnet", "sparse-ginnet")
DISPLAY = {"grconvnet": "GR-ConvNet", "ginnet": "GI-NNet",
           "sparse-grconvnet": "Sparse-GRConvNet", "sparse-ginnet": "Sparse-GINNet"}
# The only thresholds twin.evaluate scores with; the base config must agree with them.
METRIC = {"top_n": 1, "iou_threshold": 0.25, "angle_threshold_deg": 30.0}

# Keys a table config may set; everything in the base config is locked.
TABLE_KEYS = ("title", "layout", "dataset", "models", "splits", "notes")
PROTOCOL_KEYS = ("batch_size", "optimizer", "lr", "schedule", "seed", "object_wise",
                 "input_size", "top_n", "iou_threshold", "angle_threshold_deg", "checkpoint")
SCALE_KEYS = ("epochs", "batches_per_epoch", "val_batches", "input_size", "synthetic_images")

CSV_FIELDS = ["table", "dataset", "scale", "model", "k_percent", "split", "train_fraction",
              "accuracy_percent", "correct", "n_images", "active_parameters",
              "paper_parameters", "total_parameters", "epochs", "batches_per_epoch",
              "train_seconds", "run_dir"]


class RunError(Exception):
    """A cell could not be trained or evaluated (the message names its folder)."""


# ----------------------------------------------------------------------------------- config

@dataclass(frozen=True)
class Protocol:
    """The locked training/evaluation protocol (base.yaml ``protocol``)."""

    batch_size: int
    optimizer: str
    lr: float
    schedule: str
    seed: int
    object_wise: bool
    input_size: int
    top_n: int
    iou_threshold: float
    angle_threshold_deg: float
    checkpoint: str  # 'last' or 'best': the checkpoint scored in eval.json


@dataclass(frozen=True)
class Scale:
    """How much of the protocol a run does (base.yaml ``scales.<name>``).

    epochs: per base architecture ('grconvnet', 'ginnet'); batches_per_epoch / val_batches:
    None = the whole side; input_size: pixels; synthetic_images: fixture size for
    ``--dataset synthetic`` (None = twin.train's default).
    """

    name: str
    epochs: Dict[str, int]
    batches_per_epoch: Optional[int]
    val_batches: Optional[int]
    input_size: int
    synthetic_images: Optional[int] = None

    def epochs_for(self, model: str) -> int:
        return self.epochs[model.replace("sparse-", "")]


@dataclass(frozen=True)
class Base:
    """The locked base config: protocol and scales."""

    path: Path
    protocol: Protocol
    scales: Dict[str, Scale]


@dataclass(frozen=True)
class ModelSpec:
    """One model of a table: its name and the K values (fractions kept) it runs at; ks is
    (None,) for a dense model."""

    model: str
    ks: Tuple[Optional[float], ...]


@dataclass(frozen=True)
class Table:
    """One paper table: the cells it needs and how they are laid out."""

    name: str
    path: Path
    title: str
    layout: str
    dataset: str
    models: Tuple[ModelSpec, ...]
    splits: Tuple[float, ...]
    notes: str
    base: Base


@dataclass(frozen=True)
class Cell:
    """One training + evaluation: model, K (None for dense), split (train fraction)."""

    model: str
    k: Optional[float]
    split: float

    @property
    def name(self) -> str:
        k = "" if self.k is None else f"_k{round(self.k * 100):02d}"
        return f"{self.model}{k}_{split_label(self.split)}"

    @property
    def label(self) -> str:
        k = "" if self.k is None else f" K={round(self.k * 100)} %"
        return f"{DISPLAY[self.model]}{k}"


def split_label(fraction: float) -> str:
    """Train fraction -> the paper's split name: 0.1 -> '10-90' (10 % train, 90 % test)."""
    train = round(fraction * 100)
    return f"{train}-{100 - train}"


def _num(v: Any, where: str, key: str, kind=float, lo=None, hi=None, none_ok=False):
    if v is None and none_ok:
        return None
    ok = (isinstance(v, (int, float)) and not isinstance(v, bool)) if kind is float else \
        (isinstance(v, int) and not isinstance(v, bool))
    if not ok:
        raise ConfigError(f"{where}: {key!r} must be {'a number' if kind is float else 'an integer'}"
                          f", got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ConfigError(f"{where}: {key!r} = {v!r} is out of range [{lo}, {hi}]")
    return kind(v)


def _exact_keys(d: dict, keys: Sequence[str], where: str, optional: Sequence[str] = ()) -> None:
    unknown = sorted(set(d) - set(keys) - set(optional))
    missing = [k for k in keys if k not in d]
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; expected {list(keys)}")
    if missing:
        raise ConfigError(f"{where}: missing key(s) {missing}")


def load_base(path: os.PathLike = CONFIG_DIR / BASE_CONFIG) -> Base:
    """Parse and check the locked base config.

    Raises:
        ConfigError: a missing/unknown key, a bad value, a metric other than the one
            twin.evaluate implements, or a missing scale; the message names the file and key.
    """
    path = Path(path)
    d = load_yaml(path)
    _exact_keys(d, ("protocol", "scales"), str(path))
    p = d["protocol"]
    where = f"{path}: protocol"
    if not isinstance(p, dict):
        raise ConfigError(f"{where} must be a mapping")
    _exact_keys(p, PROTOCOL_KEYS, where)
    proto = Protocol(
        batch_size=_num(p["batch_size"], where, "batch_size", int, 1),
        optimizer=str(p["optimizer"]), lr=_num(p["lr"], where, "lr", float, 1e-12),
        schedule=str(p["schedule"]), seed=_num(p["seed"], where, "seed", int, 0),
        object_wise=bool(p["object_wise"]),
        input_size=_num(p["input_size"], where, "input_size", int, 8),
        top_n=_num(p["top_n"], where, "top_n", int, 1),
        iou_threshold=_num(p["iou_threshold"], where, "iou_threshold"),
        angle_threshold_deg=_num(p["angle_threshold_deg"], where, "angle_threshold_deg"),
        checkpoint=str(p["checkpoint"]))
    if proto.optimizer not in ("adam", "sgd"):
        raise ConfigError(f"{where}: 'optimizer' must be adam or sgd, got {proto.optimizer!r}")
    if proto.schedule not in ("constant", "cosine"):
        raise ConfigError(f"{where}: 'schedule' must be constant or cosine, got {proto.schedule!r}")
    if proto.checkpoint not in ("last", "best"):
        raise ConfigError(f"{where}: 'checkpoint' must be last or best, got {proto.checkpoint!r}")
    for key, value in METRIC.items():
        if getattr(proto, key) != value:
            raise ConfigError(f"{where}: {key!r} = {getattr(proto, key)!r}, but twin.evaluate "
                              f"scores with {value!r} (the paper's rectangle metric)")
    s = d["scales"]
    if not isinstance(s, dict) or sorted(s) != sorted(SCALES):
        raise ConfigError(f"{path}: scales must be a mapping with exactly {list(SCALES)}")
    scales = {}
    for name, sd in s.items():
        w = f"{path}: scales.{name}"
        if not isinstance(sd, dict):
            raise ConfigError(f"{w} must be a mapping")
        _exact_keys(sd, SCALE_KEYS[:4], w, optional=SCALE_KEYS[4:])
        ep = sd["epochs"]
        if not isinstance(ep, dict) or sorted(ep) != ["ginnet", "grconvnet"]:
            raise ConfigError(f"{w}: 'epochs' must map grconvnet and ginnet to epoch counts")
        scales[name] = Scale(
            name=name, epochs={m: _num(v, w, f"epochs.{m}", int, 1) for m, v in ep.items()},
            batches_per_epoch=_num(sd["batches_per_epoch"], w, "batches_per_epoch", int, 1,
                                   none_ok=True),
            val_batches=_num(sd["val_batches"], w, "val_batches", int, 1, none_ok=True),
            input_size=_num(sd["input_size"], w, "input_size", int, 8),
            synthetic_images=_num(sd.get("synthetic_images"), w, "synthetic_images", int, 2,
                                  none_ok=True))
    if scales["paper"].input_size != proto.input_size:
        raise ConfigError(f"{path}: scales.paper.input_size must equal protocol.input_size "
                          f"({proto.input_size})")
    return Base(path=path, protocol=proto, scales=scales)


def load_table(path: os.PathLike, base: Optional[Base] = None) -> Table:
    """Parse a table config and build it on the base config.

    Args:
        path: the table's YAML file; its name (without .yaml) is the table's name.
        base: the base config (default: base.yaml beside the table file).

    Raises:
        ConfigError: the file sets a locked key of the base config, an unknown key, or a bad
            value; the message names the file and the key.
    """
    path = Path(path)
    base = base or load_base(path.parent / BASE_CONFIG)
    d = load_yaml(path)
    locked = set(PROTOCOL_KEYS) | set(SCALE_KEYS) | {"protocol", "scales", "scale"}
    for key in d:
        if key in locked:
            raise ConfigError(f"{path}: {key!r} is locked by the base config {base.path.name}; "
                              f"a table config may set only {list(TABLE_KEYS)}")
    _exact_keys(d, ("title", "layout", "models", "splits"), str(path),
                optional=("dataset", "notes"))
    layout = d["layout"]
    if layout not in LAYOUTS:
        raise ConfigError(f"{path}: 'layout' must be one of {list(LAYOUTS)}, got {layout!r}")
    dataset = d.get("dataset", "cornell")
    if dataset not in DATASETS:
        raise ConfigError(f"{path}: 'dataset' must be one of {list(DATASETS)}, got {dataset!r}")
    if not isinstance(d["models"], list) or not d["models"]:
        raise ConfigError(f"{path}: 'models' must be a non-empty list")
    models = []
    for i, m in enumerate(d["models"]):
        w = f"{path}: models[{i}]"
        if not isinstance(m, dict) or "model" not in m:
            raise ConfigError(f"{w} must be a mapping with a 'model' key")
        for key in m:
            if key in locked:
                raise ConfigError(f"{w}: {key!r} is locked by the base config {base.path.name}")
        _exact_keys(m, ("model",), w, optional=("k",))
        name = m["model"]
        if name not in MODELS:
            raise ConfigError(f"{w}: unknown model {name!r}; choose one of {list(MODELS)}")
        if name.startswith("sparse-"):
            ks = m.get("k")
            if not isinstance(ks, list) or not ks:
                raise ConfigError(f"{w}: sparse model {name} needs 'k', a list of fractions kept")
            ks = tuple(_num(k, w, "k", float, 1e-6, 1.0) for k in ks)
        else:
            if m.get("k") is not None:
                raise ConfigError(f"{w}: {name} is dense; 'k' is for the sparse models")
            ks = (None,)
        models.append(ModelSpec(name, ks))
    splits = d["splits"]
    if not isinstance(splits, list) or not splits:
        raise ConfigError(f"{path}: 'splits' must be a non-empty list of train fractions")
    splits = tuple(_num(s, str(path), "splits", float, 0.01, 0.99) for s in splits)
    if layout == "k_by_split" and (len(models) != 1 or models[0].ks == (None,)):
        raise ConfigError(f"{path}: layout k_by_split needs exactly one sparse model")
    if layout in ("k_by_model", "base_vs_best") and len(splits) != 1:
        raise ConfigError(f"{path}: layout {layout} needs exactly one split")
    if layout == "model_by_split" and any(len(m.ks) != 1 for m in models):
        raise ConfigError(f"{path}: layout model_by_split needs one K per model")
    return Table(name=path.stem, path=path, title=str(d["title"]), layout=layout,
                 dataset=dataset, models=tuple(models), splits=splits,
                 notes=str(d.get("notes", "")), base=base)


def table_names(config_dir: os.PathLike = CONFIG_DIR) -> List[str]:
    """The tables in a config folder (every YAML but the base), sorted."""
    return sorted(p.stem for p in Path(config_dir).glob("*.yaml") if p.name != BASE_CONFIG)


def cells(table: Table) -> List[Cell]:
    """The table's cells in table order: model, then K, then split."""
    return [Cell(m.model, k, s) for m in table.models for k in m.ks for s in table.splits]


# -------------------------------------------------------------------------------------- run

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


def _cell_spec(plan: Plan, cell: Cell) -> dict:
    """What identifies a cell's run: table, data, scale, cell and the training command, less
    the folder (--out) and the machine options (--workers, --no-bf16, --cpu), which may change
    between resumed runs."""
    argv = train_argv(plan, cell)
    keep, i = [], 0
    while i < len(argv):
        if argv[i] in ("--workers", "--out"):
            i += 2
            continue
        if argv[i] not in ("--no-bf16", "--cpu"):
            keep.append(argv[i])
        i += 1
    # The model's default options (init scales etc.) belong to the run too: a finished cell made
    # under other defaults is another configuration, not one to reuse or resume.
    from twin.nets import model_options  # torch: imported only when a cell is run

    options = json.loads(json.dumps(model_options(cell.model)))
    return {"table": plan.table.name, "dataset": plan.dataset, "path": plan.path,
            "scale": plan.scale.name, "cell": asdict(cell), "train_argv": keep,
            "model_options": options}


def _check_same_spec(d: Path, spec: dict) -> None:
    """Raise RunError if the cell folder ``d`` holds a run of another configuration."""
    spec_file = d / "cell.json"
    if not spec_file.is_file():
        return
    old = json.loads(spec_file.read_text())
    if old != spec:
        diff = sorted(k for k in set(old) | set(spec) if old.get(k) != spec.get(k))
        raise RunError(f"{d}: holds a run of another configuration ({spec_file}; differs in "
                       f"{', '.join(diff)}); remove the folder or choose another --out")


def _same_run(a: dict, b: dict) -> bool:
    """Two cell specs describe the same training run (they may belong to different tables)."""
    drop = ("table",)
    return ({k: v for k, v in a.items() if k not in drop}
            == {k: v for k, v in b.items() if k not in drop})


def find_finished_twin(plan: Plan, cell: Cell, spec: dict) -> Optional[Path]:
    """The eval.json of a finished cell of another table under the same output root, dataset and
    scale whose training run is identical (same model, K, split, data and command), or None.
    Tables share cells (e.g. the K sweep at 90-10), so each run is trained once."""
    root = plan.out.parent.parent.parent  # <out>/<table>/<dataset>/<scale> -> <out>
    for f in sorted(root.glob(f"*/{plan.out.parent.name}/{plan.out.name}/{cell.name}/eval.json")):
        if f.parent == plan.cell_dir(cell) or "reused_from" in json.loads(f.read_text()):
            continue
        other = f.parent / "cell.json"
        if other.is_file() and _same_run(json.loads(other.read_text()), spec):
            return f
    return None


def run_cell(plan: Plan, cell: Cell, log=None) -> Tuple[dict, bool]:
    """Train and evaluate one cell unless its eval.json exists.

    Returns:
        (the eval.json record, True if it was run now / False if it was already finished).

    Raises:
        RunError: the folder holds a different cell, or training/evaluation failed.
    """
    from twin import evaluate, train

    log = log or sys.stderr
    d = plan.cell_dir(cell)
    done = d / "eval.json"
    spec = _cell_spec(plan, cell)
    if done.is_file():
        _check_same_spec(d, spec)
        return json.loads(done.read_text()), False
    twin_cell = find_finished_twin(plan, cell, spec)
    if twin_cell is not None:
        # The same training run, finished for another table: take its result, run nothing.
        record = {**json.loads(twin_cell.read_text()), "table": plan.table.name,
                  "reused_from": str(twin_cell.parent)}
        d.mkdir(parents=True, exist_ok=True)
        (d / "cell.json").write_text(json.dumps(spec, indent=2))
        tmp = d / "eval.json.tmp"
        tmp.write_text(json.dumps(record, indent=2))
        os.replace(tmp, done)
        print(f"[{plan.table.name}] {cell.name}: same run as {twin_cell.parent}: accuracy "
              f"{100 * record['accuracy']:.2f} % (reused)", file=log)
        return record, True
    d.mkdir(parents=True, exist_ok=True)
    spec_file = d / "cell.json"
    if spec_file.is_file():
        _check_same_spec(d, spec)
    else:
        spec_file.write_text(json.dumps(spec, indent=2))
    argv = train_argv(plan, cell)
    if (d / "last.pt").is_file():
        argv.append("--resume")
    print(f"[{plan.table.name}] {cell.name}: python -m twin.train {' '.join(argv)}", file=log)
    t0 = time.perf_counter()
    rc = train.main(argv)
    if rc != 0:
        raise RunError(f"{d}: twin.train exited with status {rc}")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = evaluate.main(evaluate_argv(plan, cell))
    if rc != 0:
        raise RunError(f"{d}: twin.evaluate exited with status {rc}")
    try:
        result = json.loads(buf.getvalue().strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError) as e:
        raise RunError(f"{d}: twin.evaluate printed no JSON result: {buf.getvalue()!r}") from e
    log_json = json.loads((d / "log.json").read_text())
    params = log_json["parameters"]
    paper_params = params["total"] if cell.k is None else round(cell.k * params["total"])
    epochs = log_json["epochs"]
    record = {**spec, **result,
              "checkpoint": plan.table.base.protocol.checkpoint,
              "active_parameters": params["active"], "total_parameters": params["total"],
              "paper_parameters": paper_params,
              "epochs": len(epochs), "batches_per_epoch": log_json["batches_per_epoch"],
              "train_seconds": epochs[-1]["elapsed_seconds"] if epochs else 0.0,
              "wall_seconds_this_call": time.perf_counter() - t0}
    tmp = d / "eval.json.tmp"
    tmp.write_text(json.dumps(record, indent=2))
    os.replace(tmp, done)
    print(f"[{plan.table.name}] {cell.name}: accuracy {100 * result['accuracy']:.2f} % "
          f"({result['correct']}/{result['n_images']}), {params['active']:,} active parameters",
          file=log)
    return record, True


def collect(plan: Plan) -> List[Tuple[Cell, Optional[dict]]]:
    """Every cell of the table with its eval.json record (None where not finished)."""
    out = []
    for cell in cells(plan.table):
        f = plan.cell_dir(cell) / "eval.json"
        out.append((cell, json.loads(f.read_text()) if f.is_file() else None))
    return out


# ----------------------------------------------------------------------------------- output

def _acc(r: Optional[dict]) -> str:
    return "—" if r is None else f"{100 * r['accuracy']:.2f}"


def _params(r: Optional[dict]) -> str:
    return "—" if r is None else f"{r['active_parameters']:,} ({r['paper_parameters']:,})"


def write_csv(plan: Plan, results, path: Path) -> None:
    """One row per cell (unfinished cells have empty result columns)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        for cell, r in results:
            row = {"table": plan.table.name, "dataset": plan.dataset, "scale": plan.scale.name,
                   "model": cell.model,
                   "k_percent": "" if cell.k is None else round(cell.k * 100),
                   "split": split_label(cell.split), "train_fraction": cell.split,
                   "run_dir": str(plan.cell_dir(cell))}
            if r is not None:
                row.update(accuracy_percent=round(100 * r["accuracy"], 2), correct=r["correct"],
                           n_images=r["n_images"], active_parameters=r["active_parameters"],
                           paper_parameters=r["paper_parameters"],
                           total_parameters=r["total_parameters"], epochs=r["epochs"],
                           batches_per_epoch=r["batches_per_epoch"],
                           train_seconds=round(r["train_seconds"], 1))
            w.writerow(row)


def _md_rows(header: List[str], rows: List[List[str]]) -> List[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def render_markdown(plan: Plan, results) -> str:
    """The table laid out like the paper's (accuracy in %, parameters active (K x base))."""
    t = plan.table
    by = {(c.model, c.k, c.split): r for c, r in results}
    splits = list(t.splits)
    if t.layout == "k_by_split":
        m = t.models[0]
        header = ["K (%)", "Parameters, active (paper)"] + [split_label(s) for s in splits]
        rows = []
        for k in m.ks:
            any_r = next((by[(m.model, k, s)] for s in splits if by[(m.model, k, s)]), None)
            rows.append([str(round(k * 100)), _params(any_r)]
                        + [_acc(by[(m.model, k, s)]) for s in splits])
    elif t.layout == "k_by_model":
        s = splits[0]
        ks = sorted({k for m in t.models for k in m.ks if k is not None})
        header = ["K (%)"]
        for m in t.models:
            header += [f"{DISPLAY[m.model]} parameters, active (paper)",
                       f"{DISPLAY[m.model]} accuracy (%)"]
        rows = []
        for k in ks:
            row = [str(round(k * 100))]
            for m in t.models:
                r = by.get((m.model, k, s))
                row += [_params(r), _acc(r)] if k in m.ks else ["", ""]
            rows.append(row)
    elif t.layout == "model_by_split":
        header = ["Split (train-test)"] + [Cell(m.model, m.ks[0], 0.5).label for m in t.models]
        rows = [[split_label(s)] + [_acc(by[(m.model, m.ks[0], s)]) for m in t.models]
                for s in splits]
        rows.append(["Parameters, active (paper)"] + [
            _params(next((by[(m.model, m.ks[0], s)] for s in splits
                          if by[(m.model, m.ks[0], s)]), None)) for m in t.models])
    else:  # base_vs_best
        s = splits[0]
        header = ["Model", "K (%)", "Parameters, active (paper)", "Accuracy (%)"]
        rows = []
        for m in t.models:
            done = [(k, by[(m.model, k, s)]) for k in m.ks if by[(m.model, k, s)]]
            if m.ks == (None,):
                r = by[(m.model, None, s)]
                rows.append([DISPLAY[m.model], "100", _params(r), _acc(r)])
                continue
            # Best accuracy; a tie goes to the smaller K (fewer parameters).
            best = max(done, key=lambda kr: (kr[1]["accuracy"], -kr[0]), default=None)
            if best is None:
                rows.append([f"best {DISPLAY[m.model]}", "—", "—", "—"])
            else:
                rows.append([f"best {DISPLAY[m.model]}", str(round(best[0] * 100)),
                             _params(best[1]), _acc(best[1])])
    n_done = sum(r is not None for _, r in results)
    sc = plan.scale
    epochs = ", ".join(f"{e} ({DISPLAY[m]} family)" for m, e in sc.epochs.items())
    lines = [f"## {t.title}", "",
             f"Dataset `{plan.dataset}`{'' if plan.path is None else f' ({plan.path})'}, "
             f"scale `{sc.name}`: epochs {epochs}; batches per epoch "
             f"{sc.batches_per_epoch or 'all'}; input {sc.input_size} px; batch "
             f"{t.base.protocol.batch_size}, {t.base.protocol.optimizer} "
             f"lr {t.base.protocol.lr:g}, seed {t.base.protocol.seed}. Top-1 rectangle metric "
             f"(IoU > {t.base.protocol.iou_threshold:g}, angle < "
             f"{t.base.protocol.angle_threshold_deg:g}°) on the test side of each split. "
             f"{n_done}/{len(results)} cells finished (— = not run).", ""]
    lines += _md_rows(header, rows)
    lines += ["", "Parameters: active (used by the forward pass, `twin.nets.count_parameters`), "
                  "in brackets the paper's K x base count."]
    if t.notes:
        lines += ["", t.notes]
    return "\n".join(lines) + "\n"


def render_plots(plan: Plan, results, folder: Path) -> List[Path]:
    """One PNG per split: accuracy (%) bar per cell of that split, coloured by model."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    colours = {"grconvnet": "#7f7f7f", "ginnet": "#bcbd22", "sparse-grconvnet": "#1f77b4",
               "sparse-ginnet": "#ff7f0e"}
    several = len(plan.table.models) > 1
    paths = []
    for s in plan.table.splits:
        row = [(c, r) for c, r in results if c.split == s]
        labels = [(c.label if several else (f"K={round(c.k * 100)} %" if c.k is not None
                                             else DISPLAY[c.model])) for c, _ in row]
        values = [0.0 if r is None else 100 * r["accuracy"] for _, r in row]
        fig, ax = plt.subplots(figsize=(max(4.0, 0.8 * len(row) + 1.5), 3.6))
        bars = ax.bar(range(len(row)), values, color=[colours[c.model] for c, _ in row])
        for b, (_, r) in zip(bars, row):
            ax.text(b.get_x() + b.get_width() / 2, b.get_height() + 1,
                    "n/a" if r is None else f"{100 * r['accuracy']:.1f}",
                    ha="center", va="bottom", fontsize=8)
        ax.set_xticks(range(len(row)))
        ax.set_xticklabels(labels, rotation=30 if several else 0, ha="right" if several else
                           "center", fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel("accuracy (%)")
        ax.set_title(f"{plan.table.name}: split {split_label(s)} ({plan.dataset}, "
                     f"{plan.scale.name})", fontsize=9)
        fig.tight_layout()
        p = folder / f"split_{split_label(s)}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def write_outputs(plan: Plan) -> Dict[str, Path]:
    """results.csv, table.md and plots/ for the finished cells of the plan."""
    results = collect(plan)
    plan.out.mkdir(parents=True, exist_ok=True)
    write_csv(plan, results, plan.out / "results.csv")
    (plan.out / "table.md").write_text(render_markdown(plan, results))
    render_plots(plan, results, plan.out / "plots")
    return {"csv": plan.out / "results.csv", "markdown": plan.out / "table.md",
            "plots": plan.out / "plots"}


def run_table(plan: Plan, log=None) -> Dict[str, Any]:
    """Run every unfinished cell of the plan, then write its outputs.

    Returns:
        {"ran": [cell names], "skipped": [...], "failed": {cell name: message}, "outputs": ...}.
        A failing cell stops the table; the outputs then hold the cells finished so far.
    """
    log = log or sys.stderr
    ran, skipped, failed, not_selected = [], [], {}, []
    for cell in cells(plan.table):
        if not plan.selects(cell):
            not_selected.append(cell.name)
            continue
        try:
            _, now = run_cell(plan, cell, log=log)
        except Exception as e:  # noqa: BLE001 - report the cell, tabulate what finished
            import traceback
            traceback.print_exc(file=log)
            failed[cell.name] = f"{type(e).__name__}: {e}"
            print(f"[{plan.table.name}] {cell.name}: FAILED: {e}", file=log)
            break
        (ran if now else skipped).append(cell.name)
    outputs = write_outputs(plan)
    print(f"[{plan.table.name}] ran {len(ran)}, skipped {len(skipped)} finished cell(s)"
          + (f", {len(not_selected)} not selected" if not_selected else "")
          + f"; {outputs['markdown']}", file=log)
    return {"ran": ran, "skipped": skipped, "failed": failed, "not_selected": not_selected,
            "outputs": outputs}


# -------------------------------------------------------------------------------------- CLI

def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``python -m experiments.run``."""
    ap = argparse.ArgumentParser(prog="python -m experiments.run",
                                 description="Re-run a table of the paper: train and evaluate "
                                             "each cell, write CSV, Markdown and bar plots.")
    ap.add_argument("table", nargs="?", help="table config name (see --list) or 'all'")
    ap.add_argument("--dataset", choices=DATASETS, default=None,
                    help="dataset kind (default: the table's, cornell or jacquard)")
    ap.add_argument("--path", default=None, help="dataset root (not for synthetic)")
    ap.add_argument("--scale", choices=SCALES, default="reduced",
                    help="paper: the paper's protocol; reduced: CPU-sized; smoke: plumbing")
    ap.add_argument("--out", default=str(DEFAULT_OUT),
                    help="output root; a table goes to OUT/<table>/<dataset>/<scale>")
    ap.add_argument("--config-dir", default=str(CONFIG_DIR),
                    help="folder of base.yaml and the table configs")
    ap.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    ap.add_argument("--no-bf16", action="store_true", help="fp32 even where bf16 is fast")
    ap.add_argument("--cpu", action="store_true", help="stay on the CPU even if CUDA is there")
    ap.add_argument("--splits", default=None,
                    help="run only these train fractions, comma-separated (e.g. 0.9); the "
                         "outputs still show every finished cell")
    ap.add_argument("--k", default=None,
                    help="run only these K, comma-separated fractions; 'dense' selects the "
                         "base models (e.g. 0.1,dense)")
    ap.add_argument("--models", default=None,
                    help="run only these models, comma-separated (e.g. grconvnet,sparse-ginnet)")
    ap.add_argument("--list", action="store_true", help="list the tables and exit")
    ap.add_argument("--dry-run", action="store_true",
                    help="print each cell's folder, state and training command; run nothing")
    return ap


def _float_list(text: Optional[str], flag: str, allow_dense: bool = False):
    """'0.1,0.3' -> (0.1, 0.3); 'dense' -> None entries where allowed; None -> None."""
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


def _fail(msg: str) -> int:
    print(f"experiments.run: error: {msg}", file=sys.stderr)
    return 2


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    config_dir = Path(args.config_dir)
    names = table_names(config_dir)
    if args.list:
        for n in names:
            print(n)
        return 0
    if args.table is None:
        return _fail(f"name a table: {', '.join(names)} or all")
    if args.table != "all" and args.table not in names:
        return _fail(f"unknown table {args.table!r}; tables: {', '.join(names)} or all")
    if args.workers < 0:
        return _fail("--workers must be >= 0")
    try:
        base = load_base(config_dir / BASE_CONFIG)
        tables = [load_table(config_dir / f"{n}.yaml", base)
                  for n in (names if args.table == "all" else [args.table])]
    except ConfigError as e:
        return _fail(str(e))
    if args.table == "all":
        if args.dataset is None:
            return _fail("'all' needs --dataset (cornell and jacquard run the tables of that "
                         "dataset; twin and synthetic run every table)")
        if args.dataset in ("cornell", "jacquard"):
            # One real dataset root serves only the tables measured on that dataset.
            skipped = [t.name for t in tables if t.dataset != args.dataset]
            tables = [t for t in tables if t.dataset == args.dataset]
            if skipped:
                print(f"experiments.run: {args.dataset}: not running {', '.join(skipped)} "
                      f"(tables of another dataset)", file=sys.stderr)
    try:
        only_splits = _float_list(args.splits, "--splits")
        only_ks = _float_list(args.k, "--k", allow_dense=True)
    except ValueError as e:
        return _fail(str(e))
    only_models = None
    if args.models is not None:
        from twin.nets import MODEL_NAMES
        only_models = tuple(m.strip() for m in args.models.split(","))
        bad = [m for m in only_models if m not in MODEL_NAMES]
        if bad:
            return _fail(f"--models: unknown {', '.join(map(repr, bad))}; "
                         f"models: {', '.join(MODEL_NAMES)}")
    plans = []
    for t in tables:
        dataset = args.dataset or t.dataset
        path = None
        if dataset != "synthetic":
            if args.path is None:
                return _fail(f"--path is required for --dataset {dataset} (table {t.name})")
            if not Path(args.path).exists():
                return _fail(f"dataset path not found: {args.path}")
            path = str(Path(args.path).resolve())
        plans.append(Plan(table=t, dataset=dataset, path=path, scale=base.scales[args.scale],
                          out=Path(args.out) / t.name / dataset / args.scale,
                          workers=args.workers, bf16=not args.no_bf16, cpu=args.cpu,
                          only_splits=only_splits, only_ks=only_ks,
                          only_models=only_models))
    if args.dry_run:
        for plan in plans:
            for cell in cells(plan.table):
                if not plan.selects(cell):
                    continue
                d = plan.cell_dir(cell)
                state = ("finished" if (d / "eval.json").is_file() else
                         "resume" if (d / "last.pt").is_file() else "to run")
                print(f"{d}\t{state}\tpython -m twin.train {' '.join(train_argv(plan, cell))}")
        return 0
    status = 0
    for plan in plans:
        res = run_table(plan)
        if res["failed"]:
            status = 1
    return status


if __name__ == "__main__":
    raise SystemExit(main())
