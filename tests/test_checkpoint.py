"""twin.nets.checkpoint: round trips, mismatch errors naming the file, compact size bound."""
import pytest
import torch

from twin import nets
from twin.nets import checkpoint

SMALL = 64


def _x(seed=0, b=2):
    return torch.randn(b, 4, SMALL, SMALL, generator=torch.Generator().manual_seed(seed))


def _trained_like(name, k=None, seed=0):
    """A model whose scores and BN statistics are no longer at their initial values."""
    m = nets.build(name, k=k, seed=seed)
    g = torch.Generator().manual_seed(seed + 100)
    with torch.no_grad():
        for p in m.parameters():
            if p.requires_grad:
                p.add_(0.05 * torch.randn(p.shape, generator=g))
        m.train()
        for i in range(2):
            m(_x(seed=i))
    return m.eval()


def _same_outputs(a, b, x):
    with torch.no_grad():
        return all(torch.allclose(p, q, atol=1e-5) for p, q in zip(a.eval()(x), b.eval()(x)))


@pytest.mark.parametrize("name,k", [("sparse-grconvnet", 0.1), ("sparse-ginnet", 0.5)])
@pytest.mark.parametrize("compact", [True, False])
def test_sparse_round_trip(tmp_path, name, k, compact):
    m = _trained_like(name, k)
    path = checkpoint.save(m, tmp_path / "m.pt", metadata={"epoch": 3, "cmd": ["a", "b"]},
                           compact=compact)
    back = checkpoint.load(path, expect_name=name, expect_k=k, expect_in_channels=4)
    assert nets.is_sparse(back) and back.config.to_dict() == m.config.to_dict()
    for (n, a), (_, b) in zip(nets.masked_layers(m), nets.masked_layers(back)):
        ma, mb = a.masks(), b.masks()
        assert torch.equal(ma[0], mb[0]), n
        assert torch.equal(a.weight * ma[0], b.weight * mb[0]), n
    for n, buf in m.named_buffers():  # BN running statistics kept
        assert torch.equal(buf, dict(back.named_buffers())[n]), n
    assert nets.count_parameters(back) == nets.count_parameters(m)
    assert _same_outputs(m, back, _x(7))
    folded = checkpoint.load(path, fold=True)
    assert not nets.is_sparse(folded) and _same_outputs(m, folded, _x(7))
    assert checkpoint.read(path).metadata == {"epoch": 3, "cmd": ["a", "b"]}
    # a masked model loaded back can train further: scores are trainable
    assert all(p.requires_grad for n, p in back.named_parameters() if n.endswith("_scores"))


def test_dense_and_folded_round_trip(tmp_path):
    d = _trained_like("grconvnet")
    back = checkpoint.load(checkpoint.save(d, tmp_path / "d.pt"), expect_name="grconvnet")
    assert all(torch.equal(a, b) for a, b in zip(d.state_dict().values(),
                                                 back.state_dict().values()))
    f = nets.fold(_trained_like("sparse-ginnet", 0.3))
    back = checkpoint.load(checkpoint.save(f, tmp_path / "f.pt"), expect_name="ginnet")
    assert _same_outputs(f, back, _x(1))
    with pytest.raises(ValueError, match="compact"):
        checkpoint.save(d, tmp_path / "x.pt", compact=True)


def test_mismatch_errors_name_the_file_and_the_difference(tmp_path):
    path = checkpoint.save(nets.build("sparse-grconvnet", k=0.1), tmp_path / "s.pt")
    cases = [
        (dict(expect_name="sparse-ginnet"), "expected 'sparse-ginnet'"),
        (dict(expect_k=0.3), "expected k=0.3"),
        (dict(expect_in_channels=1), "expected 1"),
    ]
    for kwargs, msg in cases:
        with pytest.raises(checkpoint.CheckpointError, match=msg) as e:
            checkpoint.load(path, **kwargs)
        assert str(path) in str(e.value)
    dense = checkpoint.save(nets.build("grconvnet", in_channels=1), tmp_path / "d.pt")
    with pytest.raises(checkpoint.CheckpointError, match="1 input channels, expected 4"):
        checkpoint.load(dense, expect_name="grconvnet", expect_in_channels=4)


def test_state_that_does_not_fit_fails_with_the_file_name(tmp_path):
    path = tmp_path / "tampered.pt"
    checkpoint.save(nets.build("ginnet"), path)
    raw = torch.load(path, weights_only=True)
    raw["config"]["name"] = "grconvnet"
    torch.save(raw, path)
    with pytest.raises(checkpoint.CheckpointError, match="does not fit") as e:
        checkpoint.load(path)
    assert str(path) in str(e.value)


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="no such checkpoint") as e:
        checkpoint.load(tmp_path / "nope.pt")
    assert "nope.pt" in str(e.value)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(checkpoint.CheckpointError, match="bad.pt: not a readable"):
        checkpoint.load(bad)
    bad.write_text("hello world\nthis is text\n")     # plain text: pickle reads 'h' as an opcode
    with pytest.raises(checkpoint.CheckpointError, match="bad.pt: not a readable"):
        checkpoint.load(bad)
    pickled = tmp_path / "module.pt"
    torch.save(nets.build("ginnet"), pickled)  # a whole pickled module: refused
    with pytest.raises(checkpoint.CheckpointError, match="module.pt"):
        checkpoint.load(pickled)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(checkpoint.CheckpointError, match="other.pt: not a twin-grasp"):
        checkpoint.load(other)


