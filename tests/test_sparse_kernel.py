"""The sparse inference kernel: the same convolutions as the dense layers, on kept weights only."""
import json

import pytest
import torch
from torch import nn

from twin import nets
from twin.nets import sparse_kernel as sk
from twin.perception.decode import decode
from twin.perception.precision import inference_model

needs_kernel = pytest.mark.skipif(not sk.kernel().available, reason=f"no sparse kernel: {sk.kernel().reason}")


def _masked(layer: nn.Module, density: float, gen: torch.Generator) -> nn.Module:
    with torch.no_grad():
        layer.weight.mul_((torch.rand(layer.weight.shape, generator=gen) < density).float())
        if layer.bias is not None:
            layer.bias.normal_(generator=gen)
    return layer.eval()


LAYERS = [
    lambda: nn.Conv2d(4, 32, 9, 1, 4),                                   # conv1
    lambda: nn.Conv2d(32, 64, 4, 2, 1),                                  # stride 2
    lambda: nn.Conv2d(128, 128, 3, 1, 1),                                # residual
    lambda: nn.Conv2d(5, 7, (3, 5), (2, 1), (1, 2)),                     # rectangular, mixed strides
    lambda: nn.Conv2d(3, 6, 1, bias=False),                              # 1x1, no bias
    lambda: nn.Conv2d(6, 4, 3, 3, 0),                                    # stride 3
    lambda: nn.Conv2d(32, 1, 2),                                         # a head
    lambda: nn.ConvTranspose2d(128, 64, 4, 2, 1, output_padding=1),      # conv4
    lambda: nn.ConvTranspose2d(64, 32, 4, 2, 2, output_padding=1),       # conv5
    lambda: nn.ConvTranspose2d(32, 32, 9, 1, 4),                         # conv6
    lambda: nn.ConvTranspose2d(6, 5, 3, 2, 0, bias=False),               # no padding, odd kernel
    lambda: nn.ConvTranspose2d(4, 3, (2, 3), (3, 2), (0, 1)),            # kernel smaller than stride
]


@needs_kernel
@pytest.mark.parametrize("i", range(len(LAYERS)))
@pytest.mark.parametrize("density", [0.0, 0.1, 0.5])
def test_kernel_matches_the_dense_layer(i, density):
    gen = torch.Generator().manual_seed(100 * i + int(10 * density))
    layer = _masked(LAYERS[i](), density, gen)
    for h, w in ((23, 17), (9, 70)):
        x = torch.randn(2, layer.in_channels, h, w, generator=gen)
        with torch.inference_mode():
            ref, got = layer(x), sk.SparseConv2d(layer)(x)
        assert got.shape == ref.shape
        assert float((got - ref).abs().max()) <= 1e-4 * max(1.0, float(ref.abs().max()))


@needs_kernel
def test_kernel_takes_channels_last_and_bf16_input():
    gen = torch.Generator().manual_seed(1)
    layer = _masked(nn.Conv2d(8, 8, 3, 1, 1), 0.2, gen)
    x = torch.randn(1, 8, 30, 30, generator=gen)
    with torch.inference_mode():
        ref = layer(x)
        got = sk.SparseConv2d(layer)(x.contiguous(memory_format=torch.channels_last))
        assert torch.allclose(got, ref, atol=1e-5)
        low = sk.SparseConv2d(layer)(x.bfloat16())
        assert low.dtype == torch.float32 and torch.allclose(low, layer(x.bfloat16().float()), atol=1e-4)
        # With the ReLU before it folded in (``relu_input``), as ``fuse_sparse`` makes it.
        fused = sk.SparseConv2d(layer)
        fused.relu_input = True
        for stride_layer in (fused, sk.SparseConv2d(_masked(nn.Conv2d(8, 8, 4, 2, 1), 0.2, gen))):
            stride_layer.relu_input = True
            low = stride_layer(x.bfloat16())
            assert low.dtype == torch.float32
            assert torch.equal(low, stride_layer(torch.relu(x.bfloat16()).float()))


def test_batch_norms_fold_into_the_convolutions_exactly():
    torch.manual_seed(0)
    m = nets.build("grconvnet").eval()
    for mod in m.modules():
        if isinstance(mod, nn.BatchNorm2d):
            mod.running_mean.normal_()
            mod.running_var.uniform_(0.5, 2.0)
            mod.weight.data.normal_()
            mod.bias.data.normal_()
    folded, n = sk.fold_batch_norms(m)
    assert n == 15 and not any(isinstance(x, nn.BatchNorm2d) for x in folded.modules())
    x = torch.randn(1, 4, 64, 64)
    with torch.inference_mode():
        for a, b in zip(m(x), folded(x)):
            assert float((a - b).abs().max()) < 1e-4


