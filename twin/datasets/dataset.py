"""The torch Dataset consumed by training and evaluation, and its factory :func:`make_dataset`.

Item ``i`` is ``{"x": (4, S, S) float32 tensor [depth, R, G, B], "y": (4, S, S) float32 tensor
[pos, cos, sin, width] from :func:`twin.perception.decode.make_targets`, "index": i}``; S = 224 by default.
``dataset.rectangles(i)`` gives the ground truth in network-input pixels of the *un-augmented*
crop, for the rectangle metric. With ``train_crop`` (training only) the item is a native-scale window
of that (4, S, S) input and its targets: ``x`` and ``y`` are (4, C, C), cut from the same pixels.
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from twin.datasets.augment import AugmentConfig, sample_T_crop_image, sample_train_window
from twin.datasets.base import RawSample, SampleSource
from twin.datasets.cornell import CornellSource
from twin.datasets.errors import DatasetFormatError
from twin.datasets.jacquard import JacquardSource
from twin.perception.preprocess import CROP_CENTRES, CropBox, Preprocessed, T_net_image_for, object_crop, preprocess
from twin.datasets.splits import Split, load_split, make_split, save_split
from twin.datasets.synthetic import SyntheticConfig, SyntheticSource
from twin.perception.decode import NET_SIZE, make_targets
from twin.grasp import GraspRectangle

__all__ = ["GraspDataset", "make_dataset", "make_source", "KINDS", "worker_init_fn"]

KINDS = ("cornell", "jacquard", "twin", "synthetic")


class GraspDataset(Dataset):
    """Network-ready samples from a :class:`SampleSource`.

    Args:
        source: the samples on disk (or generated).
        indices: which source samples, in this order (default: all).
        augment: an AugmentConfig to apply random rotation / zoom / shift in ``__getitem__``
            (``.rectangles()`` is never augmented); None for no augmentation.
        rng: the generator augmentation draws from; default ``numpy.random.default_rng(seed)``.
        seed: seed of the default rng.
        out_size: network input side S, pixels.
        crop_side: side of the square crop in image pixels; None = min(H, W) (the whole height of
            a 640x480 Cornell image, the whole of a square Jacquard image).
        crop_centre: "image" (centre of the image), "grasps" (mean centre of the ground-truth
            rectangles, as the public GR-ConvNet Cornell loader does -- note that it uses labels to
            place the crop, also at test time) or "object" (centred on the object found in the
            depth image by :func:`twin.perception.preprocess.object_crop`, as the grasp detector
            does on the robot; needs ``crop_side``).
        fill: depth fill method for preprocess ("nearest" or "inpaint").
        train_crop: side C of a native-scale training window, pixels (None: the whole input).
            Each item is preprocessed (and augmented) to the S x S input and its targets as
            without it; then one C x C window of both is cut out, drawn by
            :func:`twin.datasets.augment.sample_train_window` so that it holds the grasp centres
            (or, when they span more than C, a drawn one and as many others as fit). Pixels keep
            their size, so the width map (opening in input pixels) and the normalisation (over
            the whole input) stay those the network sees at test time. For the training side
            only: ``.rectangles()`` and ``.prepare()`` are of the whole input.
        cache: keep what does not change between epochs in memory: the finished (x, y) of each
            item without augmentation (about 1.6 MB per item at S = 224, float32), the decoded
            images with it (RGB and depth at their own size). Each DataLoader worker fills a cache
            of its own: meant for ``num_workers=0``.
    """

    def __init__(
        self,
        source: SampleSource,
        indices: list[int] | None = None,
        *,
        augment: AugmentConfig | None = None,
        rng: np.random.Generator | None = None,
        seed: int = 0,
        out_size: int = NET_SIZE,
        crop_side: int | None = None,
        crop_centre: str = "image",
        fill: str = "nearest",
        train_crop: int | None = None,
        cache: bool = False,
    ):
        if crop_centre not in CROP_CENTRES:
            raise ValueError(f"crop_centre must be one of {CROP_CENTRES}, got {crop_centre!r}")
        if crop_centre == "object" and crop_side is None:
            raise ValueError("crop_centre 'object' needs a crop_side (pixels)")
        self.source = source
        self.indices = list(range(len(source))) if indices is None else list(indices)
        self.augment = augment
        self.rng = np.random.default_rng(seed) if rng is None else rng
        self.out_size = int(out_size)
        self.crop_side = crop_side
        self.crop_centre = crop_centre
        self.fill = fill
        if train_crop is not None and not 1 <= int(train_crop) <= self.out_size:
            raise ValueError(f"train_crop must be in [1, {self.out_size}] (the input side), "
                             f"got {train_crop}")
        self.train_crop = None if train_crop is None else int(train_crop)
        self.cache = bool(cache)
        self._object_boxes: dict[int, CropBox] = {}
        self._raw_cache: dict[int, RawSample] = {}
        self._item_cache: dict[int, tuple[np.ndarray, np.ndarray, list[GraspRectangle]]] = {}

    # ------------------------------------------------------------------ metadata
    def __len__(self) -> int:
        return len(self.indices)

    @property
    def kind(self) -> str:
        """Dataset kind of the source ("cornell", "jacquard", "twin", "synthetic")."""
        return self.source.kind

    @property
    def names(self) -> list[str]:
        """Sample names of this dataset's items, in item order."""
        src = self.source.names
        return [src[k] for k in self.indices]

    def name(self, index: int) -> str:
        """Stable name of item ``index``."""
        return self.source.names[self.indices[index]]

    def object_id(self, index: int) -> str:
        """Object identifier of item ``index``."""
        return self.source.object_id(self.indices[index])

    # ------------------------------------------------------------------ geometry
    def crop_box(self, index: int, image_rects: list[GraspRectangle] | None = None,
                 depth: np.ndarray | None = None) -> CropBox:
        """The un-augmented square crop of item ``index`` in image pixels (``depth``: the item's
        depth image when already loaded, for the "object" centre)."""
        if self.crop_centre == "object":
            src_i = self.indices[index]
            if src_i not in self._object_boxes:
                if depth is None:
                    depth = self.source.load(src_i).depth
                self._object_boxes[src_i] = object_crop(depth, self.crop_side).box
            return self._object_boxes[src_i]
        h, w = self.source.image_shape(self.indices[index])
        centre = None
        if self.crop_centre == "grasps":
            rects = self.source.load_rectangles(self.indices[index]) if image_rects is None else image_rects
            if rects:
                centre = tuple(np.mean([r.center for r in rects], axis=0))
        return CropBox.centred(h, w, self.crop_side, centre)

    def rectangles(self, index: int) -> list[GraspRectangle]:
        """Ground truth of item ``index`` in network-input pixels (plain crop + resize, no
        augmentation), for the rectangle metric. Does not decode the images."""
        src_i = self.indices[index]
        rects = self.source.load_rectangles(src_i)
        box = self.crop_box(index, rects)
        T = T_net_image_for(box, self.out_size)
        return [r.transformed(T) for r in rects]

    def raw(self, index: int) -> RawSample:
        """Item ``index`` as loaded, in original image pixels (from memory after the first load
        when ``cache`` is on and the dataset augments; do not modify it then)."""
        src_i = self.indices[index]
        if not (self.cache and self.augment is not None):   # without augmentation: whole items
            return self.source.load(src_i)
        if src_i not in self._raw_cache:
            self._raw_cache[src_i] = self.source.load(src_i)
        return self._raw_cache[src_i]

    def prepare(self, index: int, augment: bool = True) -> tuple[Preprocessed, list[GraspRectangle]]:
        """Preprocess item ``index``; returns the network input and the rectangles in its pixels.

        ``augment`` False skips augmentation even if the dataset has it (it draws nothing then).
        """
        raw = self.raw(index)
        box = self.crop_box(index, raw.rectangles, raw.depth)
        T_crop_image = None
        if augment and self.augment is not None:
            T_crop_image = sample_T_crop_image(self.rng, box, self.augment)
        pre = preprocess(raw.rgb, raw.depth, box, out_size=self.out_size, T_crop_image=T_crop_image,
                         fill=self.fill)
        return pre, [r.transformed(pre.T_net_image) for r in raw.rectangles]

    def input_and_targets(self, index: int) -> tuple[np.ndarray, np.ndarray, list[GraspRectangle]]:
        """(x (4, S, S), y (4, S, S), rectangles in input pixels) of item ``index``, augmented
        when the dataset augments; without augmentation from the cache when ``cache`` is on."""
        if self.cache and self.augment is None and index in self._item_cache:
            return self._item_cache[index]
        pre, rects = self.prepare(index)
        y = make_targets(rects, (self.out_size, self.out_size))
        if self.cache and self.augment is None:
            self._item_cache[index] = (pre.x, y, rects)
        return pre.x, y, rects

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} items")
        index = index % len(self)
        x, y, rects = self.input_and_targets(index)
        if self.train_crop is not None and self.train_crop < self.out_size:
            c = self.train_crop
            centres = np.array([r.center for r in rects], dtype=np.float64).reshape(-1, 2)
            x0, y0 = sample_train_window(self.rng, centres, self.out_size, c)
            x = np.ascontiguousarray(x[:, y0:y0 + c, x0:x0 + c])
            y = np.ascontiguousarray(y[:, y0:y0 + c, x0:x0 + c])
        elif self.cache:
            x, y = x.copy(), y.copy()     # the cached arrays stay as they are
        return {"x": torch.from_numpy(x), "y": torch.from_numpy(y), "index": index}


