"""Grasp rectangles and the rectangle metric against hand-computed cases."""
import math

import cv2
import numpy as np
import pytest

from twin.grasp import (
    GraspRectangle,
    angle_difference,
    clip_convex_polygon,
    iou,
    is_correct,
    is_match,
    miss_reason,
    polygon_area,
    rotation_about,
)

DEG = math.pi / 180


def rect(x=100.0, y=100.0, angle_deg=0.0, opening=60.0, jaw=20.0, q=None):
    return GraspRectangle.from_params(x, y, angle_deg * DEG, opening, jaw, q)


# ------------------------------------------------------------------ construction
def test_params_round_trip_and_corner_order():
    r = rect(50.5, 70.25, 30.0, 40.0, 12.0)
    assert r.center == pytest.approx((50.5, 70.25))
    assert math.degrees(r.angle) == pytest.approx(30.0)
    assert r.opening == pytest.approx(40.0) and r.jaw == pytest.approx(12.0)
    # Counter-clockwise as displayed: the opening edge p0 -> p1 goes right and *up* (row decreases).
    d = r.corners[1] - r.corners[0]
    assert d[0] > 0 and d[1] < 0
    assert r.area == pytest.approx(40.0 * 12.0)


def test_angle_is_reported_modulo_pi():
    for a in (-170.0, -95.0, 95.0, 180.0, 270.0):
        r = rect(angle_deg=a)
        assert -90.0 <= math.degrees(r.angle) < 90.0
        assert math.degrees(angle_difference(r.angle, a * DEG)) == pytest.approx(0.0, abs=1e-9)


def test_from_cornell_keeps_points_and_uses_first_edge_as_opening():
    pts = np.array([[326, 244.483], [341, 257], [352, 244], [337, 231.483]])
    r = GraspRectangle.from_cornell(pts)
    np.testing.assert_array_equal(r.corners, pts)
    assert r.opening == pytest.approx(math.hypot(15, 12.517))
    assert r.jaw == pytest.approx(math.hypot(11, 13))
    assert math.degrees(r.angle) == pytest.approx(math.degrees(math.atan2(-12.517, 15)))


def test_jacquard_sign_and_line_round_trip():
    g = GraspRectangle.from_jacquard_line("470.14815;253.89551;68.2615;25.5;25.6211\n")
    assert (g.x, g.y) == pytest.approx((470.14815, 253.89551))
    # Jacquard's theta is clockwise as displayed: the opening goes right and *down*.
    assert math.degrees(g.angle) == pytest.approx(-68.2615)
    d = g.corners[1] - g.corners[0]
    assert d[0] > 0 and d[1] > 0
    assert g.opening == pytest.approx(25.5) and g.jaw == pytest.approx(25.6211)
    back = GraspRectangle.from_jacquard_line(g.to_jacquard_line())
    np.testing.assert_allclose(back.corners, g.corners, atol=1e-3)


@pytest.mark.parametrize("line", ["1;2;3;4", "1;2;x;4;5", ""])
def test_bad_jacquard_line_raises(line):
    with pytest.raises(ValueError):
        GraspRectangle.from_jacquard_line(line)


def test_invalid_corners_raise():
    with pytest.raises(ValueError):
        GraspRectangle(np.zeros((3, 2)))
    with pytest.raises(ValueError):
        GraspRectangle(np.array([[0, 0], [1, 0], [1, np.nan], [0, 1]]))


# ------------------------------------------------------------------ transforms
def test_rotation_matches_opencv_and_adds_angle():
    r = rect(120, 80, 10.0, 50, 20)
    T_cv = cv2.getRotationMatrix2D((100.0, 90.0), 25.0, 1.0)
    np.testing.assert_allclose(rotation_about(25 * DEG, (100.0, 90.0))[:2], T_cv, atol=1e-12)
    r2 = r.transformed(T_cv)
    assert math.degrees(r2.angle) == pytest.approx(35.0)
    assert r2.opening == pytest.approx(50) and r2.jaw == pytest.approx(20)
    np.testing.assert_allclose(r.rotated(25 * DEG, (100.0, 90.0)).corners, r2.corners, atol=1e-12)


def test_scale_and_translate():
    r = rect(10, 20, 40.0, 30, 10, q=0.7)
    s = r.scaled(2.0, origin=(10, 20))
    assert s.center == pytest.approx((10, 20)) and s.opening == pytest.approx(60)
    assert s.quality == pytest.approx(0.7)
    t = r.translated(5, -3)
    assert t.center == pytest.approx((15, 17)) and t.angle == pytest.approx(r.angle)


