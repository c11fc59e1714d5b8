"""Table distractors (``SceneConfig.distractors``): off, the twin is the plain one bit for bit;
on, the same seed lays out the same sheets, texture, edge and light, the sheets are thin and on
the table, show in the frame, go with the objects, never become object labels, and objects rest
on them.  DIRECT mode, a few renders."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twin import transforms as tf
from twin.config import ConfigError, SceneConfig, SetupConfig
from twin.datagen.cli import build_parser
from twin.datagen.generate import GenerationConfig
from twin import paths
from twin.datagen.objects import random_primitive
from twin.datagen.scene import GenerationScene, load_camera
from twin.objects import load_object_set
from twin.sim.camera import Lighting, SimCamera, scene_lighting
from twin.sim.world import (MAX_SHEET_STACK, SHEET_KINDS, TEXTURE_PATTERNS, Sheet, TableLayout, World,
                            draw_table_layout, table_texture)

#: A seed whose first placement lays out paper, two tape strips and a texture (asserted below).
SEED_WITH_PAPER = 4
#: m, the executive's "on an object resting on the table" height: sheets must stay below it.
OBJECT_MIN_HEIGHT = 0.003


@pytest.fixture(scope="module")
def setup() -> SetupConfig:
    return SetupConfig.from_yaml()


@pytest.fixture(scope="module")
def specs():
    return list(load_object_set("set1"))[:2]


@pytest.fixture(scope="module")
def world_on(setup):
    with World(setup.robot, dataclasses.replace(setup.scene, distractors=True)) as w:
        yield w


def camera(world: World, setup: SetupConfig) -> SimCamera:
    intr, noise = setup.intrinsics()
    return SimCamera(world.client, intr, world.T_world_base, setup.extrinsics().matrix, noise)


def place(world: World, specs, seed: int) -> np.random.Generator:
    world.remove_objects()
    rng = np.random.default_rng(seed)
    world.place_objects(specs, rng, min_separation=0.08)
    return rng


def test_off_by_default_and_the_default_twin_is_unchanged(setup, specs):
    # A world built without the setting and one with it explicitly off: the same bodies, the same
    # frame bit for bit, and no extra draw from the placement's generator (it goes on to the noise).
    assert not SceneConfig().distractors
    frames, states = [], []
    for scene in (None, dataclasses.replace(SceneConfig(), distractors=False)):
        with World(setup.robot, scene) as w:
            rng = place(w, specs, SEED_WITH_PAPER)
            assert w.layout is None and w.distractors == () and scene_lighting(w.client) is None
            assert w.client.getNumJoints(w.table) == 0
            frames.append(camera(w, setup).render(noise=True, rng=rng))
            states.append(rng.bit_generator.state)
    a, b = frames
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    assert np.array_equal(a.segmentation, b.segmentation)
    assert states[0] == states[1]


def test_same_seed_same_distractors(world_on, specs):
    place(world_on, specs, 7)
    first, poses = world_on.layout, [world_on.object_pose(s.name) for s in specs]
    place(world_on, specs, 7)
    assert world_on.layout == first
    # The sheets are links of a rebuilt table body: Bullet's contact order then depends on the
    # world's history, which leaves a settled object a few micrometres and ~0.02 degrees apart
    # (the plain twin: 0).  50 um and 0.1 degrees here.
    for s, T in zip(specs, poses):
        T_now = world_on.object_pose(s.name)
        assert np.allclose(T_now[:3, 3], T[:3, 3], atol=5e-5)
        assert np.allclose(T_now[:3, :3], T[:3, :3], atol=np.radians(0.1))
    place(world_on, specs, 8)
    assert world_on.layout != first
    world_on.remove_objects()


def test_sheets_are_thin_whole_on_the_table_and_around_the_objects():
    scene = dataclasses.replace(SceneConfig(), distractors=True)
    (ox0, ox1), (oy0, oy1) = scene.object_x_range, scene.object_y_range
    layouts = [draw_table_layout(scene, np.random.default_rng(seed)) for seed in range(300)]
    kinds = set()
    for lay in layouts:
        (x0, x1), (y0, y1) = lay.x_range, lay.y_range
        # the object region stays on the table, an edge in view within ~10 cm of it
        assert x0 < ox0 - 0.03 and x1 > ox1 + 0.03 and y0 < oy0 - 0.03 and y1 > oy1 + 0.03
        assert len(lay.sheets) <= scene.max_distractors
        for sh in lay.sheets:
            kinds.add(sh.kind)
            assert sh.size[2] <= 0.002 and sh.top <= MAX_SHEET_STACK < OBJECT_MIN_HEIGHT
            c = sh.corners()
            assert x0 <= c[:, 0].min() and c[:, 0].max() <= x1 and y0 <= c[:, 1].min() and c[:, 1].max() <= y1
            assert ox0 - 0.1 <= sh.xy[0] <= ox1 + 0.1 and oy0 - 0.1 <= sh.xy[1] <= oy1 + 0.1
        assert lay.texture is None or 0 <= lay.texture < TEXTURE_PATTERNS
    assert kinds == set(SHEET_KINDS)
    edges = sum(lay.edge is not None for lay in layouts) / len(layouts)
    assert 0.15 < edges < 0.35, f"a table edge in view in {edges:.0%} of placements, expected ~25 %"
    assert not any(lay.edge for lay in (draw_table_layout(dataclasses.replace(scene, table_edge_chance=0.0),
                                                          np.random.default_rng(s)) for s in range(50)))
    # In the world: the sheets' bodies lie on the table top.
    with World(scene=scene) as w:
        lay = w.lay_out_distractors(np.random.default_rng(SEED_WITH_PAPER))
        assert w.client.getNumJoints(w.table) == len(lay.sheets) > 0
        for i, sh in enumerate(lay.sheets):
            z_base = (tf.inv(w.T_world_base) @ np.r_[w.client.getLinkState(w.table, i)[4], 1.0])[2]
            assert z_base - w.table_top_z == pytest.approx(sh.z + sh.size[2] / 2, abs=1e-6)


def test_sheets_show_in_the_frame_below_the_object_height(world_on, setup, specs):
    rng = place(world_on, specs, SEED_WITH_PAPER)
    lay = world_on.layout
    assert [sh.kind for sh in lay.sheets] == ["paper", "tape", "tape"] and lay.texture is not None, \
        "SEED_WITH_PAPER no longer lays out its paper: pick another seed for this test"
    assert isinstance(scene_lighting(world_on.client), Lighting)
    on = camera(world_on, setup).render(noise=False, rng=rng)
    with World(setup.robot, setup.scene) as w_off:
        place(w_off, specs, SEED_WITH_PAPER)
        off = camera(w_off, setup).render(noise=False)
    assert np.abs(on.rgb.astype(int) - off.rgb.astype(int)).mean() > 10
    # Every pixel of the table and its sheets lies below the executive's object height, and
    # segments as the table: the distractors add no body to the frame.
    T_base_camera = setup.extrinsics().matrix
    intr = on.intrinsics
    v, u = np.nonzero((on.segmentation == world_on.table) & (on.depth > 0))
    z = on.depth[v, u]
    rays = np.stack([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z], axis=1)
    height = (rays @ T_base_camera[:3, :3].T + T_base_camera[:3, 3])[:, 2] - world_on.table_top_z
    assert height.max() < OBJECT_MIN_HEIGHT, f"a table pixel {height.max() * 1000:.1f} mm above the top"
    bodies = {world_on.table, world_on.floor, world_on.robot, -1} | {o.body for o in world_on.objects.values()}
    assert set(np.unique(on.segmentation)) <= bodies
    world_on.remove_objects()


def test_removing_objects_removes_the_distractors(world_on, specs):
    n_bodies = world_on.client.getNumBodies()
    place(world_on, specs, SEED_WITH_PAPER)
    assert world_on.distractors
    state = world_on.save()
    world_on.remove_objects()
    assert world_on.layout is None and world_on.distractors == () and not world_on.objects
    assert world_on.client.getNumJoints(world_on.table) == 0 and world_on.client.getNumBodies() == n_bodies
    assert scene_lighting(world_on.client) is None and world_on.object_name(world_on.table) is None
    with pytest.raises(ValueError, match="objects changed"):
        world_on.restore(state)
    with pytest.raises(ValueError, match="empty table"):
        world_on.add_object(specs[0], (0.68, -0.22), 0.0)
        world_on.lay_out_distractors(np.random.default_rng(0))
    world_on.remove_objects()


def test_an_object_settles_on_a_paper_sheet(world_on, specs):
    world_on.remove_objects()
    paper = Sheet("paper", (0.297, 0.210, SHEET_KINDS["paper"].thickness), (0.68, -0.22), 0.3, 0.0,
                  (0.95, 0.95, 0.92, 1.0))
    world_on.lay_out_table(TableLayout((0.45, 1.10), (-0.70, 0.70), None, (paper,), 0, (0.7, 0.6, 0.45, 1.0),
                                       Lighting(direction=(0.5, -0.3, 1.0))))
    spec = specs[0]
    o = world_on.add_object(spec, (0.68, -0.22), 0.4)
    assert world_on.settle(2.0), f"{spec.name} did not come to rest on the paper"
    # The paper carries the object (Bullet lets a resting body sink ~0.3 mm, the paper's
    # thickness, so it also grazes the table top beneath, without force).
    force = {-1: 0.0, 0: 0.0}
    for cp in world_on.client.getContactPoints(bodyA=o.body, bodyB=world_on.table):
        force[cp[4]] += cp[9]
    assert force[0] > 0.9 * (force[0] + force[-1]), f"normal force (N) on the top and the paper: {force}"
    lo, _ = world_on.client.getAABB(o.body)
    bottom = lo[2] - world_on.T_world_base[2, 3] - world_on.table_top_z
    assert abs(bottom - paper.top) < 0.006, f"{spec.name} bottom {bottom * 1000:.1f} mm above the table"
    p = world_on.object_pose(spec.name)[:3, 3]
    assert np.hypot(p[0] - 0.68, p[1] + 0.22) < 0.03
    world_on.remove_objects()


def test_datagen_labels_only_the_object():
    rng = np.random.default_rng(SEED_WITH_PAPER)
    obj = random_primitive("prim000000", rng)
    scene = GenerationScene(obj, rng, scene=GenerationConfig(objects="primitives", distractors=True).scene_config())
    try:
        assert scene.place()
        lay = scene.world.layout
        assert lay is not None and lay.sheets, "this seed should lay out sheets: pick another"
        view = scene.render()
        assert view.meta["distractors"]["sheets"] and view.light_direction == lay.lighting.direction
        # The mask is the object's pixels alone, though sheets and texture are in the crop.
        intr, _, _ = load_camera()
        frame = SimCamera(scene.client, intr, scene.world.T_world_base, view.T_base_camera).render(noise=False)
        u0, v0, side = view.crop
        seg = frame.segmentation[v0:v0 + side, u0:u0 + side]
        assert view.mask.any() and np.array_equal(view.mask, seg == scene.body)
        assert (seg == scene.world.table).any() and not view.mask[seg == scene.world.table].any()
    finally:
        scene.close()


def test_datagen_option_and_run_file():
    assert "distractors" not in GenerationConfig(objects="train").to_dict()   # old runs resume as before
    on = GenerationConfig(objects="train", distractors=True)
    assert GenerationConfig.from_dict(on.to_dict()) == on and on.scene_config().distractors
    assert build_parser().parse_args(["--objects", "train", "--scenes", "1", "--out", "x", "--distractors"]).distractors


def test_setting_parsing_and_the_distractors_config(setup):
    s = SceneConfig.from_dict({"distractors": True, "max_distractors": 0, "table_edge_chance": 0.0})
    assert s.distractors and s.max_distractors == 0 and s.table_edge_chance == 0.0
    for bad, key in (({"distractors": "yes"}, "distractors"), ({"max_distractors": -1}, "max_distractors"),
                     ({"max_distractors": 2.5}, "max_distractors"), ({"table_edge_chance": 1.5}, "table_edge_chance")):
        with pytest.raises(ConfigError, match=key):
            SceneConfig.from_dict(bad)
    on = SetupConfig.from_yaml(paths.CONFIGS_DIR / "sim_distractors.yaml")
    assert on.scene == dataclasses.replace(setup.scene, distractors=True)
    assert (on.driver, on.camera, on.workspace) == (setup.driver, setup.camera, setup.workspace)


def test_texture_patterns_are_fixed_and_bounded():
    a, b = table_texture(1, (0.65, 1.4)), table_texture(1, (0.65, 1.4))
    assert a.dtype == np.uint8 and a.shape[0] == a.shape[1] and np.array_equal(a, b)
    assert not np.array_equal(a, table_texture(2, (0.65, 1.4)))
    with pytest.raises(ValueError, match="texture pattern"):
        table_texture(TEXTURE_PATTERNS, (0.65, 1.4))
