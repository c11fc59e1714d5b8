"""Targets <-> grasps: the width unit, the compact grasp area, the decode round trip."""
import math

import numpy as np
import pytest
import torch

from twin.perception.preprocess import CropBox, T_net_image_for
from twin.perception.decode import (
    NET_SIZE,
    WIDTH_NORM,
    decode,
    decode_maps,
    find_peaks,
    make_targets,
    rectangle_mask,
    to_image_pixels,
)
from twin.grasp import GraspRectangle, angle_difference

DEG = math.pi / 180


def test_targets_shape_values_and_width_unit():
    r = GraspRectangle.from_params(100, 120, 30 * DEG, 60, 24)
    t = make_targets([r])
    assert t.shape == (4, NET_SIZE, NET_SIZE) and t.dtype == np.float32
    pos, cos, sin, width = t
    assert pos[120, 100] == 1.0
    assert cos[120, 100] == pytest.approx(math.cos(60 * DEG))
    assert sin[120, 100] == pytest.approx(math.sin(60 * DEG))
    assert width[120, 100] == pytest.approx(60 / WIDTH_NORM)
    # Zero away from grasps, in all four maps.
    assert not t[:, 10, 10].any()
    assert set(np.unique(pos)) == {0.0, 1.0}


def test_compact_area_is_central_third_of_opening_and_full_jaw():
    r = GraspRectangle.from_params(100, 100, 0.0, 60, 24)  # opening along x
    pos = make_targets([r])[0]
    row = pos[100]
    cols = np.nonzero(row)[0]
    assert cols.min() == 90 and cols.max() == 110  # |dx| <= 60 / 6 = 10
    rows = np.nonzero(pos[:, 100])[0]
    assert rows.min() == 88 and rows.max() == 112  # |dy| <= 24 / 2 = 12


def test_rectangle_mask_marks_tiny_rectangles_and_clips_at_border():
    tiny = GraspRectangle.from_params(5.2, 7.9, 0.3, 0.5, 0.5)
    m = rectangle_mask(tiny, (20, 20))
    assert m.sum() == 1 and m[8, 5]
    edge = GraspRectangle.from_params(0, 0, 0.0, 40, 40)
    assert rectangle_mask(edge, (30, 30)).sum() == 21 * 21


ROUND_TRIP = [
    # x, y, angle (deg), opening, jaw  (network-input pixels)
    (112.0, 112.0, 0.0, 60.0, 20.0),
    (80.3, 140.7, 33.0, 45.0, 22.0),
    (150.5, 70.2, -61.0, 90.0, 30.0),
    (60.0, 60.0, 89.0, 30.0, 15.0),
    (170.0, 170.0, -89.5, 40.0, 40.0),
    (100.0, 130.0, 12.0, 25.0, 30.0),  # jaw wider than opening: a ridge-shaped Q
    (120.0, 90.0, 75.0, 120.0, 60.0),  # large area: a flat-topped Q
]


@pytest.mark.parametrize("x,y,a,opening,jaw", ROUND_TRIP)
def test_round_trip_rectangle_targets_decode(x, y, a, opening, jaw):
    r = GraspRectangle.from_params(x, y, a * DEG, opening, jaw)
    grasps = decode_maps(make_targets([r]), n=1)
    assert len(grasps) == 1
    g = grasps[0]
    assert math.hypot(g.x - x, g.y - y) <= 2.0
    assert math.degrees(angle_difference(g.angle, r.angle)) <= 3.0
    assert g.opening == pytest.approx(opening, rel=0.03)
    assert g.jaw == pytest.approx(0.5 * g.opening)
    # the smoothed target peaks at 1 up to rounding (1 + 2e-16 with AVX2's arithmetic)
    assert 0.2 < g.quality <= 1.0 + 1e-12


