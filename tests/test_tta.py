"""Test-time averaging over image symmetries (twin.nets.tta)."""
import json
import math

import numpy as np
import pytest
import torch

from twin.perception.decode import decode, make_targets, rectangle_mask
from twin.grasp import GraspRectangle, angle_difference
from twin.nets import build
from twin.nets.tta import TTA_MODES, SymmetryAverage, maps_per_transform, with_tta

SIZE = 64


class BarNet(torch.nn.Module):
    """A perfectly equivariant 'network': finds the bar drawn in channel 0 by its image moments
    and returns the training targets of one grasp whose opening lies along its long axis."""

    def __init__(self):
        super().__init__()
        self.unused = torch.nn.Parameter(torch.zeros(1))   # callers ask a model for its device

    def forward(self, x):
        maps = []
        for img in x[:, 0].numpy():
            ys, xs = np.nonzero(img > 0.5)
            cx, cy = xs.mean(), ys.mean()
            dx, dy = xs - cx, ys - cy
            phi = 0.5 * math.atan2(2 * (dx * dy).mean(), (dx * dx).mean() - (dy * dy).mean())
            rect = GraspRectangle.from_params(cx, cy, -phi, 30.0, 15.0)  # rows point down
            maps.append(make_targets([rect], img.shape))
        t = torch.from_numpy(np.stack(maps))
        return tuple(t[:, i:i + 1] for i in range(4))


def _bar_image(angle, cx=27.0, cy=36.0):
    bar = GraspRectangle.from_params(cx, cy, angle, 40.0, 6.0)
    x = np.zeros((1, 4, SIZE, SIZE), np.float32)
    x[0, 0] = rectangle_mask(bar, (SIZE, SIZE))
    return torch.from_numpy(x), bar


@pytest.mark.parametrize("mode", list(TTA_MODES))
@pytest.mark.parametrize("angle_deg", [25.0, -60.0, 89.0])
def test_averaged_maps_decode_to_the_same_grasp(mode, angle_deg):
    x, bar = _bar_image(math.radians(angle_deg))
    pos, cos, sin, width = SymmetryAverage(BarNet(), mode)(x)
    assert pos.shape == cos.shape == (1, 1, SIZE, SIZE)
    (g,) = decode(pos[0, 0], cos[0, 0], sin[0, 0], width[0, 0], n=1)
    assert math.degrees(angle_difference(g.angle, bar.angle)) < 3.0
    assert math.hypot(g.x - bar.x, g.y - bar.y) < 1.5
    assert abs(g.opening - 30.0) < 1.0


def test_each_transform_alone_is_undone_exactly():
    """One transform at a time: T^-1(net(T x)) equals net(x) for the equivariant net, pixel
    for pixel and with the angle maps' signs fixed (a wrong sign fails here)."""
    x, _ = _bar_image(math.radians(25.0))
    ref = BarNet()(x)
    parts = maps_per_transform(BarNet(), x, TTA_MODES["d4"])
    assert len(parts) == 8
    for t, out in zip(TTA_MODES["d4"], parts):
        for a, b in zip(out, ref):
            assert torch.allclose(a, b, atol=1e-6), t


def test_none_is_the_model_itself_and_unknown_modes_are_refused():
    net = BarNet()
    assert with_tta(net, None) is net and with_tta(net, "none") is net
    assert isinstance(with_tta(net, "rot4"), SymmetryAverage)
    with pytest.raises(ValueError, match="'rot3'"):
        with_tta(net, "rot3")


def test_rotations_need_square_inputs_mirror_images_do_not():
    x = torch.zeros(1, 4, 32, 48)
    x[0, 0, 10:14, 5:40] = 1.0
    with pytest.raises(ValueError, match="32 x 48"):
        SymmetryAverage(BarNet(), "rot4")(x)
    out = SymmetryAverage(BarNet(), "flip")(x)
    assert out[0].shape == (1, 1, 32, 48)


