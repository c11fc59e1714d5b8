"""The camera's frames rendered without the robot (``twin.sim.picture``): the same frames as with
the robot in the scene, and every frame the robot shows in, or shades, rendered with it."""
import dataclasses

import numpy as np
import pybullet as pb
import pytest

from twin.config import ConfigError, SceneConfig
from twin.objects import load_object_set
from twin.sim.world import World

#: The grasping arm's joints (rad) where it is out of the camera's view but shades part of it,
#: and where it is in view (from a sweep of random poses: the frame without it differs there).
SHADOW_POSE = (0.28, -0.58, -0.29, 0.95, 0.41, 0.44, -0.13)
IN_VIEW_POSE = (0.95, -0.31, -0.79, 1.62, 0.17, 0.79, 0.45)


def _scene(setup_config, scene=None):
    from twin.sim.driver import SimBaxter

    w = World(setup_config.robot, scene or setup_config.scene)
    return w, SimBaxter.from_setup(setup_config, world=w).camera


@pytest.fixture(scope="module")
def scene(setup_config):
    w, cam = _scene(setup_config)
    w.add_object(load_object_set("set1").get("lego_brick"), (0.68, -0.22), 0.3)
    w.step(100)
    yield w, cam
    w.close()


@pytest.fixture
def arm_at(scene, setup_config):
    """Put the grasping arm at a pose (and back to where it was afterwards)."""
    w, _ = scene
    arm = setup_config.robot.arm(setup_config.robot.default_arm)
    before = w.joint_states(arm.joints)[0]
    yield lambda q: w.reset_joints(arm.joints, q)
    w.reset_joints(arm.joints, before)


def _frames(cam):
    """The frame as the camera renders it (with its picture), why the picture took it or not,
    and the frame with the robot in the scene."""
    pic = cam.picture
    taken = cam.render(noise=False)
    why = pic.last
    cam.use_picture(None)
    try:
        with_robot = cam.render(noise=False)
    finally:
        cam.use_picture(pic)
    return taken, why, with_robot


def _robotless_rgb(cam) -> np.ndarray:
    """The copy's picture whatever the checks say (what the picture would give without them)."""
    rgba, _, _ = cam.picture._render_copy(cam, cam.light().render_kwargs())
    return np.asarray(rgba, dtype=np.uint8).reshape(cam.intrinsics.height, cam.intrinsics.width, 4)[..., :3]


def _assert_same(a, b):
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.segmentation, b.segmentation)


def test_the_frame_without_the_robot_is_the_frame_with_it(scene):
    """At the twin's mount, the arm at neutral: the frame is drawn without the robot, and it is
    the frame with the robot to the bit, the segmentation naming the world's own bodies."""
    w, cam = scene
    taken, why, with_robot = _frames(cam)
    assert why == "taken"
    _assert_same(taken, with_robot)
    assert {w.table, w.objects["lego_brick"].body} <= set(np.unique(taken.segmentation))
    assert w.robot not in np.unique(taken.segmentation)


def test_an_arm_in_view_is_drawn_with_the_robot(scene, arm_at):
    w, cam = scene
    arm_at(IN_VIEW_POSE)
    taken, why, with_robot = _frames(cam)
    assert why == "an arm or the head is in view"
    _assert_same(taken, with_robot)
    assert w.robot in np.unique(with_robot.segmentation)
    assert not np.array_equal(_robotless_rgb(cam), with_robot.rgb)


def test_an_arm_out_of_view_whose_shadow_is_seen_is_drawn_with_the_robot(scene, arm_at):
    """Out of view, the arm shades some of what the camera sees: the shadow check (not the view
    check) sends the frame back to the world, and the frame without the robot would differ."""
    w, cam = scene
    arm_at(SHADOW_POSE)
    taken, why, with_robot = _frames(cam)
    assert why == "the robot may cast a shadow the camera sees"
    _assert_same(taken, with_robot)
    assert w.robot not in np.unique(with_robot.segmentation)
    robotless = _robotless_rgb(cam)
    darker = robotless.astype(int) - with_robot.rgb.astype(int)
    assert (darker > 0).any() and not (darker < 0).any()        # a shadow only darkens


