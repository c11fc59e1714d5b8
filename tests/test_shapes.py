"""The procedural objects (twin.shapes) and the pools that draw them (twin.datagen.objects)."""
import numpy as np
import pytest
from scipy.spatial import Delaunay

from twin import shapes
from twin.config import ConfigError
from twin.datagen.objects import SceneObject, parse_pool, random_shape

GAP_OPEN = 0.046   # robots/baxter.yaml: the gripper's open gap


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TWIN_CACHE", str(tmp_path / "cache"))


def test_every_family_is_drawn_in_turn_and_the_same_on_every_call():
    assert [shapes.make_shape(i).family for i in range(10)] == list(shapes.FAMILIES) * 2
    a, b = shapes.make_shape(1234), shapes.make_shape(1234)
    assert len(a.parts) == len(b.parts) and all(np.array_equal(p, q) for p, q in zip(a.parts, b.parts))
    assert a.mass == b.mass
    assert not np.array_equal(np.concatenate(shapes.make_shape(1239).parts)[:3],
                              np.concatenate(a.parts)[:3])


def test_shapes_are_the_size_of_things_the_gripper_can_hold():
    for i in range(200):
        s = shapes.make_shape(i)
        ext = s.extent
        assert 0.003 < ext.min() and ext.max() < 0.12, (i, s.family, ext)
        assert 0.01 <= s.mass <= 0.2
        lowest = min(p[:, 2].min() for p in s.parts)
        assert lowest == pytest.approx(0.0, abs=1e-9)
        if s.family in ("extrusion", "plate"):
            # one horizontal side fits the open gripper
            assert min(ext[:2]) <= GAP_OPEN + 1e-9, (i, ext)


def test_a_dented_extrusion_keeps_its_dent():
    """A fan of convex prisms, not one hull: some point of the outline's hull lies in no part."""
    dented = 0
    for i in range(0, 200, 5):
        s = shapes.make_shape(i)
        pts = np.concatenate(s.parts)
        mid = (pts[:, 2].min() + pts[:, 2].max()) / 2
        hull_all = Delaunay(pts)
        parts = [Delaunay(p) for p in s.parts]
        rng = np.random.default_rng(i)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        q = np.c_[rng.uniform(lo[0], hi[0], 4000), rng.uniform(lo[1], hi[1], 4000), np.full(4000, mid)]
        inside_hull = hull_all.find_simplex(q) >= 0
        inside_parts = np.any([d.find_simplex(q) >= 0 for d in parts], axis=0)
        assert not np.any(inside_parts & ~inside_hull)
        if np.mean(inside_hull & ~inside_parts) > 0.02:
            dented += 1
    assert dented >= 5


def test_the_urdf_loads_and_an_upright_shape_rests_on_its_base():
    import pybullet as pb

    c = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
        for i in range(10):
            s = shapes.make_shape(i)
            urdf = shapes.shape_urdf(i)
            assert urdf == shapes.shape_urdf(i)            # written once, then found
            body = pb.loadURDF(str(urdf), [0, 0, 0.1], physicsClientId=c)
            assert pb.getNumJoints(body, physicsClientId=c) == 0
            assert pb.getDynamicsInfo(body, -1, physicsClientId=c)[0] == pytest.approx(s.mass, rel=1e-3)
            for _ in range(480):
                pb.stepSimulation(physicsClientId=c)
            lo, hi = pb.getAABB(body, physicsClientId=c)      # the box holds the collision margin
            assert lo[2] < 0.005
            if s.upright and s.extent[2] <= min(s.extent[:2]):     # squat: it stays on its base
                com_z = pb.getDynamicsInfo(body, -1, physicsClientId=c)[3][2]
                z = pb.getBasePositionAndOrientation(body, physicsClientId=c)[0][2]
                assert z == pytest.approx(com_z, abs=0.002), (i, s.family)
            pb.removeBody(body, physicsClientId=c)
    finally:
        pb.disconnect(c)


def test_held_out_shapes_are_refused_and_pools_keep_their_ranges():
    with pytest.raises(ConfigError, match="held out"):
        random_shape(9000, np.random.default_rng(0))
    with pytest.raises(ValueError, match="outside 0-9999"):
        shapes.make_shape(10000)
    for name, ids in (("shapes", shapes.TRAIN_SHAPES), ("shapes_validation", shapes.VALIDATION_SHAPES),
                      ("varied", shapes.TRAIN_SHAPES), ("varied_validation", shapes.VALIDATION_SHAPES)):
        pool = parse_pool(name)
        assert set(pool.shape_ids) == set(ids)
        assert not set(pool.shape_ids) & set(shapes.HELD_OUT_SHAPES)


def test_the_varied_pool_draws_shapes_urdfs_and_primitives_in_its_shares():
    pool = parse_pool("varied")
    order = np.random.default_rng(0).permutation(np.array(pool.random_urdf_ids))
    kinds = [pool.sample(i, np.random.default_rng(i), order).kind for i in range(600)]
    share = {k: kinds.count(k) / len(kinds) for k in set(kinds)}
    assert share["shape"] == pytest.approx(0.40, abs=0.06)
    assert share["urdf"] == pytest.approx(0.45, abs=0.06)
    prim = sum(v for k, v in share.items() if k not in ("shape", "urdf"))
    assert prim == pytest.approx(0.15, abs=0.05)
    many = pool.sample_many(3, 5, np.random.default_rng(3), order)
    assert len({o.name for o in many}) == 5


def test_a_shape_object_round_trips_through_its_record():
    o = random_shape(42, np.random.default_rng(1))
    again = SceneObject.from_dict(o.to_dict())
    assert again == o and again.kind == "shape" and again.shape_id == 42
    # records written before shapes existed still read
    d = o.to_dict()
    d.pop("shape_id")
    assert SceneObject.from_dict(d).shape_id is None


def test_existing_pools_draw_as_before():
    """Adding shapes changed no draw of the pools made before them (their data stays reproducible)."""
    pool = parse_pool("train")
    assert pool.shape_ids == () and pool.shape_fraction == 0.0
    order = np.random.default_rng(0).permutation(np.array(pool.random_urdf_ids))
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    a = pool.sample(7, rng_a, order)
    # the pre-shapes rule, written out: a primitive at its share, else the order's random_urdf
    from twin.datagen.objects import random_primitive, random_urdf
    b = (random_primitive("prim000007", rng_b) if rng_b.random() < pool.primitive_fraction
         else random_urdf(int(order[7 % len(order)]), rng_b))
    assert a == b
