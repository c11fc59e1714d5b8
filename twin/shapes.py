"""Procedural objects: shapes the network has never seen in the random_urdfs, made from a number.

Each shape id (0-9999) stands for one object, the same on every machine: its family is
``FAMILIES[id % 5]`` and its size, proportions and density are drawn from a generator seeded
with the id.  The families cover what the random_urdfs and primitives leave out:

* ``extrusion``: a random polygon (5-9 corners, star-shaped, concave when a corner is dented)
  extruded 1.5-5 cm, lying on its base.  Built as a fan of convex prisms around its centre, so a
  dent stays a dent in the physics (PyBullet would fill it with a single convex hull).
* ``plate``: a thin plate (4-9 mm thick) lying flat, or a block 38-46 mm wide (the gripper's
  46 mm limit): the edges of what the fingers can take.
* ``superquadric``: a superellipsoid (exponents 0.2-1.6: from box-like to pointed), any pose.
* ``handle``: an upright body with a U-shaped handle on its side, like a mug or a jug.
* ``rim``: an open ring (a bowl's or a cup's rim, a tape roll), lying flat; the wall is the grasp.

Ids 0-7999 are for training, 8000-8999 for validation (object-wise), 9000-9999 are held out and
refused by the data generator (``HELD_OUT_SHAPES``), as random_urdfs 900-999 are.

``shape_urdf(id)`` writes the shape once, as a URDF with one convex OBJ per part and one visual
OBJ, into the cache folder (``$TWIN_CACHE`` or ``~/.cache/baxter-twin``; written atomically, so
parallel workers can share it) and returns its path.  Metres, kilograms.
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FAMILIES = ("extrusion", "plate", "superquadric", "handle", "rim")
TRAIN_SHAPES = range(0, 8000)
VALIDATION_SHAPES = range(8000, 9000)
HELD_OUT_SHAPES = range(9000, 10000)
#: Bumped whenever a family's drawing changes: the cache keeps each version's files apart.
SHAPES_VERSION = 1


@dataclass(frozen=True)
class Shape:
    """One procedural object: its convex parts (each an (N, 3) array of points, object frame,
    base on z = 0), mass, and how it lies when dropped (``upright``: base down, random yaw)."""

    id: int
    family: str
    parts: tuple[np.ndarray, ...]
    mass: float
    upright: bool

    @property
    def extent(self) -> np.ndarray:
        """Sides (m) of the axis-aligned box around the shape, object frame."""
        pts = np.concatenate(self.parts)
        return pts.max(axis=0) - pts.min(axis=0)


def family_of(shape_id: int) -> str:
    return FAMILIES[shape_id % len(FAMILIES)]


def make_shape(shape_id: int) -> Shape:
    """The shape ``shape_id`` (0-9999).

    Raises:
        ValueError: an id outside 0-9999.
    """
    if not 0 <= shape_id <= 9999:
        raise ValueError(f"shape id {shape_id} is outside 0-9999")
    rng = np.random.default_rng(np.random.SeedSequence(shape_id, spawn_key=(SHAPES_VERSION,)))
    family = family_of(shape_id)
    parts, upright = _BUILDERS[family](rng)
    parts = tuple(np.asarray(p, float) for p in parts)
    lo = np.concatenate(parts).min(axis=0)
    parts = tuple(p - [0.0, 0.0, lo[2]] for p in parts)
    density = rng.uniform(300.0, 1000.0)
    mass = float(np.clip(sum(_hull_volume(p) for p in parts) * density, 0.01, 0.2))
    return Shape(shape_id, family, parts, mass, upright)


# --------------------------------------------------------------------------- families
def _prism(polygon_xy: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """The corners of a prism over a convex polygon (K, 2) from z0 to z1."""
    poly = np.asarray(polygon_xy, float)
    return np.vstack([np.c_[poly, np.full(len(poly), z0)], np.c_[poly, np.full(len(poly), z1)]])


def _box(centre, size) -> np.ndarray:
    c, h = np.asarray(centre, float), np.asarray(size, float) / 2
    return np.array([c + h * [sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


def _extrusion(rng):
    n = int(rng.integers(5, 10))
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    # keep corners at least 25 degrees apart, so no sliver prisms
    angles = np.sort(np.unique(np.round(angles / math.radians(25)) * math.radians(25)))
    if len(angles) < 4:
        angles = np.linspace(0, 2 * np.pi, 5, endpoint=False)
    radii = rng.uniform(0.7, 1.0, len(angles))
    dents = rng.random(len(angles)) < 0.3
    radii[dents] = rng.uniform(0.3, 0.55, dents.sum())
    poly = np.c_[np.cos(angles) * radii, np.sin(angles) * radii]
    # one side small enough for the gripper (narrow 1.5-4.2 cm), the other up to 2.5 times it
    narrow = rng.uniform(0.015, 0.042)
    long = narrow * rng.uniform(1.0, 2.5)
    poly = poly / np.ptp(poly, axis=0) * [long, narrow]
    height = rng.uniform(0.015, 0.05)
    parts = [_prism([[0.0, 0.0], poly[i], poly[(i + 1) % len(poly)]], 0.0, height) for i in range(len(poly))]
    return parts, True


def _plate(rng):
    if rng.random() < 0.6:
        size = (rng.uniform(0.04, 0.11), rng.uniform(0.015, 0.044), rng.uniform(0.004, 0.009))
    else:
        size = (rng.uniform(0.05, 0.10), rng.uniform(0.038, 0.046), rng.uniform(0.02, 0.05))
    return [_box([0.0, 0.0, size[2] / 2], size)], True


def _superquadric(rng, n: int = 14):
    a = np.array([rng.uniform(0.01, 0.04), rng.uniform(0.008, 0.021), rng.uniform(0.008, 0.025)])
    e1, e2 = rng.uniform(0.2, 1.6, 2)
    eta = np.linspace(-np.pi / 2, np.pi / 2, n)
    omega = np.linspace(-np.pi, np.pi, 2 * n, endpoint=False)
    E, W = np.meshgrid(eta, omega)

    def f(x, e):
        return np.sign(x) * np.abs(x) ** e

    pts = np.stack([a[0] * f(np.cos(E), e1) * f(np.cos(W), e2), a[1] * f(np.cos(E), e1) * f(np.sin(W), e2),
                    a[2] * f(np.sin(E), e1)], axis=-1).reshape(-1, 3)
    return [np.unique(np.round(pts, 6), axis=0)], False


def _handle(rng):
    r = rng.uniform(0.014, 0.022)
    h = rng.uniform(0.04, 0.08)
    k = 16
    body = _prism(np.c_[np.cos(np.linspace(0, 2 * np.pi, k, endpoint=False)),
                        np.sin(np.linspace(0, 2 * np.pi, k, endpoint=False))] * r, 0.0, h)
    t = rng.uniform(0.006, 0.01)              # the handle's bar
    reach = rng.uniform(0.015, 0.025)         # how far it stands off the body
    z0, z1 = h * rng.uniform(0.15, 0.35), h * rng.uniform(0.65, 0.9)
    arms = [_box([r + reach / 2 - 0.002, 0.0, z], [reach + 0.004, t, t]) for z in (z0, z1)]
    bar = _box([r + reach, 0.0, (z0 + z1) / 2], [t, t, z1 - z0 + t])
    return [body, *arms, bar], True


def _rim(rng):
    outer = rng.uniform(0.025, 0.045)
    wall = rng.uniform(0.004, 0.009)
    h = rng.uniform(0.01, 0.035)
    k = 12
    parts = []
    for i in range(k):
        a0, a1 = 2 * np.pi * i / k, 2 * np.pi * (i + 1) / k
        quad = [[outer * np.cos(a0), outer * np.sin(a0)], [outer * np.cos(a1), outer * np.sin(a1)],
                [(outer - wall) * np.cos(a1), (outer - wall) * np.sin(a1)],
                [(outer - wall) * np.cos(a0), (outer - wall) * np.sin(a0)]]
        parts.append(_prism(quad, 0.0, h))
    return parts, True


_BUILDERS = {"extrusion": _extrusion, "plate": _plate, "superquadric": _superquadric, "handle": _handle,
             "rim": _rim}


# --------------------------------------------------------------------------- meshes and files
def _hull(points: np.ndarray):
    from scipy.spatial import ConvexHull

    return ConvexHull(points)


def _hull_volume(points: np.ndarray) -> float:
    return float(_hull(points).volume)


def _triangles(points: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The outward-facing triangles of a convex part: (3 corners, normal) each."""
    hull = _hull(points)
    out = []
    for simplex, eq in zip(hull.simplices, hull.equations):
        tri = points[simplex]
        n = eq[:3]
        if np.dot(np.cross(tri[1] - tri[0], tri[2] - tri[0]), n) < 0:
            tri = tri[[0, 2, 1]]
        out.append((tri, n))
    return out