def test_every_frame_taken_over_random_arm_poses_is_the_frame_with_the_robot(scene, arm_at, setup_config):
    arm = setup_config.robot.arm(setup_config.robot.default_arm)
    lo, hi = np.array([l.lower for l in arm.limits]), np.array([l.upper for l in arm.limits])
    rng, (_, cam) = np.random.default_rng(11), scene
    why = []
    for _ in range(8):
        arm_at(np.clip(np.array(arm.neutral) + rng.normal(0.0, 0.6, len(lo)), lo, hi))
        taken, reason, with_robot = _frames(cam)
        _assert_same(taken, with_robot)
        why.append(reason)
    assert "taken" in why and set(why) - {"taken"}, why      # both kinds of frame were tried


def test_a_body_the_world_does_not_track_sends_the_frame_back(scene):
    import pybullet as pb

    w, cam = scene
    c = w.client
    box = c.createMultiBody(0, -1, c.createVisualShape(pb.GEOM_BOX, halfExtents=[0.03] * 3, rgbaColor=[1, 0, 0, 1]),
                            basePosition=(w.T_world_base @ [0.7, -0.1, w.table_top_z + 0.03, 1.0])[:3].tolist())
    try:
        taken, why, with_robot = _frames(cam)
        assert why == "a body the world does not track is in the scene"
        _assert_same(taken, with_robot)
        assert box in np.unique(taken.segmentation)
    finally:
        c.removeBody(box)


def test_a_picture_that_fails_is_dropped_and_the_frame_drawn_with_the_robot(setup_config, caplog):
    """The picture only saves time: an error in it costs a warning, not the frame."""
    w, cam = _scene(setup_config)
    try:
        expected = cam.render(noise=False)
        assert cam.picture.last == "taken"
        cam.picture.copy.client.disconnect()             # its client gone: every call fails
        with caplog.at_level("WARNING", logger="twin.sim.camera"):
            frame = cam.render(noise=False)
        assert cam.picture is None
        assert "robotless picture failed" in caplog.text
        _assert_same(frame, expected)
    finally:
        w.close()


def test_the_emulators_camera_and_the_viewer_see_the_drivers_frame(setup_config):
    """One camera for the driver, the emulator's camera process (a world of its own, posed from
    the emulator's snapshots) and the scene viewer: the same frame, the housing included."""
    from twin.sim.driver import camera_for_setup
    from twin.sim.emulator_camera import _apply, snapshot_of
    from twin.sim.viewer import make_camera

    w, cam = _scene(setup_config)
    other = World(setup_config.robot, setup_config.scene)
    try:
        w.add_object(load_object_set("set1").get("lego_brick"), (0.66, -0.18), 0.4)
        w.step(50)
        expected = cam.render(noise=False)
        emulated = camera_for_setup(setup_config, other, noise=False)
        _apply(other, snapshot_of(w, 0.0))
        assert other.camera_body is not None and emulated.picture is not None and emulated.artefacts is None
        frame = emulated.render(noise=False)
        assert emulated.picture.last == "taken"
        np.testing.assert_array_equal(frame.rgb, expected.rgb)
        np.testing.assert_array_equal(frame.depth, expected.depth)
        viewer = make_camera(w, setup_config, np.random.default_rng(0))
        _assert_same(viewer.render(noise=False), expected)
        assert camera_for_setup(setup_config, other).artefacts is not None     # noisy: the D435's artefacts too
    finally:
        other.close()
        w.close()


