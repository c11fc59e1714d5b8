"""Dataset readers on the real Cornell / Jacquard samples, preprocessing, augmentation, splits."""
import json
import math
import os
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from conftest import SHARED_DATASETS
from twin.datasets import (
    AugmentConfig,
    CropBox,
    DatasetFormatError,
    DatasetNotFoundError,
    JacquardSource,
    SyntheticConfig,
    SyntheticSource,
    fill_invalid_depth,
    load_split,
    make_dataset,
    make_split,
    parse_cornell_rectangles,
    parse_jacquard_grasps,
    preprocess,
    sample_T_crop_image,
    sample_train_window,
    Split,
    save_split,
    split_fingerprint,
    write_jacquard_view,
)
from twin.datasets.io import read_depth, read_mask, read_rgb
from twin.datasets.pcd2tiff import main as pcd2tiff_main
from twin.datasets.pcd2tiff import read_pcd
from twin.perception.decode import NET_SIZE, decode_maps, rectangle_mask
from twin.grasp import angle_difference, iou, is_correct

REPO = Path(__file__).resolve().parents[1]
SAMPLES = SHARED_DATASETS
CORNELL = SAMPLES / "cornell"
JACQUARD_HASH = "1a1ec1cfe633adcdebbf11b1629fc16a"
JACQUARD = SAMPLES / "jacquard" / JACQUARD_HASH
JACQUARD_GRASPS = SAMPLES / "jacquard-grasps-only" / "jacquard_sample_grasps.txt"

needs_samples = pytest.mark.skipif(not SAMPLES.is_dir(), reason="real dataset samples not present")


def _expected_cornell_quads(path):
    """Independent reading of a Cornell file for the count checks: plain float parsing."""
    vals = [tuple(map(float, ln.split())) for ln in Path(path).read_bytes().decode().splitlines() if ln.strip()]
    return np.array(vals).reshape(-1, 4, 2)


# ======================================================================= Cornell
@needs_samples
def test_cornell_cpos_with_crlf_and_trailing_spaces():
    path = CORNELL / "03" / "pcd0312cpos.txt"
    raw = path.read_bytes()
    assert b"\r\n" in raw and b" \r\n" in raw  # the fixture really has CRLF and trailing spaces
    parsed = parse_cornell_rectangles(path)
    quads = _expected_cornell_quads(path)
    assert len(parsed.rectangles) == len(quads) == raw.count(b"\n") // 4 == 10
    assert parsed.skipped_nan == 0
    for r, q in zip(parsed.rectangles, quads):
        np.testing.assert_array_equal(r.corners, q)
    first = parsed.rectangles[0]
    assert first.opening == pytest.approx(math.hypot(341 - 326, 257 - 244.483))


@needs_samples
def test_cornell_cneg():
    path = CORNELL / "03" / "pcd0312cneg.txt"
    parsed = parse_cornell_rectangles(path)
    assert len(parsed.rectangles) == len(_expected_cornell_quads(path)) == 1


@needs_samples
def test_cornell_rgb_and_depth_tiffs():
    for n in ("0100", "0101"):
        rgb = read_rgb(CORNELL / "01" / f"pcd{n}r.png")
        depth = read_depth(CORNELL / "01" / f"pcd{n}d.tiff")
        assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
        assert depth.shape == (480, 640) and depth.dtype == np.float32
        assert np.isfinite(depth).all() and 0 < np.median(depth) < 3  # metres
    assert read_rgb(CORNELL / "03" / "pcd0312r.png").shape == (480, 640, 3)


def test_an_image_without_usable_rectangles_is_named(tmp_path):
    src = SyntheticSource(SyntheticConfig(n_images=2, image_size=(240, 320)), seed=5)
    for i in range(2):
        raw = src.load(i)
        write_jacquard_view(tmp_path / "obj", f"{i}_obj", raw.rgb, raw.depth, raw.rectangles)
    grasps = tmp_path / "obj" / "1_obj_grasps.txt"
    for text, why in (("", "it holds no rectangle"), ("1;2;nan;4;5\n1;nan;3;4;5\n", "all 2 of its rectangles")):
        grasps.write_text(text)
        ds = make_dataset("twin", tmp_path, split=None)
        assert len(ds.rectangles(0)) > 0
        with pytest.raises(DatasetFormatError, match=f"{grasps}: no usable grasp rectangle: {why}"):
            ds.rectangles(1)
    p = tmp_path / "pcd0001cpos.txt"
    p.write_text("NaN NaN\n1 2\n3 4\n5 6\n")
    with pytest.raises(DatasetFormatError, match="all 1 of its rectangles have a NaN value"):
        parse_cornell_rectangles(p).required()