def _timings_favour(monkeypatch, sparse_wins: bool):
    """Every layer's sparse version times 1 ms and its dense one 2 ms (``sparsify`` times
    ``lambda: s(x)`` against ``lambda: m(x)``), and the whole model wins or loses as asked: the
    plan that a machine's timings would give, without the seconds of timing."""
    monkeypatch.setattr(sk, "_MEASURED", {})        # the faked choices are kept from no other test
    monkeypatch.setattr(sk, "_median_ms", lambda fn, runs, warmup=2: 1.0 if "s" in fn.__code__.co_freevars else 2.0)
    monkeypatch.setattr(sk, "faster_whole", lambda *a, **k: sparse_wins)


@needs_kernel
@pytest.mark.parametrize("name,k", [pytest.param("sparse-grconvnet", 0.1, marks=pytest.mark.slow),   # the same path,
                                     ("sparse-ginnet", 0.5)])                                       # the other net
def test_the_sparse_path_gives_the_folded_models_maps_and_grasp(monkeypatch, name, k):
    """The timings made to favour the kernel (the real timing is
    ``test_this_machine_measures_a_plan_once_and_reuses_it``'s): the whole model runs sparse, most
    layers on the kernel, and its maps and best grasp are the folded dense model's."""
    torch.manual_seed(0)
    model = nets.build(name, k=k, seed=3)
    dense = inference_model(model, sparse_kernel=False)
    _timings_favour(monkeypatch, sparse_wins=True)
    fast = inference_model(model)
    assert fast.kernel_plan.whole == "sparse"
    assert len(fast.sparse_choices) == sum(isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))
                                           for m in dense.modules())
    assert all(c.chosen in ("sparse", "dense") for c in fast.sparse_choices)
    assert sum(c.chosen == "sparse" for c in fast.sparse_choices) > len(fast.sparse_choices) // 2
    assert any(isinstance(m, sk.SparseConv2d) for m in fast.modules())
    x = torch.rand(1, 4, 224, 224)
    with torch.inference_mode():
        a = torch.cat(dense(x.contiguous(memory_format=torch.channels_last)), 1)[0]
        b = torch.cat(fast(x), 1)[0]
    assert float((a - b).abs().max()) <= 1e-4
    # An untrained network's Q map is low everywhere: take its best peak whatever its height.
    (ga,), (gb,) = decode(*a.numpy(), n=1, threshold=-1e9), decode(*b.numpy(), n=1, threshold=-1e9)
    # The same peak: its sub-pixel centre agrees to rounding (float sums in another order).
    assert ga.x == pytest.approx(gb.x, abs=1e-6) and ga.y == pytest.approx(gb.y, abs=1e-6)
    assert ga.angle == pytest.approx(gb.angle, abs=1e-5) and ga.opening == pytest.approx(gb.opening, abs=1e-3)


def test_without_the_kernel_everything_stays_dense(monkeypatch, caplog):
    monkeypatch.setattr(sk, "_KERNEL", sk.Kernel(None, "no kernel for the test"))
    model = nets.build("sparse-grconvnet", k=0.1, seed=0)
    m = inference_model(model)
    assert m.sparse_choices == [] and not any(isinstance(x, sk.SparseConv2d) for x in m.modules())
    x = torch.rand(1, 4, 64, 64)
    with torch.inference_mode():
        ref = nets.fold(model)(x)
        assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(ref, m(x.contiguous(memory_format=torch.channels_last))))


def test_a_layer_where_dense_is_faster_stays_dense(monkeypatch):
    if not sk.kernel().available:
        pytest.skip(sk.kernel().reason)
    calls = []

    def fake_ms(fn, runs, warmup=2):
        calls.append(fn)
        return 1.0 if len(calls) % 2 else 2.0       # dense 1 ms, sparse 2 ms
    monkeypatch.setattr(sk, "_median_ms", fake_ms)
    monkeypatch.setattr(sk, "_MEASURED", {})
    m = nets.fold(nets.build("sparse-grconvnet", k=0.1, seed=0))
    choices = sk.sparsify(m, torch.zeros(1, 4, 64, 64))
    assert choices and all(c.chosen == "dense" and c.sparse_ms == 2.0 for c in choices)
    assert not any(isinstance(x, sk.SparseConv2d) for x in m.modules())


