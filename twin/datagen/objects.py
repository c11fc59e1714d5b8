"""The objects data generation draws from: object pools, and one object's full description
(``SceneObject``) that rebuilds it exactly in any physics client (for the label check).

Pools (``--objects``):

* ``train``: ``pybullet_data/random_urdfs`` 000-799, rescaled at random so that their largest
  side is 3-8 cm (they are 9-10 cm across as shipped, too big for Baxter's 46 mm gripper), plus
  primitives (boxes, lying and standing cylinders) of random size and colour, like the test set.
* ``validation``: random_urdfs 800-899, rescaled the same way, no primitives.
* ``random_urdfs:A-B``: a range of random_urdfs (never 900-999: held out).
* ``primitives``: primitives only.
* ``shapes`` / ``shapes_validation``: the procedural families of ``twin.shapes`` (extruded
  polygons, concave ones included; thin plates and blocks at the gripper's limits;
  superquadrics; handles; rims), ids 0-7999 / 8000-8999 (9000-9999 are held out).
* ``varied``: ``train``'s random_urdfs and primitives with the training shapes beside them
  (45 % random_urdfs, 15 % primitives, 40 % shapes); ``varied_validation``: random_urdfs 800-899
  and shapes 8000-8999, half each.  The data of unfamiliar objects.
* an object-set name or YAML (``set1``, ``my_objects.yaml``; schema in ``objects/README.md``):
  those objects at their own scale, mass, friction and colour.
"""
from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pybullet as pb

from twin import bullet
from twin import paths
from twin.config import ConfigError
from twin import shapes
from twin.objects import (HELD_OUT_RANDOM_URDFS, TRAIN_RANDOM_URDFS, VALIDATION_RANDOM_URDFS,
                          load_object_set)

PRIMITIVE_KINDS = ("box", "cylinder_lying", "cylinder_standing")


@dataclass(frozen=True)
class SceneObject:
    """Everything needed to rebuild one object.  Metres, kilograms.

    Attributes:
        name: the object id, also the dataset folder (object-wise splits group by it).
        kind: "urdf", "shape" (``twin.shapes``) or one of ``PRIMITIVE_KINDS``.
        urdf: URDF path (kind "urdf"): absolute, or relative to ``pybullet_data``.
        scale: globalScaling of the URDF.
        size: primitives: box (x, y, z) or cylinder (diameter, length).
        mass, friction: dynamics; mass None keeps the URDF's.
        color: RGBA in [0, 1], or None to keep the URDF's.
        random_urdf_id: the random_urdfs id, if it is one.
        shape_id: the ``twin.shapes`` id, kind "shape".
    """

    name: str
    kind: str
    urdf: str | None = None
    scale: float = 1.0
    size: tuple[float, ...] = ()
    mass: float | None = None
    friction: float = 0.8
    color: tuple[float, float, float, float] | None = None
    random_urdf_id: int | None = None
    shape_id: int | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["size"] = list(self.size)
        d["color"] = None if self.color is None else list(self.color)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SceneObject":
        d = dict(d)
        d["size"] = tuple(d.get("size") or ())
        if d.get("color") is not None:
            d["color"] = tuple(d["color"])
        return cls(**d)

    def urdf_path(self) -> Path:
        p = Path(self.urdf)
        return p if p.is_absolute() else paths.pybullet_data_dir() / p

    def create(self, client, position_world, quat_world) -> int:
        """Make the body in ``client`` at a world pose; returns its body id."""
        c = client
        if self.kind == "urdf":
            body = c.loadURDF(str(self.urdf_path()), list(position_world), list(quat_world),
                              globalScaling=self.scale)
        elif self.kind == "shape":
            body = c.loadURDF(str(shapes.shape_urdf(self.shape_id)), list(position_world), list(quat_world))
        else:
            if self.kind == "box":
                half = [s / 2 for s in self.size]
                col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
                vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=list(self.color))
            elif self.kind in ("cylinder_lying", "cylinder_standing"):
                r, h = self.size[0] / 2, self.size[1]
                col = c.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=h)
                vis = c.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=h, rgbaColor=list(self.color))
            else:
                raise ValueError(f"unknown object kind {self.kind!r}")
            body = c.createMultiBody(self.mass or 0.05, col, vis, list(position_world), list(quat_world))
        dyn = {"lateralFriction": self.friction, "rollingFriction": 2e-3, "spinningFriction": 2e-3}
        if self.mass is not None:
            dyn["mass"] = self.mass
        c.changeDynamics(body, -1, **dyn)
        if self.color is not None and self.kind in ("urdf", "shape"):
            c.changeVisualShape(body, -1, rgbaColor=list(self.color))
        return body

    def initial_orientation(self, rng: np.random.Generator) -> np.ndarray:
        """A random starting orientation (quaternion xyzw, base frame) before the drop: any
        orientation for meshes, flat for boxes, axis horizontal or vertical for cylinders."""
        from scipy.spatial.transform import Rotation

        yaw = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi))
        if self.kind == "urdf" or (self.kind == "shape" and not shapes.make_shape(self.shape_id).upright):
            return Rotation.random(random_state=int(rng.integers(2 ** 31))).as_quat()
        if self.kind == "cylinder_lying":
            return (yaw * Rotation.from_euler("x", np.pi / 2)).as_quat()
        return yaw.as_quat()