def test_hidden_folders_are_skipped_and_flat_jacquard_views_keep_their_object(tmp_path):
    src = SyntheticSource(SyntheticConfig(n_images=3, image_size=(240, 320)), seed=5)
    for i, (folder, prefix) in enumerate(((tmp_path / "obj", "0_obj"), (tmp_path / ".tmp" / "000007", "7_obj"),
                                          (tmp_path / "flat", "1_obj"))):
        raw = src.load(i)
        write_jacquard_view(folder, prefix, raw.rgb, raw.depth, raw.rectangles)
    ds = make_dataset("twin", tmp_path, split=None)
    assert ds.names == ["flat/1_obj", "obj/0_obj"]       # nothing from .tmp (a scene being written)
    flat = tmp_path / "flat"
    for f in list(flat.iterdir()):
        f.rename(flat / f.name.replace("1_obj", "1_1a1e"))
    write_jacquard_view(flat, "0_1a1e", src.load(0).rgb, src.load(0).depth, src.load(0).rectangles)
    views = make_dataset("jacquard", flat, split=None)
    assert [views.object_id(i) for i in range(2)] == ["1a1e", "1a1e"]   # Jacquard: <view>_<object>


def test_integer_depth_is_refused_not_read_as_metres(tmp_path):
    p = tmp_path / "d.tiff"
    cv2.imwrite(str(p), np.full((8, 8), 1200, np.uint16))
    with pytest.raises(DatasetFormatError, match=r"stored as integers \(uint16\), not as float metres"):
        read_depth(p)


def test_cornell_nan_rectangles_skipped_and_counted(tmp_path):
    p = tmp_path / "pcd0001cpos.txt"
    lines = ["10 10", "20 10", "20 15", "10 15",
             "NaN NaN", "30 30", "30 35", "NaN 35",
             "40 40 ", "50 40", "50 45", "40 45"]
    p.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    parsed = parse_cornell_rectangles(p)
    assert len(parsed.rectangles) == 2 and parsed.skipped_nan == 1
    assert parsed.rectangles[1].center == pytest.approx((45, 42.5))


@pytest.mark.parametrize("lines,bad_line", [
    (["1 2", "3 4", "5 6", "7 8", "9 10", "11 12 13"], 6),
    (["1 2", "3 4", "5 x", "7 8"], 3),
    (["1 2", "3 4", "5 6", "7 8", "", "9 10"], 6),  # incomplete last rectangle
])
def test_cornell_malformed_line_names_file_and_line(tmp_path, lines, bad_line):
    p = tmp_path / "pcd0002cpos.txt"
    p.write_text("\r\n".join(lines) + "\r\n")
    with pytest.raises(DatasetFormatError) as ei:
        parse_cornell_rectangles(p)
    assert ei.value.line == bad_line
    assert str(p) in str(ei.value) and f"line {bad_line}" in str(ei.value)


def test_missing_paths_are_named(tmp_path):
    missing = tmp_path / "nope"
    for call in (lambda: parse_cornell_rectangles(missing / "pcd0100cpos.txt"),
                 lambda: parse_jacquard_grasps(missing / "g.txt"),
                 lambda: make_dataset("cornell", missing),
                 lambda: make_dataset("jacquard", missing),
                 lambda: read_depth(missing / "d.tiff"),
                 lambda: load_split(missing / "split.json")):
        with pytest.raises(DatasetNotFoundError) as ei:
            call()
        assert str(missing) in str(ei.value)
    with pytest.raises(ValueError):
        make_dataset("imagenet", tmp_path)


def _cornell_layout(tmp_path):
    """A Cornell-layout folder built from links to the real samples (nothing is copied): image 0312
    with its real rectangles and a real 480x640 depth tiff of another image, and image 0100 with its
    own RGB + depth and rectangles written here."""
    root = tmp_path / "cornell"
    (root / "03").mkdir(parents=True)
    (root / "01").mkdir()
    for name in ("pcd0312r.png", "pcd0312cpos.txt", "pcd0312cneg.txt"):
        os.symlink(CORNELL / "03" / name, root / "03" / name)
    os.symlink(CORNELL / "01" / "pcd0100d.tiff", root / "03" / "pcd0312d.tiff")
    for name in ("pcd0100r.png", "pcd0100d.tiff"):
        os.symlink(CORNELL / "01" / name, root / "01" / name)
    (root / "01" / "pcd0100cpos.txt").write_text("300 200\n340 200\n340 220\n300 220\n")
    return root


@needs_samples
def test_cornell_dataset_items_and_rectangles(tmp_path):
    root = _cornell_layout(tmp_path)
    ds = make_dataset("cornell", root, split=None)
    assert ds.names == ["01/pcd0100", "03/pcd0312"] and len(ds) == 2
    item = ds[1]
    assert item["x"].shape == (4, NET_SIZE, NET_SIZE) and item["x"].dtype == torch.float32
    assert item["y"].shape == (4, NET_SIZE, NET_SIZE) and item["y"].dtype == torch.float32
    assert item["index"] == 1 and torch.isfinite(item["x"]).all()
    gt = ds.rectangles(1)
    img_rects = parse_cornell_rectangles(root / "03" / "pcd0312cpos.txt").rectangles
    assert len(gt) == len(img_rects) == 10
    s = NET_SIZE / 480  # centre square 480 of 640 -> 224
    assert gt[0].opening == pytest.approx(img_rects[0].opening * s)
    assert gt[0].x == pytest.approx((img_rects[0].x - 80 + 0.5) * s - 0.5)
    # The targets carry exactly these rectangles: decoding them is correct under the metric.
    assert is_correct(decode_maps(item["y"]), gt)
    assert ds.object_id(1) == "03/pcd0312"
    # GR-ConvNet's crop: 224 px at native resolution, centred on the grasps.
    ds2 = make_dataset("cornell", root, split=None, crop_side=224, crop_centre="grasps")
    g2 = ds2.rectangles(1)[0]
    assert g2.opening == pytest.approx(img_rects[0].opening)


