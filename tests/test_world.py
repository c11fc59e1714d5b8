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
        assert w.client.getClosestPoints(w.robot, w.camera_body, 0.0, linkIndexA=w.carrier_index("torso"))


# ---------------------------------------------------------------------- the parked arm, frozen
def _swing_grasping_arm(w: World, steps: int = 400) -> np.ndarray:
    """The grasping arm driven along a swing; its joint positions after each step."""
    arm = w.robot_config.arm()
    q0 = w.joint_states(arm.joints)[0]
    out = []
    for k in range(steps):
        w.hold_joints(arm.joints, q0 + 0.3 * np.sin(k / 60.0), arm.max_effort)
        w.step()
        out.append(w.joint_states(arm.joints)[0])
    return np.array(out)


def test_the_parked_arm_and_the_head_stand_still_without_motors(robot_config):
    import dataclasses

    from twin.config import SceneConfig

    parked = robot_config.arm("left")
    still = parked.joints + parked.gripper.joints + ("head_pan",)
    with World(robot_config) as w:
        assert set(w.frozen_joints()) == set(still)
        assert [w.frozen_joints()[n] for n in parked.joints] == pytest.approx(list(parked.parked), abs=1e-12)
        _swing_grasping_arm(w, 200)
        q, v = w.joint_states(still)
        assert np.array_equal(q, [w.frozen_joints()[n] for n in still]) and not np.any(v)
        # Their motors are off (no torque applied); the effort reported is the one holding them.
        applied = [s[3] for s in w.client.getJointStates(w.robot, [w.joint_index[n] for n in still])]
        assert not np.any(applied)
        frozen_efforts = w.joint_efforts(parked.joints)
    with World(robot_config, dataclasses.replace(SceneConfig(), freeze_parked=False)) as w:
        assert w.frozen_joints() == {}
        _swing_grasping_arm(w, 200)
        q, _ = w.joint_states(parked.joints)
        assert not np.array_equal(q, parked.parked)         # held by motors: it sags a little
        assert np.abs(q - parked.parked).max() < 0.01
        motor_efforts = w.joint_efforts(parked.joints)      # what its motors apply, holding it
    assert abs(motor_efforts[parked.joints.index("left_s1")]) > 10.0
    assert frozen_efforts == pytest.approx(motor_efforts, abs=0.05)


def test_the_grasping_arm_moves_as_beside_a_motor_held_arm(robot_config):
    """With the base fixed the arms do not act on each other: the grasping arm's motion is the
    same to the last bit whether the parked arm is frozen or motor-held, where the solver runs
    all its iterations; with its early stop (the default residual threshold) the last digits."""
    import dataclasses

    from twin.config import SceneConfig

    runs = {}
    for threshold in (0.0, None):
        for freeze in (True, False):
            with World(robot_config, dataclasses.replace(SceneConfig(), freeze_parked=freeze)) as w:
                if threshold is not None:
                    w.client.setPhysicsEngineParameter(solverResidualThreshold=threshold)
                runs[threshold, freeze] = _swing_grasping_arm(w)
    assert np.array_equal(runs[0.0, True], runs[0.0, False])
    assert np.ptp(runs[0.0, True], axis=0).max() > 0.3                  # it did swing
    assert np.abs(runs[None, True] - runs[None, False]).max() < 1e-3


def test_a_command_thaws_a_frozen_joint_a_reset_keeps_it_frozen(robot_config):
    parked = robot_config.arm("left")
    with World(robot_config) as w:
        q = np.array([w.frozen_joints()[n] for n in parked.joints])
        w.hold_joints(parked.joints, q, parked.max_effort, velocities=[0.0] * 7)     # holding still
        assert set(parked.joints) <= set(w.frozen_joints())
        moved = q.copy()
        moved[parked.joints.index("left_e1")] += 0.2
        w.reset_joints(parked.joints, moved)
        w.step(50)
        assert np.array_equal(w.joint_states(parked.joints)[0], moved)
        state = w.save()
        w.hold_joints(parked.joints, q, parked.max_effort)                           # a move
        assert not set(parked.joints) & set(w.frozen_joints())
        assert set(parked.gripper.joints) <= set(w.frozen_joints())
        w.step(400)
        assert np.abs(w.joint_states(parked.joints)[0] - q).max() < 0.02              # its motors took it there
        w.restore(state)                                                              # frozen again, at the snapshot
        assert [w.frozen_joints()[n] for n in parked.joints] == pytest.approx(list(moved), abs=1e-9)
        w.step(20)
        assert w.joint_states(parked.joints)[0] == pytest.approx(moved, abs=1e-9)


