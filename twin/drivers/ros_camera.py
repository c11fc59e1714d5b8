"""The D435 through Intel's ``realsense2_camera`` ROS node (or the twin emulator serving the
same topics): colour, depth aligned to colour, and the colour camera_info.

Frames are the same ``twin.camera.RGBDFrame`` as the other cameras: RGB uint8, depth float32
metres (0 = invalid), the intrinsics of the setup's file (checked against camera_info) and
``T_base_camera`` from the hand-eye calibration file.
"""
from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass

import numpy as np

from twin import validation
from twin.camera import RGBDFrame
from twin.config import Intrinsics, SetupConfig
from twin.drivers.realsense import CameraError


@dataclass(frozen=True)
class RosCameraOptions:
    """The ``camera`` section's options for ``type: ros`` (topic names as realsense2_camera's)."""

    color_topic: str = "/camera/color/image_raw"                        # rgb8 or bgr8
    depth_topic: str = "/camera/aligned_depth_to_color/image_raw"       # 16UC1 mm (or 32FC1 m), 0 = invalid
    info_topic: str = "/camera/color/camera_info"
    timeout: float = 5.0              # s, wait for a frame pair (and camera_info on start)
    max_skew: float = 0.05            # s, largest stamp difference between colour and depth of a pair
    intrinsics_tolerance: float = 2.0  # px, camera_info's fx, fy, cx, cy may differ this much from the file

    @classmethod
    def from_mapping(cls, d, where: str) -> "RosCameraOptions":
        """Raises: ConfigError: an unknown or mistyped option."""
        numbers = [f.name for f in dataclasses.fields(cls) if not f.name.endswith("_topic")]
        return validation.from_mapping(cls, d, where, owner="a ros camera", positive=numbers)