@needs_samples
def test_cornell_missing_depth_names_file_and_converter(tmp_path):
    root = tmp_path / "c"
    (root / "03").mkdir(parents=True)
    for name in ("pcd0312r.png", "pcd0312cpos.txt"):
        os.symlink(CORNELL / "03" / name, root / "03" / name)
    with pytest.raises(DatasetNotFoundError) as ei:
        make_dataset("cornell", root)
    assert "pcd0312d.tiff" in str(ei.value) and "pcd2tiff" in str(ei.value)


def test_cornell_object_map_and_object_wise_split(tmp_path):
    root = tmp_path / "c"
    (root / "01").mkdir(parents=True)
    rgb = np.zeros((48, 64, 3), np.uint8)
    for k in range(6):
        stem = root / "01" / f"pcd01{k:02d}"
        cv2.imwrite(f"{stem}r.png", rgb)
        cv2.imwrite(f"{stem}d.tiff", np.ones((48, 64), np.float32))
        Path(f"{stem}cpos.txt").write_text("10 10\n20 10\n20 15\n10 15\n")
    omap = tmp_path / "objects.txt"
    omap.write_text("# image object\n" + "".join(f"{100 + k} {k // 2} thing\n" for k in range(6)))
    tr = make_dataset("cornell", root, split=0.7, object_wise=True, object_map=omap)
    te = make_dataset("cornell", root, split=0.7, object_wise=True, train=False, object_map=omap)
    objs_tr = {tr.object_id(i) for i in range(len(tr))}
    objs_te = {te.object_id(i) for i in range(len(te))}
    assert objs_tr and objs_te and not objs_tr & objs_te
    assert len(tr) + len(te) == 6 and len(objs_tr) == 2  # round(0.7 * 3 objects)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        make_dataset("cornell", root, split=0.5, object_wise=True)
    assert any("image-wise" in str(x.message) for x in w)
    omap.write_text("100 0\nbad line\n")
    with pytest.raises(DatasetFormatError) as ei:
        make_dataset("cornell", root, object_map=omap)
    assert ei.value.line == 2


# ======================================================================= Jacquard
@needs_samples
def test_jacquard_rgb_masks_and_both_depths():
    for view in (0, 1):
        pre = JACQUARD / f"{view}_{JACQUARD_HASH}"
        rgb = read_rgb(f"{pre}_RGB.png")
        mask = read_mask(f"{pre}_mask.png")
        perfect = read_depth(f"{pre}_perfect_depth.tiff")
        stereo = read_depth(f"{pre}_stereo_depth.tiff")
        assert rgb.shape == (1024, 1024, 3) and mask.shape == (1024, 1024)
        assert 0 < mask.sum() < mask.size
        assert perfect.shape == stereo.shape == (1024, 1024)
        assert perfect.dtype == stereo.dtype == np.float32
        assert np.isfinite(perfect).all() and perfect.min() > 0  # metres, no holes
        assert (stereo <= 0).any()  # stereo marks its holes with -1
        filled = fill_invalid_depth(stereo)
        assert (filled > 0).all() and np.isfinite(filled).all()
        assert _tiff_compression(f"{pre}_perfect_depth.tiff") == 5  # LZW, and OpenCV read it


def _tiff_compression(path):
    """TIFF tag 259 (Compression) of the first image, read from the file header."""
    b = Path(path).read_bytes()
    e = "<" if b[:2] == b"II" else ">"
    off = struct.unpack(e + "I", b[4:8])[0]
    n = struct.unpack(e + "H", b[off:off + 2])[0]
    for k in range(n):
        tag, typ, _cnt, val = struct.unpack(e + "HHI4s", b[off + 2 + 12 * k: off + 14 + 12 * k])
        if tag == 259:
            return struct.unpack(e + "H", val[:2])[0]
    return None


@needs_samples
def test_jacquard_grasp_file_counts():
    text = JACQUARD_GRASPS.read_text()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    parsed = parse_jacquard_grasps(JACQUARD_GRASPS)
    assert len(parsed.rectangles) == len(lines) == 127 and parsed.skipped_nan == 0
    unique = parse_jacquard_grasps(JACQUARD_GRASPS, unique=True)
    assert len(unique.rectangles) == len({tuple(ln.split(";")[:4]) for ln in lines}) == 39
    x, y, th, op, jaw = map(float, lines[0].split(";"))
    g = parsed.rectangles[0]
    assert (g.x, g.y) == pytest.approx((x, y))
    assert math.degrees(g.angle) == pytest.approx(-th)
    assert (g.opening, g.jaw) == pytest.approx((op, jaw))


