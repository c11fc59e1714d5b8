"""twin.bench: target checks judged in the precision they are defined for; what it times."""
import warnings

import pytest

from twin import bench
from twin.perception.precision import Precision

MS = {"grconvnet": 10.0, "ginnet": 8.0, "sparse-grconvnet": 4.0, "sparse-ginnet": 7.9}


def _fake_runs(monkeypatch, bf16):
    calls = []

    def inference(k, runs=30, bf16=True, **_):
        calls.append(("inference", k, runs, bf16))
        return {"fp32": dict(MS), **({"bf16": {n: v / 4 for n, v in MS.items()}} if bf16 else {})}

    def train_step(k, steps=6, bf16=True, **_):
        calls.append(("train", k, steps, bf16))
        return {n: 100 * v for n, v in MS.items()}

    def throughput(k, steps=3, crop=112, **_):
        calls.append(("throughput", k, steps, crop))
        full = {"side": 224, "step_ms": 4000.0, "cpu_ms_per_step": 7000.0}
        win = {"side": crop, "step_ms": 1000.0, "cpu_ms_per_step": 2000.0}
        for d in (full, win):
            d["images_per_s"] = 8000.0 / d["step_ms"]
        return {"model": "sparse-grconvnet", "k": k, "precision": "fp32", "batch_size": 8,
                "steps": steps, "full": full, "crop": win, "speedup": 4.0, "cpu_speedup": 3.5}

    monkeypatch.setattr(bench, "bench_inference", inference)
    monkeypatch.setattr(bench, "bench_train_step", train_step)
    monkeypatch.setattr(bench, "bench_train_throughput", throughput)
    monkeypatch.setattr(bench, "bf16_available",
                        lambda device="cpu": Precision(bf16, "test" if bf16 else "no AMX here"))
    return calls


def test_latency_target_is_judged_in_bf16(monkeypatch, capsys):
    calls = _fake_runs(monkeypatch, bf16=True)
    res = bench.run_bench(k=0.1, runs=30, train_steps=2)
    assert calls == [("inference", 0.1, 30, True), ("train", 0.1, 2, True),
                     ("throughput", 0.1, 3, 112)]
    c = res["checks"]["sparse_grconvnet_bf16_inference_ms"]
    assert c["value"] == MS["sparse-grconvnet"] / 4 and c["ok"] is True
    assert res["checks"]["sparse_dense_inference_ratio"]["ok"] is True


def test_without_bf16_the_latency_target_is_not_judged(monkeypatch, capsys):
    _fake_runs(monkeypatch, bf16=False)
    res = bench.run_bench(k=0.1, runs=30, train_steps=2)
    c = res["checks"]["sparse_grconvnet_bf16_inference_ms"]
    assert c["ok"] is None and c["precision"] == "fp32" and c["value"] == MS["sparse-grconvnet"]
    assert res["checks"]["sparse_dense_train_step_ratio"]["ok"] is True   # ratios still judged
    assert bench.main(["--runs", "30", "--train-steps", "2"]) == 0
    out = capsys.readouterr().out
    assert "not measured (no AMX here); fp32 4.000" in out and "MISS" not in out


@pytest.mark.slow
def test_test_time_averaging_is_timed_beside_the_plain_models():
    out = bench.bench_inference(0.1, runs=1, warmup=0, bf16=False, tta="rot2")
    assert set(out) == {"fp32"}
    variants = {"grconvnet:bn-unfolded", "ginnet:bn-unfolded", "sparse-grconvnet:dense-kernels",
                "sparse-ginnet:dense-kernels"}
    assert set(out["fp32"]) == set(MS) | variants | {"sparse-grconvnet+rot2", "sparse-ginnet+rot2"}
    assert all(v > 0 for v in out["fp32"].values())