def obj_text(parts) -> str:
    """Wavefront OBJ of the parts' hulls, flat normals (what TinyRenderer shades)."""
    lines, v, vn = ["# procedural shape (twin.shapes)"], 0, 0
    for p in parts:
        for tri, n in _triangles(np.asarray(p)):
            lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in tri]
            lines.append(f"vn {n[0]:.6f} {n[1]:.6f} {n[2]:.6f}")
            vn += 1
            lines.append(f"f {v + 1}//{vn} {v + 2}//{vn} {v + 3}//{vn}")
            v += 3
    return "\n".join(lines) + "\n"


def urdf_text(shape: Shape) -> str:
    pts = np.concatenate(shape.parts)
    vols = np.array([_hull_volume(p) for p in shape.parts])
    com = sum(v * _hull(p).points[_hull(p).vertices].mean(axis=0) for v, p in zip(vols, shape.parts)) / vols.sum()
    ext = np.maximum(pts.max(axis=0) - pts.min(axis=0), 1e-3)
    m = shape.mass
    ixx, iyy, izz = (m / 12 * (ext[1] ** 2 + ext[2] ** 2), m / 12 * (ext[0] ** 2 + ext[2] ** 2),
                     m / 12 * (ext[0] ** 2 + ext[1] ** 2))
    collisions = "\n".join(f'    <collision><geometry><mesh filename="part{i}.obj"/></geometry></collision>'
                           for i in range(len(shape.parts)))
    return (f'<?xml version="1.0"?>\n<robot name="shape{shape.id:04d}">\n  <link name="base">\n'
            f'    <inertial><origin xyz="{com[0]:.6f} {com[1]:.6f} {com[2]:.6f}"/><mass value="{m:.5f}"/>\n'
            f'      <inertia ixx="{ixx:.3e}" iyy="{iyy:.3e}" izz="{izz:.3e}" ixy="0" ixz="0" iyz="0"/></inertial>\n'
            f'    <visual><geometry><mesh filename="visual.obj"/></geometry></visual>\n{collisions}\n'
            f'  </link>\n</robot>\n')


def cache_dir() -> Path:
    """Where generated files live: ``$TWIN_CACHE`` or ``~/.cache/baxter-twin``."""
    return Path(os.environ.get("TWIN_CACHE") or Path.home() / ".cache" / "baxter-twin")


def write_shape(shape: Shape, folder: Path) -> Path:
    """Write ``shape``'s URDF and meshes into ``folder`` (made); returns the URDF's path."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {f"part{i}.obj": obj_text([p]) for i, p in enumerate(shape.parts)}
    files["visual.obj"] = obj_text(shape.parts)
    files["shape.urdf"] = urdf_text(shape)       # last: its presence means the folder is complete
    for name, text in files.items():
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, folder / name)
    return folder / "shape.urdf"


def shape_urdf(shape_id: int) -> Path:
    """The URDF of shape ``shape_id``, written into the cache the first time it is asked for."""
    folder = cache_dir() / f"shapes-v{SHAPES_VERSION}" / f"{shape_id:04d}"
    urdf = folder / "shape.urdf"
    if not urdf.exists():
        write_shape(make_shape(shape_id), folder)
    return urdf
