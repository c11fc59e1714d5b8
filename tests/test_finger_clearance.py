"""The open fingers' clearance against the depth image (twin.finger_clearance), on frames of
boxes on a table seen by a camera looking straight down, whose depth is computed exactly."""
import math

import numpy as np
import pytest

from twin import transforms as tf
from twin.camera import RGBDFrame
from twin.config import Intrinsics
from twin.finger_clearance import (FingerGeometry, SurfacePoints, centre_between_touches, check, half_way_back, refine,
                                   side_push, side_shift, touch_point, touch_shift)
from twin.grasp_geometry import TableGrasp

TABLE_Z = 0.0
CAMERA_Z = 0.8
INTR = Intrinsics(width=640, height=480, fx=615.0, fy=615.0, cx=320.0, cy=240.0, depth_min=0.1, depth_max=3.0)
FINGERS = FingerGeometry(gap_open=0.046)


def frame_of(boxes: list[tuple[float, float, float, float, float]]) -> RGBDFrame:
    """Boxes (x, y, size x, size y, height), m, axis-aligned, on the table at z = 0; the camera
    0.8 m above the origin looking down (optical x = base x, y = -base y, z = -base z)."""
    T = tf.make(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, CAMERA_Z])
    v, u = np.mgrid[0:INTR.height, 0:INTR.width].astype(float)
    rx, ry = (u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy       # camera ray per unit depth
    depth = np.full(u.shape, CAMERA_Z - TABLE_Z)
    for x, y, sx, sy, h in boxes:
        d = CAMERA_Z - h
        bx, by = rx * d, -ry * d                                    # where the ray meets the top
        on = (np.abs(bx - x) <= sx / 2) & (np.abs(by - y) <= sy / 2)
        depth = np.where(on, np.minimum(depth, d), depth)
    return RGBDFrame(np.zeros((*depth.shape, 3), np.uint8), depth.astype(np.float32), INTR, T, 0.0)


def grasp(x: float, y: float, yaw: float, z: float = 0.0105) -> TableGrasp:
    return TableGrasp(position=np.array([x, y, z]), yaw=yaw, opening=0.035, top_z=0.021)


#: A jenga block lying flat: 35 mm wide (x), 105 mm long (y), 21 mm tall.
BLOCK = (0.0, 0.0, 0.035, 0.105, 0.021)


def test_a_centred_grasp_across_a_narrow_block_is_clear():
    c = check(frame_of([BLOCK]), grasp(0.0, 0.0, 0.0), FINGERS, TABLE_Z)
    assert c.clear and c.margin > 0 and c.between > 20


def test_a_grasp_off_centre_lands_a_finger_on_the_top_edge_and_refine_moves_it_back():
    frame = frame_of([BLOCK])
    off = grasp(0.007, 0.0, 0.0)
    c = check(frame, off, FINGERS, TABLE_Z)
    assert not c.clear and c.where == "near finger"
    # The near finger's tip comes down on the block's top, 21 mm tall: 15.8 mm into it.
    assert c.margin == pytest.approx(-(0.021 - 0.0105 + FINGERS.tip_below_tcp), abs=2e-3)
    ref, as_is = refine(frame, off, FINGERS, TABLE_Z)
    assert as_is == c
    assert ref is not None and ref.clearance.clear
    # Moved back towards the centre (closing direction +x), no more than needed.
    assert ref.grasp.position[0] == pytest.approx(0.007 + ref.shift)
    assert -0.008 <= ref.shift <= -0.002 and abs(ref.turn) <= math.radians(5.0)
    assert check(frame, ref.grasp, FINGERS, TABLE_Z).clear


def test_a_grasp_along_the_long_side_cannot_be_cleared():
    frame = frame_of([BLOCK])
    along = grasp(0.0, 0.0, math.pi / 2)
    ref, as_is = refine(frame, along, FINGERS, TABLE_Z)
    assert not as_is.clear and ref is None


def test_a_neighbour_under_the_far_finger_is_seen():
    frame = frame_of([BLOCK, (0.045, 0.0, 0.03, 0.03, 0.05)])   # a cube 5 mm beyond the far pad
    c = check(frame, grasp(0.0, 0.0, 0.0), FINGERS, TABLE_Z)
    assert not c.clear and c.where == "far finger"
    # 5 mm beyond the pad, nothing clears both the cube and the block.
    assert refine(frame, grasp(0.0, 0.0, 0.0), FINGERS, TABLE_Z)[0] is None
    # 18 mm beyond it (the finger behind the tip reaches 20 mm out), a few mm away from the cube
    # clears both, and the block stays between.
    frame = frame_of([BLOCK, (0.056, 0.0, 0.03, 0.03, 0.05)])
    assert not check(frame, grasp(0.0, 0.0, 0.0), FINGERS, TABLE_Z).clear
    ref, _ = refine(frame, grasp(0.0, 0.0, 0.0), FINGERS, TABLE_Z)
    assert ref is not None and ref.clearance.clear and ref.clearance.between >= 5
    assert -0.006 <= ref.shift < 0
    assert check(frame, ref.grasp, FINGERS, TABLE_Z).clear


#: A 3 cm cube, 3 cm tall.
CUBE = (0.0, 0.0, 0.03, 0.03, 0.03)


def test_tips_closing_past_a_small_objects_edge_are_moved_across_onto_its_middle():
    frame = frame_of([CUBE])
    # 14 mm off across the closing direction (+y): the 18 mm tips would hold 10 mm of the cube.
    off = grasp(0.0, 0.014, 0.0, z=0.015)
    pts = SurfacePoints(frame, off.position, 0.1, TABLE_Z)
    assert pts.across_shift(off.position, off.yaw, FINGERS) == pytest.approx(-0.014, abs=2.5e-3)
    ref, as_is = refine(frame, off, FINGERS, TABLE_Z)
    assert as_is.clear and ref is not None and ref.across == pytest.approx(-0.014, abs=2.5e-3)
    assert ref.grasp.position[1] == pytest.approx(0.014 + ref.across, abs=1e-9)
    assert abs(ref.grasp.position[1]) <= 0.003 and ref.clearance.clear
    # Closing along y instead, the same offset lies along the closing direction: not this move.
    assert refine(frame, grasp(0.0, 0.014, math.pi / 2, z=0.015), FINGERS, TABLE_Z)[0].across == 0.0
    # Centred, it stays; without the option, it is not moved across.
    assert refine(frame, grasp(0.0, 0.0, 0.0, z=0.015), FINGERS, TABLE_Z)[0].across == 0.0
    assert refine(frame, off, FINGERS, TABLE_Z, centre_across=False)[0].across == 0.0


def test_a_grasp_across_a_long_block_moves_only_to_keep_the_tips_inside_its_end():
    frame = frame_of([BLOCK])                     # 105 mm long along y
    pts = SurfacePoints(frame, np.zeros(3), 0.15, TABLE_Z)
    # Anywhere along the middle: the tips are on the block, nothing moves.
    for y in (0.0, 0.02, -0.03):
        assert pts.across_shift(np.array([0.0, y, 0.0105]), 0.0, FINGERS) == 0.0
    # 46 mm from the middle the tips reach 2.5 mm past the end: in by that and the 3 mm inset.
    move = pts.across_shift(np.array([0.0, 0.046, 0.0105]), 0.0, FINGERS)
    assert -0.009 <= move <= -0.004
    # Over bare table nothing stands between the pads.
    assert pts.across_shift(np.array([0.0, 0.12, 0.0105]), 0.0, FINGERS) == 0.0


def test_a_grasp_over_bare_table_finds_nothing_between_the_pads():
    c = check(frame_of([BLOCK]), grasp(0.2, 0.2, 0.0), FINGERS, TABLE_Z)
    assert c.clear and c.between == 0


def test_single_noisy_pixels_do_not_block():
    frame = frame_of([BLOCK])
    # One pixel under the near finger reads 3 cm high.
    T_cam = tf.inv(frame.T_base_camera)
    p = tf.apply(T_cam, np.array([-0.030, 0.0, 0.0]))
    u, v = int(round(INTR.fx * p[0] / p[2] + INTR.cx)), int(round(INTR.fy * p[1] / p[2] + INTR.cy))
    frame.depth[v, u] = CAMERA_Z - 0.03
    assert check(frame, grasp(0.0, 0.0, 0.0), FINGERS, TABLE_Z).clear


def test_the_table_is_taken_where_the_frame_sees_it():
    """A calibration error of 6 mm raises the table seen in the frame above the configured height:
    the table is taken from the frame, so a centred grasp at the right height above it is clear,
    and bare table is still nothing between the pads."""
    from twin.finger_clearance import local_table_z

    lifted = frame_of([(x, y, sx, sy, h + 0.006) for x, y, sx, sy, h in [BLOCK]] + [(0.0, 0.0, 0.6, 0.6, 0.006)])
    assert local_table_z(lifted, np.zeros(2), TABLE_Z) == pytest.approx(0.006, abs=1e-3)
    c = check(lifted, grasp(0.0, 0.0, 0.0, z=0.006 + 0.0105), FINGERS, TABLE_Z)
    assert c.clear and c.between > 20
    # Trusting the configured height instead, the table stands above the tips' bottom.
    from twin.finger_clearance import SurfacePoints
    pts = SurfacePoints(lifted, np.array([0.0, 0.0, 0.0105]), 0.1, TABLE_Z)
    pts.table_z = TABLE_Z
    assert not pts.check(np.array([0.0, 0.0, 0.0105]), 0.0, FINGERS).clear


def wrench_at(r, f):
    """The wrench (force, torque about the TCP) of a force ``f`` (N) pressing at ``r`` (m from the TCP)."""
    r, f = np.asarray(r, float), np.asarray(f, float)
    return np.concatenate([f, np.cross(r, f)])


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, 2.5, -math.pi])
def test_the_touch_point_is_read_from_the_wrench(yaw):
    """An upward push at the far tip (28 mm along the closing direction, at the tips' bottom)
    is located there whatever the yaw; with friction pulling sideways too; a push from the
    side says nothing of where."""
    a = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    r = 0.028 * a + [0.0, 0.0, -FINGERS.tip_below_tcp]
    assert touch_point(wrench_at(r, [0.0, 0.0, 18.0]), yaw, FINGERS) == pytest.approx(0.028, abs=1e-9)
    assert touch_point(wrench_at(r, [3.0, -2.0, 18.0]), yaw, FINGERS) == pytest.approx(0.028, abs=1e-9)
    assert touch_point(wrench_at(-r * [1, 1, -1], [0.0, 0.0, 18.0]), yaw, FINGERS) == pytest.approx(-0.028, abs=2e-3)
    assert touch_point(wrench_at(r, [9.0, -4.0, 14.0]), yaw, FINGERS) == pytest.approx(0.028, abs=1e-9)   # a slope
    # The wrench the arm exerts (every sign flipped): the same point.
    assert touch_point(-wrench_at(r, [3.0, -2.0, 18.0]), yaw, FINGERS) == pytest.approx(0.028, abs=1e-9)
    assert touch_point(wrench_at(r, [18.0, 0.0, 2.0]), yaw, FINGERS) is None
    assert touch_point(np.zeros(6), yaw, FINGERS) is None


