"""Sparse inference: convolutions that touch only the kept weights of a folded sparse model.

A folded Sparse-GRConvNet at K = 10 % holds 90 % zeros, which the dense kernels multiply
anyway.  Here each convolution and transposed convolution can run a direct sparse convolution
(``_kernels/spconv.c``, AVX2 + FMA, OpenMP over channels and rows) over a compressed weight
layout: per output channel, the offsets into the input of its kept weights and their values.
Work is ``nnz * H_out * W_out`` multiply-adds instead of ``C_in * k * k * H_out * W_out``.

``sparsify(model, example)`` measures, for every convolution at the input size it sees in
``example``, the dense layer against the sparse one and swaps in the sparse one only where it is
faster (dense wins at 50 % density); ``choices`` report what was chosen and the times.

The kernel is built by ``pip install -e .`` (setup.py); where it was not built or the CPU lacks
AVX2/FMA, ``kernel()`` says why (one warning) and everything stays dense.
"""
from __future__ import annotations

import ctypes
import importlib.machinery
import logging
import math
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from twin.machine import cpu_flags

log = logging.getLogger(__name__)

KERNEL_NAME = "_spconv"
_KERNEL_DIR = Path(__file__).resolve().parent / "_kernels"


def cpu_simd() -> str:
    """The SIMD capability of this CPU as torch sees it (e.g. "AVX2", "AVX512", "NO AVX")."""
    try:
        return torch.backends.cpu.get_cpu_capability()
    except Exception:  # noqa: BLE001 - older torch
        return "unknown"


@dataclass
class Kernel:
    """The loaded sparse kernel, or why there is none."""

    lib: ctypes.CDLL | None
    reason: str

    @property
    def available(self) -> bool:
        return self.lib is not None


_KERNEL: Kernel | None = None


def _library_path() -> Path | None:
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        p = _KERNEL_DIR / f"{KERNEL_NAME}{suffix}"
        if p.is_file():
            return p
    return None


