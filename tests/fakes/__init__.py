"""Test doubles of the real hardware.

* ``install(monkeypatch)`` puts a fake ``pyrealsense2`` into ``sys.modules`` and returns a
  ``FakeHardware``: the D435 behind it, a ``FakeClock`` (the time every call is stamped with) and
  the ``Recorder`` holding the calls.
* ``baxter_link.FakeBaxterLink`` (``hw.link``) stands in for Baxter's topics in-process, for a
  connected ``BaxterDriver`` without ROS.
* ``ros_baxter.py`` is a small Baxter at the topic level: a real rospy node, run as a child
  process, that the Baxter driver's wire tests connect to.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Call:
    """One recorded call: fake time (s), the object (``rs.pipeline``, ...), the method."""

    t: float
    target: str
    name: str
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.target}.{self.name}"


class FakeClock:
    """Monotonic time that advances only when slept on."""

    def __init__(self, t0: float = 1000.0):
        self.t = float(t0)
        self.sleeps: list[float] = []
        self.stall_at: dict[int, float] = {}     # sleep number -> extra seconds (a stalled process)

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError(f"sleep({seconds})")
        self.t += float(seconds) + self.stall_at.pop(len(self.sleeps), 0.0)
        self.sleeps.append(float(seconds))


class Recorder:
    """The log of every fake-SDK call, in order."""

    def __init__(self, clock: FakeClock):
        self.clock = clock
        self.calls: list[Call] = []

    def record(self, target: str, name: str, *args, **kwargs) -> None:
        self.calls.append(Call(self.clock(), target, name, args, kwargs))

    def keys(self) -> list[str]:
        return [c.key for c in self.calls]

    def find(self, key: str) -> list[Call]:
        """Calls whose ``target.name`` is ``key`` (or whose name is ``key``)."""
        return [c for c in self.calls if c.key == key or c.name == key]

    def index(self, key: str, start: int = 0) -> int:
        """Position of the first call matching ``key`` at or after ``start``."""
        for i, c in enumerate(self.calls[start:], start):
            if c.key == key or c.name == key:
                return i
        raise ValueError(f"no call {key!r} after position {start}; calls: {self.summary()}")

    def summary(self) -> list[str]:
        """The call keys with consecutive repeats folded (``Limb.right.set_joint_positions x300``)."""
        out = []
        for k in self.keys():
            if out and out[-1][0] == k:
                out[-1][1] += 1
            else:
                out.append([k, 1])
        return [k if n == 1 else f"{k} x{n}" for k, n in out]


@dataclass
class FakeCameraState:
    """The D435 behind the fake pyrealsense2: one scene, served on every frame."""

    serials: tuple[str, ...] = ("817612070000",)
    width: int = 640
    height: int = 480
    fx: float = 615.5
    fy: float = 615.2
    ppx: float = 318.3
    ppy: float = 247.9
    depth_scale: float = 0.001                 # m per z16 unit
    bgr: np.ndarray | None = None              # (H, W, 3) uint8
    depth_aligned: np.ndarray | None = None    # (H, W) uint16, registered to colour
    depth_raw: np.ndarray | None = None        # (H, W) uint16, in the depth imager's geometry
    frames_served: int = 0
    fail_start: bool = False


class FakeHardware:
    """The camera behind the fake ``pyrealsense2``, the Baxter behind ``link`` (a
    ``FakeBaxterLink``, when a robot is given), their clock and the call log."""

    def __init__(self, robot=None, clock: FakeClock | None = None, fk=None):
        from .baxter_link import FakeBaxterLink

        self.clock = clock or FakeClock()
        self.log = Recorder(self.clock)
        self.camera = FakeCameraState()
        self.robot = robot
        self.link = FakeBaxterLink(robot, self.clock, self.log, fk) if robot is not None else None

    @property
    def angles(self) -> dict[str, float]:
        """The fake Baxter's joint angles (rad, by name); change them to move the "real" arm."""
        return self.link.joints

    def hold_object(self, side: str, width: float):
        """Put an object of ``width`` (m) between the ``side`` fingers (closing stops on it)."""
        g = self.robot.arm(side).gripper
        self.link.grippers[side]["object"] = float(100 * (width - g.gap_closed) / (g.gap_open - g.gap_closed))


def install(monkeypatch, robot=None, clock: FakeClock | None = None, fk=None) -> FakeHardware:
    """Put the fake ``pyrealsense2`` in ``sys.modules`` (undone by ``monkeypatch`` after the test)
    and return the hardware behind it; with ``robot``, ``hw.link`` is a ``FakeBaxterLink`` for
    ``BaxterDriver(robot, hw.link, ..., clock=hw.clock, sleep=hw.clock.sleep)``."""
    from . import pyrealsense2

    hw = FakeHardware(robot, clock, fk)
    pyrealsense2.HW = hw
    monkeypatch.setitem(sys.modules, "pyrealsense2", pyrealsense2)
    return hw


def remove(monkeypatch, *names: str) -> None:
    """Make ``import <name>`` fail for each name (a machine without the package)."""
    for n in names:
        monkeypatch.setitem(sys.modules, n, None)


def synthetic_scene(cam: FakeCameraState, T_base_camera: np.ndarray, table_z: float,
                    box: tuple[float, float, float, float, float] | None = None) -> None:
    """Fill the fake camera with a table top at ``table_z`` (m, base frame) and optionally a box
    ``(x, y, half_x, half_y, height)`` (m) standing on it, seen from ``T_base_camera``: depth by
    ray casting (z16 at ``cam.depth_scale``), colour grey table and a red box (BGR)."""
    H, W = cam.height, cam.width
    v, u = np.mgrid[0:H, 0:W].astype(float)
    rays_c = np.stack([(u - cam.ppx) / cam.fx, (v - cam.ppy) / cam.fy, np.ones_like(u)], axis=-1)
    R, o = T_base_camera[:3, :3], T_base_camera[:3, 3]
    rays_b = rays_c @ R.T                     # per unit optical depth
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (table_z - o[2]) / rays_b[..., 2]
    z = np.where(z > 0, z, 0.0)
    bgr = np.full((H, W, 3), 150, np.uint8)
    if box is not None:
        bx, by, hx, hy, h = box
        with np.errstate(divide="ignore", invalid="ignore"):
            zt = (table_z + h - o[2]) / rays_b[..., 2]
        p = o + rays_b * zt[..., None]
        on_top = (zt > 0) & (np.abs(p[..., 0] - bx) <= hx) & (np.abs(p[..., 1] - by) <= hy)
        z = np.where(on_top, zt, z)
        bgr[on_top] = (30, 30, 200)
    cam.depth_aligned = np.round(z / cam.depth_scale).astype(np.uint16)
    # The raw depth imager sees the scene from 15 mm to the side: shifted by a few pixels.
    cam.depth_raw = np.roll(cam.depth_aligned, 12, axis=1)
    cam.bgr = bgr