def test_real_network_batch_is_averaged_per_image():
    torch.manual_seed(0)
    net = build("sparse-grconvnet", k=0.1, seed=0).eval()
    x = torch.randn(2, 4, 224, 224)
    with torch.no_grad():
        both = SymmetryAverage(net, "rot2")(x)
        first = SymmetryAverage(net, "rot2")(x[:1])
        plain = net(x)
    assert all(o.shape == (2, 1, 224, 224) for o in both)
    assert torch.allclose(both[0][:1], first[0], atol=1e-5)
    assert not torch.allclose(both[0], plain[0], atol=1e-4)
    assert SymmetryAverage(net, "rot2").config == net.config


@pytest.mark.slow
def test_a_checkpoint_records_its_mode_and_the_tools_use_it(tmp_path, capsys):
    from twin import evaluate
    from twin.perception.preprocess import CropBox
    from twin.perception.detector import GraspDetector
    from twin.nets import checkpoint
    from twin.nets.__main__ import main as nets_main

    p = tmp_path / "m.pt"
    checkpoint.save(build("sparse-grconvnet", k=0.1), p, metadata={"epoch": 2})
    before = checkpoint.model_from(checkpoint.read(p)).state_dict()
    assert checkpoint.inference_tta(checkpoint.read(p)) == "none"
    assert nets_main(["--set-tta", "rot4", "--checkpoint", str(p)]) == 0
    ck = checkpoint.read(p)
    assert ck.metadata == {"epoch": 2, "inference": {"tta": "rot4"}}
    after = checkpoint.model_from(ck).state_dict()
    assert before.keys() == after.keys()
    assert all(torch.equal(before[k], after[k]) for k in before)

    det = GraspDetector.from_checkpoint(p, CropBox(0, 0, 224), bf16=False)
    assert det.tta == "rot4" and isinstance(det.model, SymmetryAverage)
    det = GraspDetector.from_checkpoint(p, CropBox(0, 0, 224), bf16=False, tta="none")
    assert det.tta == "none" and not isinstance(det.model, SymmetryAverage)

    base = ["--checkpoint", str(p), "--dataset", "synthetic", "--synthetic-images", "2",
            "--input-size", "64", "--all", "--no-bf16", "--json"]
    capsys.readouterr()
    assert evaluate.main(base) == 0
    assert json.loads(capsys.readouterr().out)["tta"] == "rot4"
    assert evaluate.main(base + ["--tta", "none"]) == 0
    assert json.loads(capsys.readouterr().out)["tta"] == "none"

    checkpoint.update_metadata(p, {"inference": {"tta": "spin"}})
    with pytest.raises(checkpoint.CheckpointError, match=r"m\.pt.*'spin'"):
        checkpoint.inference_tta(checkpoint.read(p))
    assert evaluate.main(base) == 2
    assert "'spin'" in capsys.readouterr().err
    checkpoint.update_metadata(p, {"inference": None})
    assert checkpoint.read(p).metadata == {"epoch": 2}

    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    assert nets_main(["--set-tta", "rot4", "--checkpoint", str(junk)]) == 2
    assert "junk.pt" in capsys.readouterr().err
    assert nets_main(["--set-tta", "rot4"]) == 2
    assert "--checkpoint" in capsys.readouterr().err


class BarData(torch.utils.data.Dataset):
    """Bars at a few angles, each labelled with the grasp BarNet proposes for it."""

    ANGLES = (45.0, -60.0, 89.0, 0.0)

    def __len__(self):
        return len(self.ANGLES)

    def __getitem__(self, i):
        x, _ = _bar_image(math.radians(self.ANGLES[i]), cx=24.0 + 4 * i)
        return {"x": x[0], "index": i}

    def rectangles(self, i):
        _, bar = _bar_image(math.radians(self.ANGLES[i]), cx=24.0 + 4 * i)
        return [GraspRectangle.from_params(bar.x, bar.y, bar.angle, 30.0, 15.0)]