def test_jacquard_malformed_and_nan_lines(tmp_path):
    p = tmp_path / "0_a_grasps.txt"
    p.write_text("1;2;3;4;5\n1;2;nan;4;5\n1;2;3;4\n")
    with pytest.raises(DatasetFormatError) as ei:
        parse_jacquard_grasps(p)
    assert ei.value.line == 3 and str(p) in str(ei.value)
    p.write_text("1;2;3;4;5\n1;2;nan;4;5\n\n")
    parsed = parse_jacquard_grasps(p)
    assert len(parsed.rectangles) == 1 and parsed.skipped_nan == 1


def _jacquard_layout(tmp_path):
    """Jacquard layout of links to the real views, with the real grasp file as both views' grasps."""
    root = tmp_path / "jacquard"
    obj = root / JACQUARD_HASH
    obj.mkdir(parents=True)
    for f in JACQUARD.iterdir():
        os.symlink(f, obj / f.name)
    for view in (0, 1):
        os.symlink(JACQUARD_GRASPS, obj / f"{view}_{JACQUARD_HASH}_grasps.txt")
    return root


@needs_samples
@pytest.mark.parametrize("depth", ["perfect", "stereo"])
def test_jacquard_dataset(tmp_path, depth):
    root = _jacquard_layout(tmp_path)
    ds = make_dataset("jacquard", root, split=None, depth=depth)
    assert len(ds) == 2 and ds.object_id(0) == ds.object_id(1) == JACQUARD_HASH
    item = ds[0]
    x = item["x"]
    assert x.shape == (4, NET_SIZE, NET_SIZE) and torch.isfinite(x).all()
    assert x[0].abs().max() <= 1.0
    gt = ds.rectangles(0)
    assert len(gt) == 127
    assert gt[0].opening == pytest.approx(25.5 * NET_SIZE / 1024)
    raw = ds.raw(0)
    assert raw.mask is not None and raw.mask.shape == (1024, 1024)
    assert isinstance(ds.source, JacquardSource)
    with pytest.raises(ValueError):
        make_dataset("jacquard", root, depth="lidar")


@needs_samples
def test_jacquard_missing_grasp_file_is_named(tmp_path):
    obj = tmp_path / "j" / JACQUARD_HASH
    obj.mkdir(parents=True)
    for f in JACQUARD.iterdir():
        os.symlink(f, obj / f.name)
    with pytest.raises(DatasetNotFoundError) as ei:
        make_dataset("jacquard", tmp_path / "j")
    assert f"{JACQUARD_HASH}_grasps.txt" in str(ei.value)


def test_twin_layout_any_aspect_round_trip(tmp_path):
    src = SyntheticSource(SyntheticConfig(n_images=3, image_size=(240, 320)), seed=5)
    for i in range(3):
        raw = src.load(i)
        write_jacquard_view(tmp_path / f"obj{i % 2}", f"{i}_obj{i % 2}", raw.rgb, raw.depth,
                            raw.rectangles, mask=raw.depth < raw.depth.max())
    ds = make_dataset("twin", tmp_path, split=None)
    assert len(ds) == 3 and ds.kind == "twin"
    assert {ds.object_id(i) for i in range(3)} == {"obj0", "obj1"}
    for i, name in enumerate(ds.names):
        k = int(name.split("/")[1].split("_")[0])
        raw = src.load(k)
        back = ds.raw(i)
        np.testing.assert_array_equal(back.rgb, raw.rgb)
        np.testing.assert_array_equal(back.depth, raw.depth)
        assert len(back.rectangles) == len(raw.rectangles)
        for a, b in zip(back.rectangles, raw.rectangles):
            # The x;y;theta line keeps the grasp, not the corner order (theta is modulo 180).
            assert a.center == pytest.approx(b.center, abs=1e-3)
            assert (a.opening, a.jaw) == pytest.approx((b.opening, b.jaw), abs=1e-3)
            assert math.degrees(angle_difference(a.angle, b.angle)) < 1e-3
            assert iou(a, b) > 0.9999
        assert ds[i]["x"].shape == (4, NET_SIZE, NET_SIZE)  # centre 240 square of 320x240
    tr = make_dataset("twin", tmp_path, split=0.5, object_wise=True)
    te = make_dataset("twin", tmp_path, split=0.5, object_wise=True, train=False)
    assert {tr.object_id(i) for i in range(len(tr))}.isdisjoint({te.object_id(i) for i in range(len(te))})


