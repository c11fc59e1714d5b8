"""``twin.trial --operator``: who places the objects and answers "is it held?" on a robot driver's
config.  The unattended run over a real ROS master is in tests/test_emulate_trial.py."""
import threading
import time

import pytest

from twin.config import ConfigError, SetupConfig
from twin.paths import CONFIGS_DIR
from twin.trial import EmulatorOperator, OperatorError, OperatorStage, main, make_stage


def test_the_emulator_operator_needs_a_robot_driver_and_an_isolated_trial():
    sim = SetupConfig.from_yaml(CONFIGS_DIR / "sim.yaml")
    with pytest.raises(ConfigError, match="places and judges by itself"):
        make_stage(sim, 0, False, "isolated", "emulator")
    emulated = SetupConfig.from_yaml(CONFIGS_DIR / "emulated.yaml")
    with pytest.raises(ConfigError, match="one object at a time"):
        make_stage(emulated, 0, False, "pile", "emulator")
    assert isinstance(make_stage(emulated, 0, False, "isolated", "emulator"), EmulatorOperator)
    person = make_stage(emulated, 0, False, "isolated", "person")
    assert type(person) is OperatorStage


def test_the_command_line_says_what_is_wrong(tmp_path, capsys):
    assert main(["--operator", "emulator", "--out", str(tmp_path / "t"), "--trials-per-object", "1"]) == 2
    assert "--operator emulator" in capsys.readouterr().err


def test_the_held_answer_comes_from_a_message_newer_than_the_question():
    op = EmulatorOperator(SetupConfig.from_yaml(CONFIGS_DIR / "emulated.yaml"), seed=3)
    assert op._answer("Place the duck in the workspace and press Enter ") == ""
    op._held = ("duck", time.monotonic())            # seen just before the question: not enough

    def later(name):
        time.sleep(0.15)
        op._held = (name, time.monotonic())

    threading.Thread(target=later, args=("",)).start()
    t0 = time.monotonic()
    assert op._answer("gripper holding, gap 20.0 mm. Is the object held? [y/n] ") == "n"
    assert time.monotonic() - t0 >= 0.14
    threading.Thread(target=later, args=("duck",)).start()
    assert op._answer("Is the object held? [y/n] ") == "y"


def test_a_silent_emulator_is_an_error_not_a_guess():
    op = EmulatorOperator(SetupConfig.from_yaml(CONFIGS_DIR / "emulated.yaml"), seed=3)
    op.HELD_FRESH = 0.0
    with pytest.raises(OperatorError, match="stopped"):
        op._answer("Is the object held? [y/n] ")


def test_the_command_line_slows_a_robot_down_and_never_speeds_it_up():
    from twin.trial import slower

    real = SetupConfig.from_yaml(CONFIGS_DIR / "real.yaml")
    assert slower(real, None) is real
    assert slower(real, 0.15).driver.speed_scale == 0.15
    with pytest.raises(ConfigError, match="only slows the robot down"):
        slower(real, 0.5)
    with pytest.raises(ConfigError, match=r"must be in \(0, 1\]"):
        slower(real, 0.0)


@pytest.mark.slow          # two trial runs of one attempt each
def test_attempts_stops_a_run_after_n_and_resume_goes_on(tmp_path):
    out = tmp_path / "t"
    common = ["--objects", "set1", "--trials-per-object", "1", "--out", str(out), "--no-overlays", "--seed", "3"]
    assert main(common + ["--attempts", "1"]) == 0
    import json
    report = json.loads((out / "report.json").read_text())
    assert [a["object"] for a in report["attempts"]] == ["jenga_block"]
    assert report["config"]["speed_scale"] == 1.0
    assert main(common + ["--attempts", "1", "--resume"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert [a["object"] for a in report["attempts"]] == ["jenga_block", "lego_brick"]
    assert main(common + ["--attempts", "0"]) == 2
