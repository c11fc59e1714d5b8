"""The paper tables' configs: the locked base config (protocol and scales) and the table
configs built on it, parsed and checked with ``twin.validation``.

A table config names only its layout, dataset, models with their K values and splits; one that
sets a key of the base config is refused.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from twin.config import load_yaml
from twin.validation import ConfigError, exact_keys, value

EXPERIMENTS_DIR = Path(__file__).resolve().parent.parent
CONFIG_DIR = EXPERIMENTS_DIR / "configs"
BASE_CONFIG = "base.yaml"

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
        """Epochs of ``model`` at this scale: a sparse model trains as long as its base."""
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


def _each(items: list, key: str, where: str, kind: type, **limits) -> tuple:
    """Every entry of the list ``items`` (the value of ``key``) checked by ``value``; errors
    name ``key`` itself, as a list entry has no key of its own."""
    return tuple(value({key: v}, key, where, kind, **limits) for v in items)


def load_base(path: os.PathLike = CONFIG_DIR / BASE_CONFIG) -> Base:
    """Parse and check the locked base config.

    Raises:
        ConfigError: a missing/unknown key, a bad value, a metric other than the one
            twin.evaluate implements, or a missing scale; the message names the file and key.
    """
    path = Path(path)
    d = load_yaml(path)
    exact_keys(d, ("protocol", "scales"), str(path))
    p = d["protocol"]
    where = f"{path}: protocol"
    if not isinstance(p, dict):
        raise ConfigError(f"{where} must be a mapping")
    exact_keys(p, PROTOCOL_KEYS, where)
    proto = Protocol(
        batch_size=value(p, "batch_size", where, int, lo=1),
        optimizer=str(p["optimizer"]), lr=value(p, "lr", where, float, lo=1e-12),
        schedule=str(p["schedule"]), seed=value(p, "seed", where, int, lo=0),
        object_wise=bool(p["object_wise"]),
        input_size=value(p, "input_size", where, int, lo=8),
        top_n=value(p, "top_n", where, int, lo=1),
        iou_threshold=value(p, "iou_threshold", where, float),
        angle_threshold_deg=value(p, "angle_threshold_deg", where, float),
        checkpoint=str(p["checkpoint"]))
    if proto.optimizer not in ("adam", "sgd"):
        raise ConfigError(f"{where}: 'optimizer' must be adam or sgd, got {proto.optimizer!r}")
    if proto.schedule not in ("constant", "cosine"):
        raise ConfigError(f"{where}: 'schedule' must be constant or cosine, got {proto.schedule!r}")
    if proto.checkpoint not in ("last", "best"):
        raise ConfigError(f"{where}: 'checkpoint' must be last or best, got {proto.checkpoint!r}")
    for key, expected in METRIC.items():
        if getattr(proto, key) != expected:
            raise ConfigError(f"{where}: {key!r} = {getattr(proto, key)!r}, but twin.evaluate "
                              f"scores with {expected!r} (the paper's rectangle metric)")
    s = d["scales"]
    if not isinstance(s, dict) or sorted(s) != sorted(SCALES):
        raise ConfigError(f"{path}: scales must be a mapping with exactly {list(SCALES)}")
    scales = {}
    for name, sd in s.items():
        w = f"{path}: scales.{name}"
        if not isinstance(sd, dict):
            raise ConfigError(f"{w} must be a mapping")
        exact_keys(sd, SCALE_KEYS[:4], w, optional=SCALE_KEYS[4:])
        ep = sd["epochs"]
        if not isinstance(ep, dict) or sorted(ep) != ["ginnet", "grconvnet"]:
            raise ConfigError(f"{w}: 'epochs' must map grconvnet and ginnet to epoch counts")
        scales[name] = Scale(
            name=name, epochs={m: value(ep, m, f"{w}.epochs", int, lo=1) for m in ep},
            batches_per_epoch=value(sd, "batches_per_epoch", w, int, lo=1, none_ok=True),
            val_batches=value(sd, "val_batches", w, int, lo=1, none_ok=True),
            input_size=value(sd, "input_size", w, int, lo=8),
            synthetic_images=value(sd, "synthetic_images", w, int, None, lo=2, none_ok=True))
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
    exact_keys(d, ("title", "layout", "models", "splits"), str(path),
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
        exact_keys(m, ("model",), w, optional=("k",))
        name = m["model"]
        if name not in MODELS:
            raise ConfigError(f"{w}: unknown model {name!r}; choose one of {list(MODELS)}")
        if name.startswith("sparse-"):
            ks = m.get("k")
            if not isinstance(ks, list) or not ks:
                raise ConfigError(f"{w}: sparse model {name} needs 'k', a list of fractions kept")
            ks = _each(ks, "k", w, float, lo=1e-6, hi=1.0)
        else:
            if m.get("k") is not None:
                raise ConfigError(f"{w}: {name} is dense; 'k' is for the sparse models")
            ks = (None,)
        models.append(ModelSpec(name, ks))
    splits = d["splits"]
    if not isinstance(splits, list) or not splits:
        raise ConfigError(f"{path}: 'splits' must be a non-empty list of train fractions")
    splits = _each(splits, "splits", str(path), float, lo=0.01, hi=0.99)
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