def test_holding_still_keeps_a_joint_frozen_anything_else_thaws_it(robot_config):
    parked = robot_config.arm("left")
    with World(robot_config) as w:
        q = [w.frozen_joints()[n] for n in parked.joints]
        w.hold_joints(parked.joints, np.array(q), parked.max_effort)             # no velocities: still
        assert set(parked.joints) <= set(w.frozen_joints())
        w.hold_joints(parked.joints, q, np.zeros(7))                             # let go limp: thaws
        assert not set(parked.joints) & set(w.frozen_joints())
        w.step(100)
        assert w.joint_states(["left_s1"])[0][0] > q[parked.joints.index("left_s1")] + 0.05   # it fell
    with World(robot_config) as w:
        right = robot_config.arm("right").joints
        both = list(right[:1]) + ["head_pan"]
        w.hold_joints(both, [w.joint_states(right[:1])[0][0], 0.0], [50.0, 10.0])  # one frozen among others
        assert "head_pan" not in w.frozen_joints()


def test_a_scratch_pose_comes_back_frozen_where_it_was(robot_config):
    parked = robot_config.arm("left")
    with World(robot_config) as w:
        before = w.frozen_joints()
        with w.scratch():
            w.reset_joints(parked.joints, robot_config.arm("left").neutral)
            assert w.frozen_joints() != before
            w.hold_joints(["head_pan"], [0.3], [10.0])                            # thawed inside
        assert w.frozen_joints() == before
        w.step(20)
        assert w.joint_states(list(before))[0] == pytest.approx(list(before.values()), abs=0)


def test_the_driver_thaws_the_parked_gripper_and_arm_it_commands(setup_config):
    from twin.drivers import create_driver

    parked = setup_config.robot.arm("left")
    with World(setup_config.robot, setup_config.scene) as w:
        with create_driver(setup_config, world=w) as d:
            assert set(parked.joints + parked.gripper.joints) <= set(w.frozen_joints())    # connect: still frozen
            open_gap = d.gripper_opening("left")
            d.gripper_close("left")
            assert not set(parked.gripper.joints) & set(w.frozen_joints())
            assert d.gripper_opening("left") < open_gap - 0.01


def _welded_world(setup_config, **scene) -> World:
    import dataclasses

    return World(setup_config.robot, dataclasses.replace(setup_config.scene, **scene),
                 one_arm=setup_config.driver.arm)


def test_a_one_arm_twin_welds_the_parked_arm_gripper_and_head_where_they_are_parked(setup_config):
    """The same links at the same frames and the same holding torques as frozen (in a world
    that moves both arms); the welded joints neither movable nor frozen."""
    rc = setup_config.robot
    parked = rc.arm("left")
    welded_names = [*parked.joints, *parked.gripper.joints, "head_pan"]
    with World(rc, setup_config.scene) as frozen, _welded_world(setup_config) as w:
        assert sorted(w.welded) == sorted(welded_names) and w.frozen_joints() == {}
        assert set(frozen.movable_joints) - set(w.movable_joints) == set(w.welded)
        assert not set(w.welded) & set(w.movable_joints)
        assert w.link_index == frozen.link_index and w.joint_index == frozen.joint_index
        assert np.array_equal(w.joint_states(welded_names)[0], frozen.joint_states(welded_names)[0])
        for link in ("left_gripper", "l_gripper_r_finger_tip", "head", "left_upper_forearm"):
            np.testing.assert_allclose(w.link_pose(link), frozen.link_pose(link), atol=1e-12)
        np.testing.assert_allclose(w.joint_efforts(welded_names), frozen.joint_efforts(welded_names), atol=1e-9)
        assert abs(w.joint_efforts(["left_s1"])[0]) > 10.0
    with _welded_world(setup_config, weld_parked=False) as w:
        assert w.welded == {} and set(welded_names) <= set(w.frozen_joints())


