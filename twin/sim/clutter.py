"""Cluttered scenes for clutter-removal trials: a round's objects packed upright close together,
or dropped into a pile from a box above the table.  Each is drawn from one generator alone, so
a seed lays out the same scene (in DIRECT mode).

An object's footprint is the box its bounding box covers on the table as ``World.add_object``
sets it down (its resting orientation), measured once per object from its URDF.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from twin import transforms as tf
from twin.config import ConfigError, SceneConfig
from twin.objects import ObjectSpec
from twin import bullet
from twin.sim.world import PlacedObject, World

#: The cluttered scenes, by their ``--scene`` name.
SCENES = ("packed", "pile")

#: m, the gap between a packed object and the one it is pushed against (range drawn from).
PACK_GAP = (0.003, 0.010)
#: Packed: the summed footprints, each grown by half the largest gap all round, may cover at most
#: this fraction of the object region (beyond it the packer runs out of room near the cluster).
PACK_FILL = 0.5
#: Packed: places tried for each object; the one nearest the cluster's centre is kept.
PACK_CANDIDATES = 24
#: Packed: clusters started afresh (from the same generator) before the packer gives up.
PACK_RESTARTS = 20
#: m, the packer pushes an object out from the cluster's centre in steps of this, then bisects.
PACK_STEP = 0.004
PACK_REACH = 0.30            # m, the farthest it pushes

#: m, the pile box's inside (x, y), centred on the object region; its walls' height and thickness.
PILE_BOX = (0.12, 0.12)
PILE_WALL_HEIGHT = 0.30
PILE_WALL_THICKNESS = 0.01
#: Pile: the summed footprints may cover the box's floor at most this many times over.
PILE_LAYERS = 2.0
#: m, the gap between stacked objects when they are dropped (each above the one before).
PILE_DROP_GAP = 0.01
#: Pile: orientations drawn for an object until its bounding box fits the box.
PILE_ORIENTATION_TRIES = 100
#: s, the longest the pile settles inside the box, and after the box is removed.
PILE_SETTLE_TIME = 3.0

#: m, an object whose centre is this far below the table top (or off its extent) is off the table.
OFF_TABLE_DROP = 0.02


@dataclass(frozen=True)
class Footprint:
    """What an object covers resting as ``World.add_object`` sets it down.  Metres, in the object's
    frame (its base, the centre of mass; turned by its yaw on the table)."""

    half: tuple[float, float]       # half sizes of the covered box along the object's x and y
    offset: tuple[float, float]     # the box's centre from the object's base, along x and y
    height: float                   # the bounding box's height

    @property
    def area(self) -> float:
        """m^2 covered."""
        return 4.0 * self.half[0] * self.half[1]

    def grown_area(self, margin: float) -> float:
        """m^2 covered with ``margin`` (m) added all round."""
        return (2.0 * self.half[0] + 2.0 * margin) * (2.0 * self.half[1] + 2.0 * margin)


def footprint(client, spec: ObjectSpec) -> Footprint:
    """``spec``'s footprint, measured by loading it in ``client`` (a PyBullet client; the body is
    removed again).  ``spec``: anything with ``create(client, position, quaternion)``, as for
    ``World.add_object``."""
    body = spec.create(client, [0.0, 0.0, 5.0], [0.0, 0.0, 0.0, 1.0])
    try:
        lo, hi = (np.array(v) for v in client.getAABB(body))
        base = np.array(client.getBasePositionAndOrientation(body)[0])
    finally:
        client.removeBody(body)
    centre = (lo + hi) / 2 - base
    half = (hi - lo) / 2
    return Footprint((float(half[0]), float(half[1])), (float(centre[0]), float(centre[1])), float(hi[2] - lo[2]))


def measure_footprints(specs) -> dict[str, Footprint]:
    """Every spec's footprint by name, measured in a physics client of its own (no world needed)."""
    client = bullet.connect(False)
    try:
        return {s.name: footprint(client, s) for s in specs}
    finally:
        client.disconnect()