@pytest.mark.parametrize("yaw", [0.0, 2.5, -math.pi / 2])
def test_a_push_from_the_side_is_read_along_the_closing_direction(yaw):
    """A tip on a steep flank is pushed sideways (the rubber duck's wrench in a packed round: 17 N
    along the closing direction, 0.3 N up): the push along the closing direction, with its sign;
    an upward touch, a push across the closing direction, a weak or unknown one: None."""
    a = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    r = 0.03 * a + [0.0, 0.0, -FINGERS.tip_below_tcp]
    assert side_push(wrench_at(r, 17.0 * a + [0.0, 0.0, 0.3]), yaw) == pytest.approx(17.0)
    assert side_push(wrench_at(-r, -15.0 * a + 4.0 * b + [0.0, 0.0, 2.0]), yaw) == pytest.approx(-15.0)
    assert side_push(wrench_at(r, [0.0, 0.0, 18.0]), yaw) is None          # from below: touch_point's
    assert touch_point(wrench_at(r, 17.0 * a + [0.0, 0.0, 0.3]), yaw, FINGERS) is None
    assert side_push(wrench_at(r, 16.0 * b), yaw) is None                  # across: no move along it
    assert side_push(wrench_at(r, 0.6 * a), yaw) is None
    assert side_push(np.full(6, np.nan), yaw) is None


