"""Will the open fingers come down clear?  A check of a top-down grasp against the depth image.

Before the descent the fingers are open to the gripper's full gap.  Each finger tip sweeps
straight down a footprint on the table (a square of the tip's diameter, just outside the pad gap
on its side of the grasp centre); the palm sweeps a larger footprint much higher up.  A grasp is
clear when, in every footprint, no surface seen in the frame's depth image stands above the
bottom of what sweeps it at the grasp pose.  Otherwise the finger lands on the object's top
edge or on a neighbour: a guarded descent stops there (blocked), an unguarded one pushes.

It uses only the frame (depth, intrinsics, ``T_base_camera``) and the gripper's geometry, so it
runs on the real robot as in the twin.  :func:`refine` searches small shifts along the closing
direction and small turns about the vertical for the nearest grasp that is clear and still has
the object between the fingers; the grasp detector's rectangle is often a few millimetres off
the centre of a narrow object, which with Baxter's 46 mm pad gap is the whole margin.

Surfaces the camera cannot see (the shadow behind a tall object) count as free.  The depth goes
through a small median filter first, so that the sensor's noise does not raise the table.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, replace

import numpy as np

from twin import transforms as tf
from twin.camera import RGBDFrame, deproject, project
from twin.config import FingerDimensions, GripperConfig
from twin.grasp_geometry import TABLE_TOLERANCE, TableGrasp


@dataclass(frozen=True)
class FingerGeometry:
    """What sweeps down around a top-down grasp, in the grasp's frame.  Metres.

    ``a`` is along the closing direction, ``b`` across it; heights are above the TCP.
    """

    gap_open: float                    # pad gap fully open (the inner faces of the tips)
    tip_size: float = FingerDimensions.tip_size             # the half-round tips' size, along and across
    finger_proud: float = FingerDimensions.finger_proud     # the finger behind the tip beyond its outer face
    tip_below_tcp: float = FingerDimensions.tip_below_tcp   # the tips' lowest point below the TCP
    palm_half: tuple[float, float] = FingerDimensions.palm_half   # palm half extents (a, b)
    palm_above_tcp: float = FingerDimensions.palm_above_tcp # the palm's lowest point above the TCP
    margin: float = FingerDimensions.margin                 # added around every footprint (position error)

    def touched(self, contact: float, spread: float = 0.0) -> str:
        """Where a touch ``contact`` m along the closing direction from the TCP was:
        "between" the pads (the palm, or an object higher than seen), on a "tip", or
        "outside" the tip's outer face (a neighbour under the finger behind it).  ``spread`` (m):
        how far the wrench's noise may have moved the contact; a touch that may have been on
        the tip's inner edge (a rim under it) is taken as the tip's, not the palm's."""
        half = self.gap_open / 2
        if abs(contact) + spread < half - self.margin - 0.002:
            return "between"
        return "tip" if abs(contact) <= half + self.tip_size else "outside"

    @property
    def reach(self) -> float:
        """How far from the TCP the finger's outer face lies along the closing direction (m)."""
        return self.gap_open / 2 + self.tip_size + max(self.finger_proud, 0.0)

    @classmethod
    def of(cls, gripper: GripperConfig, **kwargs) -> "FingerGeometry":
        """The geometry the robot file gives (``gripper.gap_open`` and ``gripper.fingers``),
        with ``kwargs`` on top."""
        return cls(**{"gap_open": gripper.gap_open, **dataclasses.asdict(gripper.fingers), **kwargs})


@dataclass(frozen=True)
class Clearance:
    """The check of one grasp pose.

    Attributes:
        clear: nothing seen stands in any footprint above what sweeps it.
        margin: m, the smallest height of what sweeps a footprint above the highest surface seen
            in it (negative: that far into the surface); +inf where nothing was seen.
        where: the footprint with that margin ("near finger", "far finger", "palm").
        between: surface points seen between the pads above the table (the object is there).
        room: m, how far inside the nearer pad's inner face the object's nearest high surface
            lies (what the fingers have to spare sideways; +inf where nothing stands high).
    """

    clear: bool
    margin: float
    where: str
    between: int
    room: float = math.inf