def test_the_floor_from_its_layer_is_the_floor_drawn_with_the_rest(setup_config):
    """Objects in the middle of the table, by its edges and off it on the floor: every frame is
    the frame with the robot, the floor from the layer, and drawn with the rest where an object
    shades the floor the camera sees."""
    w, cam = _scene(setup_config)
    pic, s, rng = cam.picture, setup_config.scene, np.random.default_rng(7)
    objects = list(load_object_set("set1"))
    spots = [lambda: (rng.uniform(0.55, 0.85), rng.uniform(-0.4, 0.2)),         # the middle
             lambda: (rng.uniform(0.6, 0.9), -s.table_y_half + 0.03),           # by an edge
             lambda: (s.table_x_max - 0.03, rng.uniform(-0.4, 0.4)),            # by the far edge
             lambda: (s.table_x_max + 0.15, rng.uniform(-0.3, 0.3))]            # off it
    try:
        cam.render(noise=False)                 # the layer is drawn when a frame of it comes back
        layered = []
        for where in spots:
            for _ in range(3):
                w.remove_objects()
                w.add_object(objects[rng.integers(len(objects))], where(), rng.uniform(0.0, 6.28))
                w.settle()
                taken, why, with_robot = _frames(cam)
                assert why == "taken"
                _assert_same(taken, with_robot)
                layered.append(pic._from_layer)
        assert pic.layered == sum(layered) and layered[:3] == [True] * 3
        assert np.any(np.isin(with_robot.segmentation, [w.floor]))
        w.remove_objects()
        w.add_object(load_object_set("set1").get("spice_jar"), (0.3, -0.85), 0.3)     # its shadow on the floor
        w.settle()
        taken, why, with_robot = _frames(cam)
        assert why == "taken" and not pic._from_layer
        _assert_same(taken, with_robot)
    finally:
        w.close()


TWO_COLOURS = """<?xml version="1.0"?>
<robot name="two_colours"><link name="base">
  <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
  <visual><origin xyz="-0.015 0 0"/><geometry><box size="0.03 0.03 0.03"/></geometry>
    <material name="red"><color rgba="0.9 0.1 0.1 1"/></material></visual>
  <visual><origin xyz="0.015 0 0"/><geometry><box size="0.03 0.03 0.03"/></geometry>
    <material name="blue"><color rgba="0.1 0.1 0.9 1"/></material></visual>
  <collision><geometry><box size="0.06 0.03 0.03"/></geometry></collision>
</link></robot>"""


def test_a_layer_drawn_beside_a_shading_object_or_a_two_coloured_one_keeps_neither(setup_config, tmp_path):
    """The layer is drawn without the objects: an object on the floor whose shadow the camera
    sees there when it is drawn leaves no shadow in it, and an object of two colours keeps both."""
    w, cam = _scene(setup_config)
    pic = cam.picture
    urdf = tmp_path / "two_colours.urdf"
    urdf.write_text(TWO_COLOURS)

    class TwoColours:
        name = "two_colours"

        def create(self, client, position, quat):
            return client.loadURDF(str(urdf), list(position), list(quat))

    def same():
        taken, why, with_robot = _frames(cam)
        assert why == "taken"
        _assert_same(taken, with_robot)
        return pic._from_layer

    try:
        w.add_object(load_object_set("set1").get("spice_jar"), (0.3, -0.85), 0.3)   # beside the table
        w.settle()
        assert not same() and not same()            # the layer drawn now; the jar shades the floor
        w.remove_objects()
        assert same()                               # the floor without the jar's shadow
        w.add_object(TwoColours(), (0.7, -0.1), 0.3)
        w.settle()
        assert same() and same()                    # both colours, frame after frame
        w.remove_objects()
        w.lay_out_distractors(np.random.default_rng(3))     # a layout and its light: a layer of its own
        w.add_object(load_object_set("set1").get("eraser"), (0.7, -0.1), 0.3)
        w.settle()
        assert not same() and same()
    finally:
        w.close()


class _Slab:
    """A thin box of one colour, for objects that tie in depth."""

    def __init__(self, name, rgba):
        self.name, self.rgba = name, rgba

    def create(self, client, position, quat):
        half = [0.05, 0.05, 0.01]
        vis = client.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=self.rgba)
        col = client.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        return client.createMultiBody(0, col, vis, list(position), list(quat))