def test_a_welded_joint_held_or_put_where_it_is_stays_anything_else_is_refused(setup_config):
    from twin.sim.world import WeldedJointError

    parked = setup_config.robot.arm("left")
    right = setup_config.robot.arm("right")
    with _welded_world(setup_config) as w:
        q = [w.welded[n] for n in parked.joints]
        w.hold_joints(parked.joints, q, parked.max_effort)                           # where it is: fine
        w.reset_joints(parked.joints, q)
        w.hold_joints([*right.joints, "left_s0"], [*w.joint_states(right.joints)[0], q[0]], [*right.max_effort, 50.0])
        moved = list(q)
        moved[parked.joints.index("left_e1")] += 0.2
        for command in (lambda: w.reset_joints(parked.joints, moved),
                        lambda: w.hold_joints(parked.joints, moved, parked.max_effort),
                        lambda: w.hold_joints(parked.joints, q, np.zeros(7)),                # let go
                        lambda: w.hold_joints(parked.joints, q, parked.max_effort, velocities=[0.1] * 7)):
            with pytest.raises(WeldedJointError, match="'left_.*' is welded at .*scene.weld_parked: false"):
                command()
        with w.scratch():                       # a trial pose elsewhere: refused there too
            with pytest.raises(WeldedJointError, match="'head_pan' is welded"):
                w.reset_joints(["head_pan"], [0.3])
        before = {link: w.link_pose(link) for link in ("left_gripper", "l_gripper_l_finger_tip", "head")}
        w.step(20)
        for link, T in before.items():                                       # nothing of it moved
            assert np.array_equal(w.link_pose(link), T), link


def test_the_grasping_arm_moves_beside_a_welded_arm_as_beside_a_frozen_one(setup_config):
    """The arms do not act on each other with the base fixed: the same swing, and an object on
    the table at rest the same, but for the last digits (the solver's early stop, below its
    residual threshold over every row it solves, comes at another iteration)."""
    from twin.objects import load_object_set

    runs = []
    for w in (World(setup_config.robot, setup_config.scene), _welded_world(setup_config)):
        with w:
            w.add_object(load_object_set("set1").get("rubber_duck"), (0.68, -0.22), 0.3)
            runs.append((_swing_grasping_arm(w), w.object_pose("rubber_duck")))
    (a, pa), (b, pb_) = runs
    assert np.ptp(a, axis=0).max() > 0.3                     # it did swing
    assert np.abs(a - b).max() < 1e-3 and np.abs(pa - pb_).max() < 1e-4


def test_the_sim_driver_refuses_to_move_a_welded_arm_naming_the_setting(setup_config):
    from twin.drivers import DriverError, create_driver
    from twin.trajectory import plan_joint_motion

    with _welded_world(setup_config) as w, create_driver(setup_config, world=w) as d:
        q = d.joint_positions("left")
        assert q == pytest.approx([w.welded[n] for n in setup_config.robot.arm("left").joints], abs=2e-3)  # joint noise
        left = setup_config.robot.arm("left")
        nudge = q.copy()
        nudge[left.joints.index("left_e1")] += 0.1           # stays outside the workspace, as parked
        for goal in (left.neutral, nudge):                   # refused as welded, not by the checks
            with pytest.raises(DriverError, match="left arm is welded .*scene.weld_parked: false"):
                d.execute_trajectory("left", plan_joint_motion(left, q, goal))
        with pytest.raises(DriverError, match="left arm is welded"):
            d.gripper_close("left")
        d.stop()                                            # holding both where they are: fine


def test_the_preview_checks_the_same_pairs_on_a_welded_twin(setup_config):
    from twin.sim.preview import TwinPreview

    from twin.sim.preview import PreviewError
    from twin.trajectory import plan_joint_motion

    left = setup_config.robot.arm("left")
    with World(setup_config.robot, setup_config.scene) as frozen, _welded_world(setup_config) as w:
        a, b = TwinPreview(frozen), TwinPreview(w)
        assert a._arms["right"].self_queries == b._arms["right"].self_queries
        swing = plan_joint_motion(left, np.array(left.parked), left.neutral)
        with pytest.raises(PreviewError, match="left arm is welded"):      # not passed unchecked
            b.check("left", swing)


