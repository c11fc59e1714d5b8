"""Run a command as it would run on an AVX2-only CPU: every library's SIMD dispatch capped at AVX2.

    python -m experiments.avx2_only --check
    python -m experiments.avx2_only [--quiet] -- python -m twin.trial --objects set1 --no-bf16

The twin's speed target is set on an AVX2-only 2-core EPYC (Zen 3, no AVX-512).  On a CPU with
AVX-512 the libraries pick wider code paths at run time, so a figure taken there is not a figure
of the AVX2 code.  Each library has its own switch; this sets all of them for the command
(x86-64-v3 in every library: AVX2, FMA, F16C, no AVX-512 and no AVX-VNNI):

* torch's own kernels: ``ATEN_CPU_CAPABILITY=avx2``; oneDNN ``ONEDNN_MAX_CPU_ISA=AVX2``;
  MKL ``MKL_ENABLE_INSTRUCTIONS=AVX2``;
* numpy: ``NPY_ENABLE_CPU_FEATURES`` (its dispatch targets up to AVX2); OpenBLAS
  ``OPENBLAS_CORETYPE=Haswell``;
* OpenCV: ``OPENCV_CPU_DISABLE`` for every dispatched feature above AVX2 it reports here, and
  its bundled Intel IPP ``OPENCV_IPP=avx2`` (resize, morphology, filters, colour conversion);
* glibc's string and memory functions: ``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX512F,...``.

MKL is capped but not read back (on an AMD CPU it names no path); OpenBLAS is read back where
numpy's own copy can be found.  The twin's own bf16 choice follows the cap
(``twin.perception.precision.bf16_available``: fp32), as it would on the AVX2-only CPU.  The sparse kernel is AVX2 code whatever the CPU; PyBullet picks no code path at run time.  What
cannot be capped is the CPU itself: its clock, caches and cores are what they are, so a figure
taken this way is the AVX2 code on this CPU, not on a Zen 3.

``--check`` starts a Python with these settings and reads back what each library says it uses,
printing one line each; exit code 0 when every one is at AVX2 or below, 1 when one is not (a
library whose switch this version ignores), 2 on bad usage, on a CPU without AVX2 or where the
check cannot be made (torch or numpy missing).  Running a command checks first (``--quiet``: no
lines unless a check fails) and then replaces this process by it, its exit code the command's
(127 where it cannot be started).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from typing import Optional

from twin.machine import cpu_flags

#: glibc's names of the CPU features above x86-64-v3 that its string functions dispatch on
GLIBC_OFF = ("AVX512F", "AVX512VL", "AVX512BW", "AVX512DQ", "AVX512CD", "AVX_VNNI")
#: numpy before 2.4 names features one by one; 2.4 and later by x86-64 level
NUMPY_FEATURES_OLD = "SSE SSE2 SSE3 SSSE3 SSE41 POPCNT SSE42 AVX F16C FMA3 AVX2"
NUMPY_FEATURES = "X86_V3"
#: OpenCV's names at or below AVX2 (the rest of what it dispatches on here is turned off)
OPENCV_UP_TO_AVX2 = {"SSE", "SSE2", "SSE3", "SSSE3", "SSE4.1", "POPCNT", "SSE4.2", "AVX", "FP16", "AVX2", "FMA3"}


#: the environment variables ``capped_env`` sets (a run's record keeps those it ran under)
SWITCHES = ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "MKL_ENABLE_INSTRUCTIONS", "OPENBLAS_CORETYPE",
            "NPY_ENABLE_CPU_FEATURES", "OPENCV_CPU_DISABLE", "OPENCV_IPP", "GLIBC_TUNABLES")
#: OpenBLAS's names of its AVX-512 kernels
OPENBLAS_AVX512 = ("SkylakeX", "Cooperlake", "SapphireRapids")


def _opencv_dispatched() -> list[str]:
    """The features OpenCV's build dispatches on at run time here (``*NAME`` in its line)."""
    try:
        import cv2
    except ImportError:
        return []
    # "*NAME?": dispatched on, but not on this CPU (or already disabled)
    return [f.lstrip("*") for f in cv2.getCPUFeaturesLine().split() if f.startswith("*") and not f.endswith("?")]


