"""Where the shipped networks put their best grasp on real sensor frames (Cornell RGB-D images).

    python -m experiments.real_frames --frames DIR [--checkpoint FILE ...] [--crop-side PX]
        [--tta MODE] [--out experiments/results/real_frames]

``DIR`` holds Cornell frames with depth (``pcdNNNNr.png`` beside ``pcdNNNNd.tiff``, metres, as
``python -m twin.datasets.pcd2tiff`` writes them), in any sub-folders.  Each checkpoint (default:
both shipped defaults, Sparse-GRConvNet and Sparse-GINNet) runs on each frame as the robot's
detector runs it (``twin.perception.detector.GraspDetector``: the same preprocessing, its recorded
test-time averaging unless ``--tta``), on a square crop of ``--crop-side`` pixels at the image's
centre (default 320, the crop the twin's camera feeds the network: at Cornell's camera height
and focal length the table's scale is then close to the twin's).

Whether the best grasp lies **on the object** is read from the depth alone, without labels:
the table is the surface most of the crop's depth lies on (``fit_table``: RANSAC on inverse
depth, in which a plane is linear, then a quadratic refit), the object mask the blobs at least
``ON_OBJECT_HEIGHT`` above it that do not touch the crop's edge, and a grasp is on the object
where its centre is within ``CENTRE_WINDOW`` pixels of that mask.

Writes, into ``--out``: ``report.json`` (per frame and checkpoint: the best grasp's centre,
angle, opening and quality, its height above the table, on the object or not; the frame's
depth statistics: invalid pixels, the table's depth and the fit's residual) and
``<frame>_<checkpoint>.png`` overlays (the crop, the object mask's outline, the five best
grasps, the best one thick).  Exit codes: 0 done (whatever the grasps), 2 bad input (no frames,
a checkpoint that cannot be read).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from twin.camera import RGBDFrame
from twin.config import Intrinsics
from twin.datasets.errors import DatasetFormatError
from twin.datasets.io import read_depth, read_rgb
from twin.nets.checkpoint import CheckpointError
from twin.nets.tta import TTA_MODES
from twin.paths import CHECKPOINTS_DIR
from twin.perception.detector import GraspDetector
from twin.perception.preprocess import CropBox

#: A pixel at least this high above the fitted table (m) may be an object's: twice the RMS of a
#: Kinect's depth about the fitted board (about 3 mm at 1.1 m).
ON_OBJECT_HEIGHT = 0.006
#: RANSAC's inlier band about a plane (m), and the planes it tries.
PLANE_BAND = 0.010
RANSAC_ROUNDS = 300
#: The quadratic refits after RANSAC, and their inlier band (m).
REFITS = 4
SURFACE_BAND = 0.008
#: The smallest blob (pixels) taken for an object.
MIN_OBJECT_PIXELS = 50
#: The half-side of the window (pixels) whose median height decides a grasp's centre.
CENTRE_WINDOW = 2
#: The twin camera's crop (image pixels) that the networks were trained at.
TWIN_CROP_SIDE = 320
#: Kinect-like intrinsics for the detector's frame (Cornell's files carry none; the detector
#: only uses them to build the frame, not to find grasps).
CORNELL_INTRINSICS = Intrinsics(width=640, height=480, fx=585.0, fy=585.0, cx=319.5, cy=239.5, depth_min=0.3)

DEFAULT_CHECKPOINTS = (CHECKPOINTS_DIR / "sparse-grconvnet-k10.pt", CHECKPOINTS_DIR / "sparse-ginnet-k50.pt")


class UsageError(Exception):
    """Bad input: the message names what is wrong."""


@dataclass(frozen=True)
class Table:
    """The table plane fitted to a frame's depth."""

    height: np.ndarray        # (H, W) m above the table (positive toward the camera); NaN where invalid
    objects: np.ndarray       # (H, W) bool: the object mask (``fit_table``)
    depth: float              # m, the table's depth at the crop's centre
    residual: float           # m, RMS of the last refit's inliers about the table
    invalid: float            # fraction of the crop's pixels without depth
    inliers: float            # fraction of the crop's valid pixels within SURFACE_BAND of the table


