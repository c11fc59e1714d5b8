"""``python -m twin.faults`` in the twin: every fault has a line, each with its verdict, and the
exit code says whether any failed."""
import json
import subprocess
import sys

import pytest

from twin import paths
from twin.faults import FAIL, NA, NOT_MEASURED, PASS, main

FAULTS = ("e-stop mid-trajectory", "blocked descent", "gripper fault while holding", "joint-state stall",
          "command timeout", "tracking error", "camera clearance")


@pytest.fixture(scope="module")
def twin_report():
    """One run of ``python -m twin.faults --where twin --json``: (exit code, checks)."""
    p = subprocess.run([sys.executable, "-m", "twin.faults", "--where", "twin", "--json"], cwd=paths.ROOT,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode in (0, 1), p.stderr
    return p.returncode, json.loads(p.stdout)


def test_every_fault_has_a_line_with_a_verdict(twin_report):
    rc, checks = twin_report
    assert [c["where"] for c in checks] == ["twin"] * len(FAULTS)
    for fault, c in zip(FAULTS, checks):
        assert c["fault"].startswith(fault), c
        assert c["status"] in (PASS, FAIL, NOT_MEASURED, NA), c
        if c["status"] in (PASS, FAIL):
            assert c["value"] is not None and c["threshold"], c


def test_measured_lines_hold_their_figures(twin_report):
    rc, checks = twin_report
    by = {c["fault"].split(":")[0]: c for c in checks}
    blocked = by["blocked descent"]
    assert blocked["status"] == PASS and 0 < blocked["value"] <= 25.0, blocked
    assert "stopped on contact" in blocked["note"]
    assert by["e-stop mid-trajectory"]["status"] in (PASS, FAIL)
    clearance = by["camera clearance"]
    assert clearance["unit"] == "mm" and clearance["status"] == (PASS if clearance["value"] >= 20.0 else FAIL)


def test_exit_code_is_nonzero_exactly_when_a_line_fails(twin_report):
    rc, checks = twin_report
    assert rc == (1 if any(c["status"] in (FAIL, NOT_MEASURED) for c in checks) else 0)


def test_a_bad_config_is_exit_code_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("driver: {type: sim, guard_force: -1}\n")
    assert main(["--where", "twin", "--config", str(bad)]) == 2
    assert "error:" in capsys.readouterr().err