def test_a_push_from_the_side_moves_the_grasp_half_a_tip_along_it_where_the_object_leaves_room():
    """The block 35 mm wide centred between the 46 mm pads leaves 5.5 mm beside each: a push
    toward +x moves the grasp by that (less the margin) rather than half a tip.  The block 8 mm
    toward -x lies under the near tip (its flank pushes that tip toward -x) and 14 mm inside the
    far pad: the move toward it is the full 9 mm, and none the other way, which would put the
    near pad further onto it.  On a bare table, half a tip; a block that fills the gap leaves
    no room either way."""
    g = grasp(0.0, 0.0, 0.0)
    t = side_shift(frame_of([BLOCK]), g, FINGERS, TABLE_Z, 17.0)
    assert t.shift == pytest.approx(0.0055 - FINGERS.margin, abs=1.5e-3)
    assert side_shift(frame_of([BLOCK]), g, FINGERS, TABLE_Z, -17.0).shift == pytest.approx(-t.shift)
    off = frame_of([(-0.008, 0.0, 0.035, 0.105, 0.021)])
    assert side_shift(off, g, FINGERS, TABLE_Z, -17.0).shift == pytest.approx(-FINGERS.tip_size / 2)
    assert side_shift(off, g, FINGERS, TABLE_Z, 17.0).shift is None
    assert side_shift(frame_of([]), g, FINGERS, TABLE_Z, -17.0).shift == pytest.approx(-FINGERS.tip_size / 2)
    full = side_shift(frame_of([(0.0, 0.0, 0.045, 0.105, 0.021)]), g, FINGERS, TABLE_Z, 17.0)
    assert full.shift is None and "a push from the side" in full.why


