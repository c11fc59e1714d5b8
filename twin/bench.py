"""Speed of the grasp networks on this machine: inference latency and training-step time.

    python -m twin.bench --json

Inference: batch 1, 4 x 224 x 224, ``torch.inference_mode``, median of ``--runs`` (>= 30) after
warm-up, in fp32 and bf16 autocast, of what deployment runs (``inference_model``): grconvnet and
ginnet dense (batch norms folded), and the sparse ones folded, on the sparse kernel where it is
faster per layer; beside them, for the figures of each step, the dense models with their batch
norms unfolded (":bn-unfolded") and the sparse ones on the dense kernels (":dense-kernels"). Training: batch 8, forward + backward + Adam step, bf16 autocast (fp32 where
bf16 is not useful), dense vs Edge-PopUp. Dense and sparse runs are interleaved (the order
rotated run by run) so that load from other processes on a shared machine falls on both alike,
and the sparse/dense ratios come from the same run; for inference also run by run, with a 95 %
interval of their median (``sparse_dense_paired``): Sparse-GINNet's "never slower" is judged by
that interval's low end, since at K = 50 % every layer may run dense and the two be one
computation. Training throughput: images per second of Sparse-GRConvNet training steps (batch 8,
fp32) on whole 224 x 224 inputs and on the native-scale windows of ``twin.train --train-crop``
(112 x 112 by default), interleaved in the same way. Compile: the two GR-ConvNets as inference
runs them, eager against ``torch.compile`` (inductor), fp32, with the time the compilation takes;
the detector stays eager unless the compiled model is faster. ``--sections`` runs a selection.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from dataclasses import asdict
from typing import Callable, Dict, List, Optional

import torch

from twin import machine, nets
from twin.nets import sparse_kernel
from twin.nets.tta import TTA_MODES, with_tta
from twin.perception.precision import autocast, bf16_available, inference_model

# Targets this project holds itself to on the 2-core AMX-BF16 development machine.
TARGETS = {
    "sparse_grconvnet_bf16_inference_ms": 25.0,
    "sparse_dense_inference_ratio": 1.05,
    "sparse_dense_train_step_ratio": 1.2,
    # Sparse-GRConvNet K = 10 % against dense GR-ConvNet, fp32, batch 1, on an AVX2 CPU.
    "sparse_grconvnet_fp32_ratio": 0.5,
    # Sparse-GINNet K = 50 % against dense GI-NNet: never slower.
    "sparse_ginnet_ratio": 1.0,
    # Training images/s on 112 x 112 windows against whole 224 x 224 inputs, fp32: at least 3x.
    "train_crop_images_per_s_ratio": 3.0,
}

#: K of the sparse GI-NNet timed by default: the shipped model's.
GINNET_K = 0.5
#: Side of the training windows (``twin.train --train-crop``) timed against whole inputs.
TRAIN_CROP = 112
#: What ``--sections`` selects from, in the order they run.
SECTIONS = ("inference", "train-step", "train-throughput", "compile")
#: The sections run when ``--sections`` is not given (compiling takes a minute or two).
DEFAULT_SECTIONS = ("inference", "train-step", "train-throughput")


def _median_ms(times: List[float]) -> float:
    return 1000.0 * statistics.median(times)


def _interleaved(fns: Dict[str, Callable[[], None]], warmup: int, runs: int,
                 clock: Callable[[], float] = time.perf_counter) -> Dict[str, float]:
    """Median time (ms, of ``clock``: wall time by default) of each function, the functions
    called in turn run after run."""
    return {n: _median_ms(t) for n, t in _interleaved_times(fns, warmup, runs, (clock,))[0].items()}


def _interleaved_times(fns: Dict[str, Callable[[], None]], warmup: int, runs: int,
                       clocks=(time.perf_counter,)) -> List[Dict[str, List[float]]]:
    """Per clock, {function name: its times in seconds}, the functions called in turn, the
    order rotated by one each run (no function always runs right after the same one: caches
    and clocks favour none)."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: List[Dict[str, List[float]]] = [{n: [] for n in fns} for _ in clocks]
    names = list(fns)
    for r in range(runs):
        for n in names[r % len(names):] + names[:r % len(names)]:
            fn = fns[n]
            t0 = [c() for c in clocks]
            fn()
            for i, c in enumerate(clocks):
                times[i][n].append(c() - t0[i])
    return times