@functools.lru_cache(maxsize=None)
def _urdf_extent(urdf: str) -> float:
    """Largest side (m) of a URDF's axis-aligned box at scale 1, measured once per process."""
    c = bullet.connect()
    try:
        b = c.loadURDF(urdf)
        lo, hi = c.getAABB(b)
        return float(max(np.subtract(hi, lo)))
    finally:
        c.disconnect()


def random_urdf(i: int, rng: np.random.Generator, size_range=(0.03, 0.08)) -> SceneObject:
    """random_urdfs/``i`` rescaled so that its largest side is uniform in ``size_range`` (m),
    with a random mass (20-150 g), friction (0.5-1.0) and colour."""
    if i in HELD_OUT_RANDOM_URDFS:
        raise ConfigError(f"random_urdfs/{i:03d} is held out (900-999) and never used for data")
    rel = f"random_urdfs/{i:03d}/{i:03d}.urdf"
    extent = _urdf_extent(str(paths.pybullet_data_dir() / rel))
    scale = float(rng.uniform(*size_range)) / extent
    return SceneObject(name=f"ru{i:03d}", kind="urdf", urdf=rel, scale=scale,
                       mass=float(rng.uniform(0.02, 0.15)), friction=float(rng.uniform(0.5, 1.0)),
                       color=_random_color(rng), random_urdf_id=i)


def _random_color(rng: np.random.Generator) -> tuple[float, float, float, float]:
    import colorsys

    r, g, b = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.3, 1.0), rng.uniform(0.25, 1.0))
    return (float(r), float(g), float(b), 1.0)


def random_primitive(name: str, rng: np.random.Generator) -> SceneObject:
    """A box or cylinder the gripper can hold in some direction (one side 1.2-4.2 cm), like the
    objects of the test set (blocks, markers, batteries, jars)."""
    kind = PRIMITIVE_KINDS[int(rng.integers(len(PRIMITIVE_KINDS)))]
    if kind == "box":
        w = rng.uniform(0.012, 0.042)
        size = (float(rng.uniform(w, 0.11)), float(w), float(rng.uniform(0.012, 0.05)))
    elif kind == "cylinder_lying":
        size = (float(rng.uniform(0.012, 0.04)), float(rng.uniform(0.04, 0.13)))
    else:
        size = (float(rng.uniform(0.02, 0.042)), float(rng.uniform(0.03, 0.09)))
    volume = np.prod(size) if kind == "box" else np.pi * size[0] ** 2 / 4 * size[1]
    mass = float(np.clip(volume * rng.uniform(300, 1000), 0.01, 0.2))
    return SceneObject(name=name, kind=kind, size=size, mass=mass, friction=float(rng.uniform(0.5, 1.0)),
                       color=_random_color(rng))


def random_shape(i: int, rng: np.random.Generator) -> SceneObject:
    """Procedural shape ``i`` (``twin.shapes``, at its own size and mass) with a random friction
    (0.5-1.0) and colour."""
    if i in shapes.HELD_OUT_SHAPES:
        raise ConfigError(f"shape {i} is held out (9000-9999) and never used for data")
    return SceneObject(name=f"sh{i:04d}", kind="shape", friction=float(rng.uniform(0.5, 1.0)),
                       color=_random_color(rng), shape_id=i)