@pytest.mark.parametrize("k,p", [((9, 9), (4, 4)), ((3, 5), (0, 2)), ((2, 2), (1, 1))])
def test_a_stride_1_transposed_convolution_is_its_equivalent_convolution(k, p):
    gen = torch.Generator().manual_seed(sum(k) + sum(p))
    t = nn.ConvTranspose2d(6, 5, k, padding=p).eval()
    x = torch.randn(1, 6, 20, 21, generator=gen)
    with torch.inference_mode():
        assert torch.allclose(t(x), sk.as_convolution(t)(x), atol=1e-5)


def test_batch_norms_of_a_module_called_twice_are_left_alone():
    class Twice(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv, self.bn = nn.Conv2d(3, 3, 3, padding=1), nn.BatchNorm2d(3)

        def forward(self, x):
            return self.bn(self.conv(x)) + self.conv(x)

    torch.manual_seed(0)
    m = Twice().eval()
    m.bn.running_mean.normal_()
    folded, n = sk.fold_batch_norms(m)
    x = torch.randn(1, 3, 8, 8)
    with torch.inference_mode():
        assert n == 0 and torch.allclose(m(x), folded(x), atol=1e-6)


@pytest.mark.parametrize("layer", [nn.Conv2d(3, 3, 3, padding=1, padding_mode="reflect"),
                                   nn.Conv2d(3, 3, 3, padding="same"), nn.Conv2d(4, 4, 3, groups=2)])
def test_layers_the_kernel_cannot_compute_are_refused(layer):
    assert not sk.runs_on_kernel(layer)
    with pytest.raises(ValueError, match="zero-padded"):
        sk.SparseConv2d(layer)


def _maps(model, x):
    with torch.inference_mode():
        return torch.cat(model(x.contiguous(memory_format=torch.channels_last)), 1)


@needs_kernel
def test_a_kernel_plan_gives_the_same_numbers_whatever_the_timings_say(monkeypatch):
    """The per-layer choice is timed, and the kernels round differently: two models built while
    the timings favour opposite kernels give different maps, and the same plan forced on both
    gives bit-identical ones (a report's plan reused on --resume, or this machine's)."""
    model = nets.build("sparse-grconvnet", k=0.1, seed=3)
    x = torch.rand(1, 4, 224, 224)

    def timed(sparse_wins):
        _timings_favour(monkeypatch, sparse_wins)
        return inference_model(model)

    sparse_first = timed(True)
    dense_first = timed(False)
    assert sparse_first.kernel_plan.whole == "sparse" and dense_first.kernel_plan.whole == "dense"
    a, b = _maps(sparse_first, x), _maps(dense_first, x)
    assert not torch.equal(a, b) and float((a - b).abs().max()) < 1e-4      # different roundings
    sk._MEASURED.clear()
    forced = [inference_model(model, plan=m.kernel_plan) for m in (sparse_first, dense_first)]
    assert torch.equal(_maps(forced[0], x), a) and torch.equal(_maps(forced[1], x), b)
    assert forced[0].kernel_plan.to_dict() == sparse_first.kernel_plan.to_dict()
    # A plan survives JSON (a report) unchanged; a malformed one is refused by name.
    plan = sk.KernelPlan.from_dict(json.loads(json.dumps(sparse_first.kernel_plan.to_dict())), "report.json")
    assert torch.equal(_maps(inference_model(model, plan=plan), x), a)
    with pytest.raises(ValueError, match="report.json: 'whole' must be 'sparse' or 'dense'"):
        sk.KernelPlan.from_dict({**plan.to_dict(), "whole": "fast"}, "report.json")


@needs_kernel
def test_this_machine_measures_a_plan_once_and_reuses_it(monkeypatch, tmp_path):
    """``plan="machine"``: the first build measures and keeps the plan under the cache folder;
    later builds apply it without timing anything."""
    from twin.perception import precision

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    model = nets.build("sparse-grconvnet", k=0.1, seed=3)
    sk._MEASURED.clear()
    first = inference_model(model, plan="machine")
    files = list((tmp_path / "baxter-twin" / "kernel-plans").glob("*.json"))
    assert len(files) == 1 and precision.machine_plan(first.kernel_plan.key) == first.kernel_plan
    sk._MEASURED.clear()

    def no_timing(*a, **k):
        raise AssertionError("a kept plan must not be timed again")

    monkeypatch.setattr(sk, "_median_ms", no_timing)
    monkeypatch.setattr(sk, "faster_whole", no_timing)
    again = inference_model(model, plan="machine")
    assert again.kernel_plan == first.kernel_plan
    x = torch.rand(1, 4, 224, 224)
    assert torch.equal(_maps(again, x), _maps(first, x))