def test_round_trip_random_rectangles():
    rng = np.random.default_rng(0)
    for _ in range(40):
        x, y = rng.uniform(40, 184, 2)
        opening = rng.uniform(20, 100)
        r = GraspRectangle.from_params(x, y, rng.uniform(-90, 90) * DEG, opening,
                                       opening * rng.uniform(0.2, 1.0))
        g = decode_maps(make_targets([r]), n=1)[0]
        assert math.hypot(g.x - x, g.y - y) <= 2.0
        assert math.degrees(angle_difference(g.angle, r.angle)) <= 3.0
        assert g.opening == pytest.approx(opening, rel=0.03)


def test_decode_orders_by_quality_and_limits_count():
    a = GraspRectangle.from_params(60, 60, 0.0, 60, 30)
    b = GraspRectangle.from_params(160, 160, 45 * DEG, 60, 30)
    t = make_targets([a, b])
    t[0] = np.where(t[0] > 0, np.where(np.arange(NET_SIZE)[None, :] > 112, 0.6, 0.9), 0.0)
    gs = decode(*t)
    assert len(gs) == 2
    assert gs[0].quality > gs[1].quality
    assert math.hypot(gs[0].x - 60, gs[0].y - 60) <= 2 and math.hypot(gs[1].x - 160, gs[1].y - 160) <= 2
    assert len(decode(*t, n=1)) == 1
    assert decode(*t, threshold=0.95) == []


def test_decode_searches_peaks_only_inside_the_mask():
    """A better grasp outside the mask neither comes back nor suppresses the one inside, though
    the two lie closer than min_distance."""
    a = GraspRectangle.from_params(100, 100, 0.0, 60, 30)
    b = GraspRectangle.from_params(122, 100, 0.0, 60, 30)
    t = make_targets([a])
    t[0] *= 0.6
    tb = make_targets([b])
    t = np.where(tb[0] > 0, tb, t)                   # b: Q 1.0, beside a (Q 0.6)
    assert len(decode(*t, min_distance=25)) == 1 and decode(*t, min_distance=25)[0].quality > 0.9
    mask = np.zeros((NET_SIZE, NET_SIZE), bool)
    mask[:, :106] = True
    (g,) = decode(*t, min_distance=25, mask=mask)
    assert abs(g.x - 100) <= 2 and g.quality < 0.7
    assert decode(*t, mask=np.zeros((NET_SIZE, NET_SIZE), bool)) == []
    with pytest.raises(ValueError, match="mask shape"):
        decode(*t, mask=np.ones((10, 10), bool))


def test_decode_accepts_torch_and_batch_of_one():
    r = GraspRectangle.from_params(100, 100, 20 * DEG, 50, 20)
    y = torch.from_numpy(make_targets([r]))[None]
    g = decode_maps(y)[0]
    assert math.hypot(g.x - 100, g.y - 100) <= 2.0
    with pytest.raises(ValueError):
        decode_maps(np.zeros((3, 10, 10)))


def test_find_peaks_min_distance_and_plateau():
    q = np.zeros((100, 100))
    q[50, 50], q[50, 60], q[10, 90] = 0.9, 0.8, 0.5
    peaks = find_peaks(q, n=5, min_distance=20, threshold=0.2)
    assert [(int(r), int(c)) for r, c, _ in peaks] == [(50, 50), (10, 90)]
    flat = np.zeros((50, 50))
    flat[10:21, 20:41] = 1.0  # one flat top: one peak, at its centre
    (r, c, v), = find_peaks(flat, min_distance=5)
    assert (r, c, v) == (15.0, 30.0, 1.0)
    assert find_peaks(np.zeros((10, 10))) == []


def test_to_image_pixels_inverts_the_crop_resize():
    box = CropBox.centred(480, 640)  # centre 480 square of a Cornell image
    assert box == CropBox(80, 0, 480)
    T = T_net_image_for(box)
    r_img = GraspRectangle.from_params(330.0, 250.0, 20 * DEG, 40.0, 20.0, quality=0.8)
    r_net = r_img.transformed(T)
    assert r_net.opening == pytest.approx(40.0 * NET_SIZE / 480)
    back, = to_image_pixels([r_net], T)
    np.testing.assert_allclose(back.corners, r_img.corners, atol=1e-9)
    assert back.quality == pytest.approx(0.8)
    assert math.degrees(back.angle) == pytest.approx(20.0)