def image_array(msg, what: str) -> np.ndarray:
    """A sensor_msgs/Image as an array: (H, W, 3) uint8 RGB for rgb8/bgr8; (H, W) float32 metres
    for 16UC1 (mm) and 32FC1 (m).

    Raises:
        CameraError: another encoding, or a buffer that does not match its size.
    """
    h, w, step, enc = int(msg.height), int(msg.width), int(msg.step), msg.encoding
    kinds = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "16UC1": (np.uint16, 1), "mono16": (np.uint16, 1),
             "32FC1": (np.float32, 1)}
    if enc not in kinds:
        raise CameraError(f"{what}: encoding {enc!r} is not supported (expected one of {sorted(kinds)})")
    dtype, ch = kinds[enc]
    dtype = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    row = w * ch * dtype.itemsize
    data = msg.data if isinstance(msg.data, (bytes, bytearray)) else bytes(msg.data)
    if step < row or len(data) < step * h:
        raise CameraError(f"{what}: {len(data)} bytes do not hold a {w}x{h} {enc} image with step {step}")
    rows = np.frombuffer(data, np.uint8, count=step * h).reshape(h, step)[:, :row]
    img = np.ascontiguousarray(rows).view(dtype).reshape((h, w, ch) if ch > 1 else (h, w))
    if enc == "bgr8":
        return np.ascontiguousarray(img[..., ::-1])
    if enc == "rgb8":
        return img.copy()
    if enc == "32FC1":
        return np.nan_to_num(img.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    return img.astype(np.float32) * np.float32(0.001)


class RosCamera:
    """Colour and aligned depth from ROS topics (``RosCameraOptions``).

    Args:
        T_base_camera: pose of the colour optical frame in the robot base (4x4, m).
        intrinsics: the setup's colour intrinsics; camera_info must agree with them.
        options: ``RosCameraOptions``.
        node_name: the ROS node to join (one per process: shared with the driver's).
        master_timeout: s to wait for the master.
    """

    def __init__(self, T_base_camera: np.ndarray, intrinsics: Intrinsics, options: RosCameraOptions | None = None,
                 node_name: str = "baxter_grasp_twin", master_timeout: float = 3.0):
        self.T_base_camera = np.asarray(T_base_camera, dtype=float)
        self.intrinsics = intrinsics
        self.options = options or RosCameraOptions()
        self.node_name = node_name
        self.master_timeout = master_timeout
        self._subs: list = []
        self._cond = threading.Condition()
        self._color = None
        self._depth = None

    @classmethod
    def from_setup(cls, setup: SetupConfig, node_name: str = "baxter_grasp_twin",
                   master_timeout: float = 3.0) -> "RosCamera":
        """Build from ``setup.camera`` (options: ``RosCameraOptions``).

        Raises:
            ConfigError: an unknown or mistyped option.
        """
        opts = RosCameraOptions.from_mapping(setup.camera.options, f"{setup.source}: camera")
        intr, _ = setup.intrinsics()
        return cls(setup.extrinsics().matrix, intr, opts, node_name, master_timeout)

    @property
    def is_started(self) -> bool:
        return bool(self._subs)

    def start(self) -> None:
        """Join the master, check camera_info against the intrinsics, subscribe to the images.

        Raises:
            RosNotInstalledError, RosMasterError, RosTopicError: ROS missing or the topic silent.
            CameraError: camera_info disagrees with the setup's intrinsics.
        """
        if self._subs:
            return
        from twin.ros import RosError, import_ros
        from twin.ros.node import first_message, init_node

        ros = import_ros()
        o = self.options
        init_node(self.node_name, self.master_timeout)
        try:
            info = first_message(o.info_topic, ros.sensor_msgs.CameraInfo, o.timeout)
            for topic in (o.color_topic, o.depth_topic):
                first_message(topic, ros.sensor_msgs.Image, o.timeout)
        except RosError as exc:
            raise CameraError(f"the ROS camera: {exc}") from None
        self._check_info(info)
        Image = ros.sensor_msgs.Image
        self._subs = [ros.rospy.Subscriber(o.color_topic, Image, self._keep, callback_args="color", queue_size=2,
                                           buff_size=2 ** 24),
                      ros.rospy.Subscriber(o.depth_topic, Image, self._keep, callback_args="depth", queue_size=2,
                                           buff_size=2 ** 24)]

    def _check_info(self, info) -> None:
        i, o = self.intrinsics, self.options
        if (int(info.width), int(info.height)) != (i.width, i.height):
            raise CameraError(f"{o.info_topic} says {info.width}x{info.height}, but the intrinsics file holds "
                              f"{i.width}x{i.height}: stream at that size or calibrate at this one")
        K = [float(v) for v in info.K]
        got = {"fx": K[0], "fy": K[4], "cx": K[2], "cy": K[5]}
        for k, v in got.items():
            want = getattr(i, k)
            if abs(v - want) > o.intrinsics_tolerance:
                raise CameraError(f"{o.info_topic} says {k} {v:.2f} px, but the intrinsics file holds {want:.2f} px "
                                  f"(tolerance {o.intrinsics_tolerance:g} px): is it the same camera and stream?")

    def _keep(self, msg, which: str) -> None:
        with self._cond:
            if which == "color":
                self._color = msg
            else:
                self._depth = msg
            self._cond.notify_all()

    def stop(self) -> None:
        """Unsubscribe.  Safe to call twice."""
        for s in self._subs:
            s.unregister()
        self._subs = []
        with self._cond:
            self._color = self._depth = None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def capture(self) -> RGBDFrame:
        """The next colour and depth images received after the call whose stamps are within
        ``max_skew`` of each other.

        Returns:
            ``RGBDFrame``: rgb (H, W, 3) uint8; depth (H, W) float32 m, 0 = invalid; the setup's
            intrinsics; ``T_base_camera``; timestamp (s, the colour image's header stamp).

        Raises:
            CameraError: not started, no pair within ``timeout``, or images of the wrong size.
        """
        if not self._subs:
            raise CameraError("the ROS camera is not started: call start() (or connect the driver)")
        o = self.options
        with self._cond:
            self._color = self._depth = None
            deadline = time.monotonic() + o.timeout
            while True:
                c, d = self._color, self._depth
                if c is not None and d is not None:
                    if abs(c.header.stamp.to_sec() - d.header.stamp.to_sec()) <= o.max_skew:
                        break
                    if c.header.stamp < d.header.stamp:
                        self._color = None
                    else:
                        self._depth = None
                left = deadline - time.monotonic()
                if left <= 0:
                    raise CameraError(f"no colour/depth pair on {o.color_topic} and {o.depth_topic} within "
                                      f"{o.timeout:g} s (stamps within {o.max_skew:g} s)")
                self._cond.wait(left)
        rgb = image_array(c, o.color_topic)
        depth = image_array(d, o.depth_topic)
        i = self.intrinsics
        if rgb.shape != (i.height, i.width, 3) or depth.shape != (i.height, i.width):
            raise CameraError(f"frame sizes colour {rgb.shape} / depth {depth.shape} do not match the "
                              f"{i.width}x{i.height} intrinsics")
        depth[(depth < i.depth_min) | (depth > i.depth_max)] = 0.0
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=i, T_base_camera=self.T_base_camera.copy(),
                         timestamp=c.header.stamp.to_sec(),
                         metadata={"color_topic": o.color_topic, "depth_topic": o.depth_topic})