def paired_ratio(a: List[float], b: List[float]) -> Dict[str, float]:
    """The run-by-run ratios ``a[i] / b[i]`` of two interleaved timings: their median and a
    95 % interval of that median (order statistics of the binomial, as a sign test has it), so
    that "not slower" can be told from noise.  Fewer than 6 runs give the extremes."""
    r = sorted(x / y for x, y in zip(a, b))
    n = len(r)
    half = 0.98 * n ** 0.5                   # 1.96 sqrt(n) / 2
    lo, hi = max(0, int(n / 2 - half)), min(n - 1, int(math.ceil(n / 2 + half)) - 1)
    return {"median": statistics.median(r), "ci95_low": r[lo], "ci95_high": r[hi], "runs": n}


def bench_inference(k: float, runs: int = 30, warmup: int = 10, bf16: bool = True,
                    seed: int = 0, tta: Optional[str] = None, ginnet_k: float = GINNET_K,
                    layers: Optional[Dict[str, list]] = None,
                    pairs: Optional[Dict[str, Dict[str, dict]]] = None) -> Dict[str, Dict[str, float]]:
    """Median batch-1 latency (ms) of the models as inference runs them (``inference_model``).

    Sparse-GRConvNet has ``k``, Sparse-GINNet ``ginnet_k``.  Besides the four models, the
    variants ":bn-unfolded" (dense, batch norms as trained) and ":dense-kernels" (sparse, folded,
    on the dense kernels).  With ``tta`` (a mode of ``twin.nets.tta`` other than "none") the two
    sparse models are also timed with that test-time averaging, as "<name>+<mode>".  ``layers``,
    when given, receives each sparse model's per-layer kernel choice; ``pairs``, per precision
    and architecture, the run-by-run sparse/dense ratio (``paired_ratio``).

    Returns: {precision: {model name: ms}} for 'fp32' and, when ``bf16``, 'bf16'.
    """
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(1, 4, 224, 224, generator=g)
    models = {}
    for name in nets.MODEL_NAMES:
        kk = (k if "grconvnet" in name else ginnet_k) if name.startswith("sparse-") else None
        m = nets.build(name, k=kk, seed=seed)
        if name.startswith("sparse-"):
            models[name] = inference_model(m)
            models[f"{name}:dense-kernels"] = inference_model(m, sparse_kernel=False)
            if layers is not None:
                layers[name] = [asdict(c) for c in models[name].sparse_choices + models[name].transposed_choices]
        else:
            models[name] = inference_model(m)
            models[f"{name}:bn-unfolded"] = m.eval().to(memory_format=torch.channels_last)
            if layers is not None:
                layers[name] = [asdict(c) for c in models[name].transposed_choices]
    if tta and tta != "none":
        for name in [n for n in models if n.startswith("sparse-") and ":" not in n]:
            models[f"{name}+{tta}"] = with_tta(models[name], tta)
    x_cl = x.contiguous(memory_format=torch.channels_last)
    out: Dict[str, Dict[str, float]] = {}
    for prec in (["fp32", "bf16"] if bf16 else ["fp32"]):
        fns = {}
        for name, m in models.items():
            # Every model gets its input channels-last, as the detector feeds it.
            xi = x_cl

            def fn(m=m, prec=prec, xi=xi):
                with torch.inference_mode(), autocast("cpu", prec == "bf16"):
                    m(xi)
            fns[name] = fn
        (times,) = _interleaved_times(fns, warmup, runs)
        out[prec] = {n: _median_ms(t) for n, t in times.items()}
        if pairs is not None:
            pairs[prec] = {arch: paired_ratio(times[f"sparse-{arch}"], times[arch])
                           for arch in ("grconvnet", "ginnet") if arch in times and f"sparse-{arch}" in times}
    return out