@dataclass(frozen=True)
class Refinement:
    """A grasp moved to clear its fingers: how far and by how much it turned."""

    grasp: TableGrasp
    shift: float                       # m along the closing direction
    turn: float                        # rad about base z
    clearance: Clearance
    across: float = 0.0                # m across it (``SurfacePoints.across_shift``), first


#: m, how far from the configured table height the table seen in the frame may be.
LOCAL_TABLE_RANGE = 0.02
#: Points near the table needed to take its height from the frame (else the configured one).
LOCAL_TABLE_MIN_POINTS = 200


#: m, the most ``SurfacePoints.across_shift`` moves a grasp across its closing direction.
MAX_ACROSS_SHIFT = 0.012
#: m, the bins of the object's extent across the closing direction.
ACROSS_BIN = 0.002
#: m, how far inside a wide object's edges across the closing direction the tips are put.
ACROSS_INSET = 0.003


class SurfacePoints:
    """The frame's surface points around a grasp, base frame, ready for many checks.

    Args:
        frame: the RGB-D frame the grasp came from.
        centre: (3,) base frame, m: the grasp position.
        radius: m, the region around ``centre`` (in x, y) whose points are kept.
        table_z: the table top, m (base frame).
    """

    def __init__(self, frame: RGBDFrame, centre: np.ndarray, radius: float, table_z: float):
        self.table_z = float(table_z)
        intr, T = frame.intrinsics, frame.T_base_camera
        c_cam = tf.apply(tf.inv(T), np.asarray(centre, dtype=float))
        h, w = frame.depth.shape
        if c_cam[2] <= 0:
            self.xyz = np.zeros((0, 3))
            return
        u, v = project(c_cam, intr)
        # The window's half size in pixels: the radius seen at the table behind the centre,
        # generously (the table is further away than the grasp point, points on it nearer).
        r_px = int(math.ceil(max(intr.fx, intr.fy) * 1.5 * radius / max(c_cam[2] - 0.05, 0.05)))
        x0, x1 = max(int(u) - r_px, 0), min(int(u) + r_px + 1, w)
        y0, y1 = max(int(v) - r_px, 0), min(int(v) + r_px + 1, h)
        if x1 <= x0 or y1 <= y0:
            self.xyz = np.zeros((0, 3))
            return
        d = _denoised(frame.depth[y0:y1, x0:x1])
        vv, uu = np.nonzero(d > 0)
        p = tf.apply(T, deproject(np.stack([uu + x0, vv + y0], axis=1).astype(float), d[vv, uu], intr))
        near = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) <= radius
        self.xyz = p[near]
        # The table as this frame sees it here: a calibration error of a few mm and tenths of a
        # degree moves the table seen through T_base_camera off table_z by millimetres, which
        # would stand it above the tips' bottom.  Most of the region is table: its lower
        # quartile, among the points within 2 cm of table_z.
        z = self.xyz[:, 2]
        low = z[np.abs(z - self.table_z) < LOCAL_TABLE_RANGE]
        if low.size >= LOCAL_TABLE_MIN_POINTS:
            self.table_z = float(np.percentile(low, 25))

    def check(self, position: np.ndarray, yaw: float, fingers: FingerGeometry, min_points: int = 3) -> Clearance:
        """The clearance of a grasp at ``position`` (TCP, m) closing along ``yaw`` (rad).

        A footprint counts as hit when at least ``min_points`` surface points in it stand above
        what sweeps it (single noisy depth pixels do not)."""
        # The table itself is never in the way (the grasp height keeps the tips above it): only
        # what stands on it counts, so the table's depth noise does not.
        p = self._standing()
        a, b = self._along_across(position, yaw, p)
        dz = p[:, 2] - position[2]
        m, half = fingers.margin, fingers.gap_open / 2
        tip_b = fingers.tip_size / 2 + m
        band = np.abs(b) <= tip_b
        reach = fingers.reach
        footprints = {
            "near finger": band & (a <= -half + m) & (a >= -reach - m),
            "far finger": band & (a >= half - m) & (a <= reach + m),
        }
        bottoms = {"near finger": -fingers.tip_below_tcp, "far finger": -fingers.tip_below_tcp}
        palm = (np.abs(a) <= fingers.palm_half[0] + m) & (np.abs(b) <= fingers.palm_half[1] + m)
        footprints["palm"], bottoms["palm"] = palm, fingers.palm_above_tcp
        margin, where, clear = math.inf, "", True
        for name, inside in footprints.items():
            if not inside.any():
                continue
            z = np.sort(dz[inside])[::-1]
            # The min_points-th highest surface: what a finger would meet, noise aside.
            top = z[min(min_points, len(z)) - 1]
            gap = bottoms[name] - top
            if len(z) >= min_points and gap < 0:
                clear = False
            if gap < margin:
                margin, where = float(gap), name
        room = min(self._rooms(a, band, dz, fingers, min_points))
        between = int(np.count_nonzero((np.abs(a) < half - m) & band))
        return Clearance(clear and room > m, margin, where, between, room)

    def across_shift(self, position: np.ndarray, yaw: float, fingers: FingerGeometry,
                     max_shift: float = MAX_ACROSS_SHIFT, min_points: int = 3) -> float:
        """How far (m, + toward +b) to move a grasp at ``position`` closing along ``yaw`` across
        its closing direction so that the tips close on the object rather than past its edge.

        The object is what stands between the open pads above the tips' bottom: its extent
        across, the run of ``ACROSS_BIN`` bins holding ``min_points`` points each (one empty bin
        bridged) that overlaps the tips most.  The image centre of a grasp is often the middle
        of the object's silhouette, top and the face toward the camera together, and its depth
        then a point on that face, nearer the camera than the top's middle: for a 3 cm cube seen
        at 45 degrees, 10 mm.  An object no wider across than two tips is centred on; a wider one
        is moved only as far as it takes to put the tips ``ACROSS_INSET`` inside its edges.  At
        most ``max_shift``; 0 where nothing stands between the pads."""
        p = self._standing()
        if not len(p):
            return 0.0
        a, b = self._along_across(position, yaw, p)
        t = fingers.tip_size / 2
        reach = t + max_shift + 0.02
        dz = p[:, 2] - position[2]
        held = ((np.abs(a) < fingers.gap_open / 2 - fingers.margin) & (np.abs(b) <= reach)
                & (dz > -fingers.tip_below_tcp))
        if np.count_nonzero(held) < min_points:
            return 0.0
        n = int(math.ceil(reach / ACROSS_BIN))
        counts, edges = np.histogram(b[held], bins=2 * n, range=(-n * ACROSS_BIN, n * ACROSS_BIN))
        full = counts >= min_points
        full[1:-1] |= full[:-2] & full[2:]                 # one empty bin between two full ones
        runs, start = [], None
        for k, f in enumerate(np.append(full, False)):
            if f and start is None:
                start = k
            elif not f and start is not None:
                runs.append((float(edges[start]), float(edges[k])))
                start = None
        overlap = [(min(hi, t) - max(lo, -t), lo, hi) for lo, hi in runs]
        best = max(overlap, default=None)
        if best is None or best[0] <= 0:
            return 0.0
        _, lo, hi = best
        if hi - lo <= 2 * fingers.tip_size:
            move = 0.5 * (lo + hi)
        else:
            move = float(np.clip(0.0, lo + t + ACROSS_INSET, hi - t - ACROSS_INSET))
        move = float(np.clip(move, -max_shift, max_shift))
        return move if abs(move) >= ACROSS_BIN / 2 else 0.0

    def rooms(self, position: np.ndarray, yaw: float, fingers: FingerGeometry,
              min_points: int = 3) -> tuple[float, float]:
        """The room (m) beside the near (closing coordinate below 0) and the far pad of a grasp
        at ``position`` closing along ``yaw``: how far inside each pad's inner face the nearest
        surface standing above the tips' bottom lies (+inf where nothing does)."""
        p = self._standing()
        a, b = self._along_across(position, yaw, p)
        band = np.abs(b) <= fingers.tip_size / 2 + fingers.margin
        return self._rooms(a, band, p[:, 2] - position[2], fingers, min_points)

    def _standing(self) -> np.ndarray:
        """The points that stand on the table (above ``table_z + TABLE_TOLERANCE``), in their order:
        the only ones the checks of a pose look at, picked once for the many poses ``refine`` tries."""
        of = getattr(self, "_standing_of", None)
        if of is None or of[0] is not self.xyz or of[1] != self.table_z:
            self._standing_of = (self.xyz, self.table_z)
            self._standing_xyz = self.xyz[self.xyz[:, 2] > self.table_z + TABLE_TOLERANCE]
        return self._standing_xyz

    def _along_across(self, position: np.ndarray, yaw: float, p: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The coordinates (m) of the points ``p`` (default all) along the closing direction ``yaw``
        and across it, from ``position``."""
        p = self.xyz if p is None else p
        ca, sa = math.cos(yaw), math.sin(yaw)
        dx, dy = p[:, 0] - position[0], p[:, 1] - position[1]
        return dx * ca + dy * sa, -dx * sa + dy * ca

    @staticmethod
    def _rooms(a, band, dz, fingers: FingerGeometry, min_points: int) -> tuple[float, float]:
        # Room beside the pads: how far the nearest surface that stands above the tips' bottom
        # lies inside each pad's inner face (the min_points-th nearest, noise aside).
        half = fingers.gap_open / 2
        high = band & (dz > -fingers.tip_below_tcp) & (np.abs(a) < half + fingers.tip_size)
        out = []
        for sign in (-1.0, 1.0):
            side = sign * a[high]
            side = np.sort(half - side[side > -fingers.tip_size])
            out.append(float(side[min_points - 1]) if side.size >= min_points else math.inf)
        return out[0], out[1]


#: Side (pixels) of the median filter the depth goes through first: the D435's noise (~2.7 mm RMS
#: at 0.8 m) would otherwise put table pixels above the tips' bottom, 5 mm over the table.
MEDIAN_PX = 5


def _denoised(depth: np.ndarray) -> np.ndarray:
    """``depth`` (m; 0, negative or NaN invalid) through a ``MEDIAN_PX`` median filter, invalid
    pixels filled from their nearest valid neighbour for the filter only (they stay invalid)."""
    import cv2
    from scipy import ndimage

    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return np.zeros_like(d)
    if not valid.all():
        idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
        d = d[tuple(idx)]
    return np.where(valid, cv2.medianBlur(np.ascontiguousarray(d), MEDIAN_PX), 0.0).astype(np.float32)


def local_table_z(frame: RGBDFrame, near: np.ndarray, table_z: float, radius: float = 0.11) -> float:
    """The table's height (m, base frame) as ``frame`` sees it within ``radius`` (m) of ``near``
    (x, y): the lower quartile of the surface points within ``LOCAL_TABLE_RANGE`` of ``table_z``,
    or ``table_z`` itself where too few are seen.  With a calibration error the table seen through
    ``T_base_camera`` sits millimetres off the configured height; grasp heights and the finger
    check take it from here."""
    return SurfacePoints(frame, np.array([near[0], near[1], table_z]), radius, table_z).table_z


def check(frame: RGBDFrame, grasp: TableGrasp, fingers: FingerGeometry, table_z: float) -> Clearance:
    """Whether the open fingers come down clear at ``grasp`` (module docstring)."""
    pts = SurfacePoints(frame, grasp.position, _radius(fingers), table_z)
    return pts.check(grasp.position, grasp.yaw, fingers)


def _radius(fingers: FingerGeometry) -> float:
    return math.hypot(*fingers.palm_half) + fingers.gap_open / 2 + fingers.tip_size + 0.02


#: m and rad: how far ``refine`` moves a grasp along its closing direction and turns it at most.
REFINE_MAX_SHIFT = 0.010
REFINE_MAX_TURN = math.radians(45.0)
#: m: ``refine``'s score takes the room beside the pads up to this, and charges a move
#: ``ROOM_PER_MOVE`` of room per ``SHIFT_PER_ROOM`` it shifts and per ``TURN_PER_ROOM`` it turns.
ROOM_CAP = 0.01
ROOM_PER_MOVE = 0.001
SHIFT_PER_ROOM = 0.005
TURN_PER_ROOM = math.radians(10.0)


def refine(frame: RGBDFrame, grasp: TableGrasp, fingers: FingerGeometry, table_z: float, *,
           max_shift: float = REFINE_MAX_SHIFT, shift_step: float = 0.001, max_turn: float = REFINE_MAX_TURN,
           turn_step: float = math.radians(5.0), min_between: int = 5,
           comfortable: float = 0.0025, centre_across: bool = True) -> tuple[Refinement | None, Clearance]:
    """The best clear version of ``grasp``: shifted along its closing direction by up to
    ``max_shift`` and turned about the vertical by up to ``max_turn``, with at least
    ``min_between`` surface points of the object left between the pads and the most room
    beside them (the object centred between the open fingers).  With ``centre_across``, a grasp
    whose tips would close past the object's edge is first moved across onto it
    (``SurfacePoints.across_shift``; ``Refinement.across``), and the search runs about that pose,
    or about ``grasp`` itself where nothing near that pose clears.

    A grasp that is clear with at least ``comfortable`` room as it is comes back unchanged
    (shift 0, turn 0); moves cost room: a pose must gain 1 mm of room per 5 mm or 10 degrees it
    moves.

    Returns:
        (the refinement, or None when no such pose exists; the clearance of ``grasp`` itself).
    """
    pts = SurfacePoints(frame, grasp.position, _radius(fingers) + max_shift + MAX_ACROSS_SHIFT, table_z)
    as_is = pts.check(grasp.position, grasp.yaw, fingers)
    across = pts.across_shift(grasp.position, grasp.yaw, fingers) if centre_across else 0.0
    if across:
        # The tips closing past the object's edge: first the grasp moved across onto it, and
        # where nothing near that clears, the grasp as it was.
        b = np.array([-math.sin(grasp.yaw), math.cos(grasp.yaw), 0.0])
        moved = _refined(pts, replace(grasp, position=grasp.position + across * b), fingers, max_shift, shift_step,
                         max_turn, turn_step, min_between, comfortable)
        if moved is not None:
            return replace(moved, across=across), as_is
    return _refined(pts, grasp, fingers, max_shift, shift_step, max_turn, turn_step, min_between, comfortable,
                    as_is), as_is


def _refined(pts: SurfacePoints, grasp: TableGrasp, fingers: FingerGeometry, max_shift: float, shift_step: float,
             max_turn: float, turn_step: float, min_between: int, comfortable: float,
             as_is: Clearance | None = None) -> Refinement | None:
    """``refine``'s search about ``grasp`` (whose clearance is ``as_is`` where known)."""
    as_is = as_is or pts.check(grasp.position, grasp.yaw, fingers)
    if as_is.clear and as_is.room >= comfortable:
        return Refinement(grasp, 0.0, 0.0, as_is)
    n_s, n_t = int(round(max_shift / shift_step)), int(round(max_turn / turn_step)) if turn_step > 0 else 0
    best, best_score = None, -math.inf
    if as_is.clear:
        best, best_score = Refinement(grasp, 0.0, 0.0, as_is), min(as_is.room, ROOM_CAP)
    axis = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw), 0.0])
    for i in range(-n_s, n_s + 1):
        for j in range(-n_t, n_t + 1):
            if (i, j) == (0, 0):
                continue
            shift, turn = i * shift_step, j * turn_step
            c = pts.check(grasp.position + shift * axis, grasp.yaw + turn, fingers)
            if not c.clear or c.between < min_between:
                continue
            score = min(c.room, ROOM_CAP) - ROOM_PER_MOVE * (abs(shift) / SHIFT_PER_ROOM + abs(turn) / TURN_PER_ROOM)
            if score > best_score:
                best, best_score = Refinement(replace(grasp, position=grasp.position + shift * axis,
                                                      yaw=grasp.yaw + turn), shift, turn, c), score
    return best


