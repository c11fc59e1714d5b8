"""The numeric precision inference runs at: bf16 autocast where the CPU (AMX-BF16, AVX512-BF16)
or GPU runs it fast, fp32 elsewhere; and the model form inference runs (sparse models folded)."""
from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass

import torch

from twin import nets


@dataclass
class Precision:
    """Whether bf16 autocast is worth using on a device, and why."""

    bf16: bool
    reason: str


def _cpu_flags() -> set:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def bf16_available(device: str = "cpu") -> Precision:
    """Is bf16 autocast usefully fast here? (Falls back to fp32 where it is not.)

    CPU: yes with AMX-BF16 (oneDNN's bf16 convolutions run several times faster than fp32) or
    AVX512-BF16, judged from the CPU flags (``/proc/cpuinfo``, what ``lscpu`` shows) and
    ``torch.backends.cpu.get_cpu_capability()``; without them bf16 is emulated and slower than
    fp32. CUDA: ``torch.cuda.is_bf16_supported()``.
    """
    if str(device).startswith("cuda"):
        if torch.cuda.is_available() and torch.cuda.is_bf16_supported():
            return Precision(True, "CUDA device supports bf16")
        return Precision(False, "CUDA bf16 not supported; using fp32")
    try:
        capability = torch.backends.cpu.get_cpu_capability()
    except Exception:  # older torch
        capability = "unknown"
    flags = _cpu_flags()
    if "amx_bf16" in flags or "AMX" in capability.upper():
        return Precision(True, f"CPU has AMX-BF16 (torch CPU capability {capability})")
    if "avx512_bf16" in flags:
        return Precision(True, f"CPU has AVX512-BF16 (torch CPU capability {capability})")
    return Precision(False, f"no AMX/AVX512-BF16 on this CPU (capability {capability}); "
                            "bf16 would be emulated, using fp32")


def autocast(device: str, enabled: bool):
    """bf16 autocast on ``device`` when enabled, else a no-op context."""
    if not enabled:
        return contextlib.nullcontext()
    return torch.autocast("cuda" if str(device).startswith("cuda") else "cpu",
                          dtype=torch.bfloat16)


def inference_model(model: torch.nn.Module, sparse_kernel: bool = True, input_size: int = 224,
                    in_channels: int | None = None) -> torch.nn.Module:
    """What inference runs, eval mode, computing the model's function:

    * a sparse model folded to its dense architecture (``twin.nets.fold``);
    * every batch norm that follows a convolution folded into it;
    * for a folded sparse model, with ``sparse_kernel`` and where this install has the kernel,
      each convolution on the sparse kernel where that measured faster at ``input_size``
      (``twin.nets.sparse_kernel.sparsify``; the choices are kept in ``sparse_choices``);
    * every layer left on the dense kernels channels-last (oneDNN's fast layout: ~4x less layout
      conversion than NCHW here), each stride-1 transposed convolution among them run as its
      equivalent convolution where that measured faster (``transposed_choices``; one choice per
      layer shape in a process, so a sparse model left dense runs as its dense counterpart);
    * the sparse path kept only where the whole model measured faster than all-dense.

    The result keeps the model's ``config`` and ``folded_from``; ``sparse_choices`` is a list of
    ``LayerChoice`` (empty without the kernel; every one "dense" where the sparse path lost).
    """
    from twin.nets import sparse_kernel as sk

    was_sparse = nets.is_sparse(model)
    if was_sparse:
        model = nets.fold(model)
    model, _ = sk.fold_batch_norms(model.eval())
    choices: list = []
    c = in_channels or getattr(getattr(model, "config", None), "in_channels", 4)
    example = torch.zeros(1, c, input_size, input_size)
    if (was_sparse or getattr(model, "folded_from", None)) and sparse_kernel and sk.kernel().available:
        import copy

        dense = copy.deepcopy(model).to(memory_format=torch.channels_last)
        dense_transposed = sk.transposed_as_convolutions(dense, example)
        choices = sk.sparsify(model, example)
        if any(ch.chosen == "sparse" for ch in choices):
            # The layers left dense run channels-last as in the dense model (the sparse ones
            # read and write NCHW; the weights they hold are no module parameters).
            model = model.to(memory_format=torch.channels_last)
            transposed = sk.transposed_as_convolutions(model, example)
            # Layer by layer the kernel may win and the whole still lose (the layout changes
            # between sparse and dense layers cost too): keep the sparse path only where the
            # whole model measured faster.
            if sk.faster_whole(model, dense, example):
                model.sparse_choices, model.transposed_choices = choices, transposed
                return model.eval()
            # (copies: the measured choices stay as measured for the next model of this process)
            choices = [dataclasses.replace(ch, chosen="dense") for ch in choices]
        dense.sparse_choices, dense.transposed_choices = choices, dense_transposed
        return dense.eval()
    model = model.to(memory_format=torch.channels_last)
    model.sparse_choices = choices
    model.transposed_choices = sk.transposed_as_convolutions(model, example)
    return model.eval()
