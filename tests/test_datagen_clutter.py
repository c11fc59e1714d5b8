"""Cluttered scenes in the data generator: labels on every object, grasps tried among neighbours,
the densify pass and the label check on them."""
from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from twin import transforms as tf
from twin.config import ConfigError
from twin.datagen.candidates import CandidateConfig
from twin.datagen.check import check
from twin.datagen.densify import DensifyConfig, run as densify
from twin.datagen.generate import GenerationConfig, generate_scene, read_manifest, run
from twin.datagen.gripper import Outcome
from twin.datagen.objects import SceneObject, parse_pool
from twin.datagen.scene import GenerationScene
from twin.datasets import make_source
from twin.datasets.jacquard import parse_jacquard_grasps
from twin.grasp_geometry import TableGrasp

PACKED = GenerationConfig(objects="train", seed=5, scene="packed", objects_per_scene=4,
                          candidates=dataclasses.replace(CandidateConfig(), antipodal=6, random=1))


@pytest.fixture(scope="module")
def packed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("packed")
    summary = run(out, 1, PACKED, workers=1, progress=False)
    return out, summary


def _scene_files(out):
    r = read_manifest(out)[0]
    assert r["status"] == "ok" and r["grasps"] > 0, r
    base = out / r["path"]
    return r, base, json.loads((out / f"{r['path']}_meta.json").read_text())


def test_a_packed_scene_labels_every_object_it_can(packed_run):
    out, summary = packed_run
    r, base, meta = _scene_files(out)
    assert r["object"] == "packed000000" and meta["scene_kind"] == "packed"
    assert len(meta["objects"]) == len(r["objects"]) >= 2 and len({o["name"] for o in meta["objects"]}) == len(meta["objects"])
    labels = cv2.imread(f"{base}_objects.png", cv2.IMREAD_UNCHANGED)
    mask = cv2.imread(f"{base}_mask.png", cv2.IMREAD_UNCHANGED) > 0
    assert labels.dtype == np.uint8 and np.array_equal(labels > 0, mask)
    for o in meta["objects"]:
        assert (labels == o["label"]).sum() == o["pixels"]
    # More than one object got grasps, and every grasp's centre lies on the object it was tried on.
    assert sum(o["grasps"] > 0 for o in meta["objects"]) >= 2
    on = {a["rect"]: a["object"] for a in meta["attempt_list"] if a["outcome"] == "success"}
    rects = parse_jacquard_grasps(f"{base}_grasps.txt").rectangles
    assert len(rects) == r["grasps"] == len(on)
    label_of = {o["name"]: o["label"] for o in meta["objects"]}
    for rect in rects:
        x, y = (int(round(v)) for v in rect.center)
        assert labels[y, x] == label_of[on[rect.to_jacquard_line()]]
    # The scene reads as one view of one 'object' (the scene), the loader's way.
    src = make_source("twin", out, depth="stereo")
    assert len(src) == 1 and src.object_id(0) == "packed000000" and len(src.load(0).rectangles) == r["grasps"]


def test_the_same_seed_lays_out_and_labels_the_same_scene(packed_run, tmp_path):
    out, _ = packed_run
    r, base, meta = _scene_files(out)
    again = generate_scene(0, PACKED, tmp_path)
    assert again["objects"] == r["objects"] and again["grasps"] == r["grasps"]
    mine = json.loads((tmp_path / f"{again['path']}_meta.json").read_text())
    for a, b in zip(mine["objects"], meta["objects"]):
        assert np.allclose(a["T_base_object"]["matrix"], b["T_base_object"]["matrix"], atol=1e-9)


def test_label_check_and_densify_rebuild_every_object(packed_run, tmp_path):
    out, _ = packed_run
    s = check(out, sample=6, progress=False)
    assert s["checked"] == 6 and s["success_fraction"] >= 0.8, s
    import shutil

    dense = tmp_path / "dense"
    shutil.copytree(out, dense)
    r, base, meta = _scene_files(dense)
    before = parse_jacquard_grasps(f"{base}_grasps.txt").rectangles
    d = densify(dense, DensifyConfig(antipodal=12, random=2), progress=False)
    assert d["scenes_this_run"] == 1 and not d["errors"]
    after = parse_jacquard_grasps(f"{base}_grasps.txt").rectangles
    assert len(after) == len(before) + d["added"] and d["added"] > 0
    labels = cv2.imread(f"{base}_objects.png", cv2.IMREAD_UNCHANGED)
    for rect in after[len(before):]:
        x, y = (int(round(v)) for v in rect.center)
        assert labels[y, x] > 0


