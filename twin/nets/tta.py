"""Test-time averaging of the grasp maps over symmetries of the input image.

A grasp network trained with rotation augmentation should map a rotated image to rotated maps;
in practice its maps differ a little from one orientation to the next. :class:`SymmetryAverage`
runs the network on transformed copies of the input (rotations by multiples of 90 degrees and
mirror images, all in one batch), maps each output back to the original frame and averages
them. The angle maps need more than moving pixels back: rotating the image by k x 90 degrees
turns every grasp by k x 90 degrees, so 2 theta turns by k x 180 degrees and (cos 2 theta,
sin 2 theta) changes sign k times; a mirror image negates theta, so sin 2 theta changes sign.

Modes (:data:`TTA_MODES`):

* ``none``: the network alone (one pass).
* ``rot2``: the image and the image turned by 180 degrees (2 passes).
* ``flip``: the image and its left-right mirror image (2 passes).
* ``rot4``: the four 90-degree rotations (4 passes).
* ``d4``: the four rotations and their mirror images (8 passes).

The cost grows with the number of passes; the accuracy each mode gives with the shipped
checkpoints is in ``checkpoints/README.md``.
"""
from __future__ import annotations

from typing import Sequence

import torch

__all__ = ["TTA_MODES", "SymmetryAverage", "maps_per_transform", "with_tta"]

# (k, mirror): rotate by k x 90 degrees (torch.rot90 over (H, W)) after an optional left-right
# mirror image.
TTA_MODES: dict[str, tuple[tuple[int, bool], ...]] = {
    "none": ((0, False),),
    "rot2": ((0, False), (2, False)),
    "flip": ((0, False), (0, True)),
    "rot4": tuple((k, False) for k in range(4)),
    "d4": tuple((k, m) for m in (False, True) for k in range(4)),
}


def _forward_transform(x: torch.Tensor, k: int, mirror: bool) -> torch.Tensor:
    if mirror:
        x = x.flip(-1)
    return torch.rot90(x, k, dims=(-2, -1)) if k else x


def _inverse_transform(x: torch.Tensor, k: int, mirror: bool) -> torch.Tensor:
    if k:
        x = torch.rot90(x, -k, dims=(-2, -1))
    return x.flip(-1) if mirror else x


class SymmetryAverage(torch.nn.Module):
    """A grasp network whose maps are averaged over transformed copies of its input.

    Args:
        model: returns (pos, cos 2 theta, sin 2 theta, width), each (B, 1, H, W), as the
            networks of ``twin.nets`` do.
        mode: a key of :data:`TTA_MODES`.

    The forward pass returns the same tuple, averaged. Modes with 90-degree rotations need
    square inputs.
    """

    def __init__(self, model: torch.nn.Module, mode: str = "d4"):
        super().__init__()
        if mode not in TTA_MODES:
            raise ValueError(f"unknown test-time averaging mode {mode!r}; choose one of "
                             f"{', '.join(TTA_MODES)}")
        self.model = model
        self.mode = mode
        self.transforms: Sequence[tuple[int, bool]] = TTA_MODES[mode]
        # Carried over so that callers reading a model's config see the network's.
        if hasattr(model, "config"):
            self.config = model.config

    def forward(self, x: torch.Tensor):
        parts = maps_per_transform(self.model, x, self.transforms, mode=self.mode)
        t = float(len(parts))
        return tuple(sum(p[i] for p in parts) / t for i in range(4))


def maps_per_transform(model: torch.nn.Module, x: torch.Tensor,
                       transforms: Sequence[tuple[int, bool]], mode: str = "custom"):
    """The network's maps for each transformed copy of ``x``, mapped back to ``x``'s frame.

    All copies run as one batch. Returns one (pos, cos, sin, width) tuple per transform, in the
    order given; their average is :class:`SymmetryAverage`'s output.

    Raises:
        ValueError: a 90-degree rotation of a non-square input (``mode`` names it).
    """
    h, w = x.shape[-2:]
    if h != w and any(k % 2 for k, _ in transforms):
        raise ValueError(f"test-time averaging mode {mode!r} rotates by 90 degrees and "
                         f"needs a square input, got {h} x {w}")
    n = x.shape[0]
    xs = torch.cat([_forward_transform(x, k, m) for k, m in transforms])
    pos, cos, sin, width = model(xs.contiguous(memory_format=torch.channels_last))
    parts = []
    for i, (k, m) in enumerate(transforms):
        part = slice(i * n, (i + 1) * n)
        sign_cos = -1.0 if k % 2 else 1.0
        sign_sin = sign_cos * (-1.0 if m else 1.0)
        parts.append((_inverse_transform(pos[part], k, m),
                      sign_cos * _inverse_transform(cos[part], k, m),
                      sign_sin * _inverse_transform(sin[part], k, m),
                      _inverse_transform(width[part], k, m)))
    return parts


def with_tta(model: torch.nn.Module, mode: str | None) -> torch.nn.Module:
    """``model`` wrapped in :class:`SymmetryAverage` for ``mode`` (``None`` or "none": as is)."""
    if mode is None or mode == "none":
        return model
    return SymmetryAverage(model, mode)