def test_the_room_beside_each_pad():
    """The block 35 mm wide between the 46 mm pads: 5.5 mm each side centred, 12.5 and -1.5 mm
    (the edge under the far pad) 7 mm off."""
    frame = frame_of([BLOCK])
    pts = SurfacePoints(frame, np.zeros(3), 0.1, TABLE_Z)
    near, far = pts.rooms(grasp(0.0, 0.0, 0.0).position, 0.0, FINGERS)
    assert near == pytest.approx(0.0055, abs=1.5e-3) and far == pytest.approx(0.0055, abs=1.5e-3)
    near, far = pts.rooms(grasp(-0.007, 0.0, 0.0).position, 0.0, FINGERS)
    assert near == pytest.approx(0.0125, abs=1.5e-3) and far == pytest.approx(-0.0015, abs=1.5e-3)


@pytest.mark.parametrize("error", [0.006, -0.008, 0.011, 0.016])
def test_a_touch_re_aims_by_what_the_frame_had_the_object_off(error):
    """The frame shows the block where it is not: really ``error`` (m) further along x.  A grasp
    centred on it as seen puts a finger on the real block's top edge; the touch there (at the
    real edge, where it lies under the tip's inner half) moves the grasp onto the real block's
    middle; where the edge lies beyond the tip's middle (the contact is there), it moves toward
    it by less, and a second touch takes it the rest of the way."""
    frame = frame_of([BLOCK])
    g = grasp(0.0, 0.0, 0.0)
    half, edge = FINGERS.gap_open / 2, BLOCK[2] / 2 + abs(error)
    contact = math.copysign(min(edge, half + FINGERS.tip_size / 2), error)
    t = touch_shift(frame, g, FINGERS, TABLE_Z, contact, max_shift=0.02)
    assert t.shift is not None, t.why
    if edge <= half + FINGERS.tip_size / 2:
        assert t.shift == pytest.approx(error, abs=1.5e-3)
    else:
        assert 0.005 < t.shift * np.sign(error) < abs(error)


def test_a_tilted_tip_s_inner_edge_touch_steps_the_guess_out_a_quarter_tip_each_time():
    """A tip the arm tilts meets a flat top with its inner edge, wherever the block's edge lies
    under it: the touch reads at (or, through the noise, inside) the tip's inner face.  The first
    such touch takes the edge at the inner face (never inside it: the tip stood on the block);
    each later one of the same tip, re-aimed from, steps the guess out a quarter tip, to the
    tip's middle at most.  A touch clearly beyond the inner face is read where it is."""
    from twin.finger_clearance import at_inner_edge, touched_edge

    half, tip, spread = FINGERS.gap_open / 2, FINGERS.tip_size, 0.004
    inner = half - 0.003                                   # read 3 mm inside the inner face
    assert at_inner_edge(inner, spread, FINGERS) and at_inner_edge(-(half + 0.003), spread, FINGERS)
    assert not at_inner_edge(half + 0.006, spread, FINGERS)
    steps = [touched_edge(inner, spread, FINGERS, k) for k in range(4)]
    assert steps == pytest.approx([half, half + tip / 4, half + tip / 2, half + tip / 2])
    assert touched_edge(-inner, spread, FINGERS, 1) == pytest.approx(half + tip / 4)
    assert touched_edge(half + 0.006, spread, FINGERS, 2) == pytest.approx(half + 0.006)
    # through touch_shift: the frame shows the block centred; the grasp moves toward the touched
    # tip by the guessed edge less where the frame put it (its room), each time further
    frame, g = frame_of([BLOCK]), grasp(0.0, 0.0, 0.0)
    shifts = [touch_shift(frame, g, FINGERS, TABLE_Z, inner, max_shift=0.03, spread=spread, inner_before=k).shift
              for k in range(3)]
    assert 0 < shifts[0] < shifts[1] < shifts[2]
    assert shifts[1] - shifts[0] == pytest.approx(tip / 4, abs=1e-4)


