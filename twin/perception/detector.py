"""Grasp detection: RGB-D frame -> ranked grasp rectangles in image pixels.

The stage the paper's robot ran on every frame: crop the workspace, preprocess exactly as in
training, run the (folded) sparse network, decode the top-N grasps and map them back to the
camera image.  Timings of each part are measured.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from twin.perception.precision import autocast, bf16_available, inference_model
from twin.camera import RGBDFrame
from twin.perception.preprocess import CropBox, object_crop, preprocess
from twin.perception.decode import decode, to_image_pixels
from twin.perception.support import SupportFilter
from twin.grasp import GraspRectangle
from twin.nets import checkpoint
from twin.nets.tta import with_tta

#: With a support filter, the decoder proposes this many times ``top_n`` candidates, so that
#: ``top_n`` remain when the filter refuses some.
CANDIDATE_FACTOR = 4


@dataclass
class Detection:
    """What the network saw and proposed for one frame."""

    grasps: list[GraspRectangle]       # best quality first, camera-image pixels, ``quality`` set
    grasps_net: list[GraspRectangle]   # the same in network-input pixels (224 x 224)
    maps: np.ndarray                   # (4, 224, 224) float32: Q, cos 2θ, sin 2θ, width / WIDTH_NORM
    box: CropBox                       # the crop the network saw, image pixels
    T_net_image: np.ndarray            # (3, 3) image pixels -> network-input pixels
    timings_ms: dict = field(default_factory=dict)   # preprocess, network, decode, total
    object_found: bool | None = None   # object-centred crop: whether an object was found
    rejected: list[str] = field(default_factory=list)  # candidates the support filter refused, and why


#: Checkpoints this process has loaded: (file, its mtime and size) -> (checkpoint, model).  A
#: worker that runs trial after trial (a mount sweep's, a Ray actor's) reads and builds each
#: model once; each detector gets a copy of its own.
_LOADED: dict = {}


def loaded_model(path: str | Path):
    """``(checkpoint.read(path), its model folded for inference)``, the model a fresh copy,
    read from the file only when this process has not read this version of it before."""
    p = Path(path).resolve()
    st = p.stat() if p.is_file() else None
    key = (str(p), st.st_mtime_ns, st.st_size) if st else None
    if key is None or key not in _LOADED:
        ck = checkpoint.read(path)                 # CheckpointError naming the file, when it is bad
        _LOADED.clear()                            # one model at a time: a sweep uses one
        _LOADED[key] = (ck, checkpoint.model_from(ck, fold=True))
    ck, model = _LOADED[key]
    return ck, copy.deepcopy(model)


class GraspDetector:
    """A grasp network with its pre- and post-processing.

    Args:
        model: a model from ``twin.nets`` (a sparse one is folded for inference).
        box: the square workspace crop in image pixels (``twin.perception.crop.workspace_crop``).
        object_side: when set, every frame is cropped to a square of this many pixels centred on
            the object found in the depth image inside ``box`` (``object_crop``), as the network
            was trained; None crops ``box`` itself.
        bf16: bf16 autocast (default: when the CPU/GPU runs it fast).
        top_n, threshold, min_distance: decoding (``twin.perception.decode.decode``).
        tta: test-time averaging mode (``twin.nets.tta``): "none" (one pass) or the symmetries
            whose maps are averaged; ``from_checkpoint`` defaults to the checkpoint's own.
        sparse_kernel: run a folded sparse model's layers on the sparse kernel where that is
            faster (``twin.perception.precision.inference_model``); False forces the dense kernels.
        kernel_plan: which kernel each layer runs (``inference_model``'s ``plan``): None measures
            now, "machine" reuses this machine's plan for the model, or a ``KernelPlan``.
    """

    def __init__(self, model: torch.nn.Module, box: CropBox, bf16: bool | None = None, top_n: int = 5,
                 threshold: float = 0.1, min_distance: int = 10, device: str = "cpu",
                 object_side: int | None = None, tta: str = "none", sparse_kernel: bool = True,
                 kernel_plan=None):
        self.device = device
        self.object_side = None if object_side is None else int(object_side)
        self.tta = tta
        net = inference_model(model, sparse_kernel=sparse_kernel and device == "cpu", plan=kernel_plan)
        #: per-layer choice of kernel (``twin.nets.sparse_kernel.LayerChoice``); empty: all dense
        self.sparse_choices = list(getattr(net, "sparse_choices", []))
        #: the plan those choices make (``twin.nets.sparse_kernel.KernelPlan``)
        self.kernel_plan = net.kernel_plan
        self.model = with_tta(net.to(device), tta)
        self.box = box
        self.bf16 = bf16_available(device).bf16 if bf16 is None else bf16
        self.top_n, self.threshold, self.min_distance = top_n, threshold, min_distance
        # A sparse model folded for inference is named by the model it was folded from.
        folded = getattr(model, "folded_from", None)
        cfg = getattr(model, "config", None)
        self.name = folded["name"] if folded else getattr(cfg, "name", type(model).__name__)
        self.k = folded.get("k") if folded else getattr(cfg, "k", None)
        self.source: str | None = None

    @classmethod
    def from_checkpoint(cls, path: str | Path, box: CropBox, **kwargs) -> "GraspDetector":
        """Load a checkpoint (``twin.nets.checkpoint``); raises ``CheckpointError`` naming the file.

        A checkpoint trained on object-centred crops (its data metadata says ``crop_centre``
        "object") gets the same crop here, unless ``object_side`` is given; likewise the
        test-time averaging mode it records (``checkpoint.inference_tta``), unless ``tta`` is
        given (None: the checkpoint's)."""
        ck, model = loaded_model(path)
        data = (ck.metadata or {}).get("data", {})
        if "object_side" not in kwargs and data.get("crop_centre") == "object":
            kwargs["object_side"] = int(data["crop_side"])
        if kwargs.get("tta") is None:
            kwargs["tta"] = checkpoint.inference_tta(ck)
        det = cls(model, box, **kwargs)
        det.source = str(path)
        return det

    @torch.inference_mode()
    def detect(self, frame: RGBDFrame, support: SupportFilter | None = None) -> Detection:
        """Propose grasps for ``frame`` (its rgb and metric depth).

        With ``support``, the peaks are searched only where the filter's ``pixel_mask`` says
        an object's surface can be, ``CANDIDATE_FACTOR * top_n`` candidates are decoded, those the filter
        refuses are dropped (``Detection.rejected``: "#i (q Q): reason", i counting candidates
        from 0, best first) and the best ``top_n`` of the rest are returned (candidates below the
        last one kept are not judged).  Without it the ``top_n`` best are returned unfiltered.
        Robot pixels are taken out of the frame by the caller
        (``twin.perception.selfmask.remove_robot``) before this is called.
        """
        t0 = time.perf_counter()
        box, found = self.box, None
        if self.object_side is not None:
            oc = object_crop(frame.depth, self.object_side, self.box)
            box, found = oc.box, oc.found
        pre = preprocess(frame.rgb, frame.depth, box)
        x = torch.from_numpy(pre.x)[None].to(self.device).contiguous(memory_format=torch.channels_last)
        t1 = time.perf_counter()
        with autocast(self.device, self.bf16):
            out = self.model(x)
        maps = torch.cat([o.float() for o in out], dim=1)[0].cpu().numpy()
        t2 = time.perf_counter()
        n = self.top_n if support is None else CANDIDATE_FACTOR * self.top_n
        region = None if support is None else support.pixel_mask(frame, pre.T_net_image, maps.shape[1:])
        net = decode(*maps, n=n, threshold=self.threshold, min_distance=self.min_distance, mask=region)
        grasps = to_image_pixels(net, pre.T_net_image) if net else []
        rejected = []
        if support is not None:
            kept = []
            for i, (g, g_net) in enumerate(zip(grasps, net)):
                if len(kept) == self.top_n:
                    break
                why = support.reject(frame, g)
                if why is None:
                    kept.append((g, g_net))
                else:
                    rejected.append(f"#{i} (q {g.quality:.2f}): {why}")
            grasps, net = [g for g, _ in kept], [g for _, g in kept]
        t3 = time.perf_counter()
        timings = {"preprocess": 1e3 * (t1 - t0), "network": 1e3 * (t2 - t1), "decode": 1e3 * (t3 - t2),
                   "total": 1e3 * (t3 - t0)}
        return Detection(grasps, net, maps, pre.box, pre.T_net_image, timings, found, rejected)
