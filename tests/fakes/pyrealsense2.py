"""Fake ``pyrealsense2``: pipeline, config, align and frames over the FakeHardware's camera.

Depth frames out of ``wait_for_frames`` are in the depth imager's geometry (``depth_raw``);
only ``align(stream.color).process`` gives the colour-registered depth (``depth_aligned``), so a
driver that forgets to align gets visibly wrong depth.  Every call is recorded.
"""
from __future__ import annotations

import types

HW = None    # the FakeHardware, set by fakes.install

stream = types.SimpleNamespace(depth="stream.depth", color="stream.color", infrared="stream.infrared")
format = types.SimpleNamespace(z16="format.z16", bgr8="format.bgr8", rgb8="format.rgb8")


class config:
    def __init__(self):
        self.device = None
        self.streams = []
        HW.log.record("rs.config", "__init__")

    def enable_device(self, serial):
        HW.log.record("rs.config", "enable_device", serial)
        self.device = serial

    def enable_stream(self, stream_type, width, height, fmt, fps):
        HW.log.record("rs.config", "enable_stream", stream_type, width, height, fmt, fps)
        self.streams.append((stream_type, width, height, fmt, fps))


class _Intrinsics:
    def __init__(self, cam):
        self.width, self.height = cam.width, cam.height
        self.fx, self.fy, self.ppx, self.ppy = cam.fx, cam.fy, cam.ppx, cam.ppy
        self.coeffs = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.model = "distortion.brown_conrady"


class _VideoProfile:
    def __init__(self, kind):
        self.kind = kind

    def as_video_stream_profile(self):
        return self

    def get_intrinsics(self):
        HW.log.record("rs.profile", "get_intrinsics", self.kind)
        return _Intrinsics(HW.camera)


class _Sensor:
    def get_depth_scale(self):
        HW.log.record("rs.sensor", "get_depth_scale")
        return HW.camera.depth_scale


class _Device:
    def first_depth_sensor(self):
        return _Sensor()


class _Profile:
    def get_device(self):
        return _Device()

    def get_stream(self, kind):
        return _VideoProfile(kind)


class _Frame:
    def __init__(self, data):
        self.data = data

    def __bool__(self):
        return self.data is not None

    def get_data(self):
        return self.data


class _Frameset:
    def __init__(self, depth, color, number):
        self.depth, self.color, self.number = depth, color, number

    def get_depth_frame(self):
        return _Frame(self.depth)

    def get_color_frame(self):
        return _Frame(self.color)

    def get_timestamp(self):
        return 1e3 * HW.clock()     # ms, as the device reports

    def get_frame_number(self):
        return self.number


class pipeline:
    def __init__(self):
        self.started = False
        HW.log.record("rs.pipeline", "__init__")

    def start(self, cfg):
        HW.log.record("rs.pipeline", "start", cfg)
        cam = HW.camera
        if cam.fail_start or not cam.serials:
            raise RuntimeError("No device connected")
        if cfg.device is not None and cfg.device not in cam.serials:
            raise RuntimeError(f"No device with serial {cfg.device}")
        for s, w, h, fmt, fps in cfg.streams:
            if (w, h) != (cam.width, cam.height):
                raise RuntimeError(f"Couldn't resolve requests ({w}x{h})")
        self.started = True
        return _Profile()

    def wait_for_frames(self, timeout_ms=5000):
        HW.log.record("rs.pipeline", "wait_for_frames", timeout_ms)
        if not self.started:
            raise RuntimeError("wait_for_frames cannot be called before start()")
        cam = HW.camera
        cam.frames_served += 1
        return _Frameset(cam.depth_raw, cam.bgr, cam.frames_served)

    def stop(self):
        HW.log.record("rs.pipeline", "stop")
        self.started = False


class align:
    def __init__(self, to):
        HW.log.record("rs.align", "__init__", to)
        self.to = to

    def process(self, frames):
        HW.log.record("rs.align", "process", self.to)
        depth = HW.camera.depth_aligned if self.to == stream.color else frames.depth
        return _Frameset(depth, frames.color, frames.number)
