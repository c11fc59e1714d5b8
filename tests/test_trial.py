"""The executive and the trial runner: frame chain, report schema, bad input, a full attempt."""
import json

import numpy as np
import pytest

from twin import paths
from twin import transforms as tf
from twin.camera import project, robust_depth
from twin.grasp_geometry import image_to_table_grasp, table_to_image_grasp
from twin.nets import build, checkpoint
from twin.objects import load_object_set
from twin.outcomes import OUTCOMES
from twin.trial import DEFAULT_MODEL, main
from twin.sim.world import World

from scripted import placed_top


def test_object_position_through_project_deproject_transform(setup_config):
    """A known object's position -> pixel -> (depth) camera point -> base frame, within 5 mm."""
    from twin.drivers import create_driver

    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        d.noise = False
        with d:
            for name, xy in (("toy_cube", (0.62, -0.15)), ("soap_bar", (0.74, -0.30))):
                w.remove_objects()
                top = placed_top(w, load_object_set("set1").get(name), xy, 0.4)
                f = d.capture()
                uv = project(tf.apply(tf.inv(f.T_base_camera), top), f.intrinsics)
                g = image_to_table_grasp(
                    table_to_image_grasp(top, 0.3, 0.04, f.intrinsics, f.T_base_camera),
                    f.depth, f.intrinsics, f.T_base_camera, w.table_top_z)
                assert np.linalg.norm(g.position[:2] - top[:2]) < 0.005
                assert abs(g.top_z - top[2]) < 0.005
                dyaw = (g.yaw - 0.3 + np.pi / 2) % np.pi - np.pi / 2   # the gripper is symmetric
                assert abs(np.degrees(dyaw)) < 2.0 and abs(g.opening - 0.04) < 0.003
                z = robust_depth(f.depth, *uv)
                assert z > 0


@pytest.fixture(scope="module")
def untrained(tmp_path_factory):
    p = tmp_path_factory.mktemp("ckpt") / "untrained.pt"
    checkpoint.save(build("sparse-grconvnet", k=0.1), p)
    return p


def test_report_schema_and_resume(tmp_path, untrained, tmp_path_factory, capsys):
    objs = tmp_path / "two.yaml"
    objs.write_text(open(load_object_set("set1").source).read().split("  - name: rubber_duck")[0]
                    .replace("urdf: urdf/", f"urdf: {load_object_set('set1').objects[3].urdf.parent}/"))
    out = tmp_path / "run"
    assert main(["--objects", str(objs), "--trials-per-object", "1", "--model", str(untrained),
                 "--out", str(out), "--no-overlays"]) == 0
    r = json.loads((out / "report.json").read_text())
    assert isinstance(r["success_rate"], float)
    assert set(r["per_object"]) == {"jenga_block", "lego_brick"}
    for o in r["per_object"].values():
        assert isinstance(o["attempts"], int) and isinstance(o["successes"], int)
    assert len(r["attempts"]) == 2
    for a in r["attempts"]:
        assert {"object", "trial", "success", "outcome", "grasp_image", "grasp_base", "timings_ms"} <= set(a)
        assert {"perception", "planning", "execution"} <= set(a["timings_ms"])
        assert a["outcome"] in OUTCOMES
    assert r["config"]["objects"] == "set1" and (out / "attempts.csv").is_file()
    assert (out / "summary.png").is_file()
    # Resume with more trials runs only the missing ones.
    assert main(["--objects", str(objs), "--trials-per-object", "2", "--model", str(untrained),
                 "--out", str(out), "--resume", "--no-overlays"]) == 0
    r2 = json.loads((out / "report.json").read_text())
    assert len(r2["attempts"]) == 4
    assert r2["attempts"][:2] == r["attempts"]
    # Attempts made with other settings are never mixed into one report.
    again = ["--objects", str(objs), "--model", str(untrained), "--out", str(out), "--resume", "--no-overlays"]
    for extra, what in ((["--trials-per-object", "2", "--seed", "7"], "seed 0, now 7"),
                        (["--trials-per-object", "1"], "trials_per_object 2, now 1 (fewer)")):
        assert main(again + extra) == 2
        assert what in capsys.readouterr().err
    assert json.loads((out / "report.json").read_text()) == r2