#: m, the most a touch re-aims a grasp (``touch_shift``): a hand-eye calibration good to a few
#: millimetres and tenths of a degree puts the table's objects up to ~12 mm off at the table.
MAX_TOUCH_SHIFT = 0.015


def touch_point(wrench, yaw: float, fingers: FingerGeometry) -> float | None:
    """Where along the closing direction ``yaw`` (m from the TCP; + toward the pad at +a) the
    contact that stopped a descent pressed, from the wrench the arm felt: force (N) and torque
    about the TCP (N m), base frame, (6,), as the scene pushes on the arm or (all signs flipped)
    as the arm pushes on the scene: the point is the same.  The contact is taken at the tips'
    bottom height; None where the force is more than 60 degrees from vertical (a push from the
    side says little of where; a tip on a rounded top is pushed up and out, and is read).

    A force F at r from the TCP gives the torque r x F; with F mostly along +z,
    r_x = (r_z F_x - t_y) / F_z and r_y = (t_x + r_z F_y) / F_z."""
    w = np.asarray(wrench, dtype=float)
    f, t = w[:3], w[3:6]
    if np.all(np.isfinite(w)) and f[2] < 0:
        # The wrench the arm exerts rather than the one it feels (a robot's convention): the
        # same contact point, both signs flipped.
        f, t = -f, -t
    if not np.all(np.isfinite(w)) or f[2] < 1.0 or f[2] < 0.5 * np.linalg.norm(f):
        return None
    rz = -fingers.tip_below_tcp
    rx = (rz * f[0] - t[1]) / f[2]
    ry = (t[0] + rz * f[1]) / f[2]
    return float(rx * math.cos(yaw) + ry * math.sin(yaw))