def bench_train_step(k: float, steps: int = 6, warmup: int = 2, bf16: bool = True,
                     batch_size: int = 8, seed: int = 0,
                     archs=("grconvnet", "ginnet")) -> Dict[str, float]:
    """Median time (ms) of one training step (forward, backward, Adam step) at ``batch_size``.

    Returns: {model name: ms} for each arch and its 'sparse-' version.
    """
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(batch_size, 4, 224, 224, generator=g).contiguous(
        memory_format=torch.channels_last)
    y = torch.rand(batch_size, 4, 224, 224, generator=g)
    fns = {}
    for arch in archs:
        for name in (arch, "sparse-" + arch):
            m = nets.build(name, k=k if name.startswith("sparse-") else None, seed=seed)
            m = m.train().to(memory_format=torch.channels_last)
            opt = torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=1e-3)

            def step(m=m, opt=opt):
                with autocast("cpu", bf16):
                    pred = m(x)
                loss, _ = m.compute_loss(pred, y)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            fns[name] = step
    return _interleaved(fns, warmup, steps)


def bench_train_throughput(k: float, steps: int = 3, warmup: int = 1, batch_size: int = 8,
                           crop: int = TRAIN_CROP, size: int = 224, seed: int = 0) -> dict:
    """Training images per second of Sparse-GRConvNet (K = ``k``), fp32, channels-last, as
    ``twin.train`` runs its steps (forward, backward, its Adam step; no data loading): on whole
    ``size`` x ``size`` inputs and on ``crop`` x ``crop`` native-scale windows, interleaved.

    Besides the wall time, the process's CPU time per step: on a machine shared with other jobs
    it varies less than the wall time, and its ratio says what the windows save in work.

    Returns: {"model", "k", "precision", "batch_size", "steps", "full": {"side", "step_ms",
    "images_per_s", "cpu_ms_per_step"}, "crop": {the same}, "speedup": crop images/s over full
    images/s (wall time), "cpu_speedup": the same in CPU time}.
    """
    from twin.train import make_optimizer

    g = torch.Generator().manual_seed(seed)
    fns = {}
    for way, side in (("full", size), ("crop", crop)):
        x = torch.randn(batch_size, 4, side, side, generator=g).contiguous(
            memory_format=torch.channels_last)
        y = torch.rand(batch_size, 4, side, side, generator=g)
        m = nets.build("sparse-grconvnet", k=k, seed=seed).train().to(
            memory_format=torch.channels_last)
        opt = make_optimizer(m, "adam", lr=1e-3)

        def step(m=m, opt=opt, x=x, y=y):
            loss, _ = m.compute_loss(m(x), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        fns[way] = step
    wall, cpu = _interleaved_times(fns, warmup, steps, (time.perf_counter, time.process_time))
    out = {"model": "sparse-grconvnet", "k": k, "precision": "fp32", "batch_size": batch_size,
           "steps": steps}
    for way, side in (("full", size), ("crop", crop)):
        ms = _median_ms(wall[way])
        out[way] = {"side": side, "step_ms": ms, "images_per_s": 1000.0 * batch_size / ms,
                    "cpu_ms_per_step": _median_ms(cpu[way])}
    out["speedup"] = out["crop"]["images_per_s"] / out["full"]["images_per_s"]
    out["cpu_speedup"] = out["full"]["cpu_ms_per_step"] / out["crop"]["cpu_ms_per_step"]
    return out


def bench_compile(k: float, runs: int = 30, warmup: int = 5, seed: int = 0) -> dict:
    """GR-ConvNet and Sparse-GRConvNet (K = ``k``) as inference runs them (``inference_model``),
    eager and through ``torch.compile`` (inductor), fp32, batch 1, 224 x 224, interleaved.

    Returns: {model name: {"eager_ms", "compiled_ms", "ratio" (compiled / eager), "compile_s"
    (the first call, which compiles), "max_abs_diff" (compiled against eager maps)}, or
    {"error": why} for a model that does not compile}.
    """
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(1, 4, 224, 224, generator=g)
    out: Dict[str, dict] = {}
    for name in ("grconvnet", "sparse-grconvnet"):
        m = inference_model(nets.build(name, k=k if name.startswith("sparse-") else None, seed=seed))
        sparse = any(c.chosen == "sparse" for c in getattr(m, "sparse_choices", []))
        xi = x if sparse else x.contiguous(memory_format=torch.channels_last)
        t0 = time.perf_counter()
        try:
            mc = torch.compile(m)
            with torch.inference_mode():
                got = mc(xi)
        except Exception as exc:   # noqa: BLE001 - a backend that cannot compile is a result
            out[name] = {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"}
            continue
        compile_s = time.perf_counter() - t0
        with torch.inference_mode():
            ref = m(xi)
        diff = max(float((a - b).abs().max()) for a, b in zip(ref, got))

        def call(mm, xi=xi):
            def fn():
                with torch.inference_mode():
                    mm(xi)
            return fn
        t = _interleaved({"eager": call(m), "compiled": call(mc)}, warmup, runs)
        out[name] = {"eager_ms": t["eager"], "compiled_ms": t["compiled"],
                     "ratio": t["compiled"] / t["eager"], "compile_s": compile_s, "max_abs_diff": diff}
    return out


def run_bench(k: float = 0.1, runs: int = 30, train_steps: int = 6,
              threads: Optional[int] = None, tta: Optional[str] = None, ginnet_k: float = GINNET_K,
              sections=DEFAULT_SECTIONS, throughput_steps: int = 3, train_crop: int = TRAIN_CROP) -> dict:
    """Run the benchmarks of ``sections`` (of ``SECTIONS``) and compute the sparse/dense ratios
    and the target checks of those that ran."""
    if threads:
        torch.set_num_threads(threads)
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"unknown bench section(s) {sorted(unknown)}; choose from {SECTIONS}")
    prec = bf16_available("cpu")
    layers: Dict[str, list] = {}
    inf: Dict[str, Dict[str, float]] = {}
    pairs: Dict[str, Dict[str, dict]] = {}
    train: Dict[str, float] = {}
    if "inference" in sections:
        inf = bench_inference(k, runs=runs, bf16=prec.bf16, tta=tta, ginnet_k=ginnet_k,
                              layers=layers, pairs=pairs)
    if "train-step" in sections:
        train = bench_train_step(k, steps=train_steps, bf16=prec.bf16)
    throughput = (bench_train_throughput(k, steps=throughput_steps, crop=train_crop)
                  if "train-throughput" in sections else None)
    compiled = bench_compile(k, runs=runs) if "compile" in sections else None
    p = "bf16" if prec.bf16 else "fp32"
    ratios = {
        f"inference_{pr}_{arch}": inf[pr][f"sparse-{arch}"] / inf[pr][arch]
        for pr in inf for arch in ("grconvnet", "ginnet")
    }
    ratios.update({f"train_step_{arch}": train[f"sparse-{arch}"] / train[arch]
                   for arch in ("grconvnet", "ginnet") if train})
    # What each inference step gains, where the variants were timed.
    for pr, d in inf.items():
        for arch in ("grconvnet", "ginnet"):
            if f"sparse-{arch}:dense-kernels" in d:
                ratios[f"sparse_kernel_vs_dense_kernels_{pr}_{arch}"] = (
                    d[f"sparse-{arch}"] / d[f"sparse-{arch}:dense-kernels"])
            if f"{arch}:bn-unfolded" in d:
                ratios[f"bn_folded_vs_unfolded_{pr}_{arch}"] = d[arch] / d[f"{arch}:bn-unfolded"]
    checks = {}
    if inf:
        checks["sparse_grconvnet_bf16_inference_ms"] = {
            "value": inf[p]["sparse-grconvnet"],
            "target": TARGETS["sparse_grconvnet_bf16_inference_ms"]}
        checks["sparse_dense_inference_ratio"] = {
            "value": max(ratios[f"inference_{p}_grconvnet"], ratios[f"inference_{p}_ginnet"]),
            "target": TARGETS["sparse_dense_inference_ratio"]}
    if train:
        checks["sparse_dense_train_step_ratio"] = {
            "value": max(ratios["train_step_grconvnet"], ratios["train_step_ginnet"]),
            "target": TARGETS["sparse_dense_train_step_ratio"]}
    fastest = "bf16" if prec.bf16 else "fp32"
    if inf:
        checks["sparse_grconvnet_fp32_ratio"] = {
            "value": ratios["inference_fp32_grconvnet"],
            "target": TARGETS["sparse_grconvnet_fp32_ratio"], "k": k}
        checks["sparse_ginnet_ratio"] = {"value": ratios[f"inference_{fastest}_ginnet"],
                                         "target": TARGETS["sparse_ginnet_ratio"], "k": ginnet_k,
                                         "precision": fastest}
        paired = pairs.get(fastest, {}).get("ginnet")
        if paired is not None:
            # "Never slower": not measurably slower, i.e. the run-by-run ratio's 95 % interval
            # reaches down to 1 (where every layer runs dense the two are the same computation).
            checks["sparse_ginnet_ratio"].update(paired_ci95=[round(paired["ci95_low"], 4),
                                                              round(paired["ci95_high"], 4)])
    for c in checks.values():
        c["ok"] = (c["paired_ci95"][0] if "paired_ci95" in c else c["value"]) <= c["target"]
    if throughput is not None:
        # A floor, not a ceiling: the windows must give at least this many times the images/s.
        checks["train_crop_images_per_s_ratio"] = {
            "value": throughput["speedup"], "target": TARGETS["train_crop_images_per_s_ratio"],
            "crop": train_crop, "ok": throughput["speedup"] >= TARGETS["train_crop_images_per_s_ratio"]}
    if inf and not prec.bf16:
        # The latency target is a bf16 one: an fp32 figure is reported, not judged against it.
        c = checks["sparse_grconvnet_bf16_inference_ms"]
        c.update(ok=None, precision="fp32", note=prec.reason)
    return {
        "machine": {"cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                    "torch": torch.__version__, "platform": platform.platform(),
                    "cpu_model": cpu_model(), "simd": sparse_kernel.cpu_simd(),
                    "sparse_kernel": sparse_kernel.kernel().reason, "precision": asdict(prec)},
        "k": k,
        "ginnet_k": ginnet_k,
        "layers": layers,
        "inference_ms": inf,
        "inference_runs": runs,
        "train_step_ms": {"precision": p, "batch_size": 8, "steps": train_steps, **train}
        if train else {},
        "train_throughput": throughput,
        "compile": compiled,
        "sparse_dense_ratios": ratios,
        "sparse_dense_paired": pairs,
        "checks": checks,
    }


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or the platform's processor string."""
    return machine.cpu_model(platform.processor() or "unknown")


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``python -m twin.bench``."""
    ap = argparse.ArgumentParser(prog="python -m twin.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--k", type=float, default=0.1, help="K of Sparse-GRConvNet (default 0.1)")
    ap.add_argument("--ginnet-k", type=float, default=GINNET_K,
                    help=f"K of Sparse-GINNet (default {GINNET_K}, the shipped model's)")
    ap.add_argument("--runs", type=int, default=30, help="timed inference runs (>= 30)")
    ap.add_argument("--train-steps", type=int, default=6, help="timed training steps")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--tta", choices=list(TTA_MODES), default=None,
                    help="also time the sparse models with this test-time averaging mode")
    ap.add_argument("--sections", default=",".join(DEFAULT_SECTIONS), metavar="LIST",
                    help=f"comma-separated sections to run, of {', '.join(SECTIONS)} "
                         f"(default: {','.join(DEFAULT_SECTIONS)})")
    ap.add_argument("--throughput-steps", type=int, default=3,
                    help="timed training steps per way in train-throughput (after 1 warm-up)")
    ap.add_argument("--train-crop", type=int, default=TRAIN_CROP,
                    help=f"window side timed against whole inputs (default {TRAIN_CROP})")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.runs < 30:
        build_parser().error("--runs must be at least 30")
    if args.threads is not None and args.threads < 1:
        build_parser().error(f"--threads must be >= 1, got {args.threads}")
    try:
        nets.check_k(args.k)
        nets.check_k(args.ginnet_k)
    except ValueError as e:
        build_parser().error(str(e))
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    if not sections or set(sections) - set(SECTIONS):
        build_parser().error(f"--sections takes a comma-separated list of {', '.join(SECTIONS)}; "
                             f"got {args.sections!r}")
    if args.throughput_steps < 1:
        build_parser().error(f"--throughput-steps must be >= 1, got {args.throughput_steps}")
    if not 8 <= args.train_crop <= 224 or args.train_crop % 4:
        build_parser().error(f"--train-crop must be a multiple of 4 in [8, 224], got {args.train_crop}")
    result = run_bench(k=args.k, runs=args.runs, train_steps=args.train_steps,
                       threads=args.threads, tta=args.tta, ginnet_k=args.ginnet_k,
                       sections=sections, throughput_steps=args.throughput_steps,
                       train_crop=args.train_crop)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        m = result["machine"]
        print(f"CPU {m['cpu_model']}, SIMD {m['simd']}, {m['torch_threads']} threads; {m['sparse_kernel']}")
        for name, rows in result["layers"].items():
            print(f"{name}: per-layer kernel (ms "
                  f"{'dense / sparse; a transposed layer left dense: ' if name.startswith('sparse') else ''}"
                  "transposed / as convolution)")
            for c in rows:
                sp = "-" if c["sparse_ms"] is None else f"{c['sparse_ms']:.2f}"
                print(f"  {c['name']:14s} {c['shape']:26s} density {c['density']:.2f}  "
                      f"{c['dense_ms']:7.2f} / {sp:>7s}  {c['chosen']}")
        for prec, d in result["inference_ms"].items():
            for name, ms in d.items():
                print(f"inference {prec:4s} {name:23s} {ms:8.1f} ms")
        for name, ms in result["train_step_ms"].items():
            if name.startswith(("grconvnet", "ginnet", "sparse-")):
                print(f"train step {name:18s} {ms:8.1f} ms")
        tp = result["train_throughput"]
        if tp is not None:
            for way, what in (("full", "whole inputs"), ("crop", "windows")):
                d = tp[way]
                print(f"train throughput {tp['model']} k={tp['k']} {tp['precision']} batch "
                      f"{tp['batch_size']}, {d['side']} x {d['side']} {what}: "
                      f"{d['images_per_s']:6.2f} images/s ({d['step_ms']:8.1f} ms/step, "
                      f"{d['cpu_ms_per_step']:8.1f} ms CPU time)")
            print(f"train throughput windows / whole inputs: {tp['speedup']:.2f}x "
                  f"({tp['cpu_speedup']:.2f}x in CPU time)")
        for name, d in (result["compile"] or {}).items():
            if "error" in d:
                print(f"torch.compile {name}: does not compile ({d['error']})")
            else:
                print(f"torch.compile {name:16s} fp32: eager {d['eager_ms']:7.1f} ms, compiled "
                      f"{d['compiled_ms']:7.1f} ms (x{d['ratio']:.2f}; compiling took {d['compile_s']:.0f} s, "
                      f"max abs diff {d['max_abs_diff']:.1e})")
        for n, c in result["checks"].items():
            if c["ok"] is None:
                print(f"{n}: not measured ({c['note']}); fp32 {c['value']:.3f} "
                      f"(the target, <= {c['target']}, is for bf16)")
                continue
            sense = ">=" if n == "train_crop_images_per_s_ratio" else "<="
            ci = (f"; run by run {c['paired_ci95'][0]:.3f}-{c['paired_ci95'][1]:.3f} (95 %), "
                  f"judged by its low end" if "paired_ci95" in c else "")
            print(f"{n}: {c['value']:.3f} (target {sense} {c['target']}{ci}) {'ok' if c['ok'] else 'MISS'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