class FixedAngleNet(BarNet):
    """BarNet with every grasp's angle forced to 0 (cos 2 theta = 1, sin 2 theta = 0)."""

    def forward(self, x):
        pos, cos, sin, width = super().forward(x)
        return pos, (pos > 0).float(), torch.zeros_like(sin), width


def test_experiment_scores_every_mode_like_evaluate():
    from experiments.tta_modes import score_modes
    from twin.evaluate import rectangle_accuracy

    data = BarData()
    res = score_modes(BarNet(), data, batch_size=3, progress=False)
    assert set(res) == set(TTA_MODES)
    assert all(r["correct"] == r["n_images"] == 4 and r["misses"] == {} for r in res.values())
    # A network blind to orientation: the 0-degree bar is right, the others miss on angle, and
    # averaging over rotations cannot invent an orientation it never predicted.
    res = score_modes(FixedAngleNet(), data, batch_size=3, progress=False)
    for mode in ("none", "flip"):
        assert res[mode]["correct"] == 1 and res[mode]["misses"] == {"angle": 3}, mode
        plain = rectangle_accuracy(with_tta(FixedAngleNet(), mode), data, bf16=False)
        assert (plain.correct, dict((k, v) for k, v in plain.misses.items() if v)) == \
            (res[mode]["correct"], res[mode]["misses"])


def test_shipped_checkpoints_record_valid_modes():
    from twin import paths
    from twin.nets import checkpoint

    modes = {p.name: checkpoint.inference_tta(checkpoint.read(p))
             for p in sorted(paths.CHECKPOINTS_DIR.glob("*.pt"))}
    assert modes == {"sparse-ginnet-k50.pt": "rot4", "sparse-ginnet-k50-isolated.pt": "rot4",
                     "sparse-grconvnet-k10.pt": "rot4",
                     "sparse-grconvnet-k10-isolated.pt": "none"}


def test_input_scale_experiment_scores_sizes_and_width_factors(tmp_path, capsys):
    from experiments.input_scale import main, scaled, score_size, width_ratio

    g = GraspRectangle.from_params(20.0, 30.0, 0.4, 30.0, 12.0, quality=0.8)
    assert scaled(g, 1.0) is g
    h = scaled(g, 0.5)
    assert (h.x, h.y, h.angle, h.quality) == pytest.approx((g.x, g.y, g.angle, g.quality))
    assert (h.opening, h.jaw) == pytest.approx((15.0, 6.0))
    near = GraspRectangle.from_params(22.0, 30.0, 0.5, 20.0, 9.0)
    turned = GraspRectangle.from_params(20.0, 30.0, 0.4 + math.radians(60), 10.0, 9.0)
    far = GraspRectangle.from_params(40.0, 30.0, 0.4, 10.0, 9.0)
    assert width_ratio(g, [near, turned, far], radius_px=6.0) == pytest.approx(1.5)
    assert width_ratio(g, [turned, far], radius_px=6.0) is None

    # The equivariant fake proposes exactly the labelled grasp: every image is right at factor 1
    # and in every mode; shrunk to 0.3 its rectangles overlap the labels too little (IoU 0.09).
    res = score_size(BarNet(), BarData(), ["none", "rot4"], [1.0, 0.3], size=SIZE)
    for mode in ("none", "rot4"):
        r1, r3 = res[mode][1.0], res[mode][0.3]
        assert (r1["correct"], r1["n_images"], r1["misses"]) == (4, 4, {})
        assert r1["width_ratio_median"] == pytest.approx(1.0, abs=0.05)
        assert (r3["correct"], r3["misses"]) == (0, {"iou": 4})
        assert r3["width_ratio_median"] == pytest.approx(0.3, abs=0.02)

    missing = tmp_path / "none.pt"
    assert main(["--checkpoint", str(missing), "--data", str(tmp_path)]) == 2
    assert "none.pt" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--checkpoint", str(missing), "--data", str(tmp_path), "--modes", "spin"])
    assert "spin" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--checkpoint", str(missing), "--data", str(tmp_path), "--sizes", "250"])
    assert "multiples of 4" in capsys.readouterr().err