def worker_init_fn(worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: give each worker its own augmentation generator.

    Every worker holds a copy of the dataset, and with it a copy of the same generator state;
    without this, all workers would draw the same augmentations. The new generator is seeded from
    torch's per-worker seed, which is deterministic once ``torch.manual_seed`` is set.
    """
    info = torch.utils.data.get_worker_info()
    if info is not None and isinstance(info.dataset, GraspDataset):
        info.dataset.rng = np.random.default_rng([info.seed % (2 ** 63), worker_id])


def make_source(kind: str, path: str | os.PathLike | None, depth: str = "perfect",
                **options) -> SampleSource:
    """The :class:`SampleSource` of a dataset kind.

    Args:
        kind: "cornell", "jacquard", "twin" (Jacquard layout, any image size) or "synthetic".
        path: dataset root (ignored for "synthetic").
        depth: "perfect" or "stereo" (Jacquard / twin only).
        options: cornell: ``object_map``; jacquard / twin: ``unique``; synthetic: the
            :class:`SyntheticConfig` fields (e.g. ``n_images``, ``image_size``) and ``synthetic_seed``.
    """
    if kind == "cornell":
        return CornellSource(path, **options)
    if kind in ("jacquard", "twin"):
        return JacquardSource(path, depth=depth, kind=kind, **options)
    if kind == "synthetic":
        sseed = options.pop("synthetic_seed", 0)
        return SyntheticSource(SyntheticConfig(**options), seed=sseed)
    raise ValueError(f"unknown dataset kind {kind!r}; choose from {KINDS}")


def make_dataset(
    kind: str,
    path: str | os.PathLike | None = None,
    split: float | None = 0.9,
    object_wise: bool = False,
    train: bool = True,
    seed: int = 0,
    split_file: str | os.PathLike | None = None,
    augment: AugmentConfig | bool | None = None,
    depth: str = "perfect",
    *,
    rng: np.random.Generator | None = None,
    out_size: int = NET_SIZE,
    crop_side: int | None = None,
    crop_centre: str = "image",
    fill: str = "nearest",
    train_crop: int | None = None,
    cache: bool = False,
    **source_options,
) -> GraspDataset:
    """One side of a train / test split of a grasp dataset, ready for a DataLoader.

    Args:
        kind: "cornell", "jacquard", "twin" or "synthetic".
        path: dataset root (ignored for "synthetic").
        split: train fraction in (0, 1] (the paper uses 0.1 .. 0.9); None = all samples, no split.
        object_wise: split by objects (Cornell needs ``object_map=`` for real object ids;
            Jacquard / twin: object = folder) instead of images.
        train: return the training side (else the test side).
        seed: seeds the split shuffle and the default augmentation rng.
        split_file: JSON split file; loaded when it exists (its train fraction and mode must match
            the arguments, its names must exist in the dataset), else computed and saved there.
        augment: AugmentConfig, True (default AugmentConfig()) or None / False. Applied to items of
            whichever side is returned: pass it for the training side only.
        depth: "perfect" or "stereo" depth file (Jacquard / twin).
        rng: augmentation generator (overrides ``seed`` for augmentation).
        out_size, crop_side, crop_centre, fill, train_crop, cache: see :class:`GraspDataset`
            (``train_crop``: for the training side only).
        source_options: passed to :func:`make_source`.

    Raises:
        DatasetNotFoundError: a missing path (named).
        DatasetFormatError: a malformed file (named, with its line) or a split file that does not
            fit this dataset.
        ValueError: unknown kind or bad options.
    """
    source = make_source(kind, path, depth=depth, **source_options)
    names = source.names
    if split is None:
        indices = list(range(len(names)))
    else:
        if object_wise and isinstance(source, CornellSource):
            source.warn_if_no_object_map()
        object_ids = [source.object_id(i) for i in range(len(names))]
        sp = _get_split(split_file, names, object_ids, float(split), object_wise, seed,
                        kind=kind, root=None if path is None else str(Path(path)))
        pos = {n: k for k, n in enumerate(names)}
        indices = sorted(pos[n] for n in (sp.train if train else sp.test))
    if augment is True:
        augment = AugmentConfig()
    elif augment is False:
        augment = None
    ds = GraspDataset(source, indices, augment=augment, rng=rng, seed=seed, out_size=out_size,
                      crop_side=crop_side, crop_centre=crop_centre, fill=fill,
                      train_crop=train_crop, cache=cache)
    ds.split = None if split is None else sp   # the split this side came from (None: every sample)
    return ds


def _get_split(split_file, names, object_ids, fraction, object_wise, seed, **meta) -> Split:
    if split_file is not None and Path(split_file).is_file():
        sp = load_split(split_file)
        if abs(sp.train_fraction - fraction) > 1e-9 or sp.object_wise != bool(object_wise):
            raise DatasetFormatError(
                split_file, f"split is train_fraction={sp.train_fraction}, object_wise={sp.object_wise}; "
                            f"asked for train_fraction={fraction}, object_wise={bool(object_wise)}")
        known = set(names)
        unknown = [n for n in sp.train + sp.test if n not in known]
        if unknown:
            raise DatasetFormatError(
                split_file, f"{len(unknown)} sample name(s) not in this dataset, e.g. {unknown[0]!r}")
        listed = set(sp.train) | set(sp.test)
        extra = [n for n in names if n not in listed]
        if extra:
            warnings.warn(f"{split_file}: {len(extra)} sample(s) of the dataset are on neither side of "
                          f"this split (added after it was written, e.g. {extra[0]!r}); they are not used",
                          stacklevel=3)
        return sp
    sp = make_split(names, object_ids, fraction, object_wise, seed)
    if split_file is not None:
        save_split(sp, split_file, **meta)
    return sp