def find_frames(folder: Path) -> list[tuple[str, Path, Path]]:
    """(name, rgb, depth) of every Cornell frame with depth under ``folder``, sorted; the name is
    the frame's path under ``folder`` without its suffix ("01/pcd0100")."""
    out = []
    for rgb in sorted(folder.rglob("pcd*r.png")):
        depth = rgb.with_name(rgb.name[:-len("r.png")] + "d.tiff")
        if depth.is_file():
            out.append((str(depth.relative_to(folder))[:-len("d.tiff")], rgb, depth))
    return out


def _surface_terms(u: np.ndarray, v: np.ndarray, quadratic: bool) -> np.ndarray:
    cols = [u, v, np.ones_like(u)] + ([u * u, u * v, v * v] if quadratic else [])
    return np.stack(cols, axis=-1)


def fit_table(depth: np.ndarray, box: CropBox, seed: int = 0) -> Table:
    """The table under the crop.  A plane is linear in inverse depth (``1 / z = a u + b v + c``):
    RANSAC finds the plane most of the crop's valid depth lies on (``RANSAC_ROUNDS`` planes
    through three pixels, inliers within ``PLANE_BAND``); a quadratic in inverse depth is then
    fitted to its inliers and refitted ``REFITS`` times to the pixels within ``SURFACE_BAND`` of
    it (a real sensor's depth of a flat board is not quite flat: the Kinect's is bowed by
    several millimetres across the frame).  Heights are ``z_table - z`` (m along the optical
    axis), NaN outside the crop or without depth.  The object mask: pixels at least
    ``ON_OBJECT_HEIGHT`` above the table, in blobs of ``MIN_OBJECT_PIXELS`` or more that do not
    touch the crop's edge (what rises at the edge is the scene's background: a wall, a box)."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    inside = np.zeros((h, w), bool)
    inside[box.y0:box.y0 + box.side, box.x0:box.x0 + box.side] = True
    valid = np.isfinite(depth) & (depth > 0) & inside
    if valid.sum() < 100:
        raise UsageError(f"fewer than 100 pixels with depth in the crop ({int(valid.sum())}): no table to fit")
    uu, vv = u[valid] / w, v[valid] / h
    zz = depth[valid].astype(np.float64)
    A = _surface_terms(uu, vv, quadratic=False)
    rng = np.random.default_rng(seed)
    best, best_n = None, -1
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(RANSAC_ROUNDS):
            pick = rng.choice(len(zz), 3, replace=False)
            try:
                coef = np.linalg.solve(A[pick], 1.0 / zz[pick])
            except np.linalg.LinAlgError:
                continue
            n = int(np.sum(np.abs(1.0 / (A @ coef) - zz) < PLANE_BAND))
            if n > best_n:
                best, best_n = coef, n
        if best is None:
            raise UsageError("the crop's depth fits no plane (every sample of three pixels was degenerate)")
        inl = np.abs(1.0 / (A @ best) - zz) < PLANE_BAND
        Q = _surface_terms(uu, vv, quadratic=True)
        for _ in range(REFITS):
            coef, *_ = np.linalg.lstsq(Q[inl], 1.0 / zz[inl], rcond=None)
            above = 1.0 / (Q @ coef) - zz
            inl = np.abs(above) < SURFACE_BAND
    height = np.full((h, w), np.nan)
    height[valid] = above
    raised = (np.nan_to_num(height, nan=0.0) >= ON_OBJECT_HEIGHT).astype(np.uint8)
    raised = cv2.morphologyEx(raised, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(raised, connectivity=8)
    objects = np.zeros((h, w), bool)
    for i in range(1, n):
        x, y, bw, bh, area = stats[i]
        at_edge = x <= box.x0 or y <= box.y0 or x + bw >= box.x0 + box.side or y + bh >= box.y0 + box.side
        if area >= MIN_OBJECT_PIXELS and not at_edge:
            objects |= labels == i
    cx, cy = box.center
    centre = _surface_terms(np.array([cx / w]), np.array([cy / h]), quadratic=True) @ coef
    return Table(height=height, objects=objects, depth=float(1.0 / centre[0]),
                 residual=float(np.sqrt(np.mean(above[inl] ** 2))),
                 invalid=float(1.0 - (np.isfinite(depth) & (depth > 0))[inside].mean()),
                 inliers=float(inl.mean()))


def _window(shape, x: float, y: float) -> tuple[slice, slice]:
    """The rows and columns within ``CENTRE_WINDOW`` of pixel (x, y), clipped to the image
    (empty where the pixel lies further than that outside it)."""
    h, w = shape
    xi, yi = int(round(x)), int(round(y))
    return (slice(min(h, max(0, yi - CENTRE_WINDOW)), min(h, max(0, yi + CENTRE_WINDOW + 1))),
            slice(min(w, max(0, xi - CENTRE_WINDOW)), min(w, max(0, xi + CENTRE_WINDOW + 1))))


def height_at(table: Table, x: float, y: float) -> float:
    """Median height above the table (m) in the window at pixel (x, y); NaN without depth there."""
    win = table.height[_window(table.height.shape, x, y)]
    win = win[np.isfinite(win)]
    return float(np.median(win)) if win.size else float("nan")


def on_object(table: Table, x: float, y: float) -> bool:
    """Whether pixel (x, y) is within ``CENTRE_WINDOW`` pixels of the object mask."""
    return bool(table.objects[_window(table.objects.shape, x, y)].any())


def best_grasps(detector: GraspDetector, rgb: np.ndarray, depth: np.ndarray):
    """The detector's ranked grasps (image pixels) for one frame, and the detection."""
    frame = RGBDFrame(rgb=rgb, depth=np.nan_to_num(depth, nan=0.0).astype(np.float32),
                      intrinsics=CORNELL_INTRINSICS, T_base_camera=np.eye(4), timestamp=0.0)
    det = detector.detect(frame)
    return det.grasps, det


