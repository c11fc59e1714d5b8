"""Convex hulls of a PyBullet body's links' visual shapes, for the conservative checks that a
link draws no pixel of a view or shades none of it (``twin.sim.picture``, ``twin.selfmask``):
a link whose hull stays on the far side of a plane bounding the view draws nothing there.

A mesh's vertices are those PyBullet loads from its file, as the collision mesh of a one-link
URDF (PyBullet gives no visual mesh's vertices); a primitive's are its box's corners
(``primitive_bounds``).  Each hull is pushed out by ``HULL_MARGIN`` at every vertex, measured
once per body description per process and kept on disk (the system's temporary folder, by a
digest of the shapes and their files) for the next process.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np
import pybullet as pb
from scipy.spatial import ConvexHull

from twin import bullet, paths
from twin import transforms as tf

__all__ = ["HULL_MARGIN", "link_hulls", "primitive_bounds"]

#: m: each link's hull (``link_hulls``) is pushed out this much at every vertex.
HULL_MARGIN = 0.005
#: The measuring of the hulls (``_measure``, ``primitive_bounds``): change it with them,
#: and the hulls kept on disk are measured again.
HULLS_VERSION = 2
#: Each robot URDF's links' hulls (``link_hulls``), measured once per process.
_HULLS: dict[str, dict[int, np.ndarray]] = {}


def link_hulls(urdf: str, shapes: dict[int, list]) -> dict[int, np.ndarray]:
    """Each link's convex hull (its vertices, link frame, m) holding its visual shapes
    (``getVisualShapeData`` rows by link), pushed out by ``HULL_MARGIN`` at every vertex.  A
    mesh's vertices are those PyBullet loads from its file, as the collision mesh of a one-link
    URDF (PyBullet gives no visual mesh's vertices; the hulls' extents agree with the visual
    boxes measured from renders, ``tests/test_picture.py``); a primitive's are those of
    ``primitive_bounds``.  Once per URDF per process, and kept on disk (the system's temporary
    folder, by a digest of the shapes and their files) for the next process."""
    if urdf in _HULLS:
        return _HULLS[urdf]
    digest = hashlib.sha256(repr((HULLS_VERSION, HULL_MARGIN, sorted((l, [(v[2], v[3], v[4], v[5], v[6]) for v in rows])
                                                                    for l, rows in shapes.items()))).encode())
    for rows in shapes.values():
        for v in rows:
            if v[2] == pb.GEOM_MESH and os.path.isfile(v[4].decode()):
                st = os.stat(v[4].decode())
                digest.update(f"{st.st_size}:{st.st_mtime_ns}".encode())
    cache = paths.user_temp_dir("hulls") / f"{digest.hexdigest()[:24]}.npz"
    if cache.is_file():
        with np.load(cache) as z:
            _HULLS[urdf] = {int(k): z[k] for k in z.files}
        return _HULLS[urdf]
    _HULLS[urdf] = hulls = _measure(shapes)
    paths.write_whole(cache, lambda f: np.savez(f, **{str(k): v for k, v in hulls.items()}))
    return hulls


def _measure(shapes: dict[int, list]) -> dict[int, np.ndarray]:
    """``link_hulls``' hulls, measured: the meshes loaded, one URDF each, in a client of their own."""
    c = bullet.connect(False)
    hulls = {}
    try:
        with tempfile.TemporaryDirectory(prefix="twin_hulls_") as tmp:
            for link, rows in shapes.items():
                pts = []
                for k, v in enumerate(rows):
                    if v[2] != pb.GEOM_MESH:
                        pts.append(primitive_bounds([v]))
                        continue
                    # one file per shape: PyBullet keeps what it loaded by the URDF's name
                    path = Path(tmp) / f"shape_{link}_{k}.urdf"
                    sx, sy, sz = v[3]
                    path.write_text(f'<robot name="shape"><link name="shape"><collision><geometry><mesh '
                                    f'filename="{v[4].decode()}" scale="{sx} {sy} {sz}"/></geometry></collision>'
                                    '</link></robot>')
                    _, vertices = c.getMeshData(c.loadURDF(str(path)), -1)
                    pts.append(tf.apply(tf.from_pos_quat(v[5], v[6]), np.asarray(vertices, dtype=float)))
                p = np.concatenate(pts)
                p = p[ConvexHull(p).vertices]
                out = p - p.mean(axis=0)
                hulls[link] = p + HULL_MARGIN * out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    finally:
        c.disconnect()
    return hulls


def primitive_bounds(shapes) -> np.ndarray:
    """Points (8 per shape, link frame, m) whose hull holds a link's primitive visual shapes
    (``getVisualShapeData`` rows): each shape's box, turned and placed as the shape is.  A box's
    dimensions are its extents, a sphere's its radius, a cylinder's and a capsule's their length
    and radius (about the shape's z); any other shape a cube about its origin, its dimensions'
    sum its half-side."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    out = []
    for v in shapes:
        d = [float(x) for x in v[3]]
        if v[2] == pb.GEOM_BOX:
            half = np.array(d[:3]) / 2
        elif v[2] == pb.GEOM_SPHERE:
            half = np.full(3, d[0])
        elif v[2] == pb.GEOM_CYLINDER:
            half = np.array([d[1], d[1], d[0] / 2])
        elif v[2] == pb.GEOM_CAPSULE:
            half = np.array([d[1], d[1], d[0] / 2 + d[1]])
        else:
            out.append(np.asarray(v[5], dtype=float) + signs * sum(d))
            continue
        out.append(tf.apply(tf.from_pos_quat(v[5], v[6]), signs * half))
    return np.concatenate(out)
