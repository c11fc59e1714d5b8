"""The test harness's ROS master: it ends with the test process that started it, killed or not."""
import json
import os
import signal
import subprocess
import sys
import time

from rosmaster import REPO, requires_ros


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"      # not a zombie
    except FileNotFoundError:
        return False


@requires_ros
def test_a_killed_test_process_leaves_no_roscore_behind():
    """A process that started a ``RosMaster`` and a node on it is killed (SIGKILL: no teardown
    runs, as when a CI run times out): the roscore, its rosmaster and rosout, and the node go too."""
    code = """
import json, os, subprocess, sys, time
sys.path.insert(0, "tests")
from rosmaster import RosMaster
m = RosMaster().start()
node = m.popen([sys.executable, "-c", "import time; time.sleep(120)"])
time.sleep(1.0)
rows = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], capture_output=True, text=True).stdout.splitlines()
kids = [m.proc.pid] + [int(r.split()[0]) for r in rows if r.split() and int(r.split()[1]) == m.proc.pid]
print(json.dumps({"pids": kids + [node.pid]}), flush=True)
time.sleep(120)
"""
    parent = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        pids = json.loads(parent.stdout.readline())["pids"]
        assert len(pids) >= 4 and all(_alive(p) for p in pids), pids     # roscore, rosmaster, rosout, node
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 20
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = [p for p in pids if _alive(p)]
        assert not left, f"still running after the test process was killed: {left}"
    finally:
        if parent.poll() is None:
            parent.kill()
        for p in locals().get("pids", []):
            if _alive(p):
                os.kill(p, signal.SIGKILL)