@dataclass(frozen=True)
class ObjectPool:
    """Where a run's objects come from: random_urdf ids, a share of primitives, a share of
    procedural shapes (drawn at random from ``shape_ids``), or fixed specs."""

    name: str
    random_urdf_ids: tuple[int, ...] = ()
    primitive_fraction: float = 0.0
    fixed: tuple[SceneObject, ...] = field(default=(), repr=False)
    shape_ids: tuple[int, ...] = field(default=(), repr=False)
    shape_fraction: float = 0.0

    def _shape(self, rng: np.random.Generator) -> SceneObject | None:
        """A procedural shape, at the pool's share of them (no draw at all for a pool without)."""
        if self.shape_ids and (not self.random_urdf_ids and self.primitive_fraction == 0.0
                               or rng.random() < self.shape_fraction):
            return random_shape(self.shape_ids[int(rng.integers(len(self.shape_ids)))], rng)
        return None

    def sample(self, scene: int, rng: np.random.Generator, order: np.ndarray | None) -> SceneObject:
        """The object of scene ``scene``.  random_urdfs are taken in the run's shuffled ``order``
        (scene i uses ``order[i % n]``) so that every id is used before any repeats."""
        if self.fixed:
            return self.fixed[int(rng.integers(len(self.fixed)))]
        shape = self._shape(rng)
        if shape is not None:
            return shape
        if not self.random_urdf_ids or rng.random() < self.primitive_fraction:
            return random_primitive(f"prim{scene:06d}", rng)
        i = int(order[scene % len(order)]) if order is not None else self.random_urdf_ids[
            int(rng.integers(len(self.random_urdf_ids)))]
        return random_urdf(i, rng)

    def check_scene_size(self, n: int) -> None:
        """Raises ConfigError when a scene of ``n`` distinct objects cannot be drawn from this pool."""
        have = len(self.fixed) if self.fixed else len(self.random_urdf_ids)
        if (self.fixed or (self.random_urdf_ids and self.primitive_fraction == 0.0)) and n > have:
            raise ConfigError(f"--objects {self.name}: {have} objects, fewer than the {n} of a cluttered scene "
                              "(--objects-per-scene)")

    def sample_many(self, scene: int, n: int, rng: np.random.Generator, order: np.ndarray | None) -> list[SceneObject]:
        """The ``n`` objects of cluttered scene ``scene``, with distinct names.  random_urdfs are
        taken in the run's ``order`` (scene i uses ``order[i * n + j]``, wrapping), primitives
        are named ``prim<scene>_<j>``; a fixed set gives ``n`` of its objects without repeats.

        Raises:
            ConfigError: a fixed set of fewer than ``n`` objects, or a pool of fewer random_urdfs.
        """
        self.check_scene_size(n)
        if self.fixed:
            return [self.fixed[int(i)] for i in rng.choice(len(self.fixed), size=n, replace=False)]
        out = []
        for j in range(n):
            shape = self._shape(rng)
            if shape is not None and shape.name not in {o.name for o in out}:
                out.append(shape)
            elif not self.random_urdf_ids or rng.random() < self.primitive_fraction:
                out.append(random_primitive(f"prim{scene:06d}_{j}", rng))
            else:
                k = scene * n + j
                i = int(order[k % len(order)]) if order is not None else self.random_urdf_ids[
                    int(rng.integers(len(self.random_urdf_ids)))]
                out.append(random_urdf(i, rng))
        return out


