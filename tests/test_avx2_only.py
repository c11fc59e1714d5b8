"""``experiments.avx2_only``: the caps take effect in a command it runs, and its check tells."""
import os
import subprocess
import sys

import pytest

from experiments import avx2_only

pytestmark = pytest.mark.skipif(not {"avx2", "fma"} <= avx2_only.cpu_flags(), reason="this CPU has no AVX2/FMA")


def test_the_capped_environment_sets_every_librarys_switch():
    env = avx2_only.capped_env({"GLIBC_TUNABLES": "glibc.malloc.check=0"})   # from an environment of one variable
    assert env["ATEN_CPU_CAPABILITY"] == "avx2" and env["ONEDNN_MAX_CPU_ISA"] == "AVX2"
    assert env["MKL_ENABLE_INSTRUCTIONS"] == "AVX2" and env["OPENBLAS_CORETYPE"] == "Haswell"
    assert env["NPY_ENABLE_CPU_FEATURES"] in (avx2_only.NUMPY_FEATURES, avx2_only.NUMPY_FEATURES_OLD)
    # a tunable already set is kept, the hwcaps added after it
    assert env["GLIBC_TUNABLES"].startswith("glibc.malloc.check=0:glibc.cpu.hwcaps=-AVX512F")
    for feature in env.get("OPENCV_CPU_DISABLE", "").split(","):
        assert feature not in avx2_only.OPENCV_UP_TO_AVX2
    # what a run's record keeps (experiments.quickstart_speed) is every variable it sets
    assert set(env) <= set(avx2_only.SWITCHES)
    assert set(avx2_only.SWITCHES) - {"OPENCV_CPU_DISABLE"} <= set(env)   # OpenCV's: where it dispatches above AVX2


def test_every_library_reports_avx2_or_below_with_the_caps():
    seen = avx2_only.check(avx2_only.capped_env())
    assert set(seen) >= {"torch kernels", "oneDNN", "numpy", "OpenCV"}
    assert all(ok for _, ok in seen.values()), seen
    assert seen["torch kernels"][0] == "AVX2"


def test_the_check_tells_a_library_left_uncapped():
    import torch

    if torch.backends.cpu.get_cpu_capability() != "AVX512":
        pytest.skip("torch picks no AVX-512 kernels on this CPU: nothing to leave uncapped")
    env = avx2_only.capped_env()
    env.pop("ATEN_CPU_CAPABILITY")
    seen = avx2_only.check(env)
    assert seen["torch kernels"] == ("AVX512", False)
    assert all(ok for k, (_, ok) in seen.items() if k != "torch kernels")


def test_a_command_runs_with_the_caps_and_keeps_its_exit_code():
    code = ("import os, sys, torch; print(torch.backends.cpu.get_cpu_capability(), "
            "os.environ['ATEN_CPU_CAPABILITY']); sys.exit(3)")
    r = subprocess.run([sys.executable, "-m", "experiments.avx2_only", "--quiet", "--", sys.executable, "-c", code],
                       capture_output=True, text=True, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert r.returncode == 3, r.stderr
    assert r.stdout.split() == ["AVX2", "avx2"]
    assert r.stderr == ""


def test_no_command_is_refused():
    assert avx2_only.main([]) == 2
