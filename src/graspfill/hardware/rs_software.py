"""A RealSense D435i made of pyrealsense2's own `software_device`: colour and depth images from anywhere (the
simulated wrist camera, a file) enter the real library as z16 depth and rgb8 colour frames with their stream
profiles, intrinsics, depth units and depth-to-colour extrinsics, so that its syncer, alignment and depth scale
run on them exactly as on a camera's. It can also write what it emits to a recording (`rs.recorder`) that
`RealSenseCamera(playback=...)` plays back through a real pipeline.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill.errors import HardwareError
from graspfill.frames import Intrinsics
from graspfill.hardware._extra import require

Render = Callable[[], tuple[NDArray[np.uint8], NDArray[np.float32]]]
"""Returns one (rgb (H, W, 3) uint8, depth (H, W) float32 metres, 0 invalid) pair, depth aligned to colour."""

SERIAL = "SIM-D435I"


def _rs_intrinsics(rs: Any, k: Intrinsics) -> Any:
    out = rs.intrinsics()
    out.width, out.height = k.width, k.height
    out.fx, out.fy, out.ppx, out.ppy = k.fx, k.fy, k.cx, k.cy
    out.model, out.coeffs = rs.distortion.brown_conrady, [0.0] * 5
    return out


class SoftwareD435:
    """A software RealSense with a depth sensor (z16, `depth_units` m per count) and, unless `color=False`, a
    colour sensor (rgb8), both `intrinsics` (depth registered to colour: identity extrinsics). Each
    `wait_for_frames` renders one image pair, injects it, and returns the library's matched frameset.

    Implements the frame source `RealSenseCamera` reads (`start`, `wait_for_frames`, `stop`)."""

    def __init__(
        self,
        render: Render,
        intrinsics: Intrinsics,
        *,
        fps: int = 30,
        depth_units: float = 0.001,
        color: bool = True,
        record_to: Path | None = None,
        rs_module: Any = None,
    ) -> None:
        rs = rs_module if rs_module is not None else require("pyrealsense2", "pyrealsense2")
        self._rs, self.render, self.intrinsics, self.depth_units = rs, render, intrinsics, depth_units
        self.fps = fps
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.name, "Intel RealSense D435I (software)")
        self.device.register_info(rs.camera_info.serial_number, SERIAL)
        k = _rs_intrinsics(rs, intrinsics)
        self._sensors: list[tuple[Any, Any, int]] = []  # (sensor, profile, bytes per pixel)
        depth = self.device.add_sensor("Stereo Module")
        self._depth_profile = depth.add_video_stream(self._stream(rs.stream.depth, rs.format.z16, 2, 0, k, fps))
        depth.add_read_only_option(rs.option.depth_units, depth_units)
        self._sensors.append((depth, self._depth_profile, 2))
        self._depth_sensor = depth
        if color:
            rgb = self.device.add_sensor("RGB Camera")
            profile = rgb.add_video_stream(self._stream(rs.stream.color, rs.format.rgb8, 3, 1, k, fps))
            extrinsics = rs.extrinsics()
            extrinsics.rotation, extrinsics.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
            self._depth_profile.register_extrinsics_to(profile, extrinsics)
            self._sensors.append((rgb, profile, 3))
        self.device.create_matcher(rs.matchers.default)
        self._recorder = rs.recorder(str(record_to), self.device) if record_to is not None else None
        self._syncer = rs.syncer()
        self._frame = 0
        self._keep: list[np.ndarray] = []
        self._started = False

    def _stream(self, kind: Any, fmt: Any, bpp: int, uid: int, k: Any, fps: int) -> Any:
        s = self._rs.video_stream()
        s.type, s.fmt, s.bpp, s.index, s.uid = kind, fmt, bpp, 0, uid
        s.width, s.height, s.fps, s.intrinsics = k.width, k.height, fps, k
        return s

    # ----- the frame source RealSenseCamera reads -----
    def start(self) -> tuple[float, Any, set[str]]:
        """Open and start the sensors; returns (depth scale, colour intrinsics or None, stream names)."""
        for sensor, profile, _ in self._sensors:
            sensor.open(profile)
            sensor.start(self._syncer)
        self._started = True
        names = {str(p.stream_type()).split(".")[-1] for _, p, _ in self._sensors}
        color = [p for _, p, _ in self._sensors if p.stream_type() == self._rs.stream.color]
        intr = color[0].as_video_stream_profile().get_intrinsics() if color else None
        return float(self._depth_sensor.get_option(self._rs.option.depth_units)), intr, names

    def wait_for_frames(self, timeout_ms: int) -> Any:
        """Render, inject and return the matched frameset (the syncer keeps back the very first depth frame
        while it learns the streams, so the first call may inject twice)."""
        rgb, depth = self.render()
        raw = np.clip(np.round(np.asarray(depth, dtype=np.float64) / self.depth_units), 0, 65535).astype(np.uint16)
        deadline = time.monotonic() + timeout_ms / 1000.0
        while time.monotonic() < deadline:
            self._inject(np.ascontiguousarray(rgb, dtype=np.uint8), raw)
            ok, frames = self._syncer.try_wait_for_frames(max(1, int(min(200, timeout_ms))))
            if ok and frames.size() == len(self._sensors):
                return frames
        raise RuntimeError(f"software RealSense: no complete frameset within {timeout_ms} ms")

    def _inject(self, rgb: np.ndarray, raw: np.ndarray) -> None:
        rs = self._rs
        stamp = self._frame * 1000.0 / self.fps
        self._keep = [raw, rgb]  # the frames point into these until the next injection
        for sensor, profile, bpp in self._sensors:
            data = raw if bpp == 2 else rgb
            f = rs.software_video_frame()
            f.pixels, f.bpp, f.stride = data, bpp, data.shape[1] * bpp
            f.timestamp, f.domain, f.frame_number = stamp, rs.timestamp_domain.hardware_clock, self._frame
            f.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(f)
        self._frame += 1

    def stop(self) -> None:
        if not self._started:
            return
        self._started = False
        for sensor, _, _ in self._sensors:
            sensor.stop()
            sensor.close()
        self._recorder = None  # closes the recording file


def record(path: Path, render: Render, intrinsics: Intrinsics, frames: int, **kwargs: Any) -> Path:
    """Write `frames` framesets from `render` to a RealSense recording at `path` (for playback tests and
    offline replays)."""
    cam = SoftwareD435(render, intrinsics, record_to=path, **kwargs)
    try:
        cam.start()
        for _ in range(frames):
            cam.wait_for_frames(2000)
    except RuntimeError as exc:
        raise HardwareError(f"could not record software RealSense frames to {path} ({exc})") from None
    finally:
        cam.stop()
    return path
