"""Grasp rectangles in image pixels and the rectangle metric (Jiang et al.).

Conventions (used by every module of the twin that touches an image grasp):

* Pixel frame: ``x`` = column, ``y`` = row, in pixels, with the centre of pixel ``(row r, col c)``
  at ``(x=c, y=r)`` (the OpenCV ``warpAffine`` convention).
* A rectangle is four corners ``p0, p1, p2, p3`` in order. The first edge ``p0 -> p1`` is the
  gripper *opening* (the distance the fingers close over, as in the Cornell files); the edge
  ``p1 -> p2`` is the *jaw* width (the size of the finger pads).
* Angle ``theta`` (radians) is the direction of the opening edge ``p0 -> p1``, measured
  counter-clockwise *as the image is displayed* (row axis pointing down):
  ``theta = atan2(-(y1 - y0), x1 - x0)``. This is the GR-ConvNet / GG-CNN convention. A grasp
  and the same grasp turned by 180 degrees are one grasp, so angles are equivalent modulo pi and
  :attr:`GraspRectangle.angle` is reported in ``[-pi/2, pi/2)``.
* Jacquard files store ``theta_deg`` with the opposite sign (clockwise as displayed), so
  ``theta = -radians(theta_deg)``; :meth:`GraspRectangle.from_jacquard` and
  :meth:`GraspRectangle.to_jacquard_line` do that conversion.
* Affine maps between pixel frames are 2x3 or 3x3 arrays ``T_dst_src`` acting on column vectors
  ``(x, y, 1)``; ``T_dst_src @ p_src = p_dst``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

__all__ = [
    "GraspRectangle",
    "polygon_area",
    "clip_convex_polygon",
    "iou",
    "angle_difference",
    "is_match",
    "is_correct",
    "MISS_REASONS",
    "miss_reason",
    "rotation_about",
]


def _as_homogeneous(T: np.ndarray) -> np.ndarray:
    """Return a (3, 3) float64 copy of a (2, 3) or (3, 3) affine matrix."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape == (2, 3):
        T = np.vstack([T, [0.0, 0.0, 1.0]])
    if T.shape != (3, 3):
        raise ValueError(f"affine matrix must be (2, 3) or (3, 3), got {T.shape}")
    return T


def rotation_about(angle: float, center: Sequence[float]) -> np.ndarray:
    """Rotation by ``angle`` (radians, counter-clockwise as displayed) about ``center`` (x, y) px.

    Returns the (3, 3) matrix ``T_rotated_image``. It equals
    ``cv2.getRotationMatrix2D(center, degrees(angle), 1.0)``, so an image warped with it and a
    rectangle transformed with it stay aligned, and the rectangle's angle grows by ``angle``.
    """
    c, s = math.cos(angle), math.sin(angle)
    cx, cy = float(center[0]), float(center[1])
    return np.array(
        [[c, s, (1.0 - c) * cx - s * cy], [-s, c, s * cx + (1.0 - c) * cy], [0.0, 0.0, 1.0]]
    )