def _numpy_features() -> str:
    import numpy as np

    major, minor = (int(p) for p in np.__version__.split(".")[:2])
    return NUMPY_FEATURES if (major, minor) >= (2, 4) else NUMPY_FEATURES_OLD


def capped_env(env: Optional[dict] = None) -> dict:
    """``env`` (default: this process's) with every library's dispatch capped at AVX2."""
    env = dict(os.environ if env is None else env)
    env.update({"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2",
                "MKL_ENABLE_INSTRUCTIONS": "AVX2", "OPENBLAS_CORETYPE": "Haswell",
                "NPY_ENABLE_CPU_FEATURES": _numpy_features(), "OPENCV_IPP": "avx2"})
    above = [f for f in _opencv_dispatched() if f not in OPENCV_UP_TO_AVX2]
    if above:
        env["OPENCV_CPU_DISABLE"] = ",".join(above)
    env["GLIBC_TUNABLES"] = _with_hwcaps_off(env.get("GLIBC_TUNABLES", ""))
    return env


def _with_hwcaps_off(tunables: str) -> str:
    """``GLIBC_TUNABLES`` with ``GLIBC_OFF`` added to its ``glibc.cpu.hwcaps`` (one list: of two
    ``hwcaps`` entries glibc keeps the last)."""
    parts = [t for t in tunables.split(":") if t]
    hwcaps = [t for t in parts if t.startswith("glibc.cpu.hwcaps=")]
    given = [f for t in hwcaps for f in t.split("=", 1)[1].split(",") if f]
    off = given + [f"-{f}" for f in GLIBC_OFF if f"-{f}" not in given]
    return ":".join([t for t in parts if t not in hwcaps] + ["glibc.cpu.hwcaps=" + ",".join(off)])


# What the capped Python reports: one entry per library, (what it uses, at or below AVX2?).
_PROBE = r"""
import json, os, subprocess, sys
out = {}
import torch
cap = torch.backends.cpu.get_cpu_capability()
out["torch kernels"] = (cap, cap in ("DEFAULT", "AVX2", "NO AVX"))
r = subprocess.run([sys.executable, "-c", "import torch; m = torch.channels_last; "
                    "x = torch.rand(4, 32, 64, 64).contiguous(memory_format=m); "
                    "torch.nn.Conv2d(32, 32, 3).to(memory_format=m)(x)"], env=dict(os.environ, ONEDNN_VERBOSE="1"),
                   capture_output=True, text=True)
isa = next((l.split("isa:", 1)[1].strip() for l in r.stdout.splitlines() if ",isa:" in l), None)
out["oneDNN"] = (isa or f"not reported (exit {r.returncode})", isa is not None and isa.startswith("Intel AVX2")
                 and not any(s in isa for s in ("512", "AMX", "DL Boost")))
import numpy as np
try:
    from numpy._core._multiarray_umath import __cpu_dispatch__ as targets, __cpu_features__ as feats
except ImportError:
    from numpy.core._multiarray_umath import __cpu_dispatch__ as targets, __cpu_features__ as feats
used = [t for t in targets if feats.get(t)]
out["numpy"] = (" ".join(used) or "baseline only", not any("512" in t or t == "X86_V4" for t in used))
try:
    import cv2
    line = cv2.getCPUFeaturesLine()
    on = [f.lstrip("*") for f in line.split() if f.startswith("*") and not f.endswith("?")]
    out["OpenCV"] = (line, not any("512" in f or "VNNI" in f for f in on))
    ipp = cv2.ipp.getIppVersion() if cv2.ipp.useIPP() else "off"
    out["OpenCV IPP"] = (ipp, "512" not in ipp and "(k0)" not in ipp)
except ImportError:
    out["OpenCV"] = ("not installed", True)
import ctypes, glob
libs = glob.glob(os.path.join(os.path.dirname(np.__file__) + ".libs", "*openblas*.so*"))
core = None
for lib in libs:
    for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_",
                 "openblas_get_corename"):
        fn = getattr(ctypes.CDLL(lib), name, None)
        if fn is not None:
            fn.restype = ctypes.c_char_p
            core = fn().decode()
            break
out["OpenBLAS"] = (core or "not read back (no copy of its own in numpy)",
                   core is None or core not in OPENBLAS_AVX512)
ld = "/lib64/ld-linux-x86-64.so.2"
if os.path.exists(ld):
    r = subprocess.run([ld, "--list-diagnostics"], capture_output=True, text=True)
    dirs = dict(l.split("=", 1) for l in r.stdout.splitlines() if l.startswith("dl_hwcaps_subdirs"))
    names = dirs.get("dl_hwcaps_subdirs", "").strip('"').split(":")
    try:
        active = int(dirs.get("dl_hwcaps_subdirs_active", "0"), 16)
        on = [n for i, n in enumerate(names) if active >> i & 1]     # bit i: the i-th name
        out["glibc"] = ("hwcaps " + (":".join(on) or "none"), "x86-64-v4" not in on)
    except ValueError:
        out["glibc"] = ("hwcaps not reported", True)
print(json.dumps(out))
""".replace("OPENBLAS_AVX512", repr(OPENBLAS_AVX512))