#: A touch's wrench is read where twice its contact point's uncertainty (``touch_uncertainty``)
#: stays inside half a finger tip, and a push from the side where it is this many times the
#: force's uncertainty: otherwise the noise, not the object, would choose the re-aim.
TOUCH_SIGMAS = 2.0
PUSH_SIGMAS = 3.0


def touch_uncertainty(noise, force_z: float, fingers: FingerGeometry) -> float:
    """1 sigma (m) of ``touch_point``'s contact point along the closing direction, from the
    wrench's noise (``twin.fidelity.WrenchNoise``: per reading, and how many readings a stop's
    wrench and the bias subtracted from it average) and the touch's upward force ``force_z`` (N):
    the torque's noise and the force's (acting at the tips' height) over the force."""
    if force_z <= 0:
        return math.inf
    per = math.hypot(noise.torque, fingers.tip_below_tcp * noise.force) * noise.averaging
    return per / force_z


def touch_spread(wrench, noise, fingers: FingerGeometry) -> float:
    """How far (m, ``TOUCH_SIGMAS`` sigma) the wrench's measured ``noise`` may have moved the
    contact point a guarded stop's ``wrench`` gives: 0 for an exact wrench or none measured."""
    if noise is None or noise.exact:
        return 0.0
    fz = abs(float(np.asarray(wrench, dtype=float)[2]))
    return TOUCH_SIGMAS * touch_uncertainty(noise, fz, fingers)


