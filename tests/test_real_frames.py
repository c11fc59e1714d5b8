"""The shipped networks on real sensor frames: where their best grasp lands on Cornell RGB-D
images (``experiments.real_frames``), and the depth-only judge of "on the object" it uses."""
import json

import numpy as np
import pytest

from conftest import SHARED_DATASETS
from experiments import real_frames as rf
from twin.perception.preprocess import CropBox
from twin.paths import CHECKPOINTS_DIR

FRAMES = SHARED_DATASETS / "cornell"
needs_frames = pytest.mark.skipif(not (FRAMES / "01" / "pcd0100d.tiff").is_file(),
                                  reason="the Cornell sample frames with depth are not present")


def _oblique_scene(seed=0):
    """A Kinect-like depth image: a tilted board 0.8-1.45 m away (bowed by 4 mm, 1.5 mm noise),
    a 20 mm block on it, and a wall rising at the crop's top edge."""
    h, w = 480, 640
    v, u = np.mgrid[0:h, 0:w].astype(float)
    inv = 1.0 / 1.45 + (1.0 / 0.8 - 1.0 / 1.45) * v / (h - 1)           # linear in inverse depth: a plane
    z = 1.0 / inv - 0.004 * (((u - 320) / 320) ** 2 + ((v - 240) / 240) ** 2)
    z[255:355, 262:305] -= 0.020                                        # the block
    z[:100, :] = 1.0                                                    # the wall behind, at the top
    z += np.random.default_rng(seed).normal(0.0, 0.0015, z.shape)
    return z.astype(np.float32)


def test_the_table_fit_finds_the_block_and_not_the_wall_behind():
    box = CropBox.centred(480, 640, rf.TWIN_CROP_SIDE)
    t = rf.fit_table(_oblique_scene(), box)
    assert t.inliers > 0.7 and t.residual < 0.003, (t.inliers, t.residual)
    ys, xs = np.nonzero(t.objects)
    assert 0.8 * 100 * 43 < len(ys) <= 100 * 43                          # the block's pixels, and only those
    assert ys.min() >= 255 and ys.max() < 355 and xs.min() >= 262 and xs.max() < 305
    assert rf.on_object(t, 283, 305) and not rf.on_object(t, 200, 300) and not rf.on_object(t, 300, 90)
    assert rf.height_at(t, 283, 305) == pytest.approx(0.020, abs=0.003)


def test_a_frame_without_depth_in_the_crop_is_refused_by_name():
    with pytest.raises(rf.UsageError, match="fewer than 100 pixels with depth"):
        rf.fit_table(np.zeros((480, 640), np.float32), CropBox.centred(480, 640, 320))


def test_bad_input_exits_2_and_names_it(tmp_path, capsys):
    assert rf.main(["--frames", str(tmp_path / "none")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert rf.main(["--frames", str(tmp_path)]) == 2
    assert "no Cornell frame with depth" in capsys.readouterr().err
    assert rf.main(["--frames", str(tmp_path), "--crop-side", "600"]) == 2
    assert "--crop-side 600" in capsys.readouterr().err
    (tmp_path / "01").mkdir()
    (tmp_path / "01" / "pcd0000r.png").write_bytes(b"")
    (tmp_path / "01" / "pcd0000d.tiff").write_bytes(b"")
    assert rf.main(["--frames", str(tmp_path), "--checkpoint", str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err
    # a frame OpenCV cannot read, and one of the wrong size, are named
    assert rf.main(["--frames", str(tmp_path), "--checkpoint", str(CHECKPOINTS_DIR / "sparse-grconvnet-k10.pt"),
                    "--out", str(tmp_path / "out")]) == 2
    assert "pcd0000r.png" in capsys.readouterr().err
    import cv2
    cv2.imwrite(str(tmp_path / "01" / "pcd0000r.png"), np.zeros((240, 320, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "01" / "pcd0000d.tiff"), np.ones((240, 320), np.float32))
    assert rf.main(["--frames", str(tmp_path), "--checkpoint", str(CHECKPOINTS_DIR / "sparse-grconvnet-k10.pt"),
                    "--out", str(tmp_path / "out")]) == 2
    assert "pcd0000r.png: 320 x 240 pixels, not Cornell's 640 x 480" in capsys.readouterr().err


def test_a_network_without_a_grasp_is_reported_as_such(tmp_path, monkeypatch, capsys):
    import cv2
    (tmp_path / "01").mkdir()
    cv2.imwrite(str(tmp_path / "01" / "pcd0000r.png"), np.full((480, 640, 3), 255, np.uint8))
    cv2.imwrite(str(tmp_path / "01" / "pcd0000d.tiff"), _oblique_scene())
    monkeypatch.setattr(rf, "best_grasps", lambda det, rgb, depth: ([], _NoDetection()))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert rf.main(["--frames", str(tmp_path), "--checkpoint", str(CHECKPOINTS_DIR / "sparse-grconvnet-k10.pt"),
                    "--out", str(tmp_path / "out")]) == 0
    assert "01/pcd0000 sparse-grconvnet-k10 (rot4): no grasp above the threshold" in capsys.readouterr().out
    r = json.loads((tmp_path / "out" / "report.json").read_text())["frames"]["01/pcd0000"]
    assert r["checkpoints"]["sparse-grconvnet-k10"] == {"tta": "rot4", "best": None, "height_above_table_mm": None,
                                                         "on_object": False, "on_object_of_top5": 0}


class _NoDetection:
    """A detection that proposed nothing (for ``draw``)."""
    grasps: list = []
    box = CropBox.centred(480, 640, rf.TWIN_CROP_SIDE)


@needs_frames
def test_the_sample_frames_table_and_object_are_found():
    box = CropBox.centred(480, 640, rf.TWIN_CROP_SIDE)
    frames = rf.find_frames(FRAMES)
    assert [name for name, _, _ in frames] == ["01/pcd0100", "01/pcd0101"]
    for name, rgb, depth in frames:
        t = rf.fit_table(rf.read_depth(depth), box)
        # one object on the board, a remote or a block: a blob of 2,000-6,000 pixels
        assert t.inliers > 0.6 and 2000 < t.objects.sum() < 6000, (name, t.inliers, t.objects.sum())


@needs_frames
@pytest.mark.parametrize("checkpoint", [
    "sparse-grconvnet-k10.pt",
    pytest.param("sparse-ginnet-k50.pt", marks=pytest.mark.xfail(
        strict=True, raises=AssertionError, reason="Sparse-GINNet's best grasp on these frames lies on the bare board or at "
                            "its far edge, not on the object")),
])
def test_the_best_grasp_of_each_sample_frame_lies_on_the_object(checkpoint, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))       # this machine's kernel plan, not kept
    report = rf.run(FRAMES, [CHECKPOINTS_DIR / checkpoint], out=tmp_path)
    assert len(report["frames"]) == 2
    for name, entry in report["frames"].items():
        r = entry["checkpoints"][checkpoint[:-3]]
        assert r["on_object"], (name, r)
    assert (tmp_path / "report.json").is_file() and len(list(tmp_path.glob("01_pcd010*.png"))) == 2
