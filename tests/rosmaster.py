"""A real ROS 1 master for tests, and children that speak ROS.

``roscore`` is started on a free 127.0.0.1 port with its own ``ROS_HOME`` (logs, run id) in a
temporary folder, and ended, with every process it started, when the fixture ends.  rospy allows
one ``init_node`` per process, so ROS-side test code runs in child processes
(``RosMaster.python``); the test process itself never initialises a node.

    from rosmaster import requires_ros   # the ros_master fixture comes from conftest.py

    @requires_ros
    def test_x(ros_master):
        out = ros_master.python("import rospy; ...", timeout=20)

Every test here skips, with the reason, where ROS is absent (``twin.ros.import_ros`` fails or no
``roscore`` on PATH).
"""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
import xmlrpc.client
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def ros_missing() -> str | None:
    """Why ROS tests cannot run here, or None when they can."""
    from twin.ros import RosError, import_ros

    try:
        import_ros()
    except RosError as exc:
        return str(exc)
    if shutil.which("roscore") is None:
        return "no roscore on PATH (install ros-core, or source your ROS setup)"
    return None


_MISSING = ros_missing()

#: Mark for tests that need a real ROS master.
requires_ros = pytest.mark.skipif(_MISSING is not None, reason=f"ROS is not available: {_MISSING}")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (now)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:
    """In a child before it runs (``preexec_fn``): SIGTERM it when the process that started it
    dies, killed or not (Linux's ``PR_SET_PDEATHSIG``), so a test run that is killed (a CI
    timeout, an interrupted run) leaves no roscore or ROS node behind.  Elsewhere: nothing."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def end_process(proc: subprocess.Popen, grace: float = 5.0) -> None:
    """End ``proc`` and its process group (it must have been started with
    ``start_new_session=True``): SIGINT, then SIGKILL after ``grace`` seconds."""
    if proc.poll() is not None:
        return
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGKILL, 5.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(wait)
            break
        except subprocess.TimeoutExpired:
            continue
    # Children of the group that outlived their parent (roscore's rosmaster and rosout).
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)


class RosMaster:
    """``roscore -p PORT`` on 127.0.0.1 with a private ``ROS_HOME``; a context manager.

    Attributes:
        port: the master's port; ``uri``: ``http://127.0.0.1:PORT``; ``env``: the environment a
            child needs to join this master (``ROS_MASTER_URI``, ``ROS_IP``, ``ROS_HOME``, ...).
    """

    def __init__(self, start_timeout: float = 30.0):
        self.start_timeout = start_timeout
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self._home = tempfile.TemporaryDirectory(prefix="rosmaster-")
        home = self._home.name
        self.env = {**os.environ, "ROS_MASTER_URI": self.uri, "ROS_IP": "127.0.0.1", "ROS_HOME": home,
                    "ROS_LOG_DIR": os.path.join(home, "log"), "PYTHONUNBUFFERED": "1",
                    "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
        self.env.pop("ROS_HOSTNAME", None)
        self.proc: subprocess.Popen | None = None
        self.log_path = Path(home) / "roscore.log"

    def start(self) -> "RosMaster":
        """Start roscore and wait until the master answers.

        Raises:
            RuntimeError: roscore exited or did not answer within ``start_timeout`` s (with its log).
        """
        log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(["roscore", "-p", str(self.port)], env=self.env, stdout=log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                                     preexec_fn=_die_with_parent)
        log.close()
        deadline = time.monotonic() + self.start_timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"roscore exited with {self.proc.returncode}: {self.log()}")
            if self.answers():
                return self
            time.sleep(0.2)
        self.stop()
        raise RuntimeError(f"roscore did not answer on {self.uri} within {self.start_timeout} s: {self.log()}")

    def answers(self) -> bool:
        """Whether the master answers ``getSystemState`` and its /rosout node is up."""
        try:
            code, _, state = xmlrpc.client.ServerProxy(self.uri).getSystemState("/tests")
        except (OSError, xmlrpc.client.Error):
            return False
        return code == 1

    def topics(self) -> dict[str, str]:
        """Published topics and their types, as the master knows them."""
        code, _, pairs = xmlrpc.client.ServerProxy(self.uri).getTopicTypes("/tests")
        return dict(pairs) if code == 1 else {}

    def log(self, tail: int = 3000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-tail:]
        except OSError:
            return ""

    def stop(self) -> None:
        """End roscore and everything it started; remove its folder."""
        if self.proc is not None:
            end_process(self.proc)
            self.proc = None
        self._home.cleanup()

    def popen(self, argv: list[str], **kwargs) -> subprocess.Popen:
        """Start a child on this master, in its own process group (end it with ``end_process``)."""
        kwargs.setdefault("stdin", subprocess.DEVNULL)
        return subprocess.Popen(argv, env={**self.env, **kwargs.pop("env", {})}, cwd=kwargs.pop("cwd", REPO),
                                start_new_session=True, preexec_fn=_die_with_parent, **kwargs)

    def python(self, code: str, timeout: float = 60.0, check: bool = True) -> subprocess.CompletedProcess:
        """Run Python ``code`` (dedented) in a child on this master; its completed process.

        Raises:
            AssertionError: ``check`` and the child failed or ran past ``timeout`` s (with its output).
        """
        proc = self.popen([sys.executable, "-c", textwrap.dedent(code)], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            end_process(proc)
            out, err = proc.communicate()
            raise AssertionError(f"ROS child ran past {timeout} s\n--- stdout\n{out}\n--- stderr\n{err[-4000:]}")
        result = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
        if check and proc.returncode != 0:
            raise AssertionError(f"ROS child failed ({proc.returncode})\n--- stdout\n{out}\n--- stderr\n{err[-4000:]}")
        return result

    def __enter__(self) -> "RosMaster":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


@pytest.fixture(scope="session")
def ros_master():
    """A real roscore for the whole test run (skips where ROS is absent): a master holds no state
    a test relies on beyond the nodes it starts (each ends its own), so one is shared."""
    if _MISSING is not None:
        pytest.skip(f"ROS is not available: {_MISSING}")
    master = RosMaster().start()
    try:
        yield master
    finally:
        master.stop()
