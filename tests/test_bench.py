"""twin.bench: target checks judged in the precision they are defined for; what it times."""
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

    monkeypatch.setattr(bench, "bench_inference", inference)
    monkeypatch.setattr(bench, "bench_train_step", train_step)
    monkeypatch.setattr(bench, "bf16_available",
                        lambda device="cpu": Precision(bf16, "test" if bf16 else "no AMX here"))
    return calls


def test_latency_target_is_judged_in_bf16(monkeypatch, capsys):
    calls = _fake_runs(monkeypatch, bf16=True)
    res = bench.run_bench(k=0.1, runs=30, train_steps=2)
    assert calls == [("inference", 0.1, 30, True), ("train", 0.1, 2, True)]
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