def test_objects_tied_in_depth_keep_the_worlds_order_in_whole_and_layered_frames(setup_config):
    """Two slabs at one pose tie in depth at every pixel, and the one drawn first keeps each: the
    copy must draw its objects in the world's order.  A jar shading the floor sends a frame to
    the whole draw, the jar moved onto the table brings the floor's pixels back from the layer:
    every frame the frame with the robot."""
    w, cam = _scene(setup_config)
    pic = cam.picture
    try:
        cam.render(noise=False)
        cam.render(noise=False)                         # the layer drawn
        w.add_object(_Slab("red", [0.9, 0.1, 0.1, 1.0]), (0.7, -0.1), 0.0)
        w.add_object(load_object_set("set1").get("spice_jar"), (0.3, -0.85), 0.3)     # shades the floor
        w.add_object(_Slab("blue", [0.1, 0.1, 0.9, 1.0]), (0.7, -0.1), 0.0)
        w.settle()
        on_table = (w.T_world_base @ [0.7, -0.1, w.table_top_z + 0.01, 1.0])[:3].tolist()

        def slabs_tied():
            for name in ("red", "blue"):
                w.client.resetBasePositionAndOrientation(w.objects[name].body, on_table, [0, 0, 0, 1])

        slabs_tied()
        layered = []
        for move_jar in (False, True, False):
            if move_jar:
                jar = (w.T_world_base @ [0.6, 0.15, w.table_top_z + 0.06, 1.0])[:3].tolist()
                w.client.resetBasePositionAndOrientation(w.objects["spice_jar"].body, jar, [0, 0, 0, 1])
                w.settle(0.5)
                slabs_tied()
            taken, why, with_robot = _frames(cam)
            assert why == "taken"
            _assert_same(taken, with_robot)
            layered.append(pic._from_layer)
        assert layered == [False, True, True]
        assert all(np.isin(w.objects[n].body, with_robot.segmentation) for n in ("red", "blue"))   # tied
    finally:
        w.close()


def test_the_copy_follows_layouts_objects_and_their_removal(setup_config):
    """Distractors (a table rebuilt, a texture, a light of their own), objects placed and
    removed, the table cleared again: each frame the same as with the robot in the scene."""
    scene = dataclasses.replace(setup_config.scene, distractors=True)
    w, cam = _scene(setup_config, scene)
    try:
        objects = load_object_set("set1")
        w.place_objects([objects.get("lego_brick"), objects.get("rubber_duck")], np.random.default_rng(4))
        taken, _, with_robot = _frames(cam)
        _assert_same(taken, with_robot)
        assert w.layout is not None and set(cam.picture.copy.objects) == set(w.objects)
        w.remove_objects()                       # the distractors go with them
        w.add_object(objects.get("rubber_duck"), (0.66, -0.2), 0.0)
        w.step(50)
        taken, why, with_robot = _frames(cam)
        _assert_same(taken, with_robot)
        assert why == "taken" and set(cam.picture.copy.objects) == {"rubber_duck"}
    finally:
        w.close()


def test_a_frame_after_a_layouts_light_has_the_cameras_own_light(setup_config):
    """PyBullet keeps a client's light settings that a render does not pass: every setting is
    passed each time, so a frame after a distractor layout's light was cleared is lit as in a
    world that never had one (the object put down alike, without physics between)."""
    scene = dataclasses.replace(setup_config.scene, robotless_picture=False)
    frames = []
    for layout in (True, False):
        w, cam = _scene(setup_config, scene)
        try:
            if layout:
                w.lay_out_distractors(np.random.default_rng(2))
                cam.render(noise=False)
                w.clear_distractors()
            w.add_object(load_object_set("set1").get("lego_brick"), (0.68, -0.22), 0.3)
            frames.append(cam.render(noise=False).rgb)
        finally:
            w.close()
    np.testing.assert_array_equal(*frames)


