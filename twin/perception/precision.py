"""The numeric precision inference runs at: bf16 autocast where the CPU (AMX-BF16, AVX512-BF16)
or GPU runs it fast, fp32 elsewhere; and the model form inference runs (sparse models folded)."""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import platform
from dataclasses import dataclass
from typing import TYPE_CHECKING
from pathlib import Path

import torch

from twin import nets
from twin.machine import cpu_flags as _cpu_flags, cpu_model

if TYPE_CHECKING:
    from twin.nets.sparse_kernel import KernelPlan


@dataclass
class Precision:
    """Whether bf16 autocast is worth using on a device, and why."""

    bf16: bool
    reason: str


#: torch CPU capabilities below AVX-512 (on a CPU with AVX-512, one of them means a cap is set)
CAPPED_CAPABILITIES = ("DEFAULT", "NO AVX", "AVX2")


def bf16_available(device: str = "cpu") -> Precision:
    """Is bf16 autocast usefully fast here? (Falls back to fp32 where it is not.)

    CPU: yes with AMX-BF16 (oneDNN's bf16 convolutions run several times faster than fp32) or
    AVX512-BF16, judged from the CPU flags (``/proc/cpuinfo``, what ``lscpu`` shows) and
    ``torch.backends.cpu.get_cpu_capability()``; without them bf16 is emulated and slower than
    fp32.  A cap on the SIMD torch or oneDNN may use (``ATEN_CPU_CAPABILITY=avx2``,
    ``ONEDNN_MAX_CPU_ISA=AVX2``: the CPU run as an AVX2-only one, ``experiments.avx2_only``) makes
    the flags moot: fp32.  CUDA: ``torch.cuda.is_bf16_supported()``.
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
    onednn = os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA")
    if capability.upper() in CAPPED_CAPABILITIES and {"amx_bf16", "avx512_bf16"} & flags:
        return Precision(False, f"torch's CPU kernels capped below AVX-512 (capability {capability}): "
                                "bf16 would be emulated, using fp32")
    if onednn and onednn.upper() != "ALL" and not any(s in onednn.upper() for s in ("AVX512", "AMX")):
        return Precision(False, f"oneDNN capped at {onednn} (capability {capability}): bf16 would be "
                                "emulated, using fp32")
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


def plan_key(model: torch.nn.Module, input_size: int, sparse_kernel: bool) -> str:
    """What a kernel plan is valid for: the model's weights and buffers, the input size, this
    CPU and its SIMD level, torch's version and threads, whether the sparse kernel is used."""
    from twin.nets import sparse_kernel as sk

    h = hashlib.sha1()
    for name, t in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    cpu = cpu_model(platform.processor() or platform.machine())
    parts = [h.hexdigest()[:16], str(input_size), cpu, sk.cpu_simd(), torch.__version__,
             str(torch.get_num_threads()), "sparse" if sparse_kernel and sk.kernel().available else "dense"]
    return "|".join(parts)


def plan_cache_dir() -> Path:
    """Where this machine keeps the kernel plans it measured (``$XDG_CACHE_HOME`` or
    ``~/.cache``, then ``baxter-twin/kernel-plans``)."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "baxter-twin" / "kernel-plans"


def machine_plan(key: str) -> "KernelPlan | None":
    """The plan this machine measured for ``key`` before, or None (none yet, or unreadable)."""
    from twin.nets.sparse_kernel import KernelPlan

    path = plan_cache_dir() / (hashlib.sha1(key.encode()).hexdigest()[:20] + ".json")
    try:
        plan = KernelPlan.from_dict(json.loads(path.read_text()), str(path))
    except (OSError, ValueError):
        return None
    return plan if plan.key == key else None


def remember_plan(plan: "KernelPlan") -> Path | None:
    """Keep ``plan`` as this machine's plan for its key; None where the cache cannot be written."""
    path = plan_cache_dir() / (hashlib.sha1(plan.key.encode()).hexdigest()[:20] + ".json")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")     # processes measuring at once do not mix
        tmp.write_text(json.dumps(plan.to_dict(), indent=1))
        tmp.replace(path)
    except OSError:
        return None
    return path


