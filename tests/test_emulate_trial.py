"""``python -m twin.trial --config configs/emulated.yaml --operator emulator``: an unattended
trial over a real ROS master, the emulator placing each object and answering "is it held?" from
its ground truth."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rosmaster import end_process, requires_ros
from test_emulate import CONFIG, EmulatorProcess, one_object_set

pytestmark = requires_ros


@pytest.mark.slow          # ~1-2 min: real time over the wire (tests/test_operator.py covers the answers)
def test_an_unattended_attempt_with_the_emulator_as_the_operator(ros_master, tmp_path):
    objects = one_object_set(tmp_path, "toy_cube")
    emu = EmulatorProcess(ros_master, "--objects", objects, "--camera-fps", "2", "--seed", "0")
    out = tmp_path / "trial"
    try:
        trial = ros_master.popen([sys.executable, "-m", "twin.trial", "--config", CONFIG, "--objects", objects,
                                  "--operator", "emulator", "--trials-per-object", "1", "--seed", "5",
                                  "--out", str(out), "--no-overlays"],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            said, _ = trial.communicate(timeout=240)      # nobody types: stdin is closed
        except subprocess.TimeoutExpired:
            end_process(trial)
            said, _ = trial.communicate()
            pytest.fail(f"the unattended trial ran past 240 s:\n{said[-3000:]}")
    finally:
        log = emu.stop()
    assert trial.returncode == 0, said[-3000:] + log[-2000:]
    report = json.loads((out / "report.json").read_text())
    (a,) = report["attempts"]
    assert a["outcome"] == "success", (a["message"], log[-2000:])
    assert "operator said 'y'" in a["message"], a["message"]
    assert "placed toy_cube" in log