def check_fits(scene_kind: str, footprints: list[Footprint], n: int, scene: SceneConfig,
               smallest: bool = False) -> None:
    """Whether every ``n`` of the objects with ``footprints`` fit a ``scene_kind`` round (with
    ``smallest``: whether any ``n`` do): the ``n`` largest (smallest), packed, cover at most
    ``PACK_FILL`` of the object region (each grown by half the largest gap all round); piled, at
    most ``PILE_LAYERS`` times the box's floor, every one fitting the box upright or on its side,
    and the box inside the object region.

    Raises:
        ConfigError: they do not (the message names ``n`` and the areas).
    """
    if scene_kind not in SCENES:
        raise ConfigError(f"unknown cluttered scene {scene_kind!r}: known are {', '.join(SCENES)}")
    (x0, x1), (y0, y1) = scene.object_x_range, scene.object_y_range
    if scene_kind == "packed":
        areas = sorted((f.grown_area(PACK_GAP[1] / 2) for f in footprints), reverse=not smallest)[:n]
        room, what = PACK_FILL * (x1 - x0) * (y1 - y0), f"{PACK_FILL:g} of the object region"
    else:
        if PILE_BOX[0] > x1 - x0 or PILE_BOX[1] > y1 - y0:
            raise ConfigError(f"the pile box {PILE_BOX[0] * 100:g} x {PILE_BOX[1] * 100:g} cm does not fit the "
                              f"object region {scene.object_x_range} x {scene.object_y_range}")
        side = min(PILE_BOX)
        for f in footprints:
            if sorted((2 * f.half[0], 2 * f.half[1], f.height))[1] > side:
                raise ConfigError(f"an object of {2 * f.half[0] * 100:.1f} x {2 * f.half[1] * 100:.1f} x "
                                  f"{f.height * 100:.1f} cm fits the {side * 100:g} cm pile box in no orientation")
        areas = sorted((f.area for f in footprints), reverse=not smallest)[:n]
        room, what = PILE_LAYERS * PILE_BOX[0] * PILE_BOX[1], f"{PILE_LAYERS:g} x the pile box's floor"
    if sum(areas) > room:
        raise ConfigError(f"--objects-per-round {n} does not fit a {scene_kind} round: the {n} "
                          f"{'smallest' if smallest else 'largest'} footprints "
                          f"cover {sum(areas) * 1e4:.0f} cm^2, more than {what} ({room * 1e4:.0f} cm^2)")


def fits(scene_kind: str, footprints: list[Footprint], scene: SceneConfig) -> bool:
    """Whether these objects (all of them) fit one ``scene_kind`` round (``check_fits``)."""
    try:
        check_fits(scene_kind, footprints, len(footprints), scene)
    except ConfigError:
        return False
    return True