class CheckError(RuntimeError):
    """The check could not be made (a library it reads, torch or numpy, is missing or failed)."""


def check(env: dict) -> dict[str, tuple[str, bool]]:
    """What each library reports in a Python started with ``env``: {library: (what, capped)}."""
    r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise CheckError(f"the check's Python failed (exit {r.returncode}): {r.stderr.strip()[-500:]}")
    return {k: (str(v[0]), bool(v[1])) for k, v in json.loads(r.stdout.strip().splitlines()[-1]).items()}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.avx2_only",
                                description="Run a command with every library's SIMD dispatch capped at AVX2.")
    p.add_argument("--check", action="store_true", help="only say what each library uses with the caps")
    p.add_argument("--quiet", action="store_true", help="say nothing unless a check fails")
    p.add_argument("command", nargs=argparse.REMAINDER, help="the command, after --")
    return p


def main(argv: Optional[list[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if args.check == bool(command):
        print("avx2_only: give a command after --, or --check alone", file=sys.stderr)
        return 2
    flags = cpu_flags()
    if flags and not {"avx2", "fma"} <= flags:
        print("avx2_only: this CPU has no AVX2/FMA: nothing to cap, and the AVX2 code cannot run here",
              file=sys.stderr)
        return 2
    try:
        env = capped_env()
        seen = check(env)
    except (ImportError, CheckError) as exc:
        print(f"avx2_only: cannot check the caps: {exc}", file=sys.stderr)
        return 2
    failed = [k for k, (_, ok) in seen.items() if not ok]
    if args.check or failed or not args.quiet:
        for k, (what, ok) in seen.items():
            print(f"avx2_only: {k:13s} {'ok ' if ok else 'NOT CAPPED'} {what}", file=sys.stderr)
    if failed:
        print(f"avx2_only: {', '.join(failed)} still above AVX2 with the caps set: its switch is not "
              "honoured by the installed version", file=sys.stderr)
        return 1
    if args.check:
        return 0
    sys.stdout.flush()
    try:
        os.execvpe(command[0], command, env)
    except OSError as exc:
        print(f"avx2_only: cannot run {command[0]!r}: {exc}", file=sys.stderr)
        return 127


if __name__ == "__main__":
    sys.exit(main())
