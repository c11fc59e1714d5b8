"""Grasp networks: GR-ConvNet, GI-NNet and their Edge-PopUp sparse versions.

    build(name, k=None, in_channels=4, **options) -> model
    count_parameters(model) -> ParameterCount(total, active, maskable)
    set_k(model, k)             one K for all masked layers, or a dict layer name -> K
    fold(model) -> dense model  the sparse model's masked weights baked into the plain
                                architecture (inference pays nothing for masks)

Names: 'grconvnet', 'ginnet' (dense, trainable) and 'sparse-grconvnet', 'sparse-ginnet'
(frozen random weights, top-K by learned scores, non-affine batch norm). A model's forward takes
(B, in_channels, 224, 224) float32 and returns (pos, cos, sin, width), each (B, 1, 224, 224);
``model.compute_loss(pred, target)`` is the training loss; ``model.config`` is what
``twin.nets.checkpoint`` needs to rebuild it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, NamedTuple, Optional, Union

import torch
from torch import nn

from .ginnet import GINNet
from .grconvnet import MAP_NAMES, GRConvNet, GraspNet
from .layers import (MASKED_LAYERS, DenseLayers, MaskedConv2d, MaskedConvTranspose2d,
                     NonAffineBatchNorm2d, SparseLayers, check_k, masked_layers)

__all__ = ["build", "count_parameters", "set_k", "fold", "ModelConfig", "ParameterCount",
           "MODEL_NAMES", "MAP_NAMES", "GraspNet", "GRConvNet", "GINNet", "is_sparse",
           "MaskedConv2d", "MaskedConvTranspose2d", "NonAffineBatchNorm2d", "check_k",
           "masked_layers", "model_options"]

MODEL_NAMES = ("grconvnet", "ginnet", "sparse-grconvnet", "sparse-ginnet")

_ARCH = {"grconvnet": GRConvNet, "ginnet": GINNet}

# Options each architecture accepts, with their defaults. Sparse models add _SPARSE_OPTIONS.
_ARCH_OPTIONS: Dict[str, Dict[str, Any]] = {
    "grconvnet": {"dropout": 0.0, "loss_weights": (1.0, 1.0, 1.0, 1.0), "seed": 0},
    "ginnet": {"dropout": True, "loss_weights": (1.0, 1.0, 1.0, 1.0), "seed": 0},
}
_SPARSE_OPTIONS: Dict[str, Any] = {
    "init": "signed_constant",      # frozen weights: +-gain/sqrt(fan_in), or 'kaiming_normal'
    "bias_init": "signed_constant",  # frozen biases: 'zero' | 'signed_constant' | 'uniform'
    "scale_fan": False,              # use K * fan_in in the init constant
    "tail_gain": "auto",             # frozen conv6 (no batch norm after) x this; see TAIL_REF_K
    "q_head_gain": 1.0,              # frozen weights of the Q (pos) head x this
    "q_head_bias": None,             # frozen bias of the Q head set to this value (None: drawn)
}
# The Q-head options default to the draw for both architectures: a GI-NNet Q head started at the
# background level (q_head_bias=-3, q_head_gain=4) helped at K = 50 % but stopped K = 10 % from
# learning (its Q stayed under the peak threshold), and the drawn head learns at both once the
# tail is scaled (experiments/results/learning_curves/README.md).

# conv6 is the last decoder layer and no batch norm follows it, so the scale of what the heads
# see grows with the fraction kept (about in proportion to K through conv6 and a head). Edge-PopUp
# learns these dense regression maps readily at K = 10 % and slowly at larger K, where the heads
# start several times larger; tail_gain="auto" scales conv6's frozen constant by
# min(1, TAIL_REF_K / K_conv6), giving every K about the initial output scale of K = 10 % (and
# leaving K <= 10 % as drawn). Measured in experiments/results/learning_curves/README.md.
TAIL_REF_K = 0.1

KType = Union[float, Dict[str, float]]


@dataclass
class ModelConfig:
    """What rebuilds a model: its name, K (None for dense; a float or {layer name: K}), input
    channels and the resolved options."""

    name: str
    k: Optional[KType]
    in_channels: int
    options: Dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> Dict[str, Any]:
        """Plain types only (safe for ``torch.load(weights_only=True)`` and JSON)."""
        opts = {key: (list(v) if isinstance(v, tuple) else v) for key, v in self.options.items()}
        k = dict(self.k) if isinstance(self.k, dict) else self.k
        return {"name": self.name, "k": k, "in_channels": self.in_channels, "options": opts}


class ParameterCount(NamedTuple):
    """Parameter counts of a grasp network.

    total: parameters of the architecture. Dense: every trainable parameter. Sparse: the frozen
        conv/deconv weights and biases plus 2 per channel of each batch norm (the learned scale
        and shift the base model has there), so a sparse model's total equals its base model's
        (1,900,900 / 592,300 at 4 channels). Scores are not counted: they choose weights, they
        are not weights of the network.
    active: parameters the forward pass uses. Dense: = total. Sparse: the kept (unmasked)
        weights and biases; a non-affine batch norm has no parameters.
    maskable: conv/deconv weights + biases, the pool K is taken from.
    """

    total: int
    active: int
    maskable: int


def model_options(name: str) -> Dict[str, Any]:
    """Default options of a model name (a copy)."""
    _check_name(name)
    base = name.replace("sparse-", "")
    opts = dict(_ARCH_OPTIONS[base])
    if name.startswith("sparse-"):
        opts.update(_SPARSE_OPTIONS)
    return opts


def _check_name(name: str) -> None:
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")


def is_sparse(model: nn.Module) -> bool:
    """True if the model has Edge-PopUp masked layers."""
    return any(isinstance(m, MASKED_LAYERS) for m in model.modules())


def _init_output_tail(model: nn.Module, opts: Dict[str, Any], conv6_k: float) -> None:
    """Apply the sparse options tail_gain, q_head_gain and q_head_bias (in place); resolves
    tail_gain='auto' to its number in ``opts``."""
    if opts["tail_gain"] == "auto":
        opts["tail_gain"] = min(1.0, TAIL_REF_K / conv6_k)
    for key in ("tail_gain", "q_head_gain"):
        g = opts[key]
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not (
                math.isfinite(g) and g > 0):
            raise ValueError(f"{key} must be a positive number, got {g!r}")
        opts[key] = float(g)
    gain = opts["q_head_gain"]
    if opts["tail_gain"] != 1.0:
        with torch.no_grad():
            model.conv6.weight.mul_(opts["tail_gain"])
            model.conv6.bias.mul_(opts["tail_gain"])
    bias = opts["q_head_bias"]
    if bias is not None:
        if isinstance(bias, bool) or not isinstance(bias, (int, float)) or not math.isfinite(bias):
            raise ValueError(f"q_head_bias must be None or a finite number, got {bias!r}")
        opts["q_head_bias"] = float(bias)
    head = model.pos_output
    with torch.no_grad():
        if gain != 1.0:
            head.weight.mul_(float(gain))
        if bias is not None:
            head.bias.fill_(float(bias))
            # ... and its score starts at the top of the layer's, so the mask keeps it at first
            # (training may still drop it).
            head.bias_scores.fill_(float(head.weight_scores.abs().max()))


def build(name: str, k: Optional[KType] = None, in_channels: int = 4, **options) -> GraspNet:
    """Build a grasp network.

    Args:
        name: 'grconvnet', 'ginnet', 'sparse-grconvnet' or 'sparse-ginnet'.
        k: fraction of weights kept (0 < k <= 1), for sparse models only (required there): one
            float for every masked layer, or a dict {layer name: K} (layer names as in
            ``model.named_modules()``, e.g. 'conv1', 'res3.conv2'; a 'default' entry covers the
            layers not named).
        in_channels: input channels (4 = depth, R, G, B).
        **options: architecture options — grconvnet: dropout (float, before the heads),
            ginnet: dropout (bool); both: loss_weights (pos, cos, sin, width), seed (int; draws
            every initial weight and score). Sparse models also: init ('signed_constant' |
            'kaiming_normal'), bias_init ('zero' | 'signed_constant' | 'uniform'),
            scale_fan (bool); tail_gain ('auto' or a float > 0: multiplies the frozen weights
            and bias of conv6, the last decoder layer, which no batch norm follows: it sets the
            scale of the features every head sees; 'auto' = min(1, TAIL_REF_K / K of conv6));
            q_head_gain (float > 0: multiplies the frozen weights of the Q
            head, which no batch norm follows, so it sets the range its pre-activation can
            reach), q_head_bias (None or a float: the Q head's frozen bias, e.g. a negative
            prior logit so that a sigmoid Q starts near 0 on the background, as in focal-loss
            detectors; the mask may still drop it).

    Returns:
        the model (train mode), with ``model.config`` (a :class:`ModelConfig`).

    Raises:
        ValueError: unknown name, K given for a dense model or missing/invalid for a sparse one,
            unknown option, bad in_channels.
    """
    _check_name(name)
    sparse = name.startswith("sparse-")
    if isinstance(in_channels, bool) or not isinstance(in_channels, int) or in_channels < 1:
        raise ValueError(f"in_channels must be a positive integer, got {in_channels!r}")
    if sparse and k is None:
        raise ValueError(f"{name} needs k, the fraction of weights kept (0 < k <= 1)")
    if not sparse and k is not None:
        raise ValueError(f"{name} is dense: k is only for the sparse models "
                         f"(sparse-grconvnet, sparse-ginnet), got k={k!r}")
    defaults = model_options(name)
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for {name}; options: {sorted(defaults)}")
    opts = {**defaults, **options}
    opts["loss_weights"] = tuple(float(v) for v in opts["loss_weights"])
    opts["seed"] = int(opts["seed"])
    generator = torch.Generator().manual_seed(opts["seed"])
    if sparse:
        k_default = k.get("default", 1.0) if isinstance(k, dict) else k
        if isinstance(k, dict):
            k_default = check_k(k_default, "k['default']")
        else:
            k_default = check_k(k)
        factory = SparseLayers(k_default, init=opts["init"], bias_init=opts["bias_init"],
                               scale_fan=opts["scale_fan"], generator=generator)
    else:
        factory = DenseLayers(generator)
    arch = _ARCH[name.replace("sparse-", "")]
    model = arch(factory, in_channels=in_channels, dropout=opts["dropout"],
                 loss_weights=opts["loss_weights"])
    if sparse:
        conv6_k = check_k(k.get("conv6", k_default), "k['conv6']") if isinstance(k, dict) \
            else k_default
        _init_output_tail(model, opts, conv6_k)
        if isinstance(k, dict) and opts["scale_fan"]:
            raise ValueError("per-layer k with scale_fan is not supported (the init constant "
                             "depends on each layer's K); use one k or scale_fan=False")
        if isinstance(k, dict):
            set_k(model, k)
        k_cfg = (dict((key, float(v)) for key, v in k.items()) if isinstance(k, dict)
                 else k_default)
    else:
        k_cfg = None
    model.config = ModelConfig(name=name, k=k_cfg, in_channels=in_channels, options=opts)
    return model


def set_k(model: nn.Module, k: KType) -> None:
    """Set the kept fraction of a sparse model's masked layers.

    Args:
        k: one float for every layer, or {layer name: K}; a 'default' key covers layers not
            named, otherwise every masked layer must be named.

    Raises:
        ValueError: a bad K, an unknown layer name (the message lists the layers), or layers
            left without a K.
    """
    layers = dict(masked_layers(model))
    if not layers:
        raise ValueError("the model has no masked layers (is it a dense model?)")
    if isinstance(k, dict):
        unknown = sorted(set(k) - set(layers) - {"default"})
        if unknown:
            raise ValueError(f"unknown layer name(s) {unknown} in k; masked layers: "
                             f"{', '.join(layers)}")
        default = k.get("default")
        missing = [n for n in layers if n not in k]
        if missing and default is None:
            raise ValueError(f"no K for layer(s) {missing}; name them or give a 'default'")
        for n, layer in layers.items():
            layer.k = check_k(k.get(n, default), f"k[{n!r}]")
    else:
        kk = check_k(k)
        for layer in layers.values():
            layer.k = kk
    if hasattr(model, "config") and model.config.name.startswith("sparse-"):
        model.config.k = (dict((key, float(v)) for key, v in k.items()) if isinstance(k, dict)
                          else float(k))


def count_parameters(model: nn.Module) -> ParameterCount:
    """Total, active and maskable parameter counts (see :class:`ParameterCount`)."""
    maskable = active = total = 0
    sparse = is_sparse(model)
    for m in model.modules():
        if isinstance(m, MASKED_LAYERS):
            maskable += m.n_maskable
            active += m.n_active()
        elif isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            n = m.weight.numel() + (m.bias.numel() if m.bias is not None else 0)
            maskable += n
        if isinstance(m, nn.BatchNorm2d) and not m.affine and sparse:
            total += 2 * m.num_features
    if sparse:
        total += maskable
        # Any other genuinely trainable tensor (none in these architectures) would count too.
        for n, p in model.named_parameters():
            if p.requires_grad and not n.endswith("_scores"):
                total += p.numel()
                active += p.numel()
    else:
        total = sum(p.numel() for p in model.parameters())
        active = total
    return ParameterCount(total=total, active=active, maskable=maskable)


@torch.no_grad()
def fold(model: nn.Module) -> GraspNet:
    """The dense architecture with a sparse model's masked weights baked in, for inference.

    Each masked conv/deconv becomes the plain layer holding ``weight * mask`` and ``bias * mask``;
    each non-affine batch norm becomes an affine one with scale 1 and shift 0 and the same running
    statistics. The result computes the same function as the sparse model in eval mode, with no
    mask work per forward.

    Args:
        model: a model built by ``build('sparse-...')`` (or loaded from a sparse checkpoint).

    Returns:
        the dense model in eval mode; ``config.name`` is the base name and the attribute
        ``folded_from`` holds the sparse model's config (a dict).

    Raises:
        ValueError: if the model is not a sparse grasp network.
    """
    cfg = getattr(model, "config", None)
    if cfg is None or not cfg.name.startswith("sparse-"):
        raise ValueError("fold() takes a sparse model built by twin.nets.build('sparse-...')")
    base = cfg.name.replace("sparse-", "")
    dense_opts = {key: cfg.options[key] for key in _ARCH_OPTIONS[base]}
    dense = build(base, in_channels=cfg.in_channels, **dense_opts)
    src = dict(model.named_modules())
    for name, m in dense.named_modules():
        s = src.get(name)
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            if not isinstance(s, MASKED_LAYERS):
                raise ValueError(f"layer {name!r} is not masked in the sparse model")
            w, b = s.masked_weight_bias()
            m.weight.copy_(w)
            if m.bias is not None:
                m.bias.copy_(b)
        elif isinstance(m, nn.BatchNorm2d):
            m.weight.fill_(1.0)
            m.bias.zero_()
            m.running_mean.copy_(s.running_mean)
            m.running_var.copy_(s.running_var)
            m.num_batches_tracked.copy_(s.num_batches_tracked)
            m.eps, m.momentum = s.eps, s.momentum
    dense.folded_from = cfg.to_dict()
    return dense.eval()
