"""The robot's mask (twin.selfmask): the twin's own segmentation of the robot, reproduced from the
joints, the camera pose and the intrinsics alone."""
import numpy as np
import pybullet as pb
import pytest

from twin import transforms as tf
from twin.ik import Kinematics
from twin.selfmask import RobotMask, _tiny_projection, _view, render_intrinsics
from twin.sim.camera import SimCamera, projection_matrix, view_matrix
from twin.sim.world import World

#: TCP targets (m, base frame) that bring the right forearm, wrist and gripper into the view.
TARGETS = [(0.68, -0.22, -0.05), (0.75, -0.15, -0.10)]


def moved(T_base_camera: np.ndarray) -> np.ndarray:
    """The camera 6 cm back, 5 cm left, 5 cm up and rolled 3 degrees about its optical axis."""
    roll = tf.make(tf.from_xyz_rpy((0, 0, 0), (0, 0, np.radians(3)))[:3, :3], [0, 0, 0])
    return tf.make(np.eye(3), [-0.06, 0.05, 0.05]) @ T_base_camera @ roll


@pytest.fixture(scope="module")
def twin(setup_config):
    intr, _ = setup_config.intrinsics()
    kin = Kinematics(setup_config.robot)
    with World(setup_config.robot) as w, RobotMask(setup_config.robot, dilate_px=0, scale=1.0) as exact, \
            RobotMask(setup_config.robot) as default:
        yield w, kin, intr, exact, default
    kin.close()


def pose(world: World, kin: Kinematics, target) -> dict:
    """Right TCP pointing down at ``target``, fingers half open; all measured joints by name."""
    arm = world.robot_config.arm()
    r = kin.ik(tf.make(np.diag([1.0, -1.0, -1.0]), target))
    assert r.success, target
    world.reset_joints(arm.joints, r.q)
    world.reset_joints(arm.gripper.joints, [0.01, -0.01])
    return dict(zip(world.movable_joints, world.joint_states(world.movable_joints)[0]))


def robot_pixels(world: World, intr, T_base_camera) -> np.ndarray:
    frame = SimCamera(world.client, intr, world.T_world_base, T_base_camera).render(noise=False)
    return frame.segmentation == world.robot


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_the_render_matrices_are_the_twin_cameras(setup_config):
    intr, _ = setup_config.intrinsics()
    T = setup_config.extrinsics().matrix
    assert np.allclose(_tiny_projection(intr, 0.05, 2.0), projection_matrix(intr, 0.05, 2.0, raster_offset=(0, 0)))
    assert np.allclose(_view(T), view_matrix(T))


def test_render_intrinsics_keep_pixel_centres(setup_config):
    intr, _ = setup_config.intrinsics()
    half = render_intrinsics(intr, 0.5)
    assert (half.width, half.height) == (320, 240)
    # Full pixels 2i and 2i + 1 lie under small pixel i: the point at full u = 2i + 0.5 is at small u = i.
    assert half.fx * 0.3 + half.cx == pytest.approx(0.5 * (intr.fx * 0.3 + intr.cx + 0.5) - 0.5)
    with pytest.raises(ValueError, match="scale"):
        render_intrinsics(intr, 1.5)


@pytest.mark.parametrize("camera", ["design", "moved"])
@pytest.mark.parametrize("target", TARGETS)
def test_mask_matches_the_twins_segmentation(twin, setup_config, camera, target):
    w, kin, intr, exact, default = twin
    T = setup_config.extrinsics().matrix
    T = moved(T) if camera == "moved" else T
    joints = pose(w, kin, target)
    seg = robot_pixels(w, intr, T)
    assert seg.mean() > 0.02, "the arm should be in view"
    mask = exact.render(joints, T, intr)
    assert mask.shape == seg.shape and mask.dtype == bool
    assert iou(mask, seg) >= 0.95
    # The default mask (half resolution, dilated 2 px) covers the silhouette, edge included.
    cover = default.render(joints, T, intr)
    assert (cover & seg).sum() / seg.sum() >= 0.999
    assert cover.sum() > mask.sum()


def test_mask_of_random_postures_of_both_arms(twin, setup_config):
    """Both arms anywhere in their limits, the camera turned and shifted: the links hidden as out of
    view never include one that shows."""
    w, kin, intr, exact, _ = twin
    rng = np.random.default_rng(3)
    T0 = setup_config.extrinsics().matrix
    for _ in range(3):
        for arm in w.robot_config.arms.values():
            w.reset_joints(arm.joints, rng.uniform(arm.lower, arm.upper))
            travel = rng.uniform(0, arm.gripper.finger_travel)
            w.reset_joints(arm.gripper.joints, [travel, -travel])
        joints = dict(zip(w.movable_joints, w.joint_states(w.movable_joints)[0]))
        T = T0 @ tf.make(tf.from_xyz_rpy((0, 0, 0), rng.normal(0, 0.3, 3))[:3, :3], rng.normal(0, 0.08, 3))
        seg = robot_pixels(w, intr, T)
        assert iou(exact.render(joints, T, intr), seg) >= 0.95 or seg.sum() == 0


