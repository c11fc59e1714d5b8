"""The PyBullet scene: objects load and rest on the table, seeded placement, save/restore."""
import numpy as np
import pytest

from twin.config import ConfigError
from twin.objects import load_object_set
from twin.sim.world import World


@pytest.fixture(scope="module")
def world(robot_config):
    with World(robot_config) as w:
        yield w


def test_world_owns_its_client(world):
    # A second world in the same process is independent of the first.
    with World(world.robot_config) as other:
        assert other.client._client != world.client._client
        other.add_object(load_object_set("set1").get("toy_cube"), (0.7, -0.2), 0.0)
        assert "toy_cube" not in world.objects


def test_table_height_and_pedestal(world):
    assert world.table_top_z == pytest.approx(0.75 - 0.93)


@pytest.mark.parametrize("spec", list(load_object_set("set1")), ids=lambda s: s.name)
def test_set1_object_rests_on_table(world, spec):
    world.remove_objects()
    xy = (0.68, -0.22)
    world.add_object(spec, xy, 0.0)
    assert world.settle(2.0), f"{spec.name} did not come to rest"
    lo, hi = world.client.getAABB(world.objects[spec.name].body)
    bottom_base = lo[2] - world.T_world_base[2, 3]
    assert abs(bottom_base - world.table_top_z) < 0.006, f"{spec.name} bottom at {bottom_base:.4f}"
    p = world.object_pose(spec.name)[:3, 3]
    assert np.hypot(p[0] - xy[0], p[1] - xy[1]) < 0.03, f"{spec.name} moved away"
    assert world.contacts(world.objects[spec.name].body, world.table)
    size = np.array(hi) - np.array(lo)
    assert spec.graspable_width is not None and 0.01 <= spec.graspable_width <= 0.045
    assert min(size[:2]) <= spec.graspable_width + 0.008  # AABB includes the collision margin
    world.remove_objects()


def _poses(world, seed):
    world.remove_objects()
    specs = list(load_object_set("set1"))[:5]
    world.place_objects(specs, np.random.default_rng(seed), min_separation=0.06)
    return np.array([world.object_pose(s.name)[:3, 3] for s in specs])


def test_same_seed_same_scene(world):
    a, b, c = _poses(world, 7), _poses(world, 7), _poses(world, 8)
    assert np.allclose(a, b, atol=1e-6)
    assert not np.allclose(a, c, atol=1e-3)
    s = world.scene
    assert np.all((a[:, 0] > s.object_x_range[0] - 0.03) & (a[:, 0] < s.object_x_range[1] + 0.03))


def test_save_restore_round_trip(world):
    _poses(world, 3)
    state = world.save()
    before = {n: world.object_pose(n) for n in world.objects}
    name = next(iter(world.objects))
    world.client.applyExternalForce(world.objects[name].body, -1, [30, 0, 50], [0, 0, 0], 1)
    world.step(100)
    assert not np.allclose(world.object_pose(name), before[name], atol=1e-3)
    world.restore(state)
    for n, T in before.items():
        assert np.allclose(world.object_pose(n), T, atol=1e-9)
    world.remove_objects()
    with pytest.raises(ValueError, match="objects changed"):
        world.restore(state)


def test_unknown_object_set():
    with pytest.raises(ConfigError, match="unknown object set 'nope'.*set1"):
        load_object_set("nope")


def test_held_out_objects_refused_for_training(tmp_path):
    f = tmp_path / "t.yaml"
    f.write_text("name: t\nobjects:\n  - {name: a, urdf: pybullet_data/random_urdfs/950/950.urdf, mass: 0.05}\n")
    assert load_object_set(f).objects[0].held_out
    with pytest.raises(ConfigError, match="held out"):
        load_object_set(f, purpose="train")
    f.write_text("name: t\nobjects:\n  - {name: a, urdf: nothing.urdf}\n")
    with pytest.raises(ConfigError, match=r"objects\[0\] \(a\).*not found"):
        load_object_set(f)


def test_the_camera_housing_is_bolted_to_the_torso_only_the_arms_hit_it():
    """A housing moved back into the torso's outline touches the torso, which is no collision;
    the arms' links still collide with it."""
    from twin import transforms as tf

    with World() as w:
        arms = w.arm_links()
        names = {n for n, i in w.link_index.items() if i in arms}
        assert {"right_upper_shoulder", "left_upper_shoulder", "r_gripper_l_finger_tip"} <= names
        assert not {"torso", "head", "pedestal"} & names
        w.add_camera_body(tf.look_at([0.05, 0.0, 0.45], [0.68, -0.22, -0.18]), collide=True)
        w.step(10)
        assert w.client.getContactPoints(bodyA=w.robot, bodyB=w.camera_body) == ()
        assert w.client.getClosestPoints(w.robot, w.camera_body, 0.0, linkIndexA=w.link_index["torso"])
