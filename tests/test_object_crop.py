"""The object-centred crop: table plane from depth alone, the object's box, and its use by the
dataset, training / evaluation metadata and the grasp detector."""
import json

import numpy as np
import pytest

from conftest import SHARED_DATASETS
from twin.perception.preprocess import CropBox, object_crop


def tilted_table(h=480, w=640, f=614.0, tilt_deg=37.0, distance=0.75):
    """Metric depth of a table plane seen by a pinhole camera pitched ``tilt_deg`` from straight
    down (the D435 on Baxter's torso looks at the table at about this angle)."""
    t = np.radians(tilt_deg)
    n = np.array([0.0, -np.sin(t), np.cos(t)])            # plane normal in the camera frame
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], axis=-1)
    return (distance / (rays @ n)).astype(np.float32)


def with_block(depth, x0, y0, x1, y1, height=0.03):
    d = depth.copy()
    d[y0:y1, x0:x1] -= height
    return d


def test_finds_a_block_on_a_tilted_table():
    d = with_block(tilted_table(), 300, 200, 340, 230)
    oc = object_crop(d, 144)
    assert oc.found and oc.bbox == (300, 200, 339, 229) and oc.area == 40 * 30
    assert oc.box.side == 144
    cx, cy = oc.box.center
    assert abs(cx - 319.5) <= 0.5 and abs(cy - 214.5) <= 0.5


def test_noisy_depth_and_a_search_region():
    rng = np.random.default_rng(0)
    d = with_block(tilted_table(), 420, 300, 440, 318, height=0.012)
    d = d + rng.normal(0, 0.001, d.shape).astype(np.float32)
    d[rng.random(d.shape) < 0.02] = 0.0                    # dropouts
    d = with_block(d, 20, 20, 60, 60, height=0.10)         # a taller thing outside the region
    region = CropBox(300, 200, 260)
    oc = object_crop(d, 144, region)
    assert oc.found
    x0, y0, x1, y1 = oc.bbox
    assert abs((x0 + x1) / 2 - 429.5) <= 2 and abs((y0 + y1) / 2 - 308.5) <= 2


def test_empty_table_falls_back_to_the_region_centre():
    region = CropBox(100, 50, 300)
    oc = object_crop(tilted_table(), 144, region)
    assert not oc.found and oc.bbox is None
    assert oc.box == CropBox.centred(480, 640, 144, region.center)


def test_a_large_object_grows_the_box_and_it_stays_in_the_image():
    d = with_block(tilted_table(), 10, 100, 210, 160)       # 200 px long, at the left edge
    oc = object_crop(d, 144)
    assert oc.found and oc.box.side == int(np.ceil(1.15 * 200))
    assert oc.box.x0 == 0 and oc.box.y0 >= 0
    assert oc.box.x0 + oc.box.side <= 640 and oc.box.y0 + oc.box.side <= 480


def test_bad_arguments():
    with pytest.raises(ValueError, match="side"):
        object_crop(tilted_table(), 0)
    with pytest.raises(ValueError, match="depth"):
        object_crop(np.zeros((4, 4, 3)), 10)


def test_dataset_object_crop_keeps_labels_consistent():
    from twin.datasets import make_dataset

    ds = make_dataset("synthetic", split=None, n_images=4, crop_centre="object", crop_side=128)
    for i in range(len(ds)):
        pre, rects = ds.prepare(i, augment=False)
        assert pre.box.side >= 128
        gt = ds.rectangles(i)
        assert np.allclose([r.center for r in gt], [r.center for r in rects])
    with pytest.raises(ValueError, match="crop_side"):
        make_dataset("synthetic", split=None, n_images=2, crop_centre="object")


JACQUARD = SHARED_DATASETS / "jacquard"


@pytest.mark.skipif(not JACQUARD.is_dir(), reason="the Jacquard sample images are not present")
def test_finds_the_object_in_real_jacquard_images():
    from twin.datasets.io import read_depth, read_mask

    masks = sorted(JACQUARD.rglob("*_mask.png"))[:10]
    if not masks:
        pytest.skip("no Jacquard masks")
    for m in masks:
        depth = read_depth(str(m).replace("_mask.png", "_perfect_depth.tiff"))
        mask = read_mask(m) > 0
        oc = object_crop(depth, 512)
        assert oc.found, m
        ys, xs = np.nonzero(mask)
        cx, cy = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
        bx, by = (oc.bbox[0] + oc.bbox[2]) / 2, (oc.bbox[1] + oc.bbox[3]) / 2
        assert np.hypot(bx - cx, by - cy) < 0.1 * depth.shape[0], m


