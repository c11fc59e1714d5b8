"""twin.nets: exact architectures, Edge-PopUp masking, folding, per-layer K."""
import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from twin import nets
from twin.perception.precision import Precision, bf16_available
from twin.nets.layers import (MaskedConv2d, MaskedConvTranspose2d, NonAffineBatchNorm2d,
                              keep_count)

# Fully convolutional: 64 x 64 inputs give 64 x 64 maps and keep these tests fast.
SMALL = 64


def _x(b=2, c=4, s=SMALL, seed=0):
    return torch.randn(b, c, s, s, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("name,in_channels,expected", [
    ("grconvnet", 4, 1_900_900),
    ("ginnet", 4, 592_300),
    ("grconvnet", 1, 1_893_124),
])
def test_dense_parameter_counts_are_exact(name, in_channels, expected):
    m = nets.build(name, in_channels=in_channels)
    c = nets.count_parameters(m)
    assert c.total == expected == sum(p.numel() for p in m.parameters())
    assert c.active == c.total


@pytest.mark.parametrize("base,expected", [("grconvnet", 1_900_900), ("ginnet", 592_300)])
@pytest.mark.parametrize("k", [0.1, 0.3, 0.5, 0.9])
def test_sparse_active_counts_follow_k(base, expected, k):
    m = nets.build("sparse-" + base, k=k)
    c = nets.count_parameters(m)
    assert c.total == expected  # frozen weights + biases + the base's BN terms
    assert abs(c.active - k * c.maskable) <= 0.005 * k * c.maskable
    for _, layer in nets.masked_layers(m):  # each layer keeps exactly round(K * n)
        assert layer.n_active() == keep_count(layer.n_maskable, k)


@pytest.mark.parametrize("name", nets.MODEL_NAMES)
def test_forward_shapes_at_224(name):
    m = nets.build(name, k=0.3 if name.startswith("sparse") else None).eval()
    with torch.no_grad():
        out = m(_x(1, s=224))
    assert len(out) == 4
    for o in out:
        assert o.shape == (1, 1, 224, 224) and o.dtype == torch.float32


def test_ginnet_heads_are_bounded():
    m = nets.build("ginnet").eval()
    with torch.no_grad():
        pos, cos, sin, _ = m(_x() * 10)
    assert 0 <= float(pos.min()) and float(pos.max()) <= 1
    assert -1 <= float(cos.min()) and float(sin.max()) <= 1


def test_build_rejects_bad_input():
    with pytest.raises(ValueError, match="grconvnet, ginnet, sparse-grconvnet, sparse-ginnet"):
        nets.build("resnet")
    with pytest.raises(ValueError, match="dense"):
        nets.build("grconvnet", k=0.1)
    with pytest.raises(ValueError, match="needs k"):
        nets.build("sparse-ginnet")
    for bad in (0, 0.0, -0.1, 1.5, float("nan"), True, "0.1"):
        with pytest.raises(ValueError, match=r"\(0, 1\]"):
            nets.build("sparse-grconvnet", k=bad)
    with pytest.raises(ValueError, match="pass 0.1"):
        nets.check_k(10)
    with pytest.raises(ValueError, match="unknown option"):
        nets.build("grconvnet", colour="red")


def test_optimiser_step_moves_scores_only():
    m = nets.build("sparse-grconvnet", k=0.3)
    trainable = [n for n, p in m.named_parameters() if p.requires_grad]
    assert trainable and all(n.endswith("_scores") for n in trainable)
    assert "conv1.weight" in m.state_dict() and "conv1.bias" in m.state_dict()
    assert not any(isinstance(mm, nn.BatchNorm2d) and mm.affine for mm in m.modules())
    frozen = {n: p.detach().clone() for n, p in m.named_parameters() if not p.requires_grad}
    scores = {n: p.detach().clone() for n, p in m.named_parameters() if p.requires_grad}
    opt = torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=1e-2)
    y = torch.rand(2, 4, SMALL, SMALL)
    loss, parts = m.compute_loss(m(_x()), y)
    loss.backward()
    # Straight-through: pruned weights' scores get gradient too.
    mw, _ = m.conv1.masks()
    assert float(m.conv1.weight_scores.grad[~mw].abs().sum()) > 0
    opt.step()
    for n, p in m.named_parameters():
        if n in frozen:
            assert torch.equal(p, frozen[n]), n
    changed = [n for n, p in m.named_parameters() if n in scores and not torch.equal(p, scores[n])]
    assert len(changed) == len(scores)