def test_weld_parked_must_be_true_or_false():
    from twin.config import SceneConfig

    assert SceneConfig().weld_parked is True
    assert SceneConfig.from_dict({"weld_parked": False}).weld_parked is False
    with pytest.raises(ConfigError, match="weld_parked"):
        SceneConfig.from_dict({"weld_parked": 1})


def test_freeze_parked_must_be_true_or_false():
    from twin.config import SceneConfig

    assert SceneConfig.from_dict({"freeze_parked": False}).freeze_parked is False
    with pytest.raises(ConfigError, match="freeze_parked"):
        SceneConfig.from_dict({"freeze_parked": "no"})




class _FloorFirst(World):
    """The world as it was built before: the floor loaded first, so drawn first."""

    def _build_table(self):
        if self.floor is None:
            World._load_floor(self)
        super()._build_table()

    def _load_floor(self):
        pass


def test_the_floor_loaded_last_draws_the_same_frame(setup_config):
    """The floor is loaded after the table and the robot (TinyRenderer then shades only the
    floor pixels they leave): the camera's frame is that of a floor loaded first to the bit and
    the segmentation names the same bodies; a dropped object comes to rest alike (PyBullet pairs
    the bodies in another order: the last digits of the physics may differ)."""
    from twin.sim.driver import SimBaxter

    out = {}
    for cls in (World, _FloorFirst):
        with cls(setup_config.robot, setup_config.scene) as w:
            order = sorted((w.floor, w.table, w.robot))
            w.add_object(load_object_set("set1").get("lego_brick"), (0.68, -0.22), 0.3)
            w.step(100)
            frame = SimBaxter.from_setup(setup_config, world=w).camera.render(noise=False)
            role = {w.floor: "floor", w.table: "table", w.robot: "robot", w.objects["lego_brick"].body: "brick", -1: "-"}
            out[cls] = (order.index(w.floor), frame, np.vectorize(role.__getitem__)(frame.segmentation),
                        w.object_pose("lego_brick"))
    (last, f_new, s_new, p_new), (first, f_old, s_old, p_old) = out[World], out[_FloorFirst]
    assert (last, first) == (2, 0)
    np.testing.assert_array_equal(f_new.rgb, f_old.rgb)
    np.testing.assert_array_equal(f_new.depth, f_old.depth)
    np.testing.assert_array_equal(s_new, s_old)
    assert {"floor", "table", "brick"} <= set(np.unique(s_new))
    np.testing.assert_allclose(p_new, p_old, atol=1e-6)


def test_a_rebuilt_table_is_loaded_before_the_floor_again(setup_config, monkeypatch):
    """Laying out the table (distractors) rebuilds its body, and clearing it again: each time the
    floor is loaded again after it, so that it stays the last drawn; the floor keeps its id and
    the frame its floor."""
    import dataclasses

    from twin.sim.driver import SimBaxter

    calls = []
    for name in ("_build_table", "_build_table_with", "_load_floor"):
        original = getattr(World, name)
        monkeypatch.setattr(World, name, lambda self, *a, _f=original, _n=name: (calls.append((self, _n)), _f(self, *a))[1])
    scene = dataclasses.replace(setup_config.scene, distractors=True)
    with World(setup_config.robot, scene) as w:
        floor, camera = w.floor, SimBaxter.from_setup(setup_config, world=w).camera
        w.lay_out_distractors(np.random.default_rng(3))
        laid_out = camera.render(noise=False)
        w.clear_distractors()
        assert w.floor == floor
        # (the camera's robotless copy of the scene, ``twin.sim.picture``, builds its own)
        assert [n for world, n in calls if world is w] == ["_build_table", "_load_floor", "_build_table_with",
                                                            "_load_floor", "_build_table", "_load_floor"]
        assert np.any(laid_out.segmentation == w.floor)