def test_training_stores_the_crop_and_evaluation_uses_it(tmp_path, monkeypatch, capsys):
    import twin.datasets
    from twin import evaluate, train
    from twin.nets import checkpoint

    out = tmp_path / "run"
    args = ["--model", "grconvnet", "--dataset", "synthetic", "--synthetic-images", "4", "--split", "0.5",
            "--batch-size", "2", "--input-size", "64", "--batches-per-epoch", "1", "--epochs", "1",
            "--crop-centre", "object", "--crop-side", "160", "--out", str(out)]
    assert train.main(args) == 0
    data = checkpoint.read(out / "best.pt").metadata["data"]
    assert data["crop_centre"] == "object" and data["crop_side"] == 160

    seen = {}
    real = twin.datasets.make_dataset

    def spy(*a, **kw):
        seen.update(kw)
        return real(*a, **kw)

    monkeypatch.setattr(twin.datasets, "make_dataset", spy)
    capsys.readouterr()
    assert evaluate.main(["--checkpoint", str(out / "best.pt"), "--dataset", "synthetic", "--json"]) == 0
    assert seen["crop_centre"] == "object" and seen["crop_side"] == 160
    assert json.loads(capsys.readouterr().out)["n_images"] == 2


def test_training_refuses_an_object_crop_without_a_side(tmp_path, capsys):
    from twin import train

    assert train.main(["--model", "grconvnet", "--dataset", "synthetic", "--crop-centre", "object",
                       "--out", str(tmp_path / "r")]) == 2
    assert "--crop-side" in capsys.readouterr().err


def test_detector_takes_the_crop_from_the_checkpoint(tmp_path):
    from twin.camera import RGBDFrame
    from twin.config import Intrinsics
    from twin.perception.detector import GraspDetector
    from twin.nets import build, checkpoint

    model = build("grconvnet")
    plain, zoom = tmp_path / "plain.pt", tmp_path / "zoom.pt"
    checkpoint.save(model, plain, metadata={"data": {"dataset": "twin"}})
    checkpoint.save(model, zoom, metadata={"data": {"dataset": "twin", "crop_centre": "object",
                                                     "crop_side": 144}})
    workspace = CropBox(180, 120, 280)
    depth = with_block(tilted_table(), 380, 300, 420, 330)
    rgb = np.full((480, 640, 3), 128, np.uint8)
    frame = RGBDFrame(rgb, depth, Intrinsics(640, 480, 614.0, 614.0, 320.0, 240.0), np.eye(4), 0.0)

    det = GraspDetector.from_checkpoint(plain, workspace, bf16=False).detect(frame)
    assert det.box == workspace and det.object_found is None

    detector = GraspDetector.from_checkpoint(zoom, workspace, bf16=False)
    assert detector.object_side == 144
    det = detector.detect(frame)
    assert det.object_found and det.box.side == 144
    assert det.box.center == pytest.approx((399.5, 314.5), abs=0.5)
    # The map back to the image goes through the object crop: its centre is the net's centre.
    c = det.T_net_image @ np.array([399.5, 314.5, 1.0])
    assert c[:2] == pytest.approx([111.5, 111.5], abs=0.5)


def test_a_process_reads_a_checkpoint_once_and_each_detector_gets_its_own_model(tmp_path, monkeypatch):
    import os

    import torch

    from twin.nets import build, checkpoint
    from twin.perception import detector as det_mod
    from twin.perception.detector import GraspDetector
    from twin.perception.preprocess import CropBox

    p = tmp_path / "net.pt"
    checkpoint.save(build("grconvnet"), p)
    reads = []
    real = checkpoint.read
    monkeypatch.setattr(checkpoint, "read", lambda path, *a, **k: reads.append(path) or real(path, *a, **k))
    a = GraspDetector.from_checkpoint(p, CropBox(0, 0, 224), bf16=False, sparse_kernel=False)
    b = GraspDetector.from_checkpoint(p, CropBox(0, 0, 224), bf16=False, sparse_kernel=False)
    assert len(reads) == 1                                    # built once in this process
    assert a.model is not b.model
    pa, pb = (next(d.model.parameters()) for d in (a, b))
    assert pa.data_ptr() != pb.data_ptr() and torch.equal(pa, pb)
    # A file written again is read again.
    checkpoint.save(build("grconvnet"), p)
    os.utime(p, ns=(p.stat().st_atime_ns, p.stat().st_mtime_ns + 1_000_000))
    GraspDetector.from_checkpoint(p, CropBox(0, 0, 224), bf16=False, sparse_kernel=False)
    assert len(reads) == 2
    det_mod._LOADED.clear()