# ======================================================================= preprocessing
def test_preprocess_channels_normalisation_and_transform():
    h, w = 300, 400
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = 200  # red image
    depth = np.full((h, w), 0.8, np.float32)
    depth[:50, :50] = np.nan
    depth[60:70, 60:70] = 0.0
    depth[150, 250] = 3.5  # far outlier: clipped at +1 m after mean removal
    rgb[100, 300] = 255  # a marker to follow through the transform
    pre = preprocess(rgb, depth)
    x = pre.x
    assert x.shape == (4, NET_SIZE, NET_SIZE) and x.dtype == np.float32 and np.isfinite(x).all()
    assert pre.box == CropBox(50, 0, 300)
    assert abs(float(x[0].mean())) < 1e-3 and float(x[0].max()) <= 1.0
    assert x[1].mean() > x[2].mean() == pytest.approx(x[3].mean())  # channel order R, G, B
    assert abs(float(x[1:].mean())) < 1e-5
    # The marker lands where T_net_image says (within the resampling blur).
    p = pre.T_net_image @ np.array([300.0, 100.0, 1.0])
    g = x[2]
    r, c = np.unravel_index(np.argmax(g), g.shape)
    assert abs(c - p[0]) <= 1.0 and abs(r - p[1]) <= 1.0
    # Explicit box.
    pre2 = preprocess(rgb, depth, CropBox(176, 0, 224))
    assert pre2.T_net_image == pytest.approx(np.array([[1, 0, -176], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(ValueError):
        preprocess(rgb, depth[:10])


def test_fill_invalid_depth_nearest():
    d = np.array([[1.0, np.nan, 2.0], [0.0, 1.5, -1.0]], np.float32)
    f = fill_invalid_depth(d)
    assert np.isfinite(f).all() and (f > 0).all()
    assert f[0, 1] in (1.0, 1.5, 2.0) and f[1, 0] in (1.0, 1.5)
    assert (fill_invalid_depth(np.zeros((3, 3))) == 0).all()
    g = fill_invalid_depth(d, "inpaint")
    assert np.isfinite(g).all()


# ======================================================================= augmentation
def test_augmentation_keeps_rectangles_on_the_image():
    """Paint the ground-truth rectangles into the image, augment, and check that the painted pixels
    and the transformed rectangles coincide."""
    src = SyntheticSource(SyntheticConfig(n_images=4, image_size=(240, 320), n_boxes=(2, 3)), seed=1)
    cfg = AugmentConfig(max_rotation_deg=180, zoom_range=(0.5, 1.0), max_shift=0.1)
    rng = np.random.default_rng(7)
    for i in range(4):
        raw = src.load(i)
        rgb = np.zeros_like(raw.rgb)
        for r in raw.rectangles:
            rgb[rectangle_mask(r, raw.rgb.shape[:2])] = 255
        box = CropBox.centred(*raw.rgb.shape[:2])
        T = sample_T_crop_image(rng, box, cfg)
        pre = preprocess(rgb, raw.depth, box, T_crop_image=T)
        painted = pre.x[1] > pre.x[1].min() + 0.5
        drawn = np.zeros_like(painted)
        for r in raw.rectangles:
            drawn |= rectangle_mask(r.transformed(pre.T_net_image), painted.shape)
        inter, union = (painted & drawn).sum(), (painted | drawn).sum()
        assert union > 0 and inter / union > 0.8


def test_augmented_items_put_grasps_on_the_boxes():
    ds = make_dataset("synthetic", None, split=None, augment=True, rng=np.random.default_rng(3),
                      n_images=6, n_boxes=(1, 2))
    for i in range(len(ds)):
        item = ds[i]
        pos = item["y"][0] > 0
        depth = item["x"][0]
        assert pos.any()
        # Box tops are nearer than the table: grasp centres sit on raised pixels.
        table = torch.quantile(depth.flatten(), 0.9)
        assert (depth[pos] < table - 0.01).float().mean() > 0.95
    a = make_dataset("synthetic", None, split=None, augment=True, rng=np.random.default_rng(9), n_images=2)
    b = make_dataset("synthetic", None, split=None, augment=True, rng=np.random.default_rng(9), n_images=2)
    assert torch.equal(a[0]["x"], b[0]["x"]) and torch.equal(a[1]["y"], b[1]["y"])
    plain = make_dataset("synthetic", None, split=None, n_images=2)
    assert not torch.equal(a[0]["x"], plain[0]["x"])


def test_augmentation_rotation_changes_angles_consistently():
    src = SyntheticSource(SyntheticConfig(n_images=1), seed=0)
    raw = src.load(0)
    box = CropBox.centred(224, 224)
    cfg = AugmentConfig(max_rotation_deg=180, zoom_range=(1.0, 1.0), max_shift=0.0)
    rng = np.random.default_rng(0)
    probe = np.random.default_rng(0)
    T = sample_T_crop_image(rng, box, cfg)
    phi = math.radians(probe.uniform(-180, 180))
    r0 = raw.rectangles[0]
    r1 = r0.transformed(T)
    assert math.degrees(angle_difference(r1.angle, r0.angle + phi)) == pytest.approx(0, abs=1e-6)
    assert r1.opening == pytest.approx(r0.opening)


# ======================================================================= training windows
def _held(centres, x0, y0, side):
    px = np.rint(np.asarray(centres)).astype(int)
    return ((px[:, 0] >= x0) & (px[:, 0] < x0 + side) & (px[:, 1] >= y0) & (px[:, 1] < y0 + side))


def test_train_window_holds_every_centre_that_fits_and_moves():
    rng = np.random.default_rng(0)
    centres = np.array([[100.2, 120.0], [140.0, 90.7], [118.0, 150.0]])   # span 40 x 60 px
    corners = set()
    for _ in range(200):
        x0, y0 = sample_train_window(rng, centres, 224, 112)
        assert 0 <= x0 <= 112 and 0 <= y0 <= 112
        assert _held(centres, x0, y0, 112).all()
        corners.add((x0, y0))
    assert len(corners) > 50          # a random place among the windows that hold them all


def test_train_window_when_the_grasps_span_more_than_it():
    # Two objects 150 px apart, 3 and 1 labels: no 64-px window holds both; each window holds
    # its anchor and the most centres possible with it, and both objects get windows.
    centres = np.array([[30.0, 30.0], [34.0, 31.0], [28.0, 36.0], [180.0, 190.0]])
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(100):
        x0, y0 = sample_train_window(rng, centres, 224, 64)
        held = _held(centres, x0, y0, 64)
        assert held.sum() in (3, 1) and (held[:3].all() or held[3])
        seen.add(int(held.sum()))
    assert seen == {1, 3}
    # No centre on the input (none, or all outside it): any window, still inside the input.
    for c in (np.zeros((0, 2)), np.array([[-5.0, 10.0], [300.0, 3.0]])):
        x0, y0 = sample_train_window(rng, c, 224, 112)
        assert 0 <= x0 <= 112 and 0 <= y0 <= 112
    with pytest.raises(ValueError, match="window side"):
        sample_train_window(rng, centres, 64, 65)


@pytest.mark.parametrize("augment", [None, True])
def test_train_crop_cuts_input_and_targets_from_the_same_pixels(augment):
    """A cropped item is the window of the whole item: the same draws, then the window's draw;
    the Q map is 1 at every held grasp centre, moved by the window's corner."""
    opts = dict(split=None, augment=augment, n_images=4, n_boxes=(1, 2))
    cropped = make_dataset("synthetic", None, rng=np.random.default_rng(7), train_crop=112, **opts)
    whole = make_dataset("synthetic", None, rng=np.random.default_rng(7), **opts)
    for i in range(len(cropped)):
        item = cropped[i]
        x, y, rects = whole.input_and_targets(i)
        centres = np.array([r.center for r in rects])
        # whole.rng has drawn what cropped.rng had before its window: draw the window from a copy.
        probe = np.random.default_rng()
        probe.bit_generator.state = whole.rng.bit_generator.state
        x0, y0 = sample_train_window(probe, centres, 224, 112)
        whole.rng.bit_generator.state = probe.bit_generator.state
        assert item["x"].shape == item["y"].shape == (4, 112, 112)
        np.testing.assert_array_equal(item["x"].numpy(), x[:, y0:y0 + 112, x0:x0 + 112])
        np.testing.assert_array_equal(item["y"].numpy(), y[:, y0:y0 + 112, x0:x0 + 112])
        held = _held(centres, x0, y0, 112)
        assert held.any()
        for (cx, cy) in centres[held]:
            assert item["y"][0, int(round(cy)) - y0, int(round(cx)) - x0] == 1.0
        # Width values are input pixels / WIDTH_NORM, unchanged: the window does not resize.
        assert set(np.unique(item["y"][3].numpy())) <= set(np.unique(y[3]))
    # The rectangle metric's ground truth stays that of the whole input.
    assert [r.center for r in cropped.rectangles(0)] == [r.center for r in whole.rectangles(0)]
    with pytest.raises(ValueError, match="train_crop"):
        make_dataset("synthetic", None, split=None, n_images=1, out_size=64, train_crop=65)


@pytest.mark.parametrize("augment", [None, True])
def test_cached_items_are_the_uncached_ones_and_load_once(augment, monkeypatch):
    cached = make_dataset("synthetic", None, split=None, augment=augment, n_images=3,
                          rng=np.random.default_rng(2), cache=True)
    plain = make_dataset("synthetic", None, split=None, augment=augment, n_images=3,
                         rng=np.random.default_rng(2))
    loads = []
    load = cached.source.load
    monkeypatch.setattr(cached.source, "load", lambda i: loads.append(i) or load(i))
    for _ in range(2):
        for i in range(3):
            a, b = cached[i], plain[i]
            assert torch.equal(a["x"], b["x"]) and torch.equal(a["y"], b["y"])
    assert sorted(loads) == [0, 1, 2]
    cached[0]["x"].zero_()                      # an item is a copy: the cache is untouched
    plain[0]                                    # (the same draws on both sides)
    assert torch.equal(cached[0]["x"], plain[0]["x"])


# ======================================================================= synthetic
def test_synthetic_is_deterministic_and_labelled():
    cfg = SyntheticConfig(n_images=5, n_boxes=(1, 3), grasps_per_box=4)
    a, b = SyntheticSource(cfg, seed=2), SyntheticSource(cfg, seed=2)
    for i in (4, 0, 2):
        ra, rb = a.load(i), b.load(i)
        np.testing.assert_array_equal(ra.rgb, rb.rgb)
        np.testing.assert_array_equal(ra.depth, rb.depth)
        assert len(ra.rectangles) % 4 == 0 and ra.rectangles
        for r in ra.rectangles:  # every grasp centre is on a box
            assert ra.depth[int(round(r.y)), int(round(r.x))] < cfg.table_depth_m
    assert not np.array_equal(a.load(0).rgb, a.load(1).rgb)
    assert not np.array_equal(a.load(0).rgb, SyntheticSource(cfg, seed=3).load(0).rgb)


def test_synthetic_dataset_items():
    ds = make_dataset("synthetic", None, split=0.5, n_images=8)
    te = make_dataset("synthetic", None, split=0.5, n_images=8, train=False)
    assert len(ds) == len(te) == 4 and set(ds.names).isdisjoint(te.names)
    item = ds[0]
    assert set(item) == {"x", "y", "index"}
    assert is_correct(decode_maps(item["y"]), ds.rectangles(0))
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=2)))
    assert batch["x"].shape == (2, 4, NET_SIZE, NET_SIZE) and batch["index"].tolist() == [0, 1]


