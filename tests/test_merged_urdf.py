"""The robot with its fixed-joint links folded into their parents (``twin.sim.merged_urdf``,
``SceneConfig.merge_fixed_links``): the same dynamics, the same frames, the same pictures."""
import dataclasses

import numpy as np
import pybullet as pb
import pytest

from twin.config import ConfigError, RobotConfig, SceneConfig
from twin.sim.merged_urdf import combine_inertials, fixed_ancestors, merge_fixed_links
from twin.sim.world import World


def _box_inertia(m, a, b, c):
    return m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def test_two_halves_of_a_box_add_up_to_the_box():
    """Parallel axis theorem: a 2 x 1 x 1 box of 3 kg as two 1 x 1 x 1 halves side by side."""
    half = _box_inertia(1.5, 1.0, 1.0, 1.0)
    m, com, inertia = combine_inertials([(1.5, np.array([-0.5, 0.0, 0.0]), half),
                                         (1.5, np.array([0.5, 0.0, 0.0]), half)])
    assert m == 3.0
    np.testing.assert_allclose(com, 0.0, atol=1e-15)
    np.testing.assert_allclose(inertia, _box_inertia(3.0, 2.0, 1.0, 1.0), atol=1e-12)


def test_an_offset_point_mass_adds_its_cross_terms():
    m, com, inertia = combine_inertials([(1.0, np.zeros(3), np.zeros((3, 3))), (1.0, np.array([1.0, 1.0, 0.0]), np.zeros((3, 3)))])
    np.testing.assert_allclose(com, [0.5, 0.5, 0.0])
    # two unit masses at +-(0.5, 0.5, 0) from the centre
    np.testing.assert_allclose(inertia, [[0.5, -0.5, 0.0], [-0.5, 0.5, 0.0], [0.0, 0.0, 1.0]], atol=1e-12)


def test_unknown_links_to_keep_are_refused(tmp_path):
    urdf = RobotConfig.from_yaml().urdf_file()
    with pytest.raises(ValueError, match="no link named.*elbow_of_nothing"):
        merge_fixed_links(urdf, keep=["elbow_of_nothing"], out_dir=tmp_path)
    import xml.etree.ElementTree as ET

    root = ET.parse(urdf).getroot()
    assert fixed_ancestors(root, "right_gripper") == ["right_gripper", "right_gripper_base_link", "right_hand_link"]
    with pytest.raises(ValueError, match="no link named 'elbow_of_nothing'"):
        fixed_ancestors(root, "elbow_of_nothing")


def _load(c, path):
    body = c.loadURDF(str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE)
    names = {c.getJointInfo(body, j)[1].decode(): j for j in range(c.getNumJoints(body))}
    links = {c.getJointInfo(body, j)[12].decode(): j for j in range(c.getNumJoints(body))}
    movable = [n for n, j in names.items() if c.getJointInfo(body, j)[2] != pb.JOINT_FIXED]
    return body, names, links, movable


