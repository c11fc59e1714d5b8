"""Robot description, calibration and setup files parse into validated objects."""
import pytest
import yaml

from twin.config import ConfigError, RobotConfig, SetupConfig, load_extrinsics, load_intrinsics
from twin.paths import CALIBRATION_DIR, CONFIGS_DIR


def test_robot_description(robot_config):
    rc = robot_config
    assert rc.default_arm == "right"
    arm = rc.arm()
    assert arm.joints == ("right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2")
    assert arm.lower[1] == pytest.approx(-2.147) and arm.upper[3] == pytest.approx(2.618)
    assert list(arm.max_velocity) == [1.5] * 4 + [4.0] * 3
    assert arm.neutral == pytest.approx((0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0))
    assert arm.gripper.mimic.joint == "r_gripper_r_finger_joint" and arm.gripper.mimic.multiplier == -1.0
    assert arm.tcp_link == "right_gripper"
    assert arm.gripper.force_limit == 20.0
    assert not rc.urdf_path.startswith("/")


def test_urdf_loads_from_installed_package(robot_config):
    f = robot_config.urdf_file()
    assert f.is_file() and f.name == "baxter.urdf"
    assert "example-robot-data" in str(f)


def test_bad_robot_file_names_file_and_key(tmp_path):
    text = (RobotConfig.from_yaml().source and open(RobotConfig.from_yaml().source).read())
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("velocity: 1.5", "velocity: -1.5", 1))
    with pytest.raises(ConfigError, match=r"bad\.yaml.*velocity"):
        RobotConfig.from_yaml(bad)
    bad.write_text(text.replace("neutral: {s0: 0.0, s1: -0.55", "neutral: {s0: 0.0, s1: -5.0"))
    with pytest.raises(ConfigError, match=r"neutral right_s1"):
        RobotConfig.from_yaml(bad)
    with pytest.raises(ConfigError, match="not found"):
        RobotConfig.from_yaml(tmp_path / "missing.yaml")
    (tmp_path / "junk.yaml").write_text("a: [1, 2")
    with pytest.raises(ConfigError, match="not valid YAML"):
        RobotConfig.from_yaml(tmp_path / "junk.yaml")


def test_calibration_files():
    intr, noise = load_intrinsics(CALIBRATION_DIR / "d435.yaml")
    assert (intr.width, intr.height, intr.fx) == (640, 480, 614.0)
    assert noise.enabled and noise.baseline == 0.05
    ext = load_extrinsics(CALIBRATION_DIR / "T_base_camera.yaml")
    assert (ext.parent, ext.child) == ("base", "camera_color_optical_frame")
    # The camera looks down at the workspace: its optical axis points forward and down.
    z = ext.matrix[:3, 2]
    assert z[0] > 0.5 and z[2] < -0.5


def test_extrinsics_wrong_frames(tmp_path):
    f = tmp_path / "t.yaml"
    f.write_text("transform: {parent: world, child: cam, translation: [0, 0, 0], quaternion_xyzw: [0, 0, 0, 1]}")
    with pytest.raises(ConfigError, match="T_world_cam"):
        load_extrinsics(f)
    f.write_text("transform: {parent: base, child: cam, translation: [0, 0, 0], quaternion_xyzw: [0, 0, 1, 1]}")
    with pytest.raises(ConfigError, match="unit norm"):
        load_extrinsics(f)


def test_setup_file(setup_config, tmp_path):
    s = setup_config
    assert s.driver.type == "sim" and s.driver.arm == "right" and s.driver.rate_hz == 100
    assert s.workspace.contains([0.7, -0.2, -0.1])
    bad = tmp_path / "s.yaml"
    text = open(s.source).read().replace("../", str(CONFIGS_DIR.parent) + "/")
    bad.write_text(text.replace("speed_scale: 1.0", "speed_scale: 3.0"))
    with pytest.raises(ConfigError, match=r"s\.yaml: driver: speed_scale"):
        SetupConfig.from_yaml(bad)
    bad.write_text(text.replace("type: sim                  #", "type: nope #"))
    from twin.drivers import create_driver
    with pytest.raises(ConfigError, match="unknown driver type 'nope'"):
        create_driver(SetupConfig.from_yaml(bad))
    bad.write_text(text.replace("calibration/d435.yaml", "calibration/missing.yaml"))
    with pytest.raises(ConfigError, match="missing.yaml not found"):
        SetupConfig.from_yaml(bad)
    assert s.executive.touch_retries == 3 and s.executive.guard_force == 15.0
    for retries in ("-1", "1.5", "yes", "9"):
        bad.write_text(text.replace("touch_retries: 3", f"touch_retries: {retries}"))
        with pytest.raises(ConfigError, match=r"s\.yaml: executive: touch_retries must be a whole number from 0 to 5"):
            SetupConfig.from_yaml(bad)
    bad.write_text(text.replace("touch_retries: 3", "touch_retries: 0"))
    assert SetupConfig.from_yaml(bad).executive.touch_retries == 0
    bad.write_text(text.replace("recoveries: {touch_reaim: true", "recoveries: {touch_reaim: false"))
    assert SetupConfig.from_yaml(bad).executive.recoveries.touch_reaim is False
    bad.write_text(text.replace("recoveries: {touch_reaim: true", "recoveries: {touch_raim: true"))
    with pytest.raises(ConfigError, match=r"executive: recoveries: unknown \['touch_raim'\]"):
        SetupConfig.from_yaml(bad)
    bad.write_text(text.replace("recoveries: {touch_reaim: true", "recoveries: {touch_reaim: 1"))
    with pytest.raises(ConfigError, match=r"recoveries.touch_reaim must be true or false"):
        SetupConfig.from_yaml(bad)