def unreadable_touch(wrench, noise, fingers: FingerGeometry) -> str | None:
    """Why a guarded stop's ``wrench`` cannot say where a tip touched, given the wrench's
    measured ``noise`` (None: it can): the noise was not measured, or it leaves the contact
    point's estimate (``TOUCH_SIGMAS`` sigma) wider than half a tip."""
    if noise is None:
        return "the robot's wrench noise was not measured at connect: the touch is not read"
    spread = touch_spread(wrench, noise, fingers)
    if spread > fingers.tip_size / 2:
        fz = abs(float(np.asarray(wrench, dtype=float)[2]))
        return (f"the wrench's noise ({noise.torque:.2f} N m, {noise.force:.1f} N per reading, {noise.averaged:.0f} "
                f"averaged less a bias of {noise.bias_averaged}) over the touch's {fz:.1f} N puts the touch "
                f"within +-{spread * 1e3:.0f} mm, wider than "
                f"half the {fingers.tip_size * 1e3:.0f} mm tip: not re-aimed from it")
    return None


def unreadable_push(push: float, noise) -> str | None:
    """Why a push from the side of ``push`` N (``side_push``) is too weak to trust against the
    wrench's measured ``noise`` (None: it is not)."""
    if noise is None:
        return "the robot's wrench noise was not measured at connect: the push is not read"
    sigma = noise.force * noise.averaging
    if abs(push) < PUSH_SIGMAS * sigma:
        return (f"the push from the side ({push:+.1f} N) is within {PUSH_SIGMAS:g} sigma of the wrench's noise "
                f"({sigma:.2f} N averaged): not re-aimed from it")
    return None


