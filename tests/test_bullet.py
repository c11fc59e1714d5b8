"""twin.sim.bullet.connect: DIRECT clients without pybullet's ``argv[0]=`` line on stdout."""
import subprocess
import sys

import pytest

RAW = ("from pybullet_utils.bullet_client import BulletClient; import pybullet as pb; "
       "BulletClient(pb.DIRECT).disconnect(); print('done')")
QUIET = ("from twin.sim.bullet import connect; c = connect(); c.stepSimulation(); "
         "print('bodies', c.getNumBodies()); c.disconnect(); print('done')")


def _stdout(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout


def test_connect_keeps_stdout_clean_and_restores_it():
    if "argv[0]=" not in _stdout(RAW):
        pytest.skip("this pybullet build does not print argv[0]= on DIRECT connections")
    out = _stdout(QUIET)
    assert "argv[0]=" not in out
    assert out.splitlines() == ["bodies 0", "done"]  # prints after connect() still reach stdout