def test_loss_is_weighted_sum_of_smooth_l1():
    m = nets.build("grconvnet")
    pred = tuple(torch.rand(2, 1, 8, 8) for _ in range(4))
    y = torch.rand(2, 4, 8, 8)
    total, parts = m.compute_loss(pred, y)
    expected = sum(F.smooth_l1_loss(p, y[:, i:i + 1]) for i, p in enumerate(pred))
    assert math.isclose(float(total), float(expected), rel_tol=1e-6)
    w = (2.0, 1.0, 0.5, 0.0)
    total_w, _ = m.compute_loss(pred, y, weights=w)
    assert math.isclose(float(total_w), sum(wi * float(parts[n]) for wi, n in
                                            zip(w, nets.MAP_NAMES)), rel_tol=1e-6)
    m2 = nets.build("grconvnet", loss_weights=w)
    assert math.isclose(float(m2.compute_loss(pred, y)[0]), float(total_w), rel_tol=1e-6)


@pytest.mark.parametrize("base", ["grconvnet", "ginnet"])
def test_folded_model_matches_masked_model(base):
    m = nets.build("sparse-" + base, k=0.2, seed=3)
    with torch.no_grad():  # move scores and BN statistics away from their initial values
        for p in m.parameters():
            if p.requires_grad:
                p.add_(0.05 * torch.randn(p.shape, generator=torch.Generator().manual_seed(1)))
        m.train()
        for i in range(3):
            m(_x(seed=10 + i))
    m.eval()
    f = nets.fold(m)
    assert not nets.is_sparse(f) and f.config.name == base
    assert nets.count_parameters(f).total == nets.count_parameters(m).total
    x = _x(seed=99)
    with torch.no_grad():
        for a, b in zip(m(x), f(x)):
            assert torch.allclose(a, b, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="sparse"):
        nets.fold(f)


def test_per_layer_k():
    k = {"default": 0.5, "conv1": 0.1, "res3.conv2": 0.9}
    m = nets.build("sparse-grconvnet", k=k)
    layers = dict(nets.masked_layers(m))
    assert layers["conv1"].k == 0.1 and layers["res3.conv2"].k == 0.9 and layers["conv6"].k == 0.5
    assert layers["res3.conv2"].n_active() == keep_count(layers["res3.conv2"].n_maskable, 0.9)
    assert m.config.k == k
    with pytest.raises(ValueError, match="unknown layer"):
        nets.build("sparse-grconvnet", k={"conv9": 0.1, "default": 0.5})
    with pytest.raises(ValueError, match="no K for layer"):
        nets.build("sparse-grconvnet", k={"conv1": 0.1})
    with pytest.raises(ValueError, match=r"k\['conv1'\]"):
        nets.set_k(m, {"conv1": 2.0, "default": 0.5})
    nets.set_k(m, 0.3)
    assert all(layer.k == 0.3 for _, layer in nets.masked_layers(m))


@pytest.mark.parametrize("kwargs", [
    dict(stride=2, padding=1),
    dict(stride=1, padding=2, dilation=2),
    dict(stride=1, padding=1, groups=2),
    dict(stride=2, padding=0, bias=False),
])
def test_masked_conv_matches_functional_conv(kwargs):
    g = torch.Generator().manual_seed(0)
    layer = MaskedConv2d(4, 6, 3, k=0.4, generator=g, **kwargs)
    x = torch.randn(2, 4, 11, 11, generator=g)
    mw, mb = layer.masks()
    ref = F.conv2d(x, layer.weight * mw, None if layer.bias is None else layer.bias * mb,
                   stride=kwargs.get("stride", 1), padding=kwargs.get("padding", 0),
                   dilation=kwargs.get("dilation", 1), groups=kwargs.get("groups", 1))
    assert torch.allclose(layer(x), ref, atol=1e-6)
    assert layer.n_active() == keep_count(layer.n_maskable, 0.4)