# ------------------------------------------------------------------ IoU
def test_iou_identical_is_one():
    r = rect(angle_deg=17)
    assert iou(r, r) == pytest.approx(1.0)


def test_iou_disjoint_is_zero():
    assert iou(rect(100, 100), rect(300, 100)) == 0.0
    # Bounding boxes overlap but the rotated rectangles do not.
    a, b = rect(100, 100, 45, 100, 4), rect(130, 130, 45, 100, 4)
    assert iou(a, b) == 0.0


def test_iou_half_shift_is_one_third():
    # Shifting by half the opening: intersection = 1/2 area, union = 3/2 area.
    a = rect(100, 100, 0, 60, 20)
    assert iou(a, a.translated(30, 0)) == pytest.approx(1 / 3, abs=1e-12)
    # Same along a rotated axis.
    b = rect(100, 100, 37, 60, 20)
    shift = 30 * np.array([math.cos(37 * DEG), -math.sin(37 * DEG)])
    assert iou(b, b.translated(*shift)) == pytest.approx(1 / 3, abs=1e-9)


def test_iou_cross_and_octagon():
    # A 60x20 rectangle and the same turned by 90 degrees: 400 / (1200 + 1200 - 400).
    a = rect(100, 100, 0, 60, 20)
    assert iou(a, a.rotated(math.pi / 2)) == pytest.approx(0.2)
    # A square and itself turned 45 degrees: a regular octagon, IoU = 1 / sqrt(2).
    s = rect(0, 0, 0, 2, 2)
    assert iou(s, s.rotated(math.pi / 4)) == pytest.approx(1 / math.sqrt(2))


def test_iou_ignores_winding_order_and_is_symmetric():
    pts = np.array([[326, 244.483], [341, 257], [352, 244], [337, 231.483]])
    a = GraspRectangle.from_cornell(pts)
    b = GraspRectangle.from_cornell(pts[::-1])
    assert iou(a, b) == pytest.approx(1.0)
    c = rect(340, 245, 20, 25, 15)
    assert iou(a, c) == pytest.approx(iou(c, a))


def test_iou_agrees_with_fine_rasterisation():
    rng = np.random.default_rng(3)
    n = 800
    ys, xs = (np.mgrid[0:n, 0:n] + 0.5) / 4.0  # 4 samples per pixel on a 200x200 area
    for _ in range(5):
        a = rect(*rng.uniform(80, 120, 2), rng.uniform(-90, 90), rng.uniform(30, 80), rng.uniform(10, 30))
        b = rect(*rng.uniform(80, 120, 2), rng.uniform(-90, 90), rng.uniform(30, 80), rng.uniform(10, 30))
        masks = []
        for r in (a, b):
            m = np.zeros((n, n), np.uint8)
            cv2.fillPoly(m, [np.round(r.corners * 4 * 16).astype(np.int32)], 1, shift=4)
            masks.append(m.astype(bool))
        raster = (masks[0] & masks[1]).sum() / max((masks[0] | masks[1]).sum(), 1)
        assert iou(a, b) == pytest.approx(raster, abs=0.02)


# ------------------------------------------------------------------ hand-drawn ground truth
# An independent check: rasterise both polygons with an even-odd point-in-polygon test on a
# grid of spacing RASTER_H px and compare IoUs. For a quadrilateral the even-odd region is the
# region it encloses (nonzero rule), lobes of a bow-tie included. The raster's error shrinks in
# proportion to the spacing (it halves when the spacing halves) and is below 8e-4 for these
# shapes at 1/16 px, so RASTER_TOL = 2e-3 leaves margin, while the former clipping (ground truth
# as the clipper, signed shoelace area) was off by 0.018 or more in every case here.
RASTER_H = 1 / 16
RASTER_TOL = 2e-3

DART = np.array([[100.0, 80.0], [160.0, 100.0], [100.0, 120.0], [120.0, 100.0]])  # reflex at p3
# A 60x20 rectangle whose last two corners were clicked in swapped order: two 300 px^2 lobes.
BOWTIE = np.array([[70.0, 90.0], [130.0, 90.0], [70.0, 110.0], [130.0, 110.0]])
# Lopsided: its other pair of edges (p1p2, p3p0) cross, off centre.
BOWTIE_SKEW = np.array([[80.0, 85.0], [150.0, 97.0], [95.0, 118.0], [140.0, 80.0]])
PREDS = [
    rect(105, 100, 0, 30, 20),          # over the dart's notch
    rect(125, 100, 17, 40, 15),
    rect(100, 100, 69, 50, 20),
    rect(140, 100, -29, 50, 30),
    rect(100, 95, 0, 60, 8),
]