# --------------------------------------------------------------------------------------
# Packed
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rect:
    """A footprint on the table.  Metres and radians, base frame."""

    centre: tuple[float, float]
    half: tuple[float, float]
    yaw: float

    def corners(self) -> np.ndarray:
        """(4, 2) the corners."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * np.array(self.half)
        return np.asarray(self.centre) + local @ np.array([[c, s], [-s, c]])

    def clear_of(self, other: "Rect", gap: float) -> bool:
        """Whether the two lie at least ``gap`` (m) apart along one of their sides' normals
        (separating axes: a lower bound of their distance, so never closer than ``gap``)."""
        a, b = self.corners(), other.corners()
        for yaw in (self.yaw, other.yaw):
            for axis in (np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])):
                pa, pb = a @ axis, b @ axis
                if pa.min() - pb.max() >= gap or pb.min() - pa.max() >= gap:
                    return True
        return False


def pack(footprints: list[Footprint], x_range: tuple[float, float], y_range: tuple[float, float],
         rng: np.random.Generator) -> list[Rect]:
    """Footprints packed close together in the region ``x_range`` x ``y_range`` (m, base frame).

    The cluster starts at a point drawn in the region's middle half; each object, at a drawn yaw,
    is pushed out from the centre of those before it, along a drawn direction, until it lies a
    drawn ``PACK_GAP`` clear of all of them.  Of ``PACK_CANDIDATES`` such places that lie whole
    in the region, the one nearest the centre is kept.  A cluster in which an object finds no
    place is started afresh, up to ``PACK_RESTARTS`` times.  Draws from ``rng`` alone.

    Raises:
        RuntimeError: no cluster held every object.
    """
    for _ in range(PACK_RESTARTS):
        rects = _cluster(footprints, x_range, y_range, rng)
        if rects is not None:
            return rects
    raise RuntimeError(f"{len(footprints)} objects find no packing in the object region {x_range} x {y_range} "
                       f"in {PACK_RESTARTS} tries")


def _cluster(footprints: list[Footprint], x_range: tuple[float, float], y_range: tuple[float, float],
             rng: np.random.Generator) -> list[Rect] | None:
    """One cluster of ``pack``; None where an object finds no place."""
    (x0, x1), (y0, y1) = x_range, y_range
    mx, my = (x1 - x0) / 4, (y1 - y0) / 4
    start = np.array([rng.uniform(x0 + mx, x1 - mx), rng.uniform(y0 + my, y1 - my)])
    rects: list[Rect] = []
    for fp in footprints:
        anchor = np.mean([r.centre for r in rects], axis=0) if rects else start
        best, best_t = None, math.inf
        for _ in range(PACK_CANDIDATES):
            yaw, gap, theta = rng.uniform(-np.pi, np.pi), rng.uniform(*PACK_GAP), rng.uniform(-np.pi, np.pi)
            direction = np.array([math.cos(theta), math.sin(theta)])

            def at(t: float) -> Rect:
                return Rect(tuple(anchor + t * direction), fp.half, yaw)

            def clear(t: float) -> bool:
                return all(at(t).clear_of(r, gap) for r in rects)

            t = 0.0
            while not clear(t) and t < PACK_REACH:
                t += PACK_STEP
            if t >= PACK_REACH:
                continue
            if t > 0:                      # the first clear step; bisect back towards the cluster
                lo, hi = t - PACK_STEP, t
                for _ in range(4):
                    mid = (lo + hi) / 2
                    lo, hi = (lo, mid) if clear(mid) else (mid, hi)
                t = hi
            c = at(t).corners()
            if c[:, 0].min() >= x0 and c[:, 0].max() <= x1 and c[:, 1].min() >= y0 and c[:, 1].max() <= y1 \
                    and t < best_t:
                best, best_t = at(t), t
        if best is None:
            return None
        rects.append(best)
    return rects


def build_packed(world: World, specs: list[ObjectSpec], rng: np.random.Generator) -> list[PlacedObject]:
    """Put ``specs`` on the table upright, packed close together in the object region (``pack``),
    and let them settle.  With ``scene.distractors`` and an empty table the distractors are laid
    out first.  Draws from ``rng`` alone.

    Raises:
        RuntimeError: they find no packing (``pack``).
    """
    s = world.scene
    if s.distractors and not world.objects:
        world.lay_out_distractors(rng)
    footprints = [footprint(world.client, spec) for spec in specs]
    placed = []
    for spec, fp, r in zip(specs, footprints, pack(footprints, s.object_x_range, s.object_y_range, rng)):
        c, sn = math.cos(r.yaw), math.sin(r.yaw)
        off = (c * fp.offset[0] - sn * fp.offset[1], sn * fp.offset[0] + c * fp.offset[1])
        placed.append(world.add_object(spec, (r.centre[0] - off[0], r.centre[1] - off[1]), r.yaw))
    world.settle()
    for o in placed:
        o.rest_z = float(world.object_pose(o.name)[2, 3])
    return placed


# --------------------------------------------------------------------------------------
# Pile
# --------------------------------------------------------------------------------------
def _box_walls(world: World, centre: np.ndarray, inside: tuple[float, float]) -> list[int]:
    """Four fixed walls standing on the table around ``inside`` (x, y sizes, m) at ``centre``
    (m, base frame); their body ids."""
    c, t, h = world.client, PILE_WALL_THICKNESS, PILE_WALL_HEIGHT
    hx, hy = inside[0] / 2, inside[1] / 2
    z = world.table_top_z + h / 2
    walls = []
    for dx, dy, half in (((hx + t / 2), 0.0, (t / 2, hy + t, h / 2)), (-(hx + t / 2), 0.0, (t / 2, hy + t, h / 2)),
                         (0.0, (hy + t / 2), (hx, t / 2, h / 2)), (0.0, -(hy + t / 2), (hx, t / 2, h / 2))):
        col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=list(half))
        pos = tf.apply(world.T_world_base, np.array([centre[0] + dx, centre[1] + dy, z]))
        walls.append(c.createMultiBody(0, col, -1, basePosition=pos.tolist()))
    return walls


def build_pile(world: World, specs: list[ObjectSpec], rng: np.random.Generator) -> list[PlacedObject]:
    """Drop ``specs`` into a box (``PILE_BOX``, walls ``PILE_WALL_HEIGHT`` high) centred on the object
    region, let them settle, remove the box and let them settle again.

    Each object gets a uniformly drawn orientation (redrawn until its bounding box fits the box),
    a drawn place in the box, and a drop height just above the one before (``PILE_DROP_GAP``), so
    that none overlaps another at the drop.  With ``scene.distractors`` and an empty table the
    distractors are laid out first.  Draws from ``rng`` alone.

    Raises:
        RuntimeError: an object fits the box in none of ``PILE_ORIENTATION_TRIES`` orientations.
    """
    s, c = world.scene, world.client
    if s.distractors and not world.objects:
        world.lay_out_distractors(rng)
    centre = np.array([np.mean(s.object_x_range), np.mean(s.object_y_range)])
    walls = _box_walls(world, centre, PILE_BOX)
    bottom = world.table_top_z + world.drop_clearance      # base frame
    placed = []
    for spec in specs:
        o = world.add_object(spec, tuple(centre), 0.0)
        for _ in range(PILE_ORIENTATION_TRIES):
            q = rng.normal(size=4)
            R_base_object = tf.from_pos_quat([0.0, 0.0, 0.0], q / np.linalg.norm(q))[:3, :3]
            T_world = world.T_world_base @ tf.make(R_base_object, [centre[0], centre[1], 2.0])
            pos, quat = tf.to_pos_quat(T_world)
            c.resetBasePositionAndOrientation(o.body, pos.tolist(), quat.tolist())
            lo, hi = (np.array(v) for v in c.getAABB(o.body))
            room = np.array(PILE_BOX) / 2 - (hi[:2] - lo[:2]) / 2
            if np.all(room >= 0):
                break
        else:
            raise RuntimeError(f"{spec.name} fits the {PILE_BOX[0] * 100:g} x {PILE_BOX[1] * 100:g} cm pile box "
                               f"in none of {PILE_ORIENTATION_TRIES} orientations")
        box_mid = (lo[:2] + hi[:2]) / 2 - pos[:2]          # its bounding box's centre from its base
        xy = centre + rng.uniform(-room, room) - box_mid
        p_base = np.array([xy[0], xy[1], bottom + (pos[2] - lo[2])])
        T_world = world.T_world_base @ tf.make(R_base_object, p_base)
        pos, quat = tf.to_pos_quat(T_world)
        c.resetBasePositionAndOrientation(o.body, pos.tolist(), quat.tolist())
        bottom += (hi[2] - lo[2]) + PILE_DROP_GAP
        placed.append(o)
    world.settle(PILE_SETTLE_TIME)
    for w in walls:
        c.removeBody(w)
    world.settle(PILE_SETTLE_TIME)
    for o in placed:
        o.rest_z = float(world.object_pose(o.name)[2, 3])
    return placed


#: The scene builders, by name: ``(world, specs, rng) -> placed objects``.
BUILDERS = {"packed": build_packed, "pile": build_pile}


# --------------------------------------------------------------------------------------
# Clearing
# --------------------------------------------------------------------------------------
def off_table(world: World, name: str) -> bool:
    """Whether the object ``name`` has left the table: its centre below the table top
    (``OFF_TABLE_DROP``) or beyond the table's extent."""
    p = world.object_pose(name)[:3, 3]
    if world.layout is not None:
        (x0, x1), (y0, y1) = world.layout.x_range, world.layout.y_range
    else:
        s = world.scene
        (x0, x1), (y0, y1) = (s.table_x_min, s.table_x_max), (-s.table_y_half, s.table_y_half)
    return bool(p[2] < world.table_top_z - OFF_TABLE_DROP or not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1))


def remove_object(world: World, name: str) -> None:
    """Take the object ``name`` out of the world."""
    world.client.removeBody(world.objects.pop(name).body)
