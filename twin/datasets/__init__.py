"""Grasp datasets: Cornell, Jacquard, the twin's own Jacquard-layout data, and synthetic scenes.

Modules, in pipeline order:
    cornell, jacquard, synthetic   readers (sources) yielding images + rectangles in image pixels
    preprocess                     RGB-D -> (4, 224, 224) network input, shared with the executive
    augment                        random rotation / zoom / shift and native-scale windows for training
    splits                         image-wise / object-wise train-test splits, JSON split files
    dataset                        the torch Dataset and ``make_dataset``
    pcd2tiff                       ``python -m twin.datasets.pcd2tiff``: Cornell point clouds -> depth tiffs

Torch is imported only when the torch-facing names (``make_dataset``, ``GraspDataset``, ...) are
first used, so the readers and ``preprocess`` stay light for tools that do not need it.
"""
from twin.datasets.augment import AugmentConfig, sample_T_crop_image, sample_train_window
from twin.datasets.base import ParsedRectangles, RawSample, SampleSource
from twin.datasets.cornell import CornellSource, object_map_problem, parse_cornell_rectangles, read_object_map
from twin.datasets.errors import DatasetError, DatasetFormatError, DatasetNotFoundError
from twin.datasets.jacquard import JacquardSource, parse_jacquard_grasps, write_jacquard_view
from twin.perception.preprocess import CropBox, Preprocessed, fill_invalid_depth, preprocess
from twin.datasets.splits import PAPER_FRACTIONS, Split, load_split, make_split, save_split, split_fingerprint
from twin.datasets.synthetic import SyntheticConfig, SyntheticSource

_TORCH_NAMES = ("GraspDataset", "make_dataset", "make_source", "worker_init_fn", "KINDS")

__all__ = [
    "AugmentConfig", "sample_T_crop_image", "sample_train_window",
    "ParsedRectangles", "RawSample", "SampleSource",
    "CornellSource", "object_map_problem", "parse_cornell_rectangles", "read_object_map",
    "DatasetError", "DatasetFormatError", "DatasetNotFoundError",
    "JacquardSource", "parse_jacquard_grasps", "write_jacquard_view",
    "CropBox", "Preprocessed", "fill_invalid_depth", "preprocess",
    "PAPER_FRACTIONS", "Split", "load_split", "make_split", "save_split", "split_fingerprint",
    "SyntheticConfig", "SyntheticSource",
    *_TORCH_NAMES,
]


def __getattr__(name: str):
    if name in _TORCH_NAMES:
        from twin.datasets import dataset

        return getattr(dataset, name)
    raise AttributeError(f"module 'twin.datasets' has no attribute {name!r}")