def test_sections_select_what_runs_and_throughput_is_reported(monkeypatch, capsys):
    calls = _fake_runs(monkeypatch, bf16=False)
    res = bench.run_bench(k=0.1, sections=["train-throughput"], throughput_steps=2)
    assert calls == [("throughput", 0.1, 2, 112)]
    assert res["inference_ms"] == {} and res["train_step_ms"] == {}
    assert set(res["checks"]) == {"train_crop_images_per_s_ratio"}
    assert res["checks"]["train_crop_images_per_s_ratio"]["ok"] is True
    assert bench.main(["--sections", "train-throughput", "--json"]) == 0
    assert '"speedup": 4.0' in capsys.readouterr().out
    assert bench.main(["--sections", "inference,train-throughput"]) == 0
    out = capsys.readouterr().out
    assert "CPU " in out and "SIMD " in out and "2.00 images/s" in out and "4.00x (3.50x in CPU time)" in out
    assert "train_crop_images_per_s_ratio: 4.000 (target >= 3.0) ok" in out
    with pytest.raises(SystemExit):
        bench.main(["--sections", "everything"])


def test_training_throughput_times_both_ways():
    out = bench.bench_train_throughput(0.1, steps=1, warmup=0, crop=16, size=32)
    assert (out["full"]["side"], out["crop"]["side"]) == (32, 16)
    assert out["full"]["images_per_s"] > 0 and out["crop"]["images_per_s"] > 0
    assert out["speedup"] == pytest.approx(out["crop"]["images_per_s"] / out["full"]["images_per_s"])
    assert out["full"]["cpu_ms_per_step"] > 0 and out["cpu_speedup"] > 0


def test_compile_section_runs_only_when_asked(monkeypatch, capsys):
    calls = _fake_runs(monkeypatch, bf16=False)

    def compiled(k, runs=30, **_):
        calls.append(("compile", k, runs))
        return {"grconvnet": {"eager_ms": 100.0, "compiled_ms": 110.0, "ratio": 1.1, "compile_s": 50.0,
                              "max_abs_diff": 0.0},
                "sparse-grconvnet": {"error": "RuntimeError: no"}}

    monkeypatch.setattr(bench, "bench_compile", compiled)
    assert bench.run_bench(k=0.1, sections=["train-throughput"], throughput_steps=1)["compile"] is None
    assert ("compile", 0.1, 30) not in calls
    assert bench.main(["--sections", "compile"]) == 0
    out = capsys.readouterr().out
    assert "torch.compile grconvnet" in out and "(x1.10; compiling took 50 s" in out
    assert "sparse-grconvnet: does not compile (RuntimeError: no)" in out


@pytest.mark.slow
def test_compiled_models_give_the_eager_maps():
    """Each model that compiles gives the eager model's maps; where none compiles here (no C++
    compiler for inductor, ...) there is nothing to compare, and the test says why it skipped."""
    out = bench.bench_compile(0.1, runs=1, warmup=0)
    assert set(out) == {"grconvnet", "sparse-grconvnet"}
    compiled = {n: d for n, d in out.items() if "error" not in d}
    if not compiled:
        pytest.skip("nothing compiles here: " + "; ".join(f"{n}: {d['error']}" for n, d in out.items()))
    for name in set(out) - set(compiled):
        warnings.warn(f"{name} does not compile here ({out[name]['error']}): not compared")
    for name, d in compiled.items():
        assert d["max_abs_diff"] < 1e-4 and d["eager_ms"] > 0 and d["compiled_ms"] > 0, (name, d)
        assert d["compile_s"] > 0 and d["ratio"] == pytest.approx(d["compiled_ms"] / d["eager_ms"]), (name, d)


def test_the_paired_ratio_tells_not_slower_from_noise():
    """Run-by-run ratios spread around 1 give an interval that holds 1; ratios all above 1.02
    do not, and the check's verdict follows the interval's low end."""
    same = bench.paired_ratio([1.0 + 0.01 * ((i * 7) % 5 - 2) for i in range(30)], [1.0] * 30)
    assert same["runs"] == 30 and same["ci95_low"] <= 1.0 <= same["ci95_high"]
    slower = bench.paired_ratio([1.03 + 0.001 * i for i in range(30)], [1.0] * 30)
    assert slower["ci95_low"] > 1.02 and slower["median"] == pytest.approx(1.0445)
    assert bench.paired_ratio([2.0, 1.0], [1.0, 1.0]) == {"median": 1.5, "ci95_low": 1.0, "ci95_high": 2.0, "runs": 2}


def test_interleaving_rotates_the_order():
    seen = []
    fns = {n: (lambda n=n: seen.append(n)) for n in "abc"}
    bench._interleaved_times(fns, warmup=0, runs=3)
    assert seen == list("abc" "bca" "cab")
