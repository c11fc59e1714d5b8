"""``python -m twin.faults`` in the twin: every fault has a line, each with its verdict, and the
exit code says whether any failed."""
import json
import re
import subprocess
import sys

import pytest

from twin import faults, paths
from twin.faults import FAIL, NA, NOT_MEASURED, PASS, main

#: Each fault's line in the twin and the verdict it must have: the twin's driver stops, stops on
#: contact and keeps clear of the camera; it has no gripper fault and no ROS inputs to fail.
EXPECTED = {"e-stop mid-trajectory": PASS, "blocked descent": PASS, "gripper fault while holding": NA,
            "joint-state stall": NA, "command timeout": NA, "tracking error": NA, "camera clearance": PASS}


@pytest.fixture(scope="module")
def twin_report():
    """One run of ``python -m twin.faults --where twin --json``: (exit code, checks)."""
    p = subprocess.run([sys.executable, "-m", "twin.faults", "--where", "twin", "--json"], cwd=paths.ROOT,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode in (0, 1), p.stderr
    return p.returncode, json.loads(p.stdout)


def test_every_fault_has_a_line_with_its_expected_verdict(twin_report):
    rc, checks = twin_report
    assert [c["where"] for c in checks] == ["twin"] * len(EXPECTED)
    for (fault, status), c in zip(EXPECTED.items(), checks):
        assert c["fault"].startswith(fault), c
        assert c["status"] == status, c
        if status == PASS:
            assert c["value"] is not None and c["unit"] and c["threshold"], c
        else:
            assert c["value"] is None and c["note"], c


def test_measured_lines_hold_their_figures(twin_report):
    rc, checks = twin_report
    by = {c["fault"].split(":")[0]: c for c in checks}
    blocked = by["blocked descent"]
    # within the guard's overshoot (25 N), as read through the wrench's noise (3 sigma of it on top)
    slack = re.search(r"as read, (\d+\.\d) N", blocked["note"])
    assert blocked["status"] == PASS and 0 < blocked["value"] <= 25.0 + (float(slack.group(1)) if slack else 0.0), blocked
    assert "stopped on contact" in blocked["note"]
    estop = by["e-stop mid-trajectory"]
    # pressed at full speed (the twin's e-stop input halfway through the motion): it takes time
    # to come to rest, and the arm moves on a little meanwhile
    assert estop["status"] == PASS and estop["unit"] == "ms" and 0 < estop["value"] <= 500.0, estop
    moved = re.search(r"moved (\d+\.\d) mm after the press", estop["note"])
    assert moved and 0 < float(moved.group(1)) <= 20.0, estop
    clearance = by["camera clearance"]
    assert clearance["status"] == PASS and clearance["unit"] == "mm" and clearance["value"] >= 20.0, clearance


def test_exit_code_is_0_when_every_line_passes(twin_report):
    rc, checks = twin_report
    assert not any(c["status"] in (FAIL, NOT_MEASURED) for c in checks)
    assert rc == 0


def test_a_failing_line_is_exit_code_1(tmp_path, monkeypatch, capsys):
    """The guards off (``executive.guard_force: null``), the blocked descent pushes on past 25 N: its
    line fails, and so does the run.  (Only that check runs, to keep this short.)"""
    text = (paths.CONFIGS_DIR / "sim.yaml").read_text()
    assert "guard_force: 15 " in text
    cfg = tmp_path / "unguarded.yaml"
    cfg.write_text(text.replace("../", f"{paths.ROOT}/").replace("guard_force: 15 ", "guard_force: null "))
    monkeypatch.setattr(faults.TwinFaults, "run", lambda self: [self.blocked_descent()])
    assert main(["--where", "twin", "--config", str(cfg), "--json"]) == 1
    (line,) = json.loads(capsys.readouterr().out)
    assert line["fault"].startswith("blocked descent") and line["status"] == FAIL, line
    assert line["value"] > 25.0 and "guards off" in line["note"], line


@pytest.mark.parametrize("statuses,rc", [((PASS, NA), 0), ((PASS, FAIL), 1), ((NA, NOT_MEASURED), 1)])
def test_not_measured_fails_the_run_and_n_a_does_not(monkeypatch, capsys, statuses, rc):
    lines = [faults.Check("twin", f"fault {i}", s) for i, s in enumerate(statuses)]
    monkeypatch.setattr(faults, "twin_checks", lambda setup: lines)
    assert main(["--where", "twin"]) == rc
    assert capsys.readouterr().out.count("[twin] fault") == len(statuses)


def test_a_bad_config_is_exit_code_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("driver: {type: sim, guard_force: -1}\n")
    assert main(["--where", "twin", "--config", str(bad)]) == 2
    assert "error:" in capsys.readouterr().err