def draw(rgb: np.ndarray, table: Table, det, path: Path) -> None:
    img = np.ascontiguousarray(rgb[..., ::-1])
    mask = table.objects.astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, contours, -1, (255, 0, 255), 1)
    b = det.box
    cv2.rectangle(img, (b.x0, b.y0), (b.x0 + b.side, b.y0 + b.side), (200, 200, 200), 1)
    for i, g in reversed(list(enumerate(det.grasps))):
        pts = np.round(g.corners).astype(np.int32)
        colour, thick = ((0, 220, 0), 2) if i == 0 else ((0, 140, 255), 1)
        cv2.polylines(img, [pts], True, colour, thick, cv2.LINE_AA)
    cv2.imwrite(str(path), img)


def _frame(name: str, rgb_path: Path, depth_path: Path, box: CropBox):
    """(rgb, depth, table) of one frame; ``UsageError`` naming the file when it cannot be used."""
    try:
        rgb, depth = read_rgb(rgb_path), read_depth(depth_path)
    except DatasetFormatError as exc:
        raise UsageError(str(exc)) from exc
    size = (CORNELL_INTRINSICS.height, CORNELL_INTRINSICS.width)
    for path, img in ((rgb_path, rgb), (depth_path, depth)):
        if img.shape[:2] != size:
            raise UsageError(f"{path}: {img.shape[1]} x {img.shape[0]} pixels, not Cornell's {size[1]} x {size[0]}")
    try:
        return rgb, depth, fit_table(depth, box)
    except UsageError as exc:
        raise UsageError(f"{depth_path}: {exc}") from exc


def _best(det: GraspDetector, rgb, depth, table: Table):
    """(the report's entry for one checkpoint on one frame, the detection)."""
    grasps, detection = best_grasps(det, rgb, depth)
    if not grasps:
        return {"tta": det.tta, "best": None, "height_above_table_mm": None, "on_object": False,
                "on_object_of_top5": 0}, detection
    g = grasps[0]
    z = height_at(table, g.x, g.y)
    return {
        "tta": det.tta,
        "best": {"x": round(g.x, 1), "y": round(g.y, 1), "angle_deg": round(float(np.degrees(g.angle)), 1),
                 "opening_px": round(g.opening, 1), "quality": round(float(g.quality), 3)},
        "height_above_table_mm": None if np.isnan(z) else round(1e3 * z, 1),
        "on_object": on_object(table, g.x, g.y),
        "on_object_of_top5": sum(on_object(table, h.x, h.y) for h in grasps[:5]),
    }, detection