def kernel() -> Kernel:
    """The sparse kernel of this install, loaded once; a missing build or a CPU without
    AVX2/FMA is said once (a warning) and leaves ``lib`` None."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    flags = cpu_flags()
    path = _library_path()
    if flags and not {"avx2", "fma"} <= flags:
        k = Kernel(None, "this CPU has no AVX2/FMA: sparse models run on the dense kernels")
    elif path is None:
        k = Kernel(None, f"the sparse kernel was not built (no {KERNEL_NAME} in {_KERNEL_DIR}; "
                         "reinstall with `pip install -e .` and gcc present): sparse models run on the dense kernels")
    else:
        try:
            lib = ctypes.CDLL(str(path))
            fn = lib.spconv_rows
            fn.restype = ctypes.c_int
            i64, i32, ptr = ctypes.c_int64, ctypes.c_int, ctypes.c_void_p
            fn.argtypes = [ptr, i64, i32, i32, i32, ptr, ptr, ptr, ptr, ptr, i64, i64, i32, i32, i32, i32, i32]
            k = Kernel(lib, f"AVX2/FMA direct sparse convolution ({path.name})")
        except (OSError, AttributeError) as exc:
            k = Kernel(None, f"the sparse kernel {path} does not load ({exc}): sparse models run on the dense kernels")
    if not k.available:
        log.warning("%s", k.reason)
    _KERNEL = k
    return k


def _ptr(t: torch.Tensor) -> int:
    return t.data_ptr()


def runs_on_kernel(layer: nn.Module) -> bool:
    """The layer is a convolution the sparse kernel computes exactly."""
    return (isinstance(layer, (nn.Conv2d, nn.ConvTranspose2d)) and layer.groups == 1
            and tuple(layer.dilation) == (1, 1) and layer.padding_mode == "zeros"
            and isinstance(layer.padding, tuple) and all(isinstance(p, int) for p in layer.padding))


class _Phase:
    """One call of the kernel: the kept weights of a set of output positions, as CSR."""

    def __init__(self, row_ptr, off, val, py, px, rows, cols):
        self.row_ptr = torch.as_tensor(np.asarray(row_ptr, np.int32))
        self.off = torch.as_tensor(np.asarray(off, np.int32))
        self.val = torch.as_tensor(np.asarray(val, np.float32))
        self.py, self.px, self.rows, self.cols = py, px, rows, cols


class SparseConv2d(nn.Module):
    """A ``Conv2d`` or ``ConvTranspose2d`` (groups 1, dilation 1) computed by the sparse kernel.

    The input is float32 NCHW (other dtypes and layouts are converted); the output is float32
    NCHW, equal to the dense layer's within float rounding (the sums run in another order).
    The layer lays each sample out in a buffer of its own: one forward at a time per layer.
    """

    def __init__(self, layer: nn.Conv2d | nn.ConvTranspose2d, threads: int | None = None):
        super().__init__()
        if not runs_on_kernel(layer):
            raise ValueError("the sparse kernel runs zero-padded convolutions with groups 1, dilation 1 "
                             f"and integer padding only, not {layer}")
        self.transposed = isinstance(layer, nn.ConvTranspose2d)
        w = layer.weight.detach().float().cpu()
        # Conv: W[oc, ic, kh, kw]; transposed: W[ic, oc, kh, kw].
        self.weight = w.transpose(0, 1).contiguous() if self.transposed else w.contiguous()
        self.out_channels, self.in_channels = self.weight.shape[:2]
        self.kernel_size = tuple(layer.kernel_size)
        self.stride = tuple(layer.stride)
        self.padding = tuple(layer.padding)
        self.output_padding = tuple(getattr(layer, "output_padding", (0, 0)))
        self.bias = None if layer.bias is None else layer.bias.detach().float().cpu().contiguous()
        self.nnz = int(torch.count_nonzero(self.weight))
        self.density = self.nnz / self.weight.numel()
        self.threads = threads
        self._plans: dict[tuple[int, int], tuple] = {}
        #: apply ReLU to the input as it is laid out (``fuse_sparse``: a ReLU whose only user is
        #: this layer, folded into it)
        self.relu_input = False
        self._inputs: dict[tuple, torch.Tensor] = {}   # (h, w) -> a sample's zero-bordered input layout

    @classmethod
    def merged(cls, layers: list["SparseConv2d"]) -> "SparseConv2d":
        """One layer computing what ``layers`` (of one input and one geometry) compute, their
        output channels one after the other: one input layout and one kernel call for all.  Each
        output channel is summed exactly as in its own layer (the same kept weights, in the same
        order, from the same bias)."""
        first = layers[0]
        geometry = lambda m: (m.transposed, m.in_channels, m.kernel_size, m.stride, m.padding,  # noqa: E731
                              m.output_padding, m.relu_input)
        if any(geometry(m) != geometry(first) for m in layers):
            raise ValueError("only layers of one input geometry can be merged")
        m = cls.__new__(cls)
        nn.Module.__init__(m)
        m.transposed = first.transposed
        m.weight = torch.cat([x.weight for x in layers]).contiguous()
        m.out_channels, m.in_channels = m.weight.shape[:2]
        m.kernel_size, m.stride, m.padding = first.kernel_size, first.stride, first.padding
        m.output_padding = first.output_padding
        m.bias = (None if all(x.bias is None for x in layers) else
                  torch.cat([x.bias if x.bias is not None else torch.zeros(x.out_channels) for x in layers]).contiguous())
        m.nnz = sum(x.nnz for x in layers)
        m.density = m.nnz / m.weight.numel()
        m.threads = first.threads
        m._plans = {}
        m.relu_input = first.relu_input
        m._inputs = {}
        return m

    def extra_repr(self) -> str:
        kind = "transposed " if self.transposed else ""
        return (f"{kind}{self.in_channels}->{self.out_channels}, k={self.kernel_size}, s={self.stride}, "
                f"p={self.padding}, density={self.density:.3f}")

    # ------------------------------------------------------------------ layouts
    def _out_size(self, h: int, w: int) -> tuple[int, int]:
        (kh, kw), (sh, sw), (ph, pw) = self.kernel_size, self.stride, self.padding
        if self.transposed:
            oph, opw = self.output_padding
            return (h - 1) * sh - 2 * ph + kh + oph, (w - 1) * sw - 2 * pw + kw + opw
        return (h + 2 * ph - kh) // sh + 1, (w + 2 * pw - kw) // sw + 1

    def _plan(self, h: int, w: int):
        """Padding, input layout and the CSR phases for an input of ``h`` x ``w``."""
        key = (h, w)
        if key in self._plans:
            return self._plans[key]
        W = self.weight.numpy()
        OC, IC, KH, KW = W.shape
        (sh, sw), (ph, pw) = self.stride, self.padding
        OH, OW = self._out_size(h, w)
        phases = []
        if not self.transposed:
            # Columns split into sw phase planes so every kept weight reads contiguous columns.
            Hp = h + 2 * ph
            Wq = math.ceil((w + 2 * pw) / sw)
            pad = (pw, Wq * sw - w - pw, ph, ph)
            plane = Hp * Wq
            row_ptr, off, val = [0], [], []
            for oc in range(OC):
                ic, ky, kx = np.nonzero(W[oc])
                off.extend((kx % sw) * IC * plane + ic * plane + ky * Wq + kx // sw)
                val.extend(W[oc, ic, ky, kx])
                row_ptr.append(len(off))
            phases.append(_Phase(row_ptr, off, val, 0, 0, OH, OW))
            layout = ("conv", pad, sw, Hp, Wq)
            row_step = sh * Wq
        else:
            # Sub-pixel phases: output (q*s + py) gathers input row q + (py + p - kh) / s over
            # the kernel rows kh with kh = py + p (mod s); likewise columns.
            P = max(KH, KW) // min(sh, sw) + 2
            Hp, Wp = h + 2 * P, w + 2 * P
            pad = (P, P, P, P)
            plane = Hp * Wp
            for py in range(sh):
                for px in range(sw):
                    rows, cols = len(range(py, OH, sh)), len(range(px, OW, sw))
                    if rows == 0 or cols == 0:
                        continue
                    row_ptr, off, val = [0], [], []
                    for oc in range(OC):
                        ic, ky, kx = np.nonzero(W[oc])
                        keep = ((py + ph - ky) % sh == 0) & ((px + pw - kx) % sw == 0)
                        ic, ky, kx = ic[keep], ky[keep], kx[keep]
                        dy = (py + ph - ky) // sh + P
                        dx = (px + pw - kx) // sw + P
                        off.extend(ic * plane + dy * Wp + dx)
                        val.extend(W[oc, ic, ky, kx])
                        row_ptr.append(len(off))
                    phases.append(_Phase(row_ptr, off, val, py, px, rows, cols))
            layout = ("transposed", pad, 1, Hp, Wp)
            row_step = Wp
        size = (sw if layout[0] == "conv" else 1) * IC * layout[3] * layout[4]
        for ph_ in phases:
            if len(ph_.off):
                last = int(ph_.off.max()) + (ph_.rows - 1) * row_step + ph_.cols - 1
                if int(ph_.off.min()) < 0 or last >= size:     # never hand the C loop a read outside
                    raise RuntimeError(f"sparse layout of {self.extra_repr()} reads outside its input")
        plan = (layout, row_step, phases, OH, OW)
        self._plans[key] = plan
        return plan

    # ------------------------------------------------------------------ forward
    def _layout(self, x: torch.Tensor, layout) -> torch.Tensor:
        """Sample ``x`` (C, h, w, any dtype and layout) laid out for the kernel, float32: the
        zero-padded planes (and, for a strided convolution, its column phases), contiguous; ReLU
        applied on the way with ``relu_input``.  One copy into a zero-bordered buffer this layer
        keeps (its borders are never written, and each sample is laid out just before the kernel
        reads it, while it is in cache), instead of padding (zeros, then a copy) and stacking the
        phases anew per sample."""
        kind, pad, sw, Hp, Wq = layout
        c, h, w = x.shape
        if (kind == "conv" and sw == 1 and not any(pad) and not self.relu_input and x.dtype == torch.float32
                and x.is_contiguous()):
            return x                        # nothing to pad: the input itself
        key = (h, w)
        buf = self._inputs.get(key)
        if buf is None:             # one size kept: the last
            self._inputs.clear()
            shape = (sw, c, Hp, Wq) if kind == "conv" and sw > 1 else (c, Hp, Wq)
            buf = self._inputs[key] = torch.zeros(shape, dtype=torch.float32)
        left, _, top, _ = pad

        def put(dst, src):
            if not self.relu_input:
                dst.copy_(src)
            elif src.dtype == dst.dtype:
                torch.clamp_min(src, 0, out=dst)        # what F.relu computes
            else:                                       # bf16 (autocast): widened exactly, then the ReLU
                dst.copy_(src)
                dst.clamp_min_(0)

        if kind == "conv" and sw > 1:
            # Phase q holds the padded columns q, q + sw, ...: input columns q - left + j * sw.
            for q in range(sw):
                j0 = max(0, -(-(left - q) // sw))
                c0 = q + j0 * sw - left
                cols = len(range(c0, w, sw))
                if cols:
                    put(buf[q, :, top:top + h, j0:j0 + cols], x[:, :, c0::sw])
        else:
            put(buf[:, top:top + h, left:left + w], x)
        return buf

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k = kernel()
        if not k.available:
            raise RuntimeError(k.reason)
        n, c, h, w = x.shape
        if c != self.in_channels:
            raise ValueError(f"expected {self.in_channels} input channels, got {c}")
        layout, row_step, phases, OH, OW = self._plan(h, w)
        kind = layout[0]
        threads = self.threads or torch.get_num_threads()
        out = torch.empty((n, self.out_channels, OH, OW), dtype=torch.float32)
        bias = self.bias
        for b in range(n):
            xp = self._layout(x[b], layout)
            ob = out[b]
            for ph_ in phases:
                osy, osx = (self.stride if kind == "transposed" else (1, 1))
                rc = k.lib.spconv_rows(_ptr(xp), row_step, self.out_channels, ph_.rows, ph_.cols,
                                       _ptr(ph_.row_ptr), _ptr(ph_.off), _ptr(ph_.val),
                                       None if bias is None else _ptr(bias), _ptr(ob), OH * OW, OW,
                                       osy, osx, ph_.py, ph_.px, threads)
                if rc != 0:
                    raise RuntimeError(f"the sparse kernel refused an output {OW} pixels wide")
        return out


def fuse_sparse(model: nn.Module) -> int:
    """Fold, in place, the work around the sparse layers of a traced model (``fold_batch_norms``'
    ``GraphModule``) into them, computing the same numbers:

    * a ReLU whose only user is a ``SparseConv2d`` is applied by that layer as it lays out its
      input (``relu_input``: one pass over the tensor instead of two);
    * ``SparseConv2d`` layers reading the same input with the same geometry (GR-ConvNet's four
      heads) become one (``SparseConv2d.merged``), whose output channels are handed on as slices.

    Layers called from more than one place are left alone.  Returns how many nodes were folded
    away (0 for a model that is not traced).
    """
    import collections
    import operator

    import torch.fx as fx

    if not isinstance(model, fx.GraphModule):
        return 0
    g = model.graph
    mods = dict(model.named_modules())
    calls = collections.Counter(n.target for n in g.nodes if n.op == "call_module")

    def sparse(node) -> SparseConv2d | None:
        m = mods.get(node.target) if node.op == "call_module" else None
        ok = (isinstance(m, SparseConv2d) and calls[node.target] == 1 and len(node.args) == 1
              and not node.kwargs and isinstance(node.args[0], fx.Node))
        return m if ok else None

    folded = 0
    for node in list(g.nodes):
        is_relu = ((node.op == "call_function" and node.target in (F.relu, torch.relu) and len(node.args) == 1
                    and not node.kwargs.get("inplace", False) and set(node.kwargs) <= {"inplace"})
                   or (node.op == "call_module" and isinstance(mods.get(node.target), nn.ReLU)
                       and not mods[node.target].inplace and len(node.args) == 1 and not node.kwargs))
        if not is_relu or len(node.users) != 1 or not isinstance(node.args[0], fx.Node):
            continue
        user = next(iter(node.users))
        m = sparse(user)
        if m is None or m.relu_input or user.args[0] is not node:
            continue
        m.relu_input = True
        user.args = (node.args[0],)
        g.erase_node(node)
        folded += 1
    groups: dict[tuple, list] = collections.defaultdict(list)
    for node in g.nodes:
        m = sparse(node)
        if m is not None:
            groups[(node.args[0], m.transposed, m.in_channels, m.kernel_size, m.stride, m.padding,
                    m.output_padding, m.relu_input)].append(node)
    for (source, *_), nodes in groups.items():
        if len(nodes) < 2:
            continue
        layers = [mods[n.target] for n in nodes]
        name = "merged_" + "_".join(n.target.replace(".", "_") for n in nodes)
        model.add_submodule(name, SparseConv2d.merged(layers))
        start = 0
        with g.inserting_before(nodes[0]):
            merged = g.call_module(name, (source,))
            for n, m in zip(nodes, layers):
                part = g.call_function(operator.getitem, (merged, (slice(None), slice(start, start + m.out_channels))))
                start += m.out_channels
                n.replace_all_uses_with(part)
        for n in nodes:
            g.erase_node(n)
        folded += len(nodes) - 1
    g.lint()
    model.recompile()
    return folded


# --------------------------------------------------------------------------------------
# Choosing per layer
# --------------------------------------------------------------------------------------
@dataclass
class LayerChoice:
    """What ``sparsify`` chose for one convolution, and the times it measured (ms)."""

    name: str
    kind: str                # "conv" or "transposed"
    shape: str               # e.g. "128->128 k3 s1 56x56"
    density: float
    dense_ms: float | None   # None: not measured (the choice came from a ``KernelPlan``)
    sparse_ms: float | None  # None: not measured (no kernel, a layer the kernel cannot run, a plan)
    chosen: str              # "sparse" or "dense"


@dataclass
class KernelPlan:
    """Which kernel each layer of one model runs, decided once and then reused, so that the same
    model gives the same numbers on a busy machine and an idle one (the kernels round
    differently, at the 1e-6 level).

    ``sparse``: layer name -> "sparse" or "dense" (``sparsify``); ``transposed`` and
    ``dense_transposed``: layer name -> "conv" or "transposed" (``transposed_as_convolutions`` on
    the sparse path and on the all-dense model); ``whole``: "sparse" where the sparse path is
    kept, "dense" where the all-dense model runs; ``key``: what the plan was measured for (the
    model's weights, the CPU, threads, input size; ``twin.perception.precision.plan_key``).
    """

    sparse: dict[str, str]
    transposed: dict[str, str]
    dense_transposed: dict[str, str]
    whole: str
    key: str = ""

    def to_dict(self) -> dict:
        return {"sparse": dict(self.sparse), "transposed": dict(self.transposed),
                "dense_transposed": dict(self.dense_transposed), "whole": self.whole, "key": self.key}

    @classmethod
    def from_dict(cls, d: dict, source: str = "kernel plan") -> "KernelPlan":
        """Raises ``ValueError`` naming ``source`` and the field where ``d`` is not a plan."""
        if not isinstance(d, dict):
            raise ValueError(f"{source}: a kernel plan is a mapping, got {type(d).__name__}")
        for field_ in ("sparse", "transposed", "dense_transposed"):
            if not isinstance(d.get(field_, {}), dict):
                raise ValueError(f"{source}: {field_!r} must map layer names to choices")
        if d.get("whole") not in ("sparse", "dense"):
            raise ValueError(f"{source}: 'whole' must be 'sparse' or 'dense', got {d.get('whole')!r}")
        return cls(dict(d.get("sparse", {})), dict(d.get("transposed", {})), dict(d.get("dense_transposed", {})),
                   d["whole"], str(d.get("key", "")))


def _median_ms(fn, runs: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _input_shapes(model: nn.Module, example: torch.Tensor) -> dict[str, tuple]:
    shapes: dict[str, tuple] = {}

    def record(name):
        def hook(module, inputs):      # a pre-hook that returns something replaces the inputs
            shapes.setdefault(name, tuple(inputs[0].shape))
        return hook

    hooks = [m.register_forward_pre_hook(record(name)) for name, m in model.named_modules()
             if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    try:
        with torch.inference_mode():
            model(example)
    finally:
        for h in hooks:
            h.remove()
    return shapes


def _set_submodule(model: nn.Module, name: str, new: nn.Module) -> None:
    parent, _, leaf = name.rpartition(".")
    setattr(model.get_submodule(parent) if parent else model, leaf, new)


#: Choices already measured in this process: ``sparsify``'s (layer name, shape, kept weights,
#: threads, ...) and ``transposed_as_convolutions``' (layer shape, threads, ...) -> choice.
_MEASURED: dict[tuple, LayerChoice] = {}


def sparsify(model: nn.Module, example: torch.Tensor, runs: int = 5, max_density: float = 0.5,
             margin: float = 0.95, forced: dict[str, str] | None = None) -> list[LayerChoice]:
    """Swap each convolution of ``model`` (in place) for a ``SparseConv2d`` where that is faster.

    Each layer is timed at the input shape it sees when ``model`` runs ``example`` (float32,
    NCHW), dense and sparse, median of ``runs``; the sparse one is kept when it takes at most
    ``margin`` of the dense time.  Layers denser than ``max_density`` are not tried (the kernel
    loses there).  Without a kernel nothing changes.  A layer measured before in this process
    (same name, shape, kept weights and threads) keeps its choice without being timed again.
    ``forced`` (layer name -> "sparse" or "dense", from a ``KernelPlan``) decides the layers it
    names without timing them ("sparse" only where the kernel can run the layer).

    Returns:
        one ``LayerChoice`` per convolution, in model order.
    """
    k = kernel()
    shapes = _input_shapes(model, example)
    choices = []
    for name, m in list(model.named_modules()):
        if not isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)) or name not in shapes:
            continue
        shape = shapes[name]
        kind = "transposed" if isinstance(m, nn.ConvTranspose2d) else "conv"
        density = float(torch.count_nonzero(m.weight)) / m.weight.numel()
        desc = (f"{m.in_channels}->{m.out_channels} k{m.kernel_size[0]} s{m.stride[0]} "
                f"{shape[2]}x{shape[3]}")
        nnz = int(torch.count_nonzero(m.weight))
        key = (name, kind, desc, tuple(shape), tuple(m.padding), nnz, torch.get_num_threads())
        runnable = runs_on_kernel(m)
        choice = _MEASURED.get(key)
        if forced is not None and name in forced:
            want = forced[name]
            if want not in ("sparse", "dense"):
                raise ValueError(f"kernel plan: layer {name!r} is {want!r}, not 'sparse' or 'dense'")
            ok = k.available and runnable
            choice = LayerChoice(name, kind, desc, round(density, 4), None, None,
                                 "sparse" if want == "sparse" and ok else "dense")
        elif choice is None:
            x = torch.randn(shape)
            with torch.inference_mode():
                dense_ms = _median_ms(lambda: m(x), runs, warmup=1)
                sparse_ms = None
                if k.available and runnable and density <= max_density:
                    s = SparseConv2d(m)
                    sparse_ms = _median_ms(lambda: s(x), runs, warmup=1)
            chosen = "sparse" if sparse_ms is not None and sparse_ms <= margin * dense_ms else "dense"
            choice = LayerChoice(name, kind, desc, round(density, 4), round(dense_ms, 3),
                                 None if sparse_ms is None else round(sparse_ms, 3), chosen)
            if k.available:
                _MEASURED[key] = choice
        if choice.chosen == "sparse":
            _set_submodule(model, name, SparseConv2d(m))
        choices.append(choice)
    return choices


def faster_whole(sparse: nn.Module, dense: nn.Module, example: torch.Tensor, runs: int = 5,
                 margin: float = 0.95) -> bool:
    """The model on the sparse kernel takes at most ``margin`` of the dense model's time on
    ``example`` (both fed channels-last, as the detector feeds them), medians of ``runs``
    interleaved."""
    x_cl = example.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        for _ in range(2):
            sparse(x_cl)
            dense(x_cl)
        ts, td = [], []
        for _ in range(runs):
            t0 = time.perf_counter()
            sparse(x_cl)
            t1 = time.perf_counter()
            dense(x_cl)
            td.append(time.perf_counter() - t1)
            ts.append(t1 - t0)
    return statistics.median(ts) <= margin * statistics.median(td)


# --------------------------------------------------------------------------------------
# Stride-1 transposed convolutions as the equivalent convolution
# --------------------------------------------------------------------------------------
def as_convolution(layer: nn.ConvTranspose2d) -> nn.Conv2d:
    """The ``Conv2d`` computing what a stride-1 transposed convolution computes: the kernel
    flipped, its channel axes swapped, padding ``k - 1 - p``."""
    (kh, kw), (ph, pw) = layer.kernel_size, layer.padding
    conv = nn.Conv2d(layer.in_channels, layer.out_channels, (kh, kw), padding=(kh - 1 - ph, kw - 1 - pw),
                     bias=layer.bias is not None)
    with torch.no_grad():
        conv.weight.copy_(layer.weight.transpose(0, 1).flip(2, 3))
        if layer.bias is not None:
            conv.bias.copy_(layer.bias)
    return conv.eval()


def transposed_as_convolutions(model: nn.Module, example: torch.Tensor, runs: int = 5,
                               margin: float = 0.95, forced: dict[str, str] | None = None) -> list[LayerChoice]:
    """Swap each stride-1 transposed convolution of ``model`` (in place) for its equivalent
    convolution where that measured faster (channels-last, at the shape ``example`` gives it);
    ``forced`` (layer name -> "conv" or "transposed", from a ``KernelPlan``) decides the layers
    it names without timing them.

    Returns:
        one ``LayerChoice`` per such layer: ``sparse_ms`` holds the convolution's time and
        ``chosen`` is "conv" or "transposed".
    """
    shapes = _input_shapes(model, example)
    choices = []
    for name, m in list(model.named_modules()):
        if not (isinstance(m, nn.ConvTranspose2d) and tuple(m.stride) == (1, 1) and m.groups == 1
                and tuple(m.dilation) == (1, 1) and tuple(m.output_padding) == (0, 0)
                and all(k - 1 - p >= 0 for k, p in zip(m.kernel_size, m.padding)) and name in shapes):
            continue
        conv = as_convolution(m).to(memory_format=torch.channels_last)
        desc = f"{m.in_channels}->{m.out_channels} k{m.kernel_size[0]} s1 {shapes[name][2]}x{shapes[name][3]}"
        # The dense kernels' time does not depend on the weights' values: a layer of this shape
        # measured before in this process keeps its choice, so two models of one architecture
        # (a sparse model left dense and its dense counterpart) run the same computation.
        key = ("as-convolution", desc, tuple(m.kernel_size), tuple(shapes[name]), tuple(m.padding), m.bias is not None,
               torch.get_num_threads())
        choice = _MEASURED.get(key)
        if forced is not None and name in forced:
            if forced[name] not in ("conv", "transposed"):
                raise ValueError(f"kernel plan: layer {name!r} is {forced[name]!r}, not 'conv' or 'transposed'")
            choice = LayerChoice(name, "transposed", desc, 1.0, None, None, forced[name])
        elif choice is None:
            x = torch.randn(shapes[name]).contiguous(memory_format=torch.channels_last)
            mt = m.to(memory_format=torch.channels_last)
            with torch.inference_mode():
                t_ms = _median_ms(lambda: mt(x), runs, warmup=1)
                c_ms = _median_ms(lambda: conv(x), runs, warmup=1)
            chosen = "conv" if c_ms <= margin * t_ms else "transposed"
            choice = _MEASURED[key] = LayerChoice(name, "transposed", desc, 1.0, round(t_ms, 3), round(c_ms, 3),
                                                  chosen)
        if choice.chosen == "conv":
            _set_submodule(model, name, conv)
        choices.append(LayerChoice(name, "transposed", desc, 1.0, choice.dense_ms, choice.sparse_ms, choice.chosen))
    return choices


# --------------------------------------------------------------------------------------
# Batch norm folded into the convolution before it
# --------------------------------------------------------------------------------------
def fold_batch_norms(model: nn.Module) -> tuple[nn.Module, int]:
    """A copy of ``model`` (eval) with every batch norm that directly follows a convolution or
    transposed convolution (its only user) folded into that layer's weight and bias.

    Returns:
        (the traced, folded module; how many batch norms were folded).  A model that cannot be
        traced comes back as it was, with 0.
    """
    import copy

    import torch.fx as fx

    model = copy.deepcopy(model).eval()
    try:
        gm = fx.symbolic_trace(model)
    except Exception as exc:  # noqa: BLE001 - fold what can be traced, leave the rest
        log.info("batch norms not folded: %s cannot be traced (%s)", type(model).__name__, exc)
        return model, 0
    mods = dict(gm.named_modules())
    calls: dict[str, int] = {}
    for n in gm.graph.nodes:
        if n.op == "call_module":
            calls[n.target] = calls.get(n.target, 0) + 1
    folded = 0
    for node in list(gm.graph.nodes):
        if node.op != "call_module" or not isinstance(mods[node.target], nn.BatchNorm2d):
            continue
        prev = node.args[0]
        if not (isinstance(prev, fx.Node) and prev.op == "call_module" and len(prev.users) == 1):
            continue
        conv = mods[prev.target]
        if not isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d)) or conv.groups != 1:
            continue
        bn = mods[node.target]
        # A module called from two places would be changed for both; batch statistics only
        # exist where the norm tracks them.
        if calls[prev.target] != 1 or calls[node.target] != 1 or bn.running_var is None:
            continue
        scale = (bn.weight if bn.affine else torch.ones_like(bn.running_var)) / torch.sqrt(bn.running_var + bn.eps)
        shift = (bn.bias if bn.affine else torch.zeros_like(bn.running_mean)) - bn.running_mean * scale
        with torch.no_grad():
            axis = 1 if isinstance(conv, nn.ConvTranspose2d) else 0
            shape = [1, 1, 1, 1]
            shape[axis] = -1
            conv.weight.mul_(scale.reshape(shape))
            b = conv.bias if conv.bias is not None else torch.zeros_like(scale)
            new_bias = b * scale + shift
            if conv.bias is None:
                conv.bias = nn.Parameter(new_bias)
            else:
                conv.bias.copy_(new_bias)
        node.replace_all_uses_with(prev)
        gm.graph.erase_node(node)
        folded += 1
    gm.graph.lint()
    gm.delete_all_unused_submodules()
    gm.recompile()
    # Keep what callers read off the model.
    for attr in ("config", "folded_from"):
        if hasattr(model, attr):
            setattr(gm, attr, getattr(model, attr))
    return gm, folded