# ======================================================================= splits
def test_split_determinism_disjointness_and_fractions():
    names = [f"img{k:03d}" for k in range(20)]
    for frac in (0.1, 0.3, 0.5, 0.7, 0.9):
        s1 = make_split(names, None, frac, seed=4)
        s2 = make_split(names, None, frac, seed=4)
        assert s1 == s2
        assert set(s1.train).isdisjoint(s1.test) and set(s1.train) | set(s1.test) == set(names)
        assert len(s1.train) == round(frac * 20)
    assert make_split(names, None, 0.5, seed=4).train != make_split(names, None, 0.5, seed=5).train
    assert make_split(names, None, 0.1, seed=0).test  # small fractions still leave both sides


def test_split_fingerprint_tells_splits_apart():
    names = [f"img{k:03d}" for k in range(20)]
    s = make_split(names, None, 0.9, seed=0)
    fp = split_fingerprint(s)
    assert fp == split_fingerprint(make_split(list(reversed(names)), None, 0.9, seed=0))
    assert (fp["train"], fp["test"]) == (18, 2)
    # one more sample reshuffles everything: the fingerprint changes with the sides
    grown = make_split(names + ["img020"], None, 0.9, seed=0)
    assert split_fingerprint(grown) != fp
    swapped = Split(s.test + s.train[:16], s.train[16:], 0.9, False, 0)   # same sizes, other names
    assert split_fingerprint(swapped)["digest"] != fp["digest"]