def test_the_lookups_kept_from_frame_to_frame_are_those_worked_out_afresh(scene):
    """``_seen_points`` keeps each pixel's shadow-map lookup from the frames before and works out
    again only the pixels whose depth changed: over frames whose depths change here and there,
    and pixels that stop and start being drawn, its lookups are those of a picture that never
    saw a frame before."""
    w, cam = scene
    pic, light = cam.picture, cam.light().render_kwargs()
    clip_of = pic._light_clip(cam, light)
    _, zbuf, _ = pic._render_copy(cam, light)
    rng = np.random.default_rng(11)
    for _ in range(4):
        z = np.asarray(zbuf, dtype=np.float32).reshape(-1).copy()
        some = rng.choice(z.size, 5000, replace=False)
        z[some[:4000]] = np.clip(z[some[:4000]] + rng.normal(0, 1e-4, 4000).astype(np.float32), 0, 0.999)
        z[some[4000:]] = 1.0                                    # nothing drawn there now
        kept = pic._seen_points(cam, clip_of, z)
        pic._rays_key = None                                    # afresh
        fresh = pic._seen_points(cam, clip_of, z)
        for a, b in zip(kept, fresh):
            assert a.dtype == b.dtype and np.array_equal(a, b)
        assert len(kept[0]) == int((z < 1.0).sum())
    # another light: nothing kept from the one before
    other = pic._light_clip(cam, dict(light, lightDirection=[0.3, -0.6, 1.0]))
    kept = pic._seen_points(cam, other, zbuf)
    pic._rays_key = None
    fresh = pic._seen_points(cam, other, zbuf)
    assert all(np.array_equal(a, b) for a, b in zip(kept, fresh))
    assert not np.array_equal(kept[2], pic._seen_points(cam, clip_of, zbuf)[2])


def test_the_mirrored_shapes_draw_the_faces_turned_away(scene):
    """The links drawn from the light from both sides: the mirrored pass draws the pedestal
    where the direct one does (a mirror placed wrong would draw it elsewhere), its values almost
    everywhere no nearer (the far faces), and the map is the larger of the two: where a face
    turned away from the light is the nearest (the pedestal's and the torso's meshes have a few),
    only the mirrored pass has it."""
    from twin.sim.picture import _light_view

    w, cam = scene
    cam.render(noise=False)
    pic = cam.picture
    light = cam.light().render_kwargs()
    V = _light_view(light["lightDirection"], light["lightDistance"])
    pedestal = w.link_index["pedestal"]
    r = pic._robot
    both_sides = r.draw_from_light(cam, V, [pedestal], pic._link_pose)
    near, far = r.draw_side(cam, V, [pedestal], 0), r.draw_side(cam, V, [pedestal], 1)
    nothing = -cam.intrinsics.depth_max + 1e-3                   # below: nothing drawn (-inf)
    a, b = near > nothing, far > nothing
    assert a.sum() > 1000 and (a & b).sum() > 0.97 * max(a.sum(), b.sum())
    assert (near[a & b] < far[a & b] - 1e-4).mean() < 0.01
    np.testing.assert_array_equal(both_sides, np.maximum(near, far))


def test_the_shapes_drawn_alone_stand_where_the_robots_links_do(scene, arm_at):
    """The shapes, one body each, put where the world's links are, draw what a copy of the
    robot's URDF at the world's joints draws from the same view: the same pixels and depths
    (their shapes' files, scales and frames read back right), for a link fixed to the base and
    for the arm's."""
    import pybullet as pb

    from twin import bullet
    from twin import transforms as tf
    from twin.sim.camera import view_matrix

    w, cam = scene
    arm_at(SHADOW_POSE)
    cam.render(noise=False)
    pic, r = cam.picture, cam.picture._robot
    intr = cam.intrinsics
    # a view of the whole robot from in front of it (the camera's own sees none of it)
    eye, target = (tf.apply(w.T_world_base, p) for p in ([2.2, -0.9, 0.4], [0.0, -0.2, 0.0]))
    V = np.asarray(view_matrix(tf.look_at(eye, target))).reshape(4, 4).T
    c = bullet.connect(False)
    try:
        body = w.load_robot_into(c)
        idx = [w.joint_index[n] for n in w.movable_joints]
        c.resetJointStatesMultiDof(body, idx, [[s[0]] for s in w.client.getJointStates(w.robot, idx)],
                                   [[0.0]] * len(idx))
        rows = {}
        for v in c.getVisualShapeData(body):
            rows[v[1]] = rows.get(v[1], 0) + 1
        for name in ("torso", "right_lower_forearm"):
            link = w.link_index[name]
            for l, k in rows.items():                 # that link alone, shape by shape
                for i in range(k):
                    c.changeVisualShape(body, l, shapeIndex=i, rgbaColor=[1, 1, 1, 1.0 if l == link else 0.0])
            r.draw_from_light(cam, V, [link], pic._link_pose)
            cast = r.draw_side(cam, V, [link], 0)
            zb = c.getCameraImage(intr.width, intr.height, viewMatrix=V.T.reshape(-1).tolist(),
                                  projectionMatrix=cam._proj, renderer=pb.ER_TINY_RENDERER, shadow=0)[3]
            zb = np.asarray(zb, dtype=np.float64).reshape(intr.height, intr.width)[::-1]
            n, f = intr.depth_min, intr.depth_max
            d = f * n / (f - (f - n) * zb)
            urdf = np.where(zb < 1.0 - 1e-6, -((f + n) * d - 2 * f * n) / (f - n), -np.inf).astype(np.float32)
            drawn = np.isfinite(urdf) | np.isfinite(cast)
            assert drawn.sum() > 500, name
            agree = np.abs(cast[drawn] - urdf[drawn]) < 1e-3
            assert agree.mean() > 0.995, (name, agree.mean())
    finally:
        c.disconnect()


