"""``python -m twin.wrenchcheck``: the verdict from pushes (pure), and the check by the emulator's
pushes over a real ROS master, writing the setup file only when it passes."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from rosmaster import REPO, end_process, requires_ros
from twin import wrenchcheck as wc


def _still(sigma_f=1.5, sigma_t=0.2):
    return wc.Stillness(np.zeros(6), np.array([sigma_f] * 3 + [sigma_t] * 3), 100, 100.0)


def _pushes(sign=1.0, R=np.eye(3), lever=0.0, force=10.0):
    out = []
    for name, d in wc.PUSHES:
        f = sign * (R @ (force * np.asarray(d)))
        t = np.cross([0.0, 0.0, -lever], f)
        out.append(wc.Push(name, np.asarray(d, float), np.concatenate([f, t])))
    return out


def test_the_base_frame_and_either_sign_pass():
    v = wc.judge(_still(), _pushes(+1), guard_force=15)
    assert v.passed and v.sign == "on_arm", v.lines
    v = wc.judge(_still(), _pushes(-1), guard_force=15)
    assert v.passed and v.sign == "by_arm", v.lines


def test_a_tool_frame_a_weak_push_noise_or_a_torque_elsewhere_fail():
    tool = np.diag([1.0, -1.0, -1.0])               # the TCP's frame, pointing down
    v = wc.judge(_still(), _pushes(R=tool), guard_force=15)
    assert not v.passed and any("sign: the pushes disagree" in ln for ln in v.lines), v.lines
    yawed = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    v = wc.judge(_still(), _pushes(R=yawed), guard_force=15)
    assert not v.passed and sum("not along the push's axis" in ln for ln in v.lines) == 2
    v = wc.judge(_still(), _pushes(force=2.0), guard_force=15)
    assert not v.passed and all("push harder" in ln for ln in v.lines if ln.startswith("FAIL"))
    v = wc.judge(_still(sigma_f=3.0), _pushes(force=20.0), guard_force=15)
    assert not v.passed and any(ln.startswith("FAIL noise") for ln in v.lines)
    v = wc.judge(_still(), _pushes(lever=0.12), guard_force=15)  # torque about the endpoint, 12 cm up
    assert not v.passed and any("from the TCP" in ln for ln in v.lines), v.lines


def _local_copy(src: Path, dst: Path, edit=lambda d: d) -> Path:
    """A setup file copied elsewhere, its relative paths made absolute."""
    text = src.read_text().replace("../", f"{REPO}/")
    doc = edit(yaml.safe_load(text))
    dst.write_text(text if doc is None else yaml.safe_dump(doc, sort_keys=False))
    return dst


def _check(master, config: Path, *extra: str) -> tuple[int, str]:
    proc = master.popen([sys.executable, "-m", "twin.wrenchcheck", "--config", str(config), "--operator",
                         "emulator", *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        end_process(proc)
        out, _ = proc.communicate()
    return proc.returncode, out


@requires_ros
def test_the_check_passes_on_the_emulated_baxter_and_writes_sign_and_retries(ros_master, tmp_path):
    from test_emulate import EmulatorProcess

    emu = EmulatorProcess(ros_master, "--objects", "set1", "--no-camera")
    try:
        config = tmp_path / "real.yaml"
        config.write_text((REPO / "configs" / "emulated.yaml").read_text().replace("../", f"{REPO}/")
                          .replace("touch_retries: 3 ", "touch_retries: 0 "))
        assert yaml.safe_load(config.read_text())["executive"]["touch_retries"] == 0
        rc, out = _check(ros_master, config)
    finally:
        log = emu.stop()
    assert rc == 0, out + log[-2000:]
    assert "the wrench check passed" in out and "sign: on_arm" in out
    assert out.count("ok   push") == 3
    doc = yaml.safe_load(config.read_text())
    assert doc["driver"]["wrench"] == "on_arm" and doc["executive"]["touch_retries"] == 3
    assert "# wrench and tried again this often" in config.read_text()      # the file's comments stay


@requires_ros
@pytest.mark.slow          # an emulator of its own (~20 s); test_a_tool_frame_... judges the same pushes
def test_a_robot_that_publishes_its_wrench_in_the_tool_frame_fails_and_nothing_is_written(ros_master, tmp_path):
    from test_emulate import EmulatorProcess

    def tool_frame(doc):
        doc["fidelity"] = {"profile": "baxter", "wrench": {"frame": "tool", "sign": "by_arm"}}
        return doc

    twin_setup = _local_copy(REPO / "configs" / "sim.yaml", tmp_path / "sim.yaml", tool_frame)
    emu = EmulatorProcess(ros_master, "--config", str(twin_setup), "--objects", "set1", "--no-camera")
    try:
        config = tmp_path / "real.yaml"
        config.write_text((REPO / "configs" / "emulated.yaml").read_text().replace("../", f"{REPO}/"))
        before = config.read_text()
        rc, out = _check(ros_master, config)
    finally:
        log = emu.stop()
    assert rc == 1, out + log[-2000:]
    assert "did not pass" in out and out.count("FAIL") >= 1, out
    assert config.read_text() == before