def run(frames_dir: Path, checkpoints, crop_side: int = TWIN_CROP_SIDE, tta: str | None = None,
        out: Path | None = None, kernel_plan="machine", command: str | None = None) -> dict:
    """The report (see the module docstring); overlays written when ``out`` is given.
    ``kernel_plan`` as ``GraspDetector``'s (None: timed now, "machine": this machine's)."""
    frames = find_frames(frames_dir)
    if not frames:
        raise UsageError(f"{frames_dir}: no Cornell frame with depth (pcdNNNNr.png beside pcdNNNNd.tiff)")
    if tta is not None and tta not in TTA_MODES:
        raise UsageError(f"--tta {tta!r}: one of {', '.join(TTA_MODES)}")
    box = CropBox.centred(CORNELL_INTRINSICS.height, CORNELL_INTRINSICS.width, crop_side)
    detectors = {}
    for path in checkpoints:
        name = Path(path).stem
        if name in detectors:
            raise UsageError(f"--checkpoint {path}: a second checkpoint named {name}")
        try:
            detectors[name] = GraspDetector.from_checkpoint(path, box, tta=tta, kernel_plan=kernel_plan)
        except OSError as exc:
            raise UsageError(f"--checkpoint {path}: {exc}") from exc
        except CheckpointError as exc:           # it names the file
            raise UsageError(str(exc)) from exc
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    # the folder's own name only: a report records no path of the machine it ran on
    report = {"command": command, "frames_dir": frames_dir.resolve().name, "crop_side": crop_side,
              "on_object_height_m": ON_OBJECT_HEIGHT, "frames": {}}
    for name, rgb_path, depth_path in frames:
        rgb, depth, table = _frame(name, rgb_path, depth_path, box)
        entry = {"rgb": rgb_path.name, "depth": depth_path.name, "invalid_depth": round(table.invalid, 4),
                 "table_depth_m": round(table.depth, 4), "table_residual_mm": round(1e3 * table.residual, 2),
                 "table_inliers": round(table.inliers, 3), "object_pixels": int(table.objects.sum()),
                 "checkpoints": {}}
        for ck, det in detectors.items():
            entry["checkpoints"][ck], detection = _best(det, rgb, depth, table)
            if out is not None:
                draw(rgb, table, detection, out / f"{name.replace('/', '_')}_{ck}.png")
        report["frames"][name] = entry
    if out is not None:
        (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.real_frames", description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", required=True, type=Path, help="folder of Cornell frames with depth")
    ap.add_argument("--checkpoint", action="append", type=Path, default=None,
                    help="a checkpoint (repeatable; default the two shipped defaults)")
    ap.add_argument("--crop-side", type=int, default=TWIN_CROP_SIDE, help="crop side, image pixels (default 320)")
    ap.add_argument("--tta", default=None, choices=list(TTA_MODES),
                    help="test-time averaging (default: each checkpoint's own)")
    ap.add_argument("--out", type=Path, default=Path("experiments/results/real_frames"))
    args = ap.parse_args(argv)
    try:
        if not args.frames.is_dir():
            raise UsageError(f"--frames {args.frames}: no such folder")
        if not 32 <= args.crop_side <= 480:
            raise UsageError(f"--crop-side {args.crop_side}: must be within 32-480 pixels (the frames are 640 x 480)")
        # the frames' folder as DIR: a report records no path of the machine it ran on
        command = " ".join(["python -m experiments.real_frames --frames DIR", f"--crop-side {args.crop_side}"]
                           + [f"--checkpoint {c}" for c in args.checkpoint or ()]
                           + ([f"--tta {args.tta}"] if args.tta else []))
        report = run(args.frames, args.checkpoint or DEFAULT_CHECKPOINTS, args.crop_side, args.tta, args.out,
                     command=command)
    except UsageError as exc:
        print(f"real_frames: {exc}", file=sys.stderr)
        return 2
    for name, e in report["frames"].items():
        for ck, r in e["checkpoints"].items():
            if r["best"] is None:
                print(f"{name} {ck} ({r['tta']}): no grasp above the threshold")
                continue
            where = "on the object" if r["on_object"] else "OFF the object"
            print(f"{name} {ck} ({r['tta']}): best grasp {where}, {r['height_above_table_mm']} mm above the table; "
                  f"{r['on_object_of_top5']} of the top 5 on the object")
    print(f"report: {args.out / 'report.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
