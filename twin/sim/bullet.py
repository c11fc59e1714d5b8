"""PyBullet connections for the twin.

``pybullet_utils.bullet_client.BulletClient`` prints ``argv[0]=`` from C on every DIRECT
connection (bullet3 issue #4514); the data generator and the IK solver open many, so
:func:`connect` opens one with that line kept out of the process's standard output.
"""
from __future__ import annotations

import contextlib
import os
import sys

import pybullet as pb
from pybullet_utils.bullet_client import BulletClient


@contextlib.contextmanager
def _quiet_stdout():
    """Send file descriptor 1 to /dev/null for the duration (C-level prints included)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield  # stdout is not a real file (e.g. captured): nothing to silence
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def connect(gui: bool = False) -> BulletClient:
    """A new PyBullet client: headless DIRECT by default, the GUI when ``gui`` is true."""
    if gui:
        return BulletClient(connection_mode=pb.GUI)
    with _quiet_stdout():
        return BulletClient(connection_mode=pb.DIRECT)