def test_compact_sparse_grconvnet_k10_is_small(tmp_path):
    dense_sd = tmp_path / "dense_state_dict.pt"
    torch.save(nets.build("grconvnet").state_dict(), dense_sd)
    sparse = checkpoint.save(_trained_like("sparse-grconvnet", 0.1), tmp_path / "s.pt")
    ratio = sparse.stat().st_size / dense_sd.stat().st_size
    assert ratio <= 0.15, ratio


def test_per_layer_k_and_extra_state_round_trip(tmp_path):
    k = {"default": 0.3, "conv1": 0.9}
    m = _trained_like("sparse-grconvnet", k)
    opt = torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=1e-3)
    path = checkpoint.save(m, tmp_path / "k.pt", extra={"optimizer": opt.state_dict(),
                                                         "torch_rng": torch.get_rng_state()})
    ck = checkpoint.read(path)
    assert ck.storage == "full" and set(ck.extra) == {"optimizer", "torch_rng"}
    back = checkpoint.load(path, expect_k=k)
    assert back.conv1.k == 0.9 and back.conv2.k == 0.3
    assert _same_outputs(m, back, _x(2))
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.load(path, expect_k=0.3)


def test_checkpoint_from_before_the_tail_options_rebuilds_as_drawn(tmp_path):
    """A checkpoint whose config predates tail_gain / q_head_* rebuilds with the values of
    then (1, 1, drawn bias), not today's defaults."""
    old = nets.build("sparse-ginnet", k=0.5, tail_gain=1.0, q_head_gain=1.0, q_head_bias=None)
    for key in checkpoint.LEGACY_SPARSE_OPTIONS:
        del old.config.options[key]
    p = tmp_path / "old.pt"
    checkpoint.save(old, p)
    back = checkpoint.load(p)
    ref = nets.build("sparse-ginnet", k=0.5, tail_gain=1.0, q_head_gain=1.0, q_head_bias=None)
    got = back.state_dict()
    for n, t in ref.state_dict().items():
        if "scores" not in n:  # a compact file keeps the mask, not the scores
            assert torch.equal(got[n], t), n
    for (name, a), (_, b) in zip(nets.masked_layers(ref), nets.masked_layers(back)):
        assert all(torch.equal(x, y) for x, y in zip(a.masks(), b.masks()) if x is not None), name


def test_fine_tuning_from_a_compact_checkpoint_can_change_the_mask(tmp_path):
    """A compact file keeps no scores: the kept ones are set just above the regenerated pruned
    ones, so top-K gives back the mask and an optimizer can still move entries across it."""
    from twin.train import make_optimizer

    torch.manual_seed(0)
    m = nets.build("sparse-grconvnet", k=0.1)
    checkpoint.save(m, tmp_path / "c.pt", compact=True)
    back = checkpoint.load(tmp_path / "c.pt")
    before = [layer.masks()[0].clone() for _, layer in nets.masked_layers(back)]
    assert all(torch.equal(a, layer.masks()[0]) for a, (_, layer) in zip(before, nets.masked_layers(m)))
    back.train()
    opt = make_optimizer(back, lr=1e-3)
    for _ in range(12):     # (with the old + 1.0 gap, none in a whole run)
        x, y = torch.randn(2, 4, 64, 64), torch.rand(2, 4, 64, 64) * 0.2
        loss, _ = back.compute_loss(back(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    flips = sum(int((a != layer.masks()[0]).sum()) for a, (_, layer) in zip(before, nets.masked_layers(back)))
    assert flips > 0


def test_a_sparse_checkpoint_folds_into_a_dense_one_that_computes_the_same(tmp_path):
    """``python -m twin.nets --fold``: the dense checkpoint holds the base architecture with the
    kept weights (every weight free to train), computes the sparse model's maps, and loads as the
    base model; a dense checkpoint or no --out is refused."""
    from twin.nets.__main__ import main as nets_main

    sparse = nets.build("sparse-grconvnet", k=0.1, seed=3).eval()
    src = checkpoint.save(sparse, tmp_path / "sparse.pt")
    out = tmp_path / "dense.pt"
    assert nets_main(["--fold", str(src), "--out", str(out)]) == 0
    dense = checkpoint.load(out, expect_name="grconvnet").eval()
    assert not nets.is_sparse(dense)
    x = torch.randn(1, 4, 96, 96, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for a, b in zip(sparse(x), dense(x)):
            assert torch.allclose(a, b, atol=1e-5)
    # The pruned weights are zeros that train: a loss gives them gradients.
    conv = next(m for m in dense.modules() if isinstance(m, torch.nn.Conv2d) and m.weight.numel() > 1000)
    pruned = conv.weight.detach() == 0
    assert 0.5 < pruned.float().mean() < 1.0
    sum(o.square().sum() for o in dense.train()(torch.randn(2, 4, 64, 64))).backward()
    assert torch.count_nonzero(conv.weight.grad[pruned]) > 0
    assert nets_main(["--fold", str(out), "--out", str(tmp_path / "again.pt")]) == 2
    assert nets_main(["--fold", str(src)]) == 2