def _two_boxes(gap: float):
    """Two standing boxes 3 x 3 x 5 cm, ``gap`` (m) apart along base x, resting on the table."""
    objs = [SceneObject(name=n, kind="box", size=(0.03, 0.03, 0.05), mass=0.05, friction=0.9,
                        color=(0.8, 0.2, 0.2, 1.0)) for n in ("a", "b")]
    scene = GenerationScene(objs, np.random.default_rng(0))
    z = scene.table_z + 0.025
    poses = {"a": tf.make(np.eye(3), [0.70, -0.20, z]), "b": tf.make(np.eye(3), [0.70 + 0.03 + gap, -0.20, z])}
    scene.set_object_poses(poses)
    scene.world.settle(max_time=0.5)
    scene.rest_zs = {n: float(scene.object_pose(n)[2, 3]) for n in poses}
    scene.add_gripper()
    return scene, z


def test_a_finger_landing_on_a_neighbour_is_not_a_success():
    scene, z = _two_boxes(gap=0.008)
    try:
        # Across box a along x, opened 45 mm: the outer finger comes down on box b, 8 mm away.
        wide = TableGrasp(position=np.array([0.70, -0.20, z]), yaw=0.0, opening=0.045, top_z=z + 0.025)
        assert scene.try_grasp(wide, "a") is Outcome.COLLISION_NEIGHBOUR
        # Closing along y instead, the fingers miss b: the same box is picked up.
        across = TableGrasp(position=np.array([0.70, -0.20, z]), yaw=np.pi / 2, opening=0.045, top_z=z + 0.025)
        assert scene.try_grasp(across, "a") is Outcome.SUCCESS
        # Alone on the table, the wide grasp would have held: it is the neighbour that spoils it.
        scene.rest_zs.pop("b")
        scene.bodies.pop("b")
        scene.world.client.resetBasePositionAndOrientation(scene.world.objects["b"].body, [3, 3, 0.1], [0, 0, 0, 1])
        scene._state = scene.client.saveState()
        assert scene.try_grasp(wide, "a") is Outcome.SUCCESS
    finally:
        scene.close()


def test_lifting_two_objects_is_not_a_success():
    objs = [SceneObject(name=n, kind="box", size=(0.012, 0.03, 0.04), mass=0.03, friction=1.0,
                        color=(0.2, 0.2, 0.8, 1.0)) for n in ("a", "b")]
    scene = GenerationScene(objs, np.random.default_rng(0))
    try:
        z = scene.table_z + 0.02
        # Two slabs 12 mm thick along x and 30 mm long along y, side by side and touching; closing
        # along y with a 40 mm opening takes both by their ends.
        scene.set_object_poses({"a": tf.make(np.eye(3), [0.70 - 0.0062, -0.20, z]),
                                "b": tf.make(np.eye(3), [0.70 + 0.0062, -0.20, z])})
        scene.world.settle(max_time=0.5)
        scene.rest_zs = {n: float(scene.object_pose(n)[2, 3]) for n in ("a", "b")}
        scene.add_gripper()
        both = TableGrasp(position=np.array([0.70, -0.20, z]), yaw=np.pi / 2, opening=0.04, top_z=z + 0.02)
        assert scene.try_grasp(both, "a") is Outcome.TWO_OBJECTS
        assert scene.try_grasp(both, "b") is Outcome.TWO_OBJECTS
    finally:
        scene.close()


def test_bad_cluttered_runs_are_refused_before_anything_runs(tmp_path, capsys):
    from twin.datagen.cli import main as datagen_main

    out = tmp_path / "run"
    assert datagen_main(["--objects", "train", "--scenes", "1", "--out", str(out), "--scene", "packed",
                         "--objects-per-scene", "1"]) == 2
    assert "--objects-per-scene must be in [2, 10]" in capsys.readouterr().err and not out.exists()
    with pytest.raises(SystemExit):
        datagen_main(["--objects", "train", "--scenes", "1", "--out", str(out), "--scene", "heap"])
    assert "invalid choice: 'heap'" in capsys.readouterr().err
    two = tmp_path / "two.yaml"
    two.write_text("name: two\nobjects:\n"
                   "  - {name: cube, urdf: pybullet_data/cube_small.urdf}\n"
                   "  - {name: lego, urdf: pybullet_data/lego/lego.urdf}\n")
    assert len(parse_pool(str(two)).fixed) == 2
    assert datagen_main(["--objects", str(two), "--scenes", "1", "--out", str(out), "--scene", "pile",
                         "--objects-per-scene", "3"]) == 2
    assert "2 objects, fewer than the 3 of a cluttered scene" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(ConfigError, match="unknown scene 'heap'"):
        run(out, 1, dataclasses.replace(PACKED, scene="heap"), progress=False)