def even_odd_inside(poly, xs, ys):
    """Crossing-number test: a point is inside when a ray to +x crosses the outline an odd number
    of times."""
    inside = np.zeros(xs.shape, bool)
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0)):
        spans = (y0 > ys) != (y1 > ys)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = x0 + (ys - y0) * (x1 - x0) / (y1 - y0)
        inside ^= spans & (xs < x_cross)
    return inside


def raster_iou_and_areas(a, b, h=RASTER_H):
    pts = np.vstack([a, b])
    lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
    xs, ys = np.meshgrid(np.arange(lo[0] + h / 2, hi[0], h), np.arange(lo[1] + h / 2, hi[1], h))
    ma, mb = even_odd_inside(a, xs, ys), even_odd_inside(b, xs, ys)
    return (ma & mb).sum() / (ma | mb).sum(), ma.sum() * h * h, mb.sum() * h * h


@pytest.mark.parametrize("gt_corners", [DART, BOWTIE, BOWTIE_SKEW],
                         ids=["dart", "bowtie", "bowtie_skew"])
def test_iou_with_non_convex_ground_truth_agrees_with_raster(gt_corners):
    gt = GraspRectangle.from_cornell(gt_corners)
    for pred in PREDS:
        expected, _, gt_area = raster_iou_and_areas(pred.corners, gt_corners)
        assert expected > 0.01  # every case overlaps, so a wrong clip would show
        assert iou(pred, gt) == pytest.approx(expected, abs=RASTER_TOL), pred
        assert iou(gt, pred) == pytest.approx(iou(pred, gt), abs=1e-12)  # either argument order
        assert gt.area == pytest.approx(gt_area, rel=RASTER_TOL)


def test_non_convex_ground_truth_as_the_clipper_was_wrong():
    # What the test above guards against: Sutherland-Hodgman with the dart as the clipper loses
    # the part of the prediction beside the notch, and the signed area of a bow-tie cancels.
    pred = PREDS[0]
    expected, _, _ = raster_iou_and_areas(pred.corners, DART)
    inter = abs(polygon_area(clip_convex_polygon(pred.corners, DART)))
    wrong = inter / (pred.area + abs(polygon_area(DART)) - inter)
    assert abs(wrong - expected) > 20 * RASTER_TOL
    assert polygon_area(BOWTIE) == 0.0
    assert GraspRectangle.from_cornell(BOWTIE).area == pytest.approx(600.0)


def test_iou_of_two_non_convex_quadrilaterals_agrees_with_raster():
    for a, b in ((DART, BOWTIE), (DART, BOWTIE_SKEW), (BOWTIE_SKEW, BOWTIE)):
        expected, _, _ = raster_iou_and_areas(a, b)
        ga, gb = GraspRectangle(a), GraspRectangle(b)
        assert iou(ga, gb) == pytest.approx(expected, abs=RASTER_TOL)
        assert iou(gb, ga) == pytest.approx(iou(ga, gb), abs=1e-12)


def test_concave_subject_clips_to_its_exact_area():
    big = rect(120, 100, 0, 100, 60).corners
    assert abs(polygon_area(clip_convex_polygon(DART, big))) == pytest.approx(800.0)
    # Left of x = 120 the dart is two slivers between its outer edges (slope 1/3) and the
    # notch's (slope 1): 2 * integral_0^20 (2/3) t dt = 800/3, though the clip's output has a
    # zero-width bridge along x = 120 joining them.
    left = rect(105, 100, 0, 30, 60).corners  # x in [90, 120]
    assert abs(polygon_area(clip_convex_polygon(DART, left))) == pytest.approx(800 / 3, rel=1e-12)


def test_convex_pairs_agree_with_the_even_odd_raster():
    rng = np.random.default_rng(11)

    def random_rect():
        return rect(*rng.uniform(90, 110, 2), rng.uniform(-90, 90), rng.uniform(30, 60),
                    rng.uniform(10, 30))

    for _ in range(4):
        a, b = random_rect(), random_rect()
        expected, _, _ = raster_iou_and_areas(a.corners, b.corners)
        assert iou(a, b) == pytest.approx(expected, abs=RASTER_TOL)


