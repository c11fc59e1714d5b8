"""``experiments.avx2_only``: the caps take effect in a command it runs, and its check tells."""
import os
import subprocess
import sys

import pytest

from experiments import avx2_only

pytestmark = pytest.mark.skipif(not {"avx2", "fma"} <= avx2_only.cpu_flags(), reason="this CPU has no AVX2/FMA")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_capped_environment_sets_every_librarys_switch():
    env = avx2_only.capped_env({"GLIBC_TUNABLES": "glibc.malloc.check=0"})   # from an environment of one variable
    assert env["ATEN_CPU_CAPABILITY"] == "avx2" and env["ONEDNN_MAX_CPU_ISA"] == "AVX2"
    assert env["MKL_ENABLE_INSTRUCTIONS"] == "AVX2" and env["OPENBLAS_CORETYPE"] == "Haswell"
    assert env["NPY_ENABLE_CPU_FEATURES"] in (avx2_only.NUMPY_FEATURES, avx2_only.NUMPY_FEATURES_OLD)
    assert env["OPENCV_IPP"] == "avx2"
    assert env["GLIBC_TUNABLES"] == "glibc.malloc.check=0:glibc.cpu.hwcaps=-AVX512F,-AVX512VL,-AVX512BW," \
                                    "-AVX512DQ,-AVX512CD,-AVX_VNNI"
    for feature in env.get("OPENCV_CPU_DISABLE", "").split(","):
        assert feature not in avx2_only.OPENCV_UP_TO_AVX2 and not feature.endswith("?")
    # what a run's record keeps (experiments.quickstart_speed) is every variable it sets
    assert set(env) <= set(avx2_only.SWITCHES)
    assert set(avx2_only.SWITCHES) - {"OPENCV_CPU_DISABLE"} <= set(env)   # OpenCV's: where it dispatches above AVX2


def test_a_users_own_hwcaps_are_kept_in_the_one_list():
    merged = avx2_only._with_hwcaps_off("glibc.cpu.hwcaps=-AVX2,-AVX512F:glibc.malloc.check=0")
    assert merged == "glibc.malloc.check=0:glibc.cpu.hwcaps=-AVX2,-AVX512F,-AVX512VL,-AVX512BW,-AVX512DQ," \
                     "-AVX512CD,-AVX_VNNI"
    assert avx2_only._with_hwcaps_off("").startswith("glibc.cpu.hwcaps=-AVX512F")


def test_every_library_reports_avx2_or_below_with_the_caps_and_is_told_without():
    capped = avx2_only.check(avx2_only.capped_env())
    assert set(capped) >= {"torch kernels", "oneDNN", "numpy", "OpenCV", "OpenCV IPP", "OpenBLAS"}
    assert all(ok for _, ok in capped.values()), capped
    assert capped["torch kernels"][0] == "AVX2" and capped["oneDNN"][0] == "Intel AVX2"
    # without the caps, every library that picks AVX-512 code on this CPU is told
    if "avx512f" not in avx2_only.cpu_flags():
        return
    env = {k: v for k, v in os.environ.items() if k not in avx2_only.SWITCHES}
    free = avx2_only.check(env)
    for library in ("torch kernels", "oneDNN", "numpy", "OpenCV IPP", "glibc"):
        if library in free:
            assert free[library][1] is False, (library, free[library])


def test_a_command_runs_with_the_caps_and_keeps_its_exit_code():
    code = ("import os, sys, torch; from twin.perception.precision import bf16_available; "
            "print(torch.backends.cpu.get_cpu_capability(), os.environ['OPENCV_IPP'], bf16_available().bf16); "
            "sys.exit(3)")
    r = subprocess.run([sys.executable, "-m", "experiments.avx2_only", "--quiet", "--", sys.executable, "-c", code],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 3, r.stderr
    assert r.stdout.split() == ["AVX2", "avx2", "False"]       # and the twin picks fp32, as on an AVX2-only CPU
    assert "avx2_only:" not in r.stderr


def test_bad_usage_and_a_command_that_is_not_there():
    assert avx2_only.main([]) == 2
    assert avx2_only.main(["--check", "--", "true"]) == 2
    r = subprocess.run([sys.executable, "-m", "experiments.avx2_only", "--quiet", "--", "no-such-command-here"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 127 and "cannot run 'no-such-command-here'" in r.stderr
