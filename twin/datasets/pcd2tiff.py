"""Convert Cornell point clouds (``pcdNNNN.txt``) into depth tiffs (``pcdNNNNd.tiff``).

    python -m twin.datasets.pcd2tiff <cornell root or pcd files...> [--mode range|z] [--overwrite]

A Cornell point cloud is an ASCII PCD file: a header (``FIELDS x y z rgb index`` ... ``DATA
ascii``) and then one point a line, ``x y z rgb index``, with x, y, z in millimetres and the pixel
of the point at (row, column) = (index // 640, index % 640). The tiff holds, per pixel, float32
metres: by default the range sqrt(x^2 + y^2 + z^2) / 1000 (what the public GR-ConvNet tools write),
or z / 1000 with ``--mode z``. Pixels without a point are 0 (invalid; preprocessing fills them),
or filled with ``--fill nearest``.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from twin.datasets.errors import DatasetFormatError, DatasetNotFoundError
from twin.datasets.io import write_depth_tiff
from twin.perception.preprocess import fill_invalid_depth

__all__ = ["read_pcd", "pcd_to_depth", "convert_file", "find_pcd_files", "build_parser", "main"]

_PCD_RE = re.compile(r"^pcd\d{4}\.txt$")
CORNELL_SHAPE = (480, 640)


def read_pcd(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read an ASCII PCD point cloud with fields x, y, z and index.

    Returns:
        (points (N, 3) float64 in the file's unit (mm for Cornell), index (N,) int64 pixel index).

    Raises:
        DatasetNotFoundError: no such file.
        DatasetFormatError: bad header, binary data, or a malformed point line (named, 1-based).
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetNotFoundError(p, "point cloud file")
    with open(p, "r", encoding="ascii", errors="replace", newline=None) as f:
        lines = f.read().split("\n")
    fields: list[str] | None = None
    start = None
    declared = None           # the header's POINTS count
    for no, raw in enumerate(lines, start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        key, _, rest = s.partition(" ")
        key = key.upper()
        if key == "FIELDS":
            fields = rest.split()
        elif key == "POINTS":
            try:
                declared = int(rest.strip())
            except ValueError:
                raise DatasetFormatError(p, f"POINTS must be a whole number, got {rest.strip()!r}", no) from None
        elif key == "DATA":
            if rest.strip().lower() != "ascii":
                raise DatasetFormatError(p, f"only 'DATA ascii' point clouds are supported, got {s!r}", no)
            start = no  # data starts after this line
            break
    if fields is None or start is None:
        raise DatasetFormatError(p, "no PCD header (FIELDS ... / DATA ascii) found")
    missing = [k for k in ("x", "y", "z", "index") if k not in fields]
    if missing:
        raise DatasetFormatError(p, f"FIELDS lacks {missing} (has {fields})")
    cols = [fields.index(k) for k in ("x", "y", "z", "index")]
    nf = len(fields)
    data_lines = [(no, ln) for no, ln in enumerate(lines[start:], start=start + 1) if ln.strip()]
    try:
        flat = np.array(" ".join(ln for _, ln in data_lines).split(), dtype=np.float64)
        ok = flat.size == nf * len(data_lines)
    except ValueError:
        ok = False
    if not ok:
        # Slow path, only to name the first bad line.
        for no, ln in data_lines:
            parts = ln.split()
            if len(parts) != nf:
                raise DatasetFormatError(p, f"expected {nf} values ({' '.join(fields)}), got {len(parts)}", no)
            try:
                [float(v) for v in parts]
            except ValueError:
                raise DatasetFormatError(p, f"not a number in {ln.strip()!r}", no) from None
        raise DatasetFormatError(p, "malformed point data")
    if declared is not None and declared != len(data_lines):
        raise DatasetFormatError(p, f"the header declares POINTS {declared} but the file holds {len(data_lines)} "
                                    "point lines (truncated?)")
    table = flat.reshape(len(data_lines), nf)
    index = table[:, cols[3]]
    if np.any(index < 0) or np.any(index != np.round(index)):
        bad = int(np.argmax((index < 0) | (index != np.round(index))))
        raise DatasetFormatError(p, f"pixel index must be a non-negative integer, got {index[bad]}",
                                 data_lines[bad][0])
    return table[:, cols[:3]], index.astype(np.int64)


def pcd_to_depth(
    points: np.ndarray,
    index: np.ndarray,
    shape: tuple[int, int] = CORNELL_SHAPE,
    mode: str = "range",
    scale: float = 0.001,
) -> np.ndarray:
    """Scatter points into a depth image.

    Args:
        points: (N, 3) x, y, z in the cloud's unit.
        index: (N,) pixel index = row * W + column.
        shape: (H, W) of the image.
        mode: "range" (distance to the camera) or "z" (the z coordinate).
        scale: multiplies the values (0.001: millimetres -> metres).

    Returns:
        (H, W) float32; 0 where no point falls.
    """
    h, w = shape
    if mode == "range":
        v = np.linalg.norm(points, axis=1)
    elif mode == "z":
        v = points[:, 2]
    else:
        raise ValueError(f"mode must be 'range' or 'z', got {mode!r}")
    inside = index < h * w
    img = np.zeros(h * w, dtype=np.float64)
    img[index[inside]] = v[inside] * scale
    return img.reshape(h, w).astype(np.float32)


def convert_file(pcd: str | os.PathLike, out: str | os.PathLike | None = None, mode: str = "range",
                 fill: str = "none", shape: tuple[int, int] = CORNELL_SHAPE) -> Path:
    """Convert one ``pcdNNNN.txt`` to ``pcdNNNNd.tiff`` (next to it unless ``out`` is given)."""
    p = Path(pcd)
    points, index = read_pcd(p)
    if index.size and index.max() >= shape[0] * shape[1]:
        raise DatasetFormatError(p, f"pixel index {index.max()} outside a {shape[1]}x{shape[0]} image")
    depth = pcd_to_depth(points, index, shape, mode)
    if fill != "none":
        depth = fill_invalid_depth(depth, fill)
    dst = Path(out) if out is not None else p.with_name(p.stem + "d.tiff")
    write_depth_tiff(dst, depth)
    return dst


def find_pcd_files(inputs: Sequence[str | os.PathLike]) -> list[Path]:
    """Point-cloud files named by ``inputs``: files as given, folders searched for pcdNNNN.txt."""
    out: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("pcd*.txt") if _PCD_RE.match(q.name)))
        elif p.is_file():
            out.append(p)
        else:
            raise DatasetNotFoundError(p, "point cloud file or folder")
    return out


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser."""
    ap = argparse.ArgumentParser(
        prog="python -m twin.datasets.pcd2tiff",
        description="Convert Cornell point clouds pcdNNNN.txt into float32 depth tiffs pcdNNNNd.tiff (metres).")
    ap.add_argument("inputs", nargs="+", help="pcdNNNN.txt files or folders to search (e.g. the Cornell root)")
    ap.add_argument("--mode", choices=("range", "z"), default="range",
                    help="range = sqrt(x^2+y^2+z^2) (default, as GR-ConvNet's tools), z = the z coordinate")
    ap.add_argument("--fill", choices=("none", "nearest", "inpaint"), default="none",
                    help="fill pixels without a point (default: leave 0 = invalid)")
    ap.add_argument("--overwrite", action="store_true", help="replace existing tiffs")
    ap.add_argument("--height", type=int, default=CORNELL_SHAPE[0])
    ap.add_argument("--width", type=int, default=CORNELL_SHAPE[1])
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run the converter; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        files = find_pcd_files(args.inputs)
    except DatasetNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not files:
        print("error: no pcdNNNN.txt point clouds found", file=sys.stderr)
        return 2
    done = skipped = 0
    for f in files:
        dst = f.with_name(f.stem + "d.tiff")
        if dst.exists() and not args.overwrite:
            skipped += 1
            continue
        try:
            convert_file(f, dst, args.mode, args.fill, (args.height, args.width))
        except (DatasetFormatError, DatasetNotFoundError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        done += 1
    print(f"wrote {done} depth tiff(s), skipped {skipped} existing")
    return 0


if __name__ == "__main__":
    sys.exit(main())