def test_bad_input_exits_2(tmp_path, capsys, untrained):
    assert main(["--model", str(tmp_path / "none.pt"), "--out", str(tmp_path)]) == 2
    assert "none.pt not found" in capsys.readouterr().err
    assert main(["--objects", "set99", "--model", str(untrained), "--out", str(tmp_path)]) == 2
    assert "unknown object set 'set99'" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("driver: [1, 2\n")
    assert main(["--config", str(bad), "--model", str(untrained), "--out", str(tmp_path)]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    bad.write_text("driver: {type: sim}\n")
    assert main(["--config", str(bad), "--model", str(untrained), "--out", str(tmp_path)]) == 2
    assert "missing key 'camera'" in capsys.readouterr().err
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    assert main(["--model", str(junk), "--out", str(tmp_path)]) == 2
    assert "junk.pt" in capsys.readouterr().err
    sym = tmp_path / "sym.yaml"
    sym.write_text((paths.CONFIGS_DIR / "sim.yaml").read_text().replace("type: sim", "type: sym", 1)
                   .replace("../", f"{paths.ROOT}/"))
    assert main(["--config", str(sym), "--model", str(untrained), "--out", str(tmp_path)]) == 2
    assert "unknown driver type 'sym'" in capsys.readouterr().err
    assert main(["--model", str(untrained), "--out", str(junk)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_full_attempt_with_the_shipped_model_succeeds(tmp_path):
    assert DEFAULT_MODEL.is_file(), f"the shipped checkpoint {DEFAULT_MODEL} is missing"
    objs = tmp_path / "cube.yaml"
    cube = load_object_set("set1").get("toy_cube")
    objs.write_text(f"name: easy\nobjects:\n  - {{name: toy_cube, urdf: {cube.urdf}, mass: 0.03, friction: 0.9}}\n")
    out = tmp_path / "run"
    assert main(["--objects", str(objs), "--trials-per-object", "1", "--seed", "1", "--out", str(out)]) == 0
    r = json.loads((out / "report.json").read_text())
    assert r["attempts"][0]["outcome"] == "success", r["attempts"][0]["message"]
    # The twin tracks how near the arm came to the camera's housing; at the design mount it
    # keeps well clear (python -m twin.faults requires 20 mm).
    assert r["min_camera_clearance_mm"] == r["attempts"][0]["camera_clearance_mm"] > 20.0


def test_the_touches_say_how_far_the_camera_had_the_objects_off():
    """Touches on closing directions that span the table give the objects' offset by least
    squares; touches all along one direction give none."""
    from twin.trial import touch_summary

    off = np.array([3.0, -5.0])
    axes = [0.0, 40.0, 95.0, 150.0, -60.0]
    touched = [{"success": i != 2, "details": {"touches": [
        {"peak_n": 15.0, "axis_deg": a, "error_mm": float(off @ [np.cos(np.radians(a)), np.sin(np.radians(a))]),
         "shift_mm": 4.0}]}} for i, a in enumerate(axes)]
    s = touch_summary(touched)
    assert s["attempts"] == 5 and s["touches"] == 5 and s["re_aimed"] == 5 and s["succeeded"] == 4
    assert s["object_offset_mm"] == pytest.approx(off.tolist(), abs=0.11) and s["offset_rms_mm"] <= 0.1
    one_way = [{"success": True, "details": {"touches": [{"peak_n": 15.0, "axis_deg": a, "error_mm": 4.0,
                                                          "shift_mm": 4.0}]}}
               for a in (10.0, 12.0, 9.0, 190.0)]
    assert touch_summary(one_way)["re_aimed"] == 4 and "object_offset_mm" not in touch_summary(one_way)
    assert "object_offset_mm" in touch_summary(one_way + touched)
