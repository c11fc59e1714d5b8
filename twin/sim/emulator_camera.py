"""The torso D435 of the emulated Baxter, published as Intel's ``realsense2_camera`` node does.

PyBullet renders while holding the GIL (~0.1-0.8 s a frame), which would stall the robot's
100 Hz topics, so the camera runs in a process of its own: a render-only copy of the twin that
the emulator's physics loop sends snapshots (joint angles, object poses) when asked.  A frame
is rendered only while someone subscribes, at most ``fps`` times a second, and only when the
scene moved since the last one (otherwise the last frame goes out again with a new stamp).

Topics: ``/camera/color/image_raw`` (rgb8), ``/camera/aligned_depth_to_color/image_raw``
(16UC1, millimetres, 0 = no depth) and their ``camera_info``, in the frame
``camera_color_optical_frame``; the depth is aligned to the colour stream, so both share the
colour intrinsics.
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass

import numpy as np

from twin.config import SetupConfig

log = logging.getLogger(__name__)

COLOR_TOPIC = "/camera/color/image_raw"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
COLOR_INFO_TOPIC = "/camera/color/camera_info"
DEPTH_INFO_TOPIC = "/camera/aligned_depth_to_color/camera_info"
OPTICAL_FRAME = "camera_color_optical_frame"


@dataclass
class Snapshot:
    """What the camera needs of the scene: ``stamp`` (s, wall clock), joint angles by name
    (rad, m), objects by name: (spec, position (3,) m, quaternion xyzw) in the world frame, and
    ``placement``, which counts the times the table was set."""

    stamp: float
    joints: dict
    objects: dict
    placement: int = 0


def snapshot_of(world, stamp: float, placement: int = 0) -> Snapshot:
    """The scene of ``world`` now (``placement``: how often the table has been set)."""
    q, _ = world.joint_states(world.movable_joints)
    objs = {}
    for name, o in world.objects.items():
        pos, quat = world.client.getBasePositionAndOrientation(o.body)
        objs[name] = (o.spec, tuple(pos), tuple(quat))
    return Snapshot(stamp, dict(zip(world.movable_joints, map(float, q))), objs, placement)


def _moved(a: Snapshot | None, b: Snapshot, tol: float = 1e-4) -> bool:
    if a is None or set(a.objects) != set(b.objects):
        return True
    if max(abs(a.joints[k] - v) for k, v in b.joints.items()) > tol:
        return True
    return any(np.max(np.abs(np.subtract(a.objects[k][1] + a.objects[k][2], v[1] + v[2]))) > tol
               for k, v in b.objects.items())


#: Renders in a row the camera may discard because the robot moved meanwhile; then it publishes
#: the last one anyway, so a scene in motion still streams.
MAX_DISCARDED = 3


def _outdated(rendered: Snapshot, now: Snapshot, discarded: int) -> bool:
    """Whether a frame rendered from ``rendered`` would mislead about the scene ``now``: the
    table was set anew since (always), or the scene moved (up to ``MAX_DISCARDED`` times in a row)."""
    if rendered.placement != now.placement or set(rendered.objects) != set(now.objects):
        return True
    return discarded < MAX_DISCARDED and _moved(rendered, now, tol=1e-3)


class CameraProcess:
    """The camera's process, started before the emulator's own node (``spawn``: no rospy state
    is inherited).  ``serve(world, stamp)`` answers its requests for snapshots; ``close`` ends it.

    Args:
        setup_path: the twin's setup file (robot, scene, camera calibration).
        fps: most frames rendered per second.
        noise: add the D435 depth noise of the calibration file.
        seed: seed of the noise.
    """

    def __init__(self, setup_path: str, fps: float = 2.0, noise: bool = True, seed: int = 0):
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_camera_main, args=(child, setup_path, fps, noise, seed),
                                name="emulated-d435", daemon=True)
        self.proc.start()
        child.close()

    def serve(self, world, stamp: float, placement: int) -> None:
        """Send a snapshot if the camera asked for one (never blocks)."""
        try:
            while self._conn.poll():
                self._conn.recv()
                self._conn.send(snapshot_of(world, stamp, placement))
        except (EOFError, OSError, BrokenPipeError):
            pass

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.proc.join(5.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(2.0)


def _camera_main(conn, setup_path: str, fps: float, noise: bool, seed: int) -> None:  # pragma: no cover - child
    from twin.ros import import_ros
    from twin.sim.driver import camera_for_setup
    from twin.sim.world import World

    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the emulator ends this process when it ends
    # Rendering takes a core; the robot's topics and the driver under test come first.
    os.nice(10)
    ros = import_ros()
    rospy, Image, CameraInfo = ros.rospy, ros.sensor_msgs.Image, ros.sensor_msgs.CameraInfo
    setup = SetupConfig.from_yaml(setup_path)
    world = World(setup.robot, setup.scene)
    # the twin's camera as its driver has it (housing, links out of view, the robotless picture)
    cam = camera_for_setup(setup, world, noise=noise, rng=np.random.default_rng(seed))
    intr = cam.intrinsics
    noisy = noise and cam.noise.params.enabled
    rospy.init_node("realsense2_camera", anonymous=True, disable_signals=True)
    pubs = {t: rospy.Publisher(t, Image, queue_size=1) for t in (COLOR_TOPIC, DEPTH_TOPIC)}
    infos = {t: rospy.Publisher(t, CameraInfo, queue_size=1, latch=True) for t in (COLOR_INFO_TOPIC, DEPTH_INFO_TOPIC)}
    info = CameraInfo(width=intr.width, height=intr.height, distortion_model="plumb_bob", D=[0.0] * 5,
                      K=[intr.fx, 0, intr.cx, 0, intr.fy, intr.cy, 0, 0, 1], R=[1, 0, 0, 0, 1, 0, 0, 0, 1],
                      P=[intr.fx, 0, intr.cx, 0, 0, intr.fy, intr.cy, 0, 0, 0, 1, 0])
    info.header.frame_id = OPTICAL_FRAME
    last, frame, seq, discarded = None, None, 0, 0
    period = 1.0 / fps

    def snapshot():
        conn.send("snapshot")
        return conn.recv()

    while not rospy.is_shutdown():
        t0 = time.monotonic()
        try:
            if not any(p.get_num_connections() for p in list(pubs.values()) + list(infos.values())):
                if conn.poll() and conn.recv() is None:
                    break
                time.sleep(0.05)
                continue
            snap = snapshot()
            if snap is None:
                break
            if _moved(last, snap):
                _apply(world, snap)
                rendered = cam.render(noise=noisy)
                fresh = snapshot()
                if fresh is None:
                    break
                if _outdated(snap, fresh, discarded):
                    # The scene changed during the render: a consumer that asks for the next
                    # frame must not get one of the scene before (the object not yet placed).
                    discarded += 1
                    last = None
                    continue
                discarded = 0
                depth_mm = np.round(rendered.depth * 1000.0)
                depth_mm[~np.isfinite(depth_mm) | (depth_mm < 0)] = 0
                frame = (rendered.rgb, np.clip(depth_mm, 0, 65535).astype(np.uint16))
                last = snap
        except (EOFError, OSError):
            break                       # the emulator has gone
        stamp = rospy.Time.from_sec(snap.stamp)
        seq += 1
        rgb, depth = frame
        for topic, data, enc, bpp in ((COLOR_TOPIC, rgb, "rgb8", 3), (DEPTH_TOPIC, depth, "16UC1", 2)):
            msg = Image(height=intr.height, width=intr.width, encoding=enc, is_bigendian=0,
                        step=intr.width * bpp, data=np.ascontiguousarray(data).tobytes())
            msg.header.stamp, msg.header.frame_id, msg.header.seq = stamp, OPTICAL_FRAME, seq
            pubs[topic].publish(msg)
        info.header.stamp = stamp
        for p in infos.values():
            p.publish(info)
        time.sleep(max(period - (time.monotonic() - t0), 0.0))
    world.close()


def _apply(world, snap: Snapshot) -> None:
    """Pose the render-only twin as the snapshot says (kinematically)."""
    world.reset_joints(list(snap.joints), list(snap.joints.values()))
    for name in [n for n in world.objects if n not in snap.objects]:
        world.client.removeBody(world.objects.pop(name).body)
    for name, (spec, pos, quat) in snap.objects.items():
        if name not in world.objects:
            world.add_object(spec, (0.0, 0.0), 0.0, name=name)
        world.client.resetBasePositionAndOrientation(world.objects[name].body, list(pos), list(quat))