def centre_between_touches(contact: float, last_contact: float, last_shift: float) -> float:
    """Where to move a grasp whose descent stopped on one finger's tip (``contact``, m along the
    closing direction from the grasp) after the other finger's tip had touched the descent
    before (``last_contact``, from the grasp as it was then) and that touch moved the grasp by
    ``last_shift`` toward it: the object's two edges are known, at ``contact`` and at
    ``last_contact - last_shift`` from here, and the grasp goes to the middle between them.  The
    object lies between the two aims, so the move stays between here and the last grasp (at
    ``-last_shift``)."""
    middle = 0.5 * (contact + last_contact - last_shift)
    lo, hi = sorted((0.0, -last_shift))
    return float(min(max(middle, lo), hi))


@dataclass(frozen=True)
class TouchShift:
    """How a touch re-aims a grasp: ``shift`` (m along its closing direction; None: it cannot
    be re-aimed, ``why``)."""

    shift: float | None
    contact: float                      # m along the closing direction, where the touch was
    why: str = ""
    error: float | None = None          # m along the closing direction: how far the object's edge
                                        # really is from where the frame showed it


def at_inner_edge(contact: float, spread: float, fingers: FingerGeometry) -> bool:
    """Whether a tip's touch at ``contact`` (m, ``spread`` m uncertain) may have been its inner
    edge: a tip the arm tilts (an arm that sags under load, as Baxter's does) meets a flat top
    there first, wherever the object's edge lies under the tip."""
    return abs(contact) - spread <= fingers.gap_open / 2