def test_guard_keys_under_driver_are_refused_with_their_new_place(setup_config, tmp_path):
    """``guard_force`` and ``touch_retries`` moved from ``driver:`` to ``executive:``: an old setup
    file is refused with a message naming the new keys, not run with the defaults."""
    text = open(setup_config.source).read().replace("../", str(CONFIGS_DIR.parent) + "/")
    bad = tmp_path / "old.yaml"
    bad.write_text(text.replace("  rate_hz: 100 ", "  guard_force: 12\n  touch_retries: 1\n  rate_hz: 100 ", 1))
    with pytest.raises(ConfigError, match=r"old\.yaml: driver: guard_force, touch_retries moved to the executive "
                                          r"section: write executive\.guard_force, executive\.touch_retries"):
        SetupConfig.from_yaml(bad)


def test_setup_typos_and_wrong_types_are_named(setup_config, tmp_path):
    from twin.sim.driver import SimBaxter
    from twin.config import SceneConfig

    text = open(setup_config.source).read().replace("../", str(CONFIGS_DIR.parent) + "/")
    bad = tmp_path / "s.yaml"
    world = object()     # the checks come before the twin is touched
    for old, new, match in (("  speed_scale: 1.0", "  speed_scal: 0.2", r"driver: unknown keys \['speed_scal'\]"),
                            ("  noise: true", "  nosie: false", r"camera: unknown keys \['nosie'\]"),
                            ("  type: sim\n", "  type: realsense\n", "type must be 'sim', got 'realsense'")):
        bad.write_text(text.replace(old, new))
        with pytest.raises(ConfigError, match=f"{bad}: {match}" if "unknown" in match else match):
            SimBaxter.from_setup(SetupConfig.from_yaml(bad), world=world)
    bad.write_text(text.replace("min: [0.25, -0.95, -0.172]", "min: [0.25, -0.95]"))
    with pytest.raises(ConfigError, match="workspace: 'min' must be 3 finite numbers"):
        SetupConfig.from_yaml(bad)
    for scene, match in (({"object_x_range": [0.5, "a"]}, "'object_x_range' must be 2 numbers"),
                         ({"solver_iterations": "ten"}, "'solver_iterations' must be an integer, got 'ten'"),
                         ({"table_height": float("nan")}, "'table_height' must be a finite number, got nan")):
        with pytest.raises(ConfigError, match=match):
            SceneConfig.from_dict(scene)


def test_write_setting_replaces_adds_and_refuses_keeping_the_comments(tmp_path):
    from twin.config import write_setting

    f = tmp_path / "s.yaml"
    f.write_text("# head\ndriver:\n  type: baxter   # the robot\n  arm: right\nexecutive:\n"
                 "  touch_retries: 0   # until checked\n                    # (a continued comment)\nscene: {}\n")
    write_setting(f, "executive", "touch_retries", "2", "checked")
    write_setting(f, "driver", "wrench", "by_arm")
    write_setting(f, "scene", "table_height", "0.7512")
    text = f.read_text()
    doc = yaml.safe_load(text)
    assert doc["executive"]["touch_retries"] == 2 and doc["driver"]["wrench"] == "by_arm"
    assert doc["driver"]["type"] == "baxter" and doc["scene"]["table_height"] == 0.7512
    assert "# head" in text and "# the robot" in text and "# (a continued comment)" in text
    assert "touch_retries: 2   # checked" in text and "until checked" not in text
    with pytest.raises(ConfigError, match="no 'workspace' section"):
        write_setting(f, "workspace", "min", "[0, 0, 0]")
    assert f.read_text() == text