@dataclass(frozen=True, eq=False)
class GraspRectangle:
    """A grasp rectangle in one image's pixel frame.

    Attributes:
        corners: (4, 2) float64, corners ``p0..p3`` as (x=column, y=row) pixels; ``p0 -> p1`` is the
            gripper opening edge. Stored read-only. Cornell annotations are kept as given (they are
            hand-drawn quadrilaterals), so the IoU uses the annotated shape.
        quality: grasp quality in [0, 1] for predicted grasps (the network's Q at the peak);
            ``None`` for ground truth.
    """

    corners: np.ndarray
    quality: float | None = None

    def __post_init__(self) -> None:
        pts = np.array(self.corners, dtype=np.float64)
        if pts.size == 8:  # also accept a flat (8,) array x0, y0, x1, y1, ...
            pts = pts.reshape(4, 2)
        if pts.shape != (4, 2):
            raise ValueError(f"a grasp rectangle needs (4, 2) corners, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError(f"grasp rectangle corners must be finite, got {pts.tolist()}")
        pts.setflags(write=False)
        object.__setattr__(self, "corners", pts)
        if self.quality is not None:
            object.__setattr__(self, "quality", float(self.quality))

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_params(
        cls,
        x: float,
        y: float,
        angle: float,
        opening: float,
        jaw: float,
        quality: float | None = None,
    ) -> "GraspRectangle":
        """Build a rectangle from its centre and size.

        Args:
            x, y: centre, pixels (x = column, y = row).
            angle: opening direction, radians, counter-clockwise as displayed.
            opening: gripper opening (length of ``p0 -> p1``), pixels.
            jaw: jaw width (length of ``p1 -> p2``), pixels.
            quality: optional grasp quality.
        """
        # Unit vectors in (x, y) pixel coordinates; the row axis points down, hence the minus.
        u = np.array([math.cos(angle), -math.sin(angle)])
        v = np.array([math.sin(angle), math.cos(angle)])
        c = np.array([x, y], dtype=np.float64)
        hl, hj = 0.5 * opening * u, 0.5 * jaw * v
        corners = np.stack([c - hl - hj, c + hl - hj, c + hl + hj, c - hl + hj])
        return cls(corners, quality)

    @classmethod
    def from_cornell(cls, points: np.ndarray) -> "GraspRectangle":
        """From the four "x y" points of one Cornell rectangle, (4, 2) pixels, in file order."""
        return cls(np.asarray(points, dtype=np.float64))

    @classmethod
    def from_jacquard(
        cls, x: float, y: float, theta_deg: float, opening: float, jaw: float
    ) -> "GraspRectangle":
        """From one Jacquard grasp: centre x, y (pixels), theta (degrees, clockwise as displayed),
        opening and jaw size (pixels)."""
        return cls.from_params(x, y, -math.radians(theta_deg), opening, jaw)

    @classmethod
    def from_jacquard_line(cls, line: str) -> "GraspRectangle":
        """Parse one ``x;y;theta_deg;opening;jaw`` line. Raises ValueError when malformed."""
        fields = line.strip().split(";")
        if len(fields) != 5:
            raise ValueError(f"expected 5 ';'-separated fields x;y;theta;opening;jaw, got {len(fields)}")
        try:
            vals = [float(f) for f in fields]
        except ValueError as exc:
            raise ValueError(f"non-numeric field in {line.strip()!r}") from exc
        return cls.from_jacquard(*vals)

    def to_jacquard_line(self) -> str:
        """The rectangle as a Jacquard ``x;y;theta_deg;opening;jaw`` line (no newline)."""
        return (
            f"{self.x:.5f};{self.y:.5f};{-math.degrees(self.angle):.4f};"
            f"{self.opening:.4f};{self.jaw:.4f}"
        )

    # ------------------------------------------------------------------- geometry
    @property
    def center(self) -> tuple[float, float]:
        """Centre (x, y) in pixels: the mean of the four corners."""
        c = self.corners.mean(axis=0)
        return float(c[0]), float(c[1])

    @property
    def x(self) -> float:
        """Centre column, pixels."""
        return self.center[0]

    @property
    def y(self) -> float:
        """Centre row, pixels."""
        return self.center[1]

    @property
    def angle(self) -> float:
        """Opening direction in radians, counter-clockwise as displayed, in [-pi/2, pi/2)."""
        d = self.corners[1] - self.corners[0]
        a = math.atan2(-d[1], d[0])
        return (a + math.pi / 2) % math.pi - math.pi / 2

    @property
    def opening(self) -> float:
        """Gripper opening: length of edge p0 -> p1, pixels."""
        return float(np.linalg.norm(self.corners[1] - self.corners[0]))

    @property
    def jaw(self) -> float:
        """Jaw width: length of edge p1 -> p2, pixels."""
        return float(np.linalg.norm(self.corners[2] - self.corners[1]))

    @property
    def area(self) -> float:
        """Area of the region the corners enclose, square pixels.

        The shoelace area for a convex or concave quadrilateral; for a self-crossing (bow-tie)
        one, the sum of its two lobes (see :func:`iou`).
        """
        return _region_area(self.corners)

    # ----------------------------------------------------------------- transforms
    def transformed(self, T_dst_src: np.ndarray) -> "GraspRectangle":
        """Map the corners through an affine ``T_dst_src`` ((2, 3) or (3, 3)); keeps the quality.

        Use similarity transforms (rotation, uniform scale, translation) so that the result is still
        a rectangle; the angle and sizes follow from the mapped corners.
        """
        T = _as_homogeneous(T_dst_src)
        pts = self.corners @ T[:2, :2].T + T[:2, 2]
        return GraspRectangle(pts, self.quality)

    def translated(self, dx: float, dy: float) -> "GraspRectangle":
        """Shift by (dx, dy) pixels."""
        return GraspRectangle(self.corners + np.array([dx, dy]), self.quality)

    def scaled(self, factor: float, origin: Sequence[float] = (0.0, 0.0)) -> "GraspRectangle":
        """Scale by ``factor`` about ``origin`` (x, y) pixels."""
        o = np.asarray(origin, dtype=np.float64)
        return GraspRectangle((self.corners - o) * factor + o, self.quality)

    def rotated(self, angle: float, center: Sequence[float] | None = None) -> "GraspRectangle":
        """Rotate by ``angle`` radians counter-clockwise as displayed about ``center`` (default: own centre)."""
        return self.transformed(rotation_about(angle, self.center if center is None else center))

    def with_quality(self, quality: float | None) -> "GraspRectangle":
        """The same corners with another quality."""
        return GraspRectangle(self.corners, quality)

    def __repr__(self) -> str:
        q = "" if self.quality is None else f", quality={self.quality:.3f}"
        return (
            f"GraspRectangle(x={self.x:.2f}, y={self.y:.2f}, angle={math.degrees(self.angle):.2f}deg, "
            f"opening={self.opening:.2f}, jaw={self.jaw:.2f}{q})"
        )


# ----------------------------------------------------------------------- metric
def polygon_area(poly: np.ndarray) -> float:
    """Signed shoelace area of a polygon given as (N, 2) vertices, square pixels."""
    p = np.asarray(poly, dtype=np.float64)
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def clip_convex_polygon(subject: np.ndarray, clipper: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of polygon ``subject`` inside the convex polygon ``clipper``.

    Both are (N, 2) vertex arrays in either winding order. ``clipper`` must be convex (the
    result is wrong otherwise); ``subject`` may be any simple polygon, concave included: the
    result may then have zero-width bridges along the clipper's edges, but its shoelace area is
    still exactly the overlap's. Returns an (M, 2) array, M = 0 when the polygons do not overlap.
    """
    clip = np.asarray(clipper, dtype=np.float64)
    # The inside test below assumes a positively wound clipper; flip the other winding.
    if polygon_area(clip) < 0:
        clip = clip[::-1]
    out = [tuple(p) for p in np.asarray(subject, dtype=np.float64)]
    n = len(clip)
    for i in range(n):
        if not out:
            break
        ax, ay = clip[i]
        bx, by = clip[(i + 1) % n]
        ex, ey = bx - ax, by - ay

        def side(p: tuple[float, float]) -> float:
            return ex * (p[1] - ay) - ey * (p[0] - ax)

        inp, out = out, []
        prev = inp[-1]
        s_prev = side(prev)
        for cur in inp:
            s_cur = side(cur)
            if s_cur >= 0:
                if s_prev < 0:
                    t = s_prev / (s_prev - s_cur)
                    out.append((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])))
                out.append(cur)
            elif s_prev >= 0:
                t = s_prev / (s_prev - s_cur)
                out.append((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])))
            prev, s_prev = cur, s_cur
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def _turns(poly: np.ndarray) -> list[float]:
    """Cross product of the two edges at each vertex: its sign says which way the path turns."""
    q = poly.tolist()
    n = len(q)
    out = []
    for i in range(n):
        (x0, y0), (x1, y1), (x2, y2) = q[i - 1], q[i], q[(i + 1) % n]
        out.append((x1 - x0) * (y2 - y1) - (y1 - y0) * (x2 - x1))
    return out


def _is_convex(poly: np.ndarray) -> bool:
    """Whether a quadrilateral is convex: it turns one way at every vertex (or goes straight).

    Enough for four vertices: turning one way at each, the path turns once in all, so it cannot
    cross itself (a spike doubling back makes its neighbours turn opposite ways).
    """
    t = _turns(poly)
    return all(v >= 0.0 for v in t) or all(v <= 0.0 for v in t)


def _bowtie_lobes(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The two triangles of a self-crossing quadrilateral, or None when its edges do not cross.

    Only opposite edges can cross in a quadrilateral; the triangles meet at the crossing point.
    """
    p0, p1, p2, p3 = (np.asarray(v, dtype=np.float64) for v in poly)

    def orient(a, b, c) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    for (a, b), (c, d), lobes in (
        ((p0, p1), (p2, p3), lambda x: (np.stack([x, p1, p2]), np.stack([x, p3, p0]))),
        ((p1, p2), (p3, p0), lambda x: (np.stack([p0, p1, x]), np.stack([x, p2, p3]))),
    ):
        da, db = orient(c, d, a), orient(c, d, b)
        if da * db < 0.0 and orient(a, b, c) * orient(a, b, d) < 0.0:
            return lobes(a + da / (da - db) * (b - a))
    return None


def _simple_pieces(poly: np.ndarray) -> list[np.ndarray]:
    """Simple polygons whose interiors do not overlap and together make the enclosed region."""
    lobes = _bowtie_lobes(poly)
    return [poly] if lobes is None else list(lobes)


def _convex_pieces(poly: np.ndarray) -> list[np.ndarray]:
    """Convex polygons whose interiors do not overlap and together make the enclosed region."""
    if _is_convex(poly):
        return [poly]
    lobes = _bowtie_lobes(poly)
    if lobes is not None:
        return list(lobes)
    # A simple concave quadrilateral has one reflex vertex (turning against the winding); the
    # diagonal from it runs inside and cuts the shape into two triangles.
    t = _turns(poly)
    s = 1.0 if polygon_area(poly) >= 0 else -1.0
    i = next((k for k in range(4) if t[k] * s < 0.0), 0)
    q = [poly[(i + k) % 4] for k in range(4)]
    return [np.stack([q[0], q[1], q[2]]), np.stack([q[0], q[2], q[3]])]


def _region_area(poly: np.ndarray) -> float:
    """Area of the region a quadrilateral encloses (both lobes of a bow-tie), square pixels."""
    # A self-crossing Cornell quadrilateral is a hand-drawn outline gone wrong (jittered clicks on
    # a thin rectangle, or corners clicked out of order). The outline is all the file says, so
    # the area is what it encloses, each lobe once: the nonzero rule, which for four vertices is
    # also the even-odd rule (no point can be wound twice). The signed shoelace area would cancel
    # one lobe against the other (0 for a symmetric bow-tie), and the convex hull would guess at
    # pixels the outline never enclosed.
    lobes = _bowtie_lobes(poly)
    if lobes is None:
        return abs(polygon_area(poly))
    return abs(polygon_area(lobes[0])) + abs(polygon_area(lobes[1]))


def _intersection_area(pa: np.ndarray, pb: np.ndarray) -> float:
    """Area common to the regions two quadrilaterals enclose, when at least one is not convex."""
    # Sutherland-Hodgman needs a convex clipper; a predicted rectangle always is one, a hand-drawn
    # ground truth need not be. So the convex one clips and the other is the subject, cut into
    # simple pieces so that the two lobes of a bow-tie add rather than cancel. Should neither be
    # convex, ``pa`` is cut into convex pieces that clip in turn.
    clipper, subject = (pa, pb) if _is_convex(pa) or not _is_convex(pb) else (pb, pa)
    return sum(
        abs(polygon_area(clip_convex_polygon(s, c)))
        for c in _convex_pieces(clipper)
        for s in _simple_pieces(subject)
    )


def iou(a: GraspRectangle, b: GraspRectangle) -> float:
    """Exact intersection-over-union of two (rotated) rectangles, by polygon clipping.

    Either may be any quadrilateral (Cornell ground truth is hand-drawn, sometimes concave or
    self-crossing): the IoU is that of the regions the corners enclose, a bow-tie enclosing
    both of its lobes. Symmetric in ``a`` and ``b``.

    Returns a value in [0, 1]; 0 when either rectangle has zero area.
    """
    pa, pb = a.corners, b.corners
    # Cheap reject on bounding boxes: most prediction/ground-truth pairs are far apart.
    if (pa[:, 0].max() <= pb[:, 0].min() or pb[:, 0].max() <= pa[:, 0].min()
            or pa[:, 1].max() <= pb[:, 1].min() or pb[:, 1].max() <= pa[:, 1].min()):
        return 0.0
    if _is_convex(pa) and _is_convex(pb):
        # The common case, kept to the very operations it always used so scores do not move.
        area_a, area_b = abs(polygon_area(pa)), abs(polygon_area(pb))
        if area_a <= 0.0 or area_b <= 0.0:
            return 0.0
        inter = abs(polygon_area(clip_convex_polygon(pa, pb)))
    else:
        area_a, area_b = _region_area(pa), _region_area(pb)
        if area_a <= 0.0 or area_b <= 0.0:
            return 0.0
        inter = _intersection_area(pa, pb)
    union = area_a + area_b - inter
    return float(min(max(inter / union, 0.0), 1.0)) if union > 0 else 0.0


def angle_difference(a: float, b: float) -> float:
    """Smallest difference between two grasp angles (radians) modulo pi; result in [0, pi/2]."""
    d = (a - b) % math.pi
    return min(d, math.pi - d)


def is_match(
    pred: GraspRectangle,
    gt: GraspRectangle,
    iou_threshold: float = 0.25,
    angle_threshold_deg: float = 30.0,
) -> bool:
    """Rectangle metric for one pair: angle difference < threshold and IoU > threshold."""
    if math.degrees(angle_difference(pred.angle, gt.angle)) >= angle_threshold_deg:
        return False
    return iou(pred, gt) > iou_threshold


def is_correct(
    preds: Iterable[GraspRectangle],
    gts: Iterable[GraspRectangle],
    iou_threshold: float = 0.25,
    angle_threshold_deg: float = 30.0,
    top_n: int | None = None,
) -> bool:
    """Whether one image counts as correct under the rectangle metric.

    Args:
        preds: predicted grasps, best first (as returned by :func:`twin.perception.decode.decode`).
        gts: ground-truth rectangles of the same image, same pixel frame.
        iou_threshold: IoU must be strictly greater than this.
        angle_threshold_deg: angle difference (modulo 180 degrees) must be strictly below this.
        top_n: only the first ``top_n`` predictions count (all when None).

    Returns:
        True if some prediction among the top N matches some ground-truth rectangle.
    """
    preds = list(preds)
    if top_n is not None:
        preds = preds[:top_n]
    gts = list(gts)
    return any(is_match(p, g, iou_threshold, angle_threshold_deg) for p in preds for g in gts)


#: Why an image missed under the rectangle metric (see :func:`miss_reason`), in report order.
MISS_REASONS = ("no_grasp", "off_target", "angle", "iou", "angle_and_iou")


def miss_reason(
    preds: Iterable[GraspRectangle],
    gts: Iterable[GraspRectangle],
    iou_threshold: float = 0.25,
    angle_threshold_deg: float = 30.0,
    top_n: int | None = None,
) -> str | None:
    """Why an image is not correct under the rectangle metric, or None when it is correct.

    One of :data:`MISS_REASONS`, judged over the first ``top_n`` predictions and every
    ground-truth rectangle:

    * ``no_grasp``: the network proposed no grasp (no Q peak above the decoding threshold);
    * ``off_target``: no prediction overlaps any ground-truth rectangle at all;
    * ``angle``: a prediction overlaps a rectangle enough (IoU above the threshold) but at the
      wrong angle;
    * ``iou``: a prediction has a rectangle's angle but not enough overlap with it;
    * ``angle_and_iou``: predictions overlap rectangles, but none closely enough in either sense.
    """
    preds = list(preds)
    if top_n is not None:
        preds = preds[:top_n]
    gts = list(gts)
    if not preds:
        return "no_grasp"
    any_overlap = overlap = angle_ok = False
    for p in preds:
        for g in gts:
            o = iou(p, g)
            a = math.degrees(angle_difference(p.angle, g.angle)) < angle_threshold_deg
            if o > iou_threshold and a:
                return None
            any_overlap |= o > 0.0
            overlap |= o > iou_threshold
            angle_ok |= a and o > 0.0
    if not any_overlap:
        return "off_target"
    if overlap:
        return "angle"
    if angle_ok:
        return "iou"
    return "angle_and_iou"