def test_convex_iou_is_still_the_plain_clip():
    # Bit for bit the computation iou has always made for convex pairs, so that scores on
    # ordinary rectangles (predictions and convex Cornell quadrilaterals) never move.
    rng = np.random.default_rng(5)

    def random_rect():
        return rect(*rng.uniform(90, 110, 2), rng.uniform(-180, 180), rng.uniform(5, 80),
                    rng.uniform(2, 40))

    for _ in range(300):
        a = random_rect()
        b = GraspRectangle.from_cornell(np.round(random_rect().corners, 3))  # as read from a file
        for p, q in ((a, b), (b, a)):
            pa, pb = p.corners, q.corners
            area_a, area_b = abs(polygon_area(pa)), abs(polygon_area(pb))
            inter = abs(polygon_area(clip_convex_polygon(pa, pb)))
            union = area_a + area_b - inter
            assert iou(p, q) == (float(min(max(inter / union, 0.0), 1.0)) if inter > 0 else 0.0)


def test_clip_of_disjoint_polygons_is_empty():
    a = rect(0, 0, 0, 2, 2).corners
    b = rect(10, 0, 0, 2, 2).corners
    assert len(clip_convex_polygon(a, b)) == 0
    assert polygon_area(np.zeros((0, 2))) == 0.0


# ------------------------------------------------------------------ angles and the metric
def test_angle_difference_wraps_modulo_180():
    assert math.degrees(angle_difference(179 * DEG, 1 * DEG)) == pytest.approx(2.0)
    assert math.degrees(angle_difference(-89 * DEG, 89 * DEG)) == pytest.approx(2.0)
    assert math.degrees(angle_difference(0.0, 90 * DEG)) == pytest.approx(90.0)
    assert math.degrees(angle_difference(10 * DEG, 190 * DEG)) == pytest.approx(0.0, abs=1e-9)


def test_angle_threshold_29_vs_31_degrees():
    gt = rect(100, 100, 0, 40, 30)  # nearly square, so the IoU stays well above 0.25
    assert iou(gt, rect(100, 100, 31, 40, 30)) > 0.5
    assert is_match(rect(100, 100, 29, 40, 30), gt)
    assert not is_match(rect(100, 100, 31, 40, 30), gt)
    assert is_match(rect(100, 100, -29, 40, 30), gt)
    assert not is_match(rect(100, 100, -31, 40, 30), gt)


def test_wrap_around_179_vs_1_degree_is_a_match():
    assert is_match(rect(angle_deg=179), rect(angle_deg=1))


def test_iou_threshold_is_strict():
    a = rect(100, 100, 0, 60, 20)
    third = a.translated(30, 0)  # IoU exactly 1/3
    assert is_match(third, a, iou_threshold=0.25)
    assert not is_match(third, a, iou_threshold=1 / 3)


def test_is_correct_over_top_n_and_several_ground_truths():
    gts = [rect(50, 50, 0), rect(150, 150, 90)]
    wrong = rect(100, 20, 0)
    right = rect(152, 148, 85)
    assert is_correct([wrong, right], gts)
    assert not is_correct([wrong, right], gts, top_n=1)
    assert not is_correct([], gts)
    assert not is_correct([right], [])


def test_miss_reason_names_what_failed_and_agrees_with_is_correct():
    gt = rect(100, 100, 0, 60, 20)
    cases = {
        None: [rect(102, 100, 10)],                       # a match
        "no_grasp": [],
        "off_target": [rect(300, 300, 0)],
        "angle": [rect(100, 100, 40)],                    # on the rectangle, 40 deg off
        "iou": [rect(100, 100, 0, 60, 20).translated(0, 17)],   # right angle, IoU 3/37
        "angle_and_iou": [rect(100, 100, 60).translated(40, 0)],  # far along, turned
    }
    for expected, preds in cases.items():
        assert miss_reason(preds, [gt]) == expected, expected
        assert is_correct(preds, [gt]) == (expected is None), expected
    # top_n: only the first predictions count
    assert miss_reason([rect(300, 300, 0), rect(100, 100, 0)], [gt], top_n=1) == "off_target"
    assert miss_reason([rect(300, 300, 0), rect(100, 100, 0)], [gt], top_n=2) is None