def touched_edge(contact: float, spread: float, fingers: FingerGeometry, inner_before: int = 0) -> float:
    """How far from the TCP (m, along the closing direction) the object's edge under the tip
    that touched at ``contact`` (m, ``spread`` m uncertain) lies.

    A rounded tip meets an edge under its inner half at the edge, and an edge beyond its middle
    at its lowest point (the middle): the edge is taken at the contact, at most the middle, and
    at least the tip's inner face (the tip stood on the object; a contact read inside it is the
    noise's).  A touch at the tip's inner edge (``at_inner_edge``) says only that the edge lies
    somewhere under the tip; after ``inner_before`` such touches of this tip that the grasp was
    re-aimed from (each guess fell short: the tip met the top again), the guess steps out a
    quarter tip each time, to the middle at most (never more than half a tip wrong)."""
    half = fingers.gap_open / 2
    middle = half + fingers.tip_size / 2
    edge = min(max(abs(contact), half), middle)
    if inner_before > 0 and at_inner_edge(contact, spread, fingers):
        edge = max(edge, half + min(inner_before * fingers.tip_size / 4, fingers.tip_size / 2))
    return edge


def touch_shift(frame: RGBDFrame, grasp: TableGrasp, fingers: FingerGeometry, table_z: float,
                contact: float, max_shift: float = MAX_TOUCH_SHIFT, spread: float = 0.0,
                inner_before: int = 0) -> TouchShift:
    """Re-aim ``grasp`` (in the frame's terms, as the finger check saw it) after its descent
    stopped on one finger's touch at ``contact`` (``touch_point``).

    A touch beyond the tip's outer face is a neighbour under the outside of the finger: the
    grasp moves away from it by the overlap, where the object leaves that much room inside the
    finger that touched.
    Otherwise the touch tells where the object's edge on that side really is (``touched_edge``):
    at the contact, where the edge lies under the tip's inner half (the rounded tip meets it there
    first), or the tip's middle, where the contact is its lowest point; further out where the
    tip's inner edge has met the top again after ``inner_before`` re-aims.  The frame put that edge ``room``
    inside the pad's inner face; the difference is how far the object really is from where the
    frame (through ``T_base_camera``) shows it.  The grasp moves by that, and onto the middle
    of the object as the frame saw it between the pads, at most ``max_shift``.  ``spread`` (m):
    the contact's uncertainty (``FingerGeometry.touched``).  ``inner_before``: this tip's touches
    at its inner edge before, re-aimed from (``touched_edge``).
    """
    half = fingers.gap_open / 2
    side = 1.0 if contact > 0 else -1.0
    where = fingers.touched(contact, spread)
    if where == "between":
        return TouchShift(None, contact, f"the touch was between the pads ({contact * 1e3:+.1f} mm), "
                                         "not on a finger")
    pts = SurfacePoints(frame, grasp.position, _radius(fingers), table_z)
    near, far = pts.rooms(grasp.position, grasp.yaw, fingers)
    r_t, r_o = (far, near) if side > 0 else (near, far)
    if where == "outside":
        # Beyond the tip's outer face: a neighbour's edge under the outside of the finger.  Away
        # from it, by as much as the finger overlaps it, if the object leaves that much room
        # inside the finger that touched (which moves toward the object).
        away = fingers.reach - abs(contact) + 2 * fingers.margin
        if not r_t > away + fingers.margin:
            return TouchShift(None, contact, f"a neighbour under the outside of the finger ({abs(contact) * 1e3:.1f} "
                                             f"mm out), and the object leaves no {away * 1e3:.1f} mm to move away")
        return TouchShift(float(-side * away), contact)
    if not math.isfinite(r_t):
        return TouchShift(None, contact, "the frame shows nothing under the finger that touched")
    edge = touched_edge(contact, spread, fingers, inner_before)
    error = side * (edge - (half - r_t))                      # real edge - edge as seen
    centre = side * (r_o - r_t) / 2 if math.isfinite(r_o) else side * fingers.margin
    shift = error + centre
    if abs(shift) > max_shift:
        return TouchShift(None, contact, f"re-aiming would move the grasp {abs(shift) * 1e3:.0f} mm "
                                         f"(more than {max_shift * 1e3:.0f} mm)", float(error))
    return TouchShift(float(shift), contact, error=float(error))