def test_every_objects_hull_holds_the_pixels_it_draws(setup_config):
    """The objects' hulls (meshes and primitives alike, turned, scaled, their inertia off their
    frame): every pixel an object draws lies in its hull's projection."""
    import cv2

    from twin import transforms as tf

    w, cam = _scene(setup_config)
    rng = np.random.default_rng(11)
    try:
        for spec in load_object_set("set1"):
            w.remove_objects()
            w.add_object(spec, (rng.uniform(0.6, 0.8), rng.uniform(-0.3, 0.1)), rng.uniform(0.0, 6.28))
            w.settle()
            f = cam.render(noise=False)
            assert cam.picture.last == "taken"
            p = tf.apply(tf.inv(cam.T_world_camera), cam.picture._object_hull(spec.name))
            intr = cam.intrinsics
            uv = np.stack([intr.fx * p[:, 0] / p[:, 2] + intr.cx, intr.fy * p[:, 1] / p[:, 2] + intr.cy], axis=1)
            mask = np.zeros((intr.height, intr.width), np.uint8)
            cv2.fillConvexPoly(mask, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
            drawn = f.segmentation == w.objects[spec.name].body
            assert drawn.sum() > 100
            assert not np.any(drawn & (cv2.dilate(mask, np.ones((3, 3), np.uint8)) == 0)), spec.name
    finally:
        w.close()


def test_the_links_hulls_span_their_measured_visual_boxes(scene):
    """Each link's hull spans the visual box measured from renders (``twin.selfmask``, less its
    3 cm margin) to within a centimetre, and where the link is meshes alone (a primitive's
    bound is loose) reaches no more than 1.5 cm beyond it (its own 5 mm margin, and thin parts the
    measuring renders' 1 cm pixels miss): the vertices read as a collision mesh are the drawn
    meshes', placed and scaled as drawn."""
    import pybullet as pb

    from twin.selfmask import BOUNDS_MARGIN

    w, cam = scene
    cam.render(noise=False)
    r = cam.picture._robot
    measured = w.visual_bounds()
    # (a link carrying folded ones has their measured boxes too, drawn or not in the folded robot)
    carriers = {w.link_index[carrier] for carrier, _ in w.link_frames.values()}
    meshes_alone = 0
    for link, hull in r.hulls.items():
        if link not in measured or link in carriers:
            continue
        box = measured[link]
        lo, hi = box.min(axis=0) + BOUNDS_MARGIN, box.max(axis=0) - BOUNDS_MARGIN
        assert np.all(hull.min(axis=0) <= lo + 0.01) and np.all(hull.max(axis=0) >= hi - 0.01), link
        if all(v[2] == pb.GEOM_MESH for v in r.shapes[link]):
            np.testing.assert_allclose(hull.min(axis=0), lo, atol=0.015, err_msg=str(link))
            np.testing.assert_allclose(hull.max(axis=0), hi, atol=0.015, err_msg=str(link))
            meshes_alone += 1
    assert meshes_alone >= 15


def test_robotless_picture_must_be_true_or_false():
    assert SceneConfig().robotless_picture is True
    assert SceneConfig.from_dict({"robotless_picture": False}).robotless_picture is False
    with pytest.raises(ConfigError, match="robotless_picture"):
        SceneConfig.from_dict({"robotless_picture": "no"})