def parse_pool(spec: str, primitive_fraction: float | None = None) -> ObjectPool:
    """``--objects`` value -> ObjectPool (see the module docstring).

    Raises:
        ConfigError: unknown pool, bad range, held-out ids, or an invalid object-set file.
    """
    if spec == "train":
        return ObjectPool("train", tuple(TRAIN_RANDOM_URDFS),
                          0.25 if primitive_fraction is None else primitive_fraction)
    if spec in ("validation", "val"):
        return ObjectPool("validation", tuple(VALIDATION_RANDOM_URDFS), primitive_fraction or 0.0)
    if spec == "primitives":
        return ObjectPool("primitives", (), 1.0)
    if spec == "shapes":
        return ObjectPool("shapes", shape_ids=tuple(shapes.TRAIN_SHAPES), shape_fraction=1.0)
    if spec == "shapes_validation":
        return ObjectPool("shapes_validation", shape_ids=tuple(shapes.VALIDATION_SHAPES), shape_fraction=1.0)
    if spec == "varied":
        # 40 % shapes; of the rest, 25 % primitives (train's share): 15 % and 45 % random_urdfs
        return ObjectPool("varied", tuple(TRAIN_RANDOM_URDFS),
                          0.25 if primitive_fraction is None else primitive_fraction,
                          shape_ids=tuple(shapes.TRAIN_SHAPES), shape_fraction=0.4)
    if spec == "varied_validation":
        return ObjectPool("varied_validation", tuple(VALIDATION_RANDOM_URDFS), primitive_fraction or 0.0,
                          shape_ids=tuple(shapes.VALIDATION_SHAPES), shape_fraction=0.5)
    if spec.startswith("random_urdfs:"):
        try:
            a, b = (int(v) for v in spec.split(":", 1)[1].split("-"))
        except ValueError:
            raise ConfigError(f"--objects {spec!r}: expected random_urdfs:A-B, e.g. random_urdfs:0-799") from None
        ids = tuple(range(a, b + 1))
        if not ids or a < 0 or b > 999:
            raise ConfigError(f"--objects {spec!r}: range must lie in 0-999")
        bad = [i for i in ids if i in HELD_OUT_RANDOM_URDFS]
        if bad:
            raise ConfigError(f"--objects {spec!r}: random_urdfs 900-999 are held out and never used")
        return ObjectPool(spec, ids, primitive_fraction or 0.0)
    oset = load_object_set(spec, purpose="train")
    fixed = tuple(SceneObject(name=o.name, kind="urdf", urdf=str(o.urdf), scale=o.scale, mass=o.mass,
                              friction=o.friction, color=o.color, random_urdf_id=o.random_urdf_id)
                  for o in oset)
    return ObjectPool(oset.name, (), 0.0, fixed)


def pool_object_set(pool: ObjectPool, seed: int = 0) -> dict:
    """An object-set document (``objects/README.md``'s schema) of a pool's random_urdfs, each
    rescaled, weighted and coloured the way the generator draws it for a scene (``random_urdf``;
    one draw per object, from ``SeedSequence(seed, spawn_key=(id,))``), so a trial can run on
    objects of the kind the data holds: e.g. the validation pool (800-899) in clutter."""
    if not pool.random_urdf_ids:
        raise ConfigError(f"--objects {pool.name}: not a pool of random_urdfs")
    objects = []
    for i in pool.random_urdf_ids:
        o = random_urdf(i, np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i,))))
        objects.append({"name": o.name, "urdf": f"pybullet_data/{o.urdf}", "scale": round(o.scale, 6),
                        "mass": round(o.mass, 4), "friction": round(o.friction, 3),
                        "color": [round(c, 3) for c in o.color]})
    return {"name": f"{pool.name}_pool", "objects": objects}


def main(argv=None) -> int:
    """``python -m twin.datagen.objects --pool validation --out objects/validation_pool.yaml``:
    write a pool's random_urdfs, rescaled as in the data, as an object set for the trial."""
    import argparse
    import sys

    import yaml

    p = argparse.ArgumentParser(prog="python -m twin.datagen.objects", description=main.__doc__)
    p.add_argument("--pool", required=True, help="validation, train or random_urdfs:A-B")
    p.add_argument("--out", required=True, help="the object-set YAML to write")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    try:
        doc = pool_object_set(parse_pool(args.pool, primitive_fraction=0.0), args.seed)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    header = (f"# {args.pool} pool as an object set: pybullet_data/random_urdfs rescaled to a largest side of\n"
              f"# 3-8 cm with random mass, friction and colour, drawn as twin.datagen draws them for a scene\n"
              f"# (one draw per object, seed {args.seed}).\n"
              f"# Written by: python -m twin.datagen.objects --pool {args.pool} --out {args.out} --seed {args.seed}\n")
    Path(args.out).write_text(header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    print(f"{args.out}: {len(doc['objects'])} objects")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