def test_object_wise_split_keeps_objects_together():
    names = [f"o{k // 3}/v{k % 3}" for k in range(30)]
    objects = [n.split("/")[0] for n in names]
    s = make_split(names, objects, 0.7, object_wise=True, seed=1)
    tr = {n.split("/")[0] for n in s.train}
    te = {n.split("/")[0] for n in s.test}
    assert tr.isdisjoint(te) and len(tr) == 7 and len(te) == 3
    with pytest.raises(ValueError):
        make_split(names, None, 0.7, object_wise=True)
    with pytest.raises(ValueError):
        make_split(names, objects, 0.0)


def test_split_file_save_load_and_reuse(tmp_path):
    f = tmp_path / "splits" / "synth.json"
    a = make_dataset("synthetic", None, split=0.7, seed=3, split_file=f, n_images=10)
    assert f.is_file()
    doc = json.loads(f.read_text())
    assert doc["train_fraction"] == 0.7 and len(doc["train"]) == 7 and doc["kind"] == "synthetic"
    # Reloaded, not recomputed: a different seed gives the same split from the file.
    b = make_dataset("synthetic", None, split=0.7, seed=99, split_file=f, n_images=10)
    assert a.names == b.names
    t = make_dataset("synthetic", None, split=0.7, seed=3, split_file=f, train=False, n_images=10)
    assert set(t.names).isdisjoint(a.names) and len(t) == 3
    with pytest.raises(DatasetFormatError):
        make_dataset("synthetic", None, split=0.5, split_file=f, n_images=10)
    with pytest.raises(DatasetFormatError):  # names not in a smaller dataset
        make_dataset("synthetic", None, split=0.7, split_file=f, n_images=4)
    sp = load_split(f)
    save_split(sp, tmp_path / "copy.json")
    assert load_split(tmp_path / "copy.json") == sp
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "twin-split-v1",\n "train": [1, 2]\n')
    with pytest.raises(DatasetFormatError) as ei:
        load_split(bad)
    assert str(bad) in str(ei.value)
    bad.write_text(json.dumps({"format": "twin-split-v1", "train": ["a"], "test": ["a"],
                               "train_fraction": 0.5, "object_wise": False, "seed": 0}))
    with pytest.raises(DatasetFormatError, match="both train and test"):
        load_split(bad)