def test_a_mask_is_one_render_at_its_scale_on_its_own_client(twin, setup_config, monkeypatch):
    """What a mask costs, structurally: one TinyRenderer pass per frame at ``scale`` times the
    image's resolution, on the client the mask made once, with the links wholly out of view (the
    parked left arm) hidden and those in view (the right hand) drawn; the mask comes back at the
    image's resolution.  (The time per frame is a benchmark's figure, not a test's:
    ``python -m twin.selfmask`` prints it.)"""
    w, kin, intr, exact, default = twin
    T = moved(setup_config.extrinsics().matrix)
    joints = pose(w, kin, TARGETS[0])
    for m, size in ((exact, (640, 480)), (default, (320, 240))):
        c = m._kinematics.client
        real, calls = c.getCameraImage, []

        def spy(width, height, *args, real=real, calls=calls, **kwargs):
            calls.append((width, height, kwargs.get("renderer")))
            return real(width, height, *args, **kwargs)

        monkeypatch.setattr(c, "getCameraImage", spy)
        for _ in range(2):
            assert m.render(joints, T, intr).shape == (intr.height, intr.width)
        assert calls == [(*size, pb.ER_TINY_RENDERER)] * 2
        assert m._kinematics.client is c
        body = m._kinematics.body
        hidden = {c.getJointInfo(body, link)[12].decode() for link, shown in m._shown.items() if not shown}
        assert {"left_wrist", "left_hand_link", "l_gripper_l_finger"} <= hidden, hidden
        in_view = {"right_wrist", "right_hand_link", "right_gripper_base_link", "r_gripper_l_finger",
                   "r_gripper_r_finger"}
        assert not in_view & hidden, hidden


def test_the_links_fixed_to_the_base_are_rendered_once_per_camera_pose(twin, setup_config, monkeypatch):
    """At the design mount with both arms at neutral, out of view, only the torso is left shown
    (its hull reaches into the view, its pixels do not): it is rendered at the first frame and
    then known to draw nothing from that camera pose, so the next mask is empty without a render.
    From in front of the robot, where the torso and the pedestal are all that is in view and they
    draw, each frame is rendered.  Every mask is the one a mask that always renders gives."""
    w, kin, intr, exact, default = twin
    m, always = RobotMask(setup_config.robot), RobotMask(setup_config.robot)
    always._fixed = frozenset()                     # never takes the shortcut
    try:
        for arm in w.robot_config.arms.values():
            w.reset_joints(arm.joints, arm.neutral)
        joints = dict(zip(w.movable_joints, w.joint_states(w.movable_joints)[0]))
        T = setup_config.extrinsics().matrix
        c = m._kinematics.client
        real, calls = c.getCameraImage, []
        monkeypatch.setattr(c, "getCameraImage", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
        first, second = m.render(joints, T, intr), m.render(joints, T, intr)
        shown = {l for l, s in m._shown.items() if s}
        assert shown and shown <= m._fixed and len(calls) == 1
        assert not first.any() and np.array_equal(first, second) and second.shape == (intr.height, intr.width)
        assert np.array_equal(second, always.render(joints, T, intr)) and not robot_pixels(w, intr, T).any()
        front = tf.look_at((1.2, 0.0, -0.3), (0.0, 0.0, -0.5))
        for _ in range(2):
            mask = m.render(joints, front, intr)
            assert {l for l, s in m._shown.items() if s} <= m._fixed and mask.any()
            assert np.array_equal(mask, always.render(joints, front, intr))
        assert len(calls) == 3
        for camera in (moved(T), T):
            assert np.array_equal(m.render(joints, camera, intr), always.render(joints, camera, intr))
        assert len(calls) == 4                      # the moved camera rendered, the mount known again
    finally:
        m.close()
        always.close()


def test_joints_are_checked(twin, setup_config):
    _, _, intr, _, default = twin
    T = setup_config.extrinsics().matrix
    with pytest.raises(ValueError, match="elbow_9"):
        default.render({"right_elbow_9": 0.0}, T, intr)
    with pytest.raises(ValueError, match="finite"):
        default.render({"right_s0": float("nan")}, T, intr)
    with pytest.raises(ValueError, match="4, 4"):
        default.render({}, np.eye(3), intr)
    # Joints the URDF keeps fixed (the real Baxter reports them) are accepted.
    assert default.render({"head_nod": 0.1, "torso_t0": 0.0}, T, intr).shape == (intr.height, intr.width)


def test_bad_settings_are_refused(setup_config):
    with pytest.raises(ValueError, match="dilate_px"):
        RobotMask(setup_config.robot, dilate_px=-1)
    with pytest.raises(ValueError, match="scale"):
        RobotMask(setup_config.robot, scale=0)


def test_a_masks_robot_gives_the_bounds_by_name_without_loading_another(setup_config, monkeypatch):
    from twin import selfmask

    monkeypatch.setattr(selfmask, "_VISUAL_BOUNDS", {})
    monkeypatch.setattr(selfmask, "_LINK_NAMES", {})
    with RobotMask(setup_config.robot) as mask:
        by_index = selfmask.link_visual_bounds(setup_config.robot)
        assert by_index is mask._bounds

        def no_second_load(*args, **kwargs):
            raise AssertionError("the URDF was loaded again for its bounds or link names")

        monkeypatch.setattr(selfmask, "Kinematics", no_second_load)
        by_name = selfmask.link_visual_bounds(setup_config.robot, by_name=True)
    names = {-1: "base", **{i: n for n, i in mask._kinematics.link_index.items()}}
    assert set(by_name) == {names[i] for i in by_index}
    for i, corners in by_index.items():
        assert by_name[names[i]] is corners and corners.shape == (8, 3)
    # measured on a copy of its own (no mask first), the same boxes to the bit
    monkeypatch.undo()
    monkeypatch.setattr(selfmask, "_VISUAL_BOUNDS", {})
    monkeypatch.setattr(selfmask, "_LINK_NAMES", {})
    alone = selfmask.link_visual_bounds(setup_config.robot)
    assert alone.keys() == by_index.keys()
    assert all(np.array_equal(alone[i], by_index[i]) for i in alone)