@pytest.mark.parametrize("kwargs", [
    dict(stride=2, padding=1, output_padding=1),
    dict(stride=2, padding=2, output_padding=1, dilation=1),
    dict(stride=1, padding=1, groups=2),
    dict(stride=3, padding=0, output_padding=2, dilation=2, bias=False),
])
def test_masked_deconv_matches_functional_deconv(kwargs):
    g = torch.Generator().manual_seed(0)
    layer = MaskedConvTranspose2d(4, 6, 3, k=0.4, generator=g, **kwargs)
    x = torch.randn(2, 4, 7, 7, generator=g)
    mw, mb = layer.masks()
    ref = F.conv_transpose2d(x, layer.weight * mw,
                             None if layer.bias is None else layer.bias * mb,
                             stride=kwargs.get("stride", 1), padding=kwargs.get("padding", 0),
                             output_padding=kwargs.get("output_padding", 0),
                             groups=kwargs.get("groups", 1), dilation=kwargs.get("dilation", 1))
    assert torch.allclose(layer(x), ref, atol=1e-6)


def test_k_one_keeps_everything_and_scores_get_straight_through_gradient():
    g = torch.Generator().manual_seed(0)
    layer = MaskedConv2d(3, 5, 3, padding=1, k=1.0, generator=g)
    x = torch.randn(1, 3, 6, 6, generator=g)
    assert torch.allclose(layer(x), F.conv2d(x, layer.weight, layer.bias, padding=1))
    layer(x).sum().backward()
    w = layer.weight.detach().clone().requires_grad_(True)
    F.conv2d(x, w, layer.bias, padding=1).sum().backward()
    # dL/ds = dL/dw_eff * w * sign(s)
    expected = w.grad * layer.weight * layer.weight_scores.detach().sign()
    assert torch.allclose(layer.weight_scores.grad, expected, atol=1e-6)


def test_init_options_and_seeds():
    a = nets.build("sparse-ginnet", k=0.5, seed=1)
    b = nets.build("sparse-ginnet", k=0.5, seed=1)
    c = nets.build("sparse-ginnet", k=0.5, seed=2)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[n], sb[n]) for n in sa)
    assert not torch.equal(sa["conv1.weight"], sc["conv1.weight"])
    # signed constant: one magnitude per layer, gain / sqrt(fan_in)
    w = a.conv1.weight
    assert torch.allclose(w.abs(), torch.full_like(w, math.sqrt(2) / math.sqrt(4 * 81)))
    n = nets.build("sparse-ginnet", k=0.5, init="kaiming_normal")
    assert n.conv1.weight.abs().unique().numel() > 100
    s = nets.build("sparse-ginnet", k=0.25, scale_fan=True)
    assert math.isclose(float(s.conv1.weight.abs()[0, 0, 0, 0]),
                        math.sqrt(2) / math.sqrt(0.25 * 4 * 81), rel_tol=1e-6)
    z = nets.build("sparse-grconvnet", k=0.5, bias_init="zero")
    assert float(z.conv6.bias.abs().sum()) == 0.0
    with pytest.raises(ValueError, match="init"):
        nets.build("sparse-grconvnet", k=0.5, init="xavier")
    assert isinstance(nets.build("sparse-grconvnet", k=0.5).bn1, NonAffineBatchNorm2d)