def side_push(wrench, yaw: float) -> float | None:
    """The push from the side that stopped a descent, where ``touch_point`` cannot say where a
    finger touched: the horizontal force on the arm along the closing direction ``yaw`` (N; + toward
    the pad at +a), from the wrench as the scene pushes on the arm (``ExecutionResult.contact_wrench``).
    None where the force is within 60 degrees of vertical (a touch from below, which
    ``touch_point`` reads), weaker than 1 N, or mostly across the closing direction.

    A finger's tip on a steep flank is pushed away from what it stands on: off an object's own
    side (the object lies off-centre toward that push) or off a neighbour's side under the finger's
    outside (the neighbour lies against it).  Either way the grasp belongs further along the push."""
    w = np.asarray(wrench, dtype=float)
    f = w[:3]
    norm = float(np.linalg.norm(f)) if np.all(np.isfinite(f)) else 0.0
    if norm < 1.0 or abs(f[2]) >= 0.5 * norm:
        return None
    along = float(f[0] * math.cos(yaw) + f[1] * math.sin(yaw))
    if abs(along) < 0.7 * math.hypot(f[0], f[1]):
        return None
    return along


def half_way_back(push: float, last_push: float | None, last_shift: float | None) -> float | None:
    """The move (m along the closing direction) after a push from the side ``push`` (N, along
    the closing direction) stopped a descent that the touch before it had re-aimed by
    ``last_shift`` (m) along a push the other way (``last_push``, N): half way back, since
    the tips have now pressed on both of the object's flanks and it lies between the two aims
    (a second step along this push would only return to the first).  None otherwise (the touch
    before was no push that re-aimed the grasp: either is None)."""
    if last_push is None or last_shift is None or last_push * push >= 0:
        return None
    return -0.5 * float(last_shift)


def side_shift(frame: RGBDFrame, grasp: TableGrasp, fingers: FingerGeometry, table_z: float,
               push: float) -> TouchShift:
    """Re-aim ``grasp`` (in the frame's terms) after a push from the side (``side_push``) stopped
    its descent: along the push by half a tip (the flank was under it), less where the frame shows
    the object closer than that inside the pad that moves toward it; no move under 2 mm."""
    side = 1.0 if push > 0 else -1.0
    pts = SurfacePoints(frame, grasp.position, _radius(fingers), table_z)
    near, far = pts.rooms(grasp.position, grasp.yaw, fingers)
    behind = near if side > 0 else far              # the pad that moves toward the object
    step = min(fingers.tip_size / 2, behind - fingers.margin) if math.isfinite(behind) else fingers.tip_size / 2
    if step < 0.002:
        return TouchShift(None, math.nan, f"a push from the side, and the object leaves the other pad "
                                          f"{max(behind, 0.0) * 1e3:.1f} mm to move toward it")
    return TouchShift(float(side * step), math.nan)