# ======================================================================= pcd2tiff
PCD_HEADER = """# .PCD v.7 - Point Cloud Data file format
FIELDS x y z rgb index
SIZE 4 4 4 4 4
TYPE F F F F U
COUNT 1 1 1 1 1
WIDTH {n}
HEIGHT 1
POINTS {n}
DATA ascii
"""


def _write_pcd(path, pts, crlf=False):
    body = "".join(f"{x} {y} {z} 4.8e-39 {i}\n" for x, y, z, i in pts)
    text = PCD_HEADER.format(n=len(pts)) + body
    path.write_bytes(text.replace("\n", "\r\n").encode() if crlf else text.encode())


def test_pcd2tiff_converts_points_to_metres(tmp_path):
    folder = tmp_path / "01"
    folder.mkdir()
    pts = [(300.0, 400.0, 0.0, 0), (0.0, 0.0, 700.0, 7), (1.0, 2.0, 2.0, 6 * 4 - 1)]
    _write_pcd(folder / "pcd0100.txt", pts, crlf=True)
    pts_r, idx = read_pcd(folder / "pcd0100.txt")
    assert pts_r.shape == (3, 3) and idx.tolist() == [0, 7, 23]
    assert pcd2tiff_main([str(tmp_path), "--height", "4", "--width", "6"]) == 0
    d = read_depth(folder / "pcd0100d.tiff")
    assert d.shape == (4, 6)
    assert d[0, 0] == pytest.approx(0.5)  # range of (300, 400, 0) mm
    assert d[7 // 6, 7 % 6] == pytest.approx(0.7)
    assert d[3, 5] == pytest.approx(0.003)
    assert (d == 0).sum() == 24 - 3
    assert pcd2tiff_main([str(folder / "pcd0100.txt"), "--height", "4", "--width", "6", "--mode", "z",
                          "--overwrite"]) == 0
    assert read_depth(folder / "pcd0100d.tiff")[0, 0] == 0.0


def test_pcd2tiff_malformed_line(tmp_path, capsys):
    p = tmp_path / "pcd0200.txt"
    _write_pcd(p, [(1.0, 2.0, 3.0, 0), (1.0, 2.0, 3.0, 1)])
    with open(p, "a") as f:
        f.write("1 2 3\n")
    with pytest.raises(DatasetFormatError) as ei:
        read_pcd(p)
    assert ei.value.line == 12
    assert pcd2tiff_main([str(p)]) == 1
    assert "line 12" in capsys.readouterr().err


def test_pcd2tiff_truncated_cloud_is_refused(tmp_path):
    p = tmp_path / "pcd0201.txt"
    _write_pcd(p, [(1.0, 2.0, 3.0, 0), (1.0, 2.0, 3.0, 1), (1.0, 2.0, 3.0, 2)])
    p.write_text(p.read_text().rsplit("\n", 2)[0] + "\n")     # cut at a line boundary
    with pytest.raises(DatasetFormatError, match="declares POINTS 3 but the file holds 2 point lines"):
        read_pcd(p)


def test_pcd2tiff_command_line(tmp_path):
    _write_pcd(tmp_path / "pcd0300.txt", [(0.0, 0.0, 1000.0, 5)])
    res = subprocess.run([sys.executable, "-m", "twin.datasets.pcd2tiff", str(tmp_path)],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert res.returncode == 0, res.stderr
    assert read_depth(tmp_path / "pcd0300d.tiff")[0, 5] == pytest.approx(1.0)


@needs_samples
def test_cornell_object_wise_train_and_evaluate_with_an_object_map(tmp_path, capsys):
    from twin import evaluate, train

    root = _cornell_layout(tmp_path)
    objects = tmp_path / "objects.txt"
    objects.write_text("100 7 mug\n312 9 shoe\n")
    run = tmp_path / "run"
    assert train.main(["--model", "grconvnet", "--dataset", "cornell", "--path", str(root), "--object-wise",
                       "--object-map", str(objects), "--split", "0.5", "--epochs", "1", "--batch-size", "1",
                       "--input-size", "64", "--no-bf16", "--out", str(run)]) == 0
    split = json.loads((run / "split.json").read_text())
    assert split["object_wise"] and len(split["train"]) == len(split["test"]) == 1
    capsys.readouterr()
    # The checkpoint records its map: evaluate scores the held-out object without being told again.
    assert evaluate.main(["--checkpoint", str(run / "best.pt"), "--dataset", "cornell", "--path", str(root),
                          "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_images"] == 1