def test_output_tail_and_q_head_init():
    """tail_gain='auto' scales conv6's frozen constant by min(1, 0.1 / K); the Q-head options
    set the head's frozen constant and bias (its score at the layer's top, so the mask keeps it
    at first); the defaults leave the head as drawn."""
    fan6 = 32 * 81  # conv6 is ConvTranspose2d(32 -> 32, k9): fan_in 32 * 9 * 9
    base = math.sqrt(2) / math.sqrt(fan6)
    for k, gain in ((0.1, 1.0), (0.05, 1.0), (0.5, 0.2), (0.9, 0.1 / 0.9)):
        for name in ("sparse-grconvnet", "sparse-ginnet"):
            m = nets.build(name, k=k)
            assert math.isclose(m.config.options["tail_gain"], gain)
            assert torch.allclose(m.conv6.weight.abs(),
                                  torch.full_like(m.conv6.weight, base * gain))
            assert float(m.pos_output.bias.abs().max()) < 1.0  # drawn
    assert nets.build("sparse-grconvnet", k={"default": 0.1, "conv6": 0.5}).config.options[
        "tail_gain"] == pytest.approx(0.2)
    g = nets.build("sparse-ginnet", k=0.5, q_head_bias=-3.0, q_head_gain=4.0)
    assert float(g.pos_output.bias) == -3.0
    assert bool(g.pos_output.masks()[1].all())  # the set bias starts kept
    fan_h = 32 * 4
    assert torch.allclose(g.pos_output.weight.abs(),
                          torch.full_like(g.pos_output.weight, 4 * math.sqrt(2 / fan_h)))
    assert torch.allclose(g.cos_output.weight.abs(),
                          torch.full_like(g.cos_output.weight, math.sqrt(2 / fan_h)))
    with torch.no_grad():
        q = g.eval()(torch.zeros(1, 4, 64, 64))[0]
    assert float(q.mean()) < 0.2  # starts near the background, not at sigmoid(0) = 0.5
    plain = nets.build("sparse-ginnet", k=0.5, tail_gain=1.0)
    assert torch.allclose(plain.conv6.weight.abs(), torch.full_like(plain.conv6.weight, base))
    for bad in ({"tail_gain": 0}, {"q_head_gain": -1.0}, {"q_head_bias": float("nan")},
                {"tail_gain": "big"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            nets.build("sparse-ginnet", k=0.5, **bad)
    # Dense models are the reference architectures: none of this applies.
    with pytest.raises(ValueError, match="unknown option"):
        nets.build("ginnet", tail_gain=1.0)


@pytest.mark.parametrize("flags,capability,bf16,names", [
    ({"avx2", "amx_bf16", "amx_tile"}, "AVX512", True, "AMX-BF16"),
    ({"avx2", "avx512f", "avx512_bf16"}, "AVX512", True, "AVX512-BF16"),
    (set(), "AMX", True, "AMX-BF16"),                  # torch's own reading of the CPU
    ({"avx2", "avx512f", "amx_tile"}, "AVX512", False, "no AMX/AVX512-BF16"),
    ({"avx2", "fma"}, "AVX2", False, "no AMX/AVX512-BF16"),
    ({"avx2", "avx512f", "avx512_bf16"}, "AVX2", False, "capped below AVX-512"),   # ATEN_CPU_CAPABILITY=avx2
    ({"avx2", "amx_bf16", "amx_tile"}, "DEFAULT", False, "capped below AVX-512"),
])
def test_bf16_helper_says_why(monkeypatch, flags, capability, bf16, names):
    from twin.perception import precision

    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
    monkeypatch.setattr(precision, "_cpu_flags", lambda: set(flags))
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: capability)
    p = bf16_available("cpu")
    assert isinstance(p, Precision) and p.bf16 is bf16
    assert names in p.reason and f"capability {capability}" in p.reason, p.reason
    assert ("fp32" in p.reason) is not bf16, p.reason


@pytest.mark.parametrize("isa,bf16", [("AVX2", False), ("avx2", False), ("AVX512_CORE_BF16", True),
                                      ("AVX512_CORE_AMX", True), ("ALL", True)])
def test_bf16_helper_honours_a_cap_on_onednn(monkeypatch, isa, bf16):
    from twin.perception import precision

    monkeypatch.setattr(precision, "_cpu_flags", lambda: {"avx2", "avx512f", "avx512_bf16"})
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: "AVX512")
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", isa)
    p = bf16_available("cpu")
    assert p.bf16 is bf16, p.reason
    assert (f"oneDNN capped at {isa}" in p.reason) is not bf16, p.reason


def test_bf16_helper_reads_the_flags_of_this_cpu(monkeypatch):
    from twin.perception import precision

    flags = precision._cpu_flags()
    try:
        text = open("/proc/cpuinfo").read()
    except OSError:
        text = ""
    line = next((ln for ln in text.splitlines() if ln.startswith("flags")), None)
    assert flags == (set(line.split(":", 1)[1].split()) if line else set())
    capability = torch.backends.cpu.get_cpu_capability()
    expected = ("amx_bf16" in flags or "avx512_bf16" in flags or "AMX" in capability.upper()) \
        and capability.upper() not in precision.CAPPED_CAPABILITIES
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
    assert bf16_available("cpu").bf16 is expected
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert bf16_available("cuda") == Precision(False, "CUDA bf16 not supported; using fp32")


def test_parameter_table(capsys):
    from twin.nets.__main__ import main
    assert main(["--table"]) == 0
    out = capsys.readouterr().out
    assert "190,090" in out and "296,150" in out and "sparse-ginnet" in out