def test_the_merged_baxter_has_the_dynamics_and_frames_of_the_original(tmp_path):
    """Fewer links, and at random poses the same mass matrix, gravity torques and link frames
    (a folded link's at its carrier's pose times its offset)."""
    from twin import bullet
    from twin import transforms as tf

    rc = RobotConfig.from_yaml()
    merged = merge_fixed_links(rc.urdf_file(), keep=["right_gripper", "r_gripper_l_finger_tip"], out_dir=tmp_path)
    c = bullet.connect(False)
    try:
        c.setAdditionalSearchPath(str(rc.mesh_search_path()))
        a, a_joints, a_links, a_movable = _load(c, rc.urdf_file())
        b, b_joints, b_links, b_movable = _load(c, merged.path)
        assert a_movable == b_movable
        assert len(b_links) < len(a_links) - 20
        assert "torso" in merged.frames and "right_gripper" not in merged.frames
        rng = np.random.default_rng(3)
        for _ in range(5):
            q = rng.uniform(-1.0, 1.0, len(a_movable)) * 0.5
            for body, joints in ((a, a_joints), (b, b_joints)):
                for n, v in zip(a_movable, q):
                    c.resetJointState(body, joints[n], float(v))
            zero = [0.0] * len(q)
            np.testing.assert_allclose(c.calculateInverseDynamics(b, q.tolist(), zero, zero),
                                       c.calculateInverseDynamics(a, q.tolist(), zero, zero), rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(np.array(c.calculateMassMatrix(b, q.tolist())),
                                       np.array(c.calculateMassMatrix(a, q.tolist())), rtol=1e-9, atol=1e-9)
            for name in ("right_gripper", "r_gripper_l_finger_tip", "torso", "right_hand_camera_link", "pedestal"):
                sa = c.getLinkState(a, a_links[name], computeForwardKinematics=True)
                T_a = tf.from_pos_quat(sa[4], sa[5])
                carrier = merged.carrier(name)
                if carrier == "base":         # the link frame, not the centre of mass PyBullet gives
                    pos, orn = c.getBasePositionAndOrientation(b)
                    T_b = tf.from_pos_quat(pos, orn) @ tf.inv(tf.from_pos_quat(*c.getDynamicsInfo(b, -1)[3:5]))
                else:
                    sb = c.getLinkState(b, b_links[carrier], computeForwardKinematics=True)
                    T_b = tf.from_pos_quat(sb[4], sb[5])
                np.testing.assert_allclose(T_b @ merged.offset(name), T_a, atol=1e-6)   # to a micrometre
    finally:
        c.disconnect()


def test_the_twin_with_merged_links_renders_and_moves_as_baxter_link_by_link():
    """The world's default (merged) against ``merge_fixed_links: false``: the same camera frame
    to the bit, the same link frames, the frozen arm's holding torques alike."""
    from twin.config import SetupConfig
    from twin.objects import load_object_set
    from twin.sim.driver import SimBaxter
    from twin.sim.stage import TwinStage

    setup = SetupConfig.from_yaml()
    assert setup.scene.merge_fixed_links
    out = {}
    for merge in (True, False):
        s = dataclasses.replace(setup, scene=dataclasses.replace(setup.scene, merge_fixed_links=merge))
        stage = TwinStage(s, seed=0)
        try:
            w = stage.world
            drv = SimBaxter.from_setup(s, world=w)
            stage.prepare(load_object_set("set1").objects[0], 0, 0)
            frame = drv.camera.render(noise=False)
            left = s.robot.arm("left").joints
            out[merge] = (w.client.getNumJoints(w.robot), frame, w.link_pose("right_gripper"), w.link_pose("torso"),
                          w.link_pose("right_hand_camera_link"), w.joint_efforts(left))
        finally:
            stage.close()
    (n_m, f_m, *rest_m), (n_u, f_u, *rest_u) = out[True], out[False]
    assert n_m < n_u
    np.testing.assert_array_equal(f_m.rgb, f_u.rgb)
    np.testing.assert_array_equal(f_m.depth, f_u.depth)
    np.testing.assert_array_equal(f_m.segmentation, f_u.segmentation)
    for x, y in zip(rest_m[:3], rest_u[:3]):       # after the object settled: the physics' last digits
        np.testing.assert_allclose(x, y, atol=1e-6)
    np.testing.assert_allclose(rest_m[3], rest_u[3], rtol=1e-6, atol=1e-6)
    assert abs(rest_m[3][1]) > 10.0           # left_s1 holds the parked arm up


def test_merge_fixed_links_must_be_true_or_false():
    assert SceneConfig.from_dict({"merge_fixed_links": False}).merge_fixed_links is False
    with pytest.raises(ConfigError, match="merge_fixed_links"):
        SceneConfig.from_dict({"merge_fixed_links": "yes"})


def test_hiding_links_out_of_view_leaves_every_shape_its_colour():
    """A carrier whose shapes differ in colour (the hand with its camera and range finder folded
    in) is always drawn, so no render changes the colours PyBullet keeps; links drawn without a
    measured box, and what carries them, are always drawn."""
    from twin.config import SetupConfig
    from twin.sim.driver import SimBaxter

    setup = SetupConfig.from_yaml()
    with World(setup.robot, setup.scene) as w:
        drv = SimBaxter.from_setup(setup, world=w)
        before = [tuple(v[7]) for v in w.client.getVisualShapeData(w.robot)]
        drv.camera.render(noise=False)
        hidden = set(drv.camera._unseen_links())
        drv.camera.render(noise=False)
        assert [tuple(v[7]) for v in w.client.getVisualShapeData(w.robot)] == before
        hand = w.carrier_index("right_hand_camera_link")
        assert hand == w.link_index["right_hand_link"] and hand not in hidden
        shades = {}
        for v in w.client.getVisualShapeData(w.robot):
            shades.setdefault(v[1], set()).add(tuple(v[7]))
        assert len(shades[hand]) > 1
        assert all(len(shades[link]) == 1 for link in hidden)
        assert len(hidden) > 15                                   # the parked arm, out of view
        bounds = w.visual_bounds()
        assert w.carrier_index("right_hand_range_link") not in bounds   # drawn without a box


def test_pybullets_own_merge_would_not_do(tmp_path):
    """Why the project folds the links itself: PyBullet's ``URDF_MERGE_FIXED_LINKS`` misplaces
    the merged masses (with gravity, every joint at 0.3 rad, the torque at ``right_s1`` is
    44.7 N m against the URDF's 49.7), the merge here does not."""
    from twin import bullet

    rc = RobotConfig.from_yaml()
    merged = merge_fixed_links(rc.urdf_file(), out_dir=tmp_path)
    c = bullet.connect(False)
    try:
        c.setGravity(0, 0, -9.81)
        c.setAdditionalSearchPath(str(rc.mesh_search_path()))
        tau = {}
        for name, path, flags in (("urdf", rc.urdf_file(), 0), ("pybullet", rc.urdf_file(), pb.URDF_MERGE_FIXED_LINKS),
                                  ("ours", merged.path, 0)):
            body = c.loadURDF(str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE | flags)
            joints = {c.getJointInfo(body, j)[1].decode(): j for j in range(c.getNumJoints(body))
                      if c.getJointInfo(body, j)[2] != pb.JOINT_FIXED}
            q = [0.3] * len(joints)
            for j in joints.values():
                c.resetJointState(body, j, 0.3)
            tau[name] = dict(zip(joints, c.calculateInverseDynamics(body, q, [0.0] * len(q), [0.0] * len(q))))
        assert tau["urdf"]["right_s1"] == pytest.approx(-49.7, abs=0.05)
        assert tau["pybullet"]["right_s1"] == pytest.approx(-44.7, abs=0.05)
        assert tau["ours"]["right_s1"] == pytest.approx(tau["urdf"]["right_s1"], abs=1e-9)
    finally:
        c.disconnect()


def test_welded_joints_hold_their_links_where_the_joints_put_them(tmp_path):
    """Each welded joint's links at the frames the movable joint gave them at that position, the
    other joints still movable, link and joint indices unchanged."""
    from twin import bullet
    from twin import transforms as tf
    from twin.sim.merged_urdf import weld_joints

    rc = RobotConfig.from_yaml()
    left = rc.arm("left")
    weld = {**dict(zip(left.joints, left.parked)), left.gripper.joints[0]: 0.015, left.gripper.joints[1]: -0.015,
            "head_pan": 0.4}
    path = weld_joints(rc.urdf_file(), weld, out_dir=tmp_path)
    assert weld_joints(rc.urdf_file(), weld, out_dir=tmp_path) == path          # written once, reused
    c = bullet.connect(False)
    try:
        c.setAdditionalSearchPath(str(rc.mesh_search_path()))
        a, a_joints, a_links, a_movable = _load(c, rc.urdf_file())
        b, b_joints, b_links, b_movable = _load(c, path)
        assert a_joints == b_joints and a_links == b_links
        assert b_movable == [n for n in a_movable if n not in weld]
        for n, q in weld.items():
            c.resetJointState(a, a_joints[n], q)
        for name in ("left_gripper", "l_gripper_l_finger_tip", "l_gripper_r_finger", "head", "left_lower_elbow"):
            sa = c.getLinkState(a, a_links[name], computeForwardKinematics=True)
            sb = c.getLinkState(b, b_links[name], computeForwardKinematics=True)
            np.testing.assert_allclose(tf.from_pos_quat(sb[4], sb[5]), tf.from_pos_quat(sa[4], sa[5]), atol=1e-9)
    finally:
        c.disconnect()


def test_welding_refuses_what_it_cannot_weld(tmp_path):
    from twin.sim.merged_urdf import weld_joints

    urdf = RobotConfig.from_yaml().urdf_file()
    with pytest.raises(ValueError, match="no joint named \\['left_knee'\\]"):
        weld_joints(urdf, {"left_knee": 0.1}, out_dir=tmp_path)
    with pytest.raises(ValueError, match="'torso_t0' is fixed"):
        weld_joints(urdf, {"torso_t0": 0.0}, out_dir=tmp_path)
    with pytest.raises(ValueError, match="'l_gripper_r_finger_joint' mimics the welded 'l_gripper_l_finger_joint'"):
        weld_joints(urdf, {"l_gripper_l_finger_joint": 0.01}, out_dir=tmp_path)