def test_a_neighbour_under_the_outside_of_a_finger_moves_the_grasp_away_from_it():
    """A touch 42 mm out, beyond the tip's outer face (41 mm), is a neighbour's edge under the
    finger behind the tip (43.3 mm): away from it by the overlap and a little, when the block
    leaves the room; a block that fills the gap leaves none."""
    g = grasp(0.0, 0.0, 0.0)
    assert FINGERS.reach == pytest.approx(0.0433)
    t = touch_shift(frame_of([BLOCK]), g, FINGERS, TABLE_Z, 0.042)
    assert t.shift == pytest.approx(-(FINGERS.reach - 0.042 + 2 * FINGERS.margin)) and t.error is None
    assert touch_shift(frame_of([BLOCK]), g, FINGERS, TABLE_Z, -0.042).shift > 0
    wide = frame_of([(0.0, 0.0, 0.045, 0.105, 0.021)])
    t = touch_shift(wide, g, FINGERS, TABLE_Z, 0.042)
    assert t.shift is None and "no 3.3 mm to move away" in t.why
    # The block 4 mm toward the touched finger (room 1.5 mm inside it, 9.5 mm inside the other):
    # moving away from the neighbour would put that finger on the block, so it does not.
    off = frame_of([(0.004, 0.0, 0.035, 0.105, 0.021)])
    assert touch_shift(off, g, FINGERS, TABLE_Z, 0.042).shift is None
    assert touch_shift(off, g, FINGERS, TABLE_Z, -0.042).shift == pytest.approx(
        FINGERS.reach - 0.042 + 2 * FINGERS.margin)


def test_a_touch_between_the_pads_or_beyond_the_limit_is_not_re_aimed():
    frame = frame_of([BLOCK])
    g = grasp(0.0, 0.0, 0.0)
    assert touch_shift(frame, g, FINGERS, TABLE_Z, 0.005).shift is None            # the palm, the object higher
    far = touch_shift(frame, g, FINGERS, TABLE_Z, 0.030, max_shift=0.004)
    assert far.shift is None and "more than 4 mm" in far.why
    bare = touch_shift(frame_of([]), g, FINGERS, TABLE_Z, 0.028)
    assert bare.shift is None and "nothing under the finger" in bare.why


def test_after_both_tips_touched_the_grasp_is_centred_between_the_felt_edges():
    """The left tip touched at +22.4 mm and moved the grasp +8.1 mm; the right tip then touched
    at -26.6 mm: the edges lie at +14.3 and -26.6 mm from here, and the object's middle at
    -6.15 mm (halving the last move back, -4.05 mm, would leave 0.5 mm beside it).  The move
    never goes past where the grasp was before the last move, nor away from it."""
    assert centre_between_touches(-0.0266, 0.0224, 0.0081) == pytest.approx(-0.00615, abs=1e-9)
    assert centre_between_touches(0.0266, -0.0224, -0.0081) == pytest.approx(0.00615, abs=1e-9)
    assert centre_between_touches(-0.040, 0.020, 0.004) == pytest.approx(-0.004)     # clipped at the last grasp
    assert centre_between_touches(-0.020, 0.030, 0.004) == 0.0                       # not further on


def test_a_push_from_the_side_the_other_way_after_a_move_along_one_goes_half_way_back():
    """The rubber duck's flanks: pushed one way, moved 9 mm along the push, then pushed back the
    other way; a second 9 mm step would return to where it started."""
    assert half_way_back(14.5, -14.5, -0.009) == pytest.approx(0.0045)
    assert half_way_back(-14.5, -14.5, -0.009) is None             # the same way: along it again
    assert half_way_back(14.5, None, -0.009) is None               # the touch before was a tip's
    assert half_way_back(14.5, -14.5, None) is None                # ... or did not re-aim