def inference_model(model: torch.nn.Module, sparse_kernel: bool = True, input_size: int = 224,
                    in_channels: int | None = None, plan: "KernelPlan | str | None" = None) -> torch.nn.Module:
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

    ``plan``: None measures every choice now; a ``KernelPlan`` applies its choices without
    timing anything; "machine" applies the plan this machine measured before for this model
    (``machine_plan``), measuring and keeping one (``remember_plan``) the first time.  The kernels
    round differently, so only a fixed plan gives the same numbers on an idle and a busy machine.

    The result keeps the model's ``config`` and ``folded_from``; ``sparse_choices`` is a list of
    ``LayerChoice`` (empty without the kernel; every one "dense" where the sparse path lost);
    ``kernel_plan`` is the plan it ran (a ``KernelPlan``).
    """
    from twin.nets import sparse_kernel as sk

    was_sparse = nets.is_sparse(model)
    if was_sparse:
        model = nets.fold(model)
    model, _ = sk.fold_batch_norms(model.eval())
    c = in_channels or getattr(getattr(model, "config", None), "in_channels", 4)
    example = torch.zeros(1, c, input_size, input_size)
    key = plan_key(model, input_size, sparse_kernel)
    given = plan
    if plan == "machine":
        plan = machine_plan(key)
    elif plan is not None and not isinstance(plan, sk.KernelPlan):
        raise ValueError(f"plan must be a KernelPlan, 'machine' or None, got {plan!r}")
    net = _apply_plan(model, example, sparse_kernel, plan)
    on_sparse_path = net.whole == "sparse"
    net.kernel_plan = sk.KernelPlan({ch.name: ch.chosen for ch in net.sparse_choices},
                                    {ch.name: ch.chosen for ch in net.transposed_choices} if on_sparse_path else {},
                                    net.dense_transposed, net.whole, key)
    if given == "machine" and plan is None:
        remember_plan(net.kernel_plan)
    return net


def _apply_plan(model: torch.nn.Module, example: torch.Tensor, sparse_kernel: bool,
                plan: "KernelPlan | None") -> torch.nn.Module:
    """``inference_model``'s choices, measured (``plan`` None) or as ``plan`` says."""
    from twin.nets import sparse_kernel as sk

    sparse_forced = None if plan is None else plan.sparse
    dense_forced = None if plan is None else plan.dense_transposed
    if (nets.is_sparse(model) or getattr(model, "folded_from", None)) and sparse_kernel and sk.kernel().available:
        import copy

        dense = copy.deepcopy(model).to(memory_format=torch.channels_last)
        dense_transposed = sk.transposed_as_convolutions(dense, example, forced=dense_forced)
        dense.dense_transposed = {ch.name: ch.chosen for ch in dense_transposed}
        choices = sk.sparsify(model, example, forced=sparse_forced)
        if any(ch.chosen == "sparse" for ch in choices):
            # The layers left dense run channels-last as in the dense model (the sparse ones
            # read and write NCHW; the weights they hold are no module parameters).
            model = model.to(memory_format=torch.channels_last)
            transposed = sk.transposed_as_convolutions(model, example,
                                                       forced=None if plan is None else plan.transposed)
            # Layer by layer the kernel may win and the whole still lose (the layout changes
            # between sparse and dense layers cost too): keep the sparse path only where the
            # whole model measured faster.
            keep = sk.faster_whole(model, dense, example) if plan is None else plan.whole == "sparse"
            if keep:
                model.sparse_choices, model.transposed_choices = choices, transposed
                model.dense_transposed, model.whole = dense.dense_transposed, "sparse"
                sk.fuse_sparse(model)       # the same numbers, less work around the sparse layers
                return model.eval()
            # (copies: the measured choices stay as measured for the next model of this process)
            choices = [dataclasses.replace(ch, chosen="dense") for ch in choices]
        dense.sparse_choices, dense.transposed_choices = choices, dense_transposed
        dense.whole = "dense"
        return dense.eval()
    model = model.to(memory_format=torch.channels_last)
    model.sparse_choices = []
    model.transposed_choices = sk.transposed_as_convolutions(model, example, forced=dense_forced)
    model.dense_transposed = {ch.name: ch.chosen for ch in model.transposed_choices}
    model.whole = "dense"
    return model.eval()
