"""Intel RealSense (D435i in the paper) as a `graspfill.interfaces.Camera`, over pyrealsense2.

Depth is aligned to the colour stream (`rs.align`), so one set of intrinsics — the colour stream's, read from its
stream profile — describes both images. Raw z16 depth times the sensor's depth scale gives metres; 0 stays 0 and
marks an invalid pixel. 848x480 is the D435i's best depth resolution. The lens distortion of the colour stream
(Brown-Conrady, near zero on a D435i) is ignored, as the rest of the pipeline uses a pinhole model.

Frames come from a `FrameSource`: a camera or a recording through `rs.pipeline` (`PipelineSource`), or the
library's software device fed by the simulator (`rs_software.SoftwareD435`); what follows is the same library
code for all of them.
"""

from __future__ import annotations

import time
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from graspfill.errors import HardwareError
from graspfill.frames import Intrinsics
from graspfill.hardware._extra import require
from graspfill.interfaces import RGBDFrame, Robot

STREAMS = frozenset({"depth", "color"})


def intrinsics_from_profile(rs_intrinsics: Any) -> Intrinsics:
    """`rs.intrinsics` (fx, fy, ppx, ppy, width, height) to the project's Intrinsics."""
    return Intrinsics(
        fx=float(rs_intrinsics.fx),
        fy=float(rs_intrinsics.fy),
        cx=float(rs_intrinsics.ppx),
        cy=float(rs_intrinsics.ppy),
        width=int(rs_intrinsics.width),
        height=int(rs_intrinsics.height),
    )


def depth_to_metres(raw: NDArray[Any], depth_scale: float, max_depth: float | None = None) -> NDArray[np.float32]:
    """z16 depth units to float32 metres; 0 (no return) stays 0, and so does anything beyond `max_depth`."""
    if raw.ndim != 2:
        raise HardwareError(f"RealSense depth frame must be 2-D, got shape {raw.shape}")
    if not depth_scale > 0:
        raise HardwareError(f"RealSense depth scale must be positive, got {depth_scale}")
    depth = raw.astype(np.float32) * np.float32(depth_scale)
    if max_depth is not None:
        depth[depth > max_depth] = 0.0
    return depth


def color_to_rgb(data: NDArray[np.uint8], fmt: str) -> NDArray[np.uint8]:
    """A colour frame as (H, W, 3) RGB uint8 whatever the stream format (rgb8 or bgr8)."""
    if data.ndim != 3 or data.shape[2] != 3:
        raise HardwareError(f"RealSense colour frame must be (H, W, 3), got shape {data.shape}")
    if fmt == "bgr8":
        return np.ascontiguousarray(data[:, :, ::-1])
    if fmt == "rgb8":
        return np.ascontiguousarray(data)
    raise HardwareError(f"unsupported RealSense colour format {fmt!r} (use rgb8 or bgr8)")


class FrameSource(Protocol):
    def start(self) -> tuple[float, Any, set[str]]:
        """Start streaming; returns (depth scale in m per count, colour `rs.intrinsics` or None, stream names)."""
        ...

    def wait_for_frames(self, timeout_ms: int) -> Any: ...

    def stop(self) -> None: ...


class PipelineSource:
    """A camera (the first, or `serial`) or a recording (`playback`, as `rs.recorder` writes it) through
    `rs.pipeline`, depth z16 and colour rgb8 at `width` x `height` @ `fps`."""

    def __init__(
        self,
        rs: Any,
        width: int,
        height: int,
        fps: int,
        serial: str | None = None,
        playback: Path | None = None,
    ) -> None:
        self._rs, self.size = rs, (width, height, fps)
        self._context = rs.context()
        self._pipeline = rs.pipeline(self._context)
        self._config = rs.config()
        if playback is not None:
            if not Path(playback).is_file():
                raise HardwareError(f"RealSense recording {playback} not found")
            self._config.enable_device_from_file(str(playback), repeat_playback=False)
        elif serial:
            self._config.enable_device(serial)
        self._config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        self._config.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        self.playback = playback

    def start(self) -> tuple[float, Any, set[str]]:
        rs = self._rs
        if self.playback is None and len(self._context.query_devices()) == 0:
            raise RuntimeError("No device connected")  # at once: the pipeline would wait 15 s for one
        profile = self._pipeline.start(self._config)
        if self.playback is not None:
            profile.get_device().as_playback().set_real_time(False)  # every recorded frame, none dropped
        depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        names = {str(s.stream_type()).split(".")[-1] for s in profile.get_streams()}
        color = profile.get_stream(rs.stream.color) if "color" in names else None
        intr = color.as_video_stream_profile().get_intrinsics() if color else None
        return depth_scale, intr, names

    def wait_for_frames(self, timeout_ms: int) -> Any:
        return self._pipeline.wait_for_frames(timeout_ms)

    def stop(self) -> None:
        self._pipeline.stop()


class RealSenseCamera:
    """A RealSense on the wrist. Implements `graspfill.interfaces.Camera`.

    Arguments:
    - `robot`: the arm carrying the camera; its `tool_pose()` right after a frame arrives is the frame's
      `T_base_tool` (None: identity, for a camera used off the arm).
    - `width`, `height`, `fps`: of both streams (848x480 at 30 fps by default).
    - `serial`: pick one camera when several are plugged in; `playback`: read a recording instead.
    - `source`: any other frame source (the simulator's software device); overrides the three above.
    - `max_depth`: depth beyond this many metres is marked invalid (0); None keeps everything.
    - `timeout`: seconds to wait for a frame; `warmup_frames`: dropped after start, while auto-exposure settles.
    """

    def __init__(
        self,
        robot: Robot | None = None,
        *,
        width: int = 848,
        height: int = 480,
        fps: int = 30,
        serial: str | None = None,
        playback: Path | None = None,
        source: FrameSource | None = None,
        max_depth: float | None = 3.0,
        timeout: float = 2.0,
        warmup_frames: int = 15,
        rs_module: ModuleType | Any | None = None,
    ) -> None:
        rs = rs_module if rs_module is not None else require("pyrealsense2", "pyrealsense2")
        self.robot = robot
        self.max_depth = max_depth
        self.timeout_ms = int(timeout * 1000)
        self._source = source or PipelineSource(rs, width, height, fps, serial, playback)
        if playback is not None:
            which, hint = f"RealSense recording {playback}", "does it hold depth and colour at this size?"
        else:
            which = f"RealSense camera {serial}" if serial else "a RealSense camera"
            hint = "is it plugged into a USB 3 port and not used by another program?"
        try:
            self.depth_scale, color_intrinsics, streams = self._source.start()
        except RuntimeError as exc:
            raise HardwareError(f"cannot start {which} at {width}x{height}@{fps} ({exc}); {hint}") from None
        self.streams = frozenset(streams)
        """The streams running: `depth` and `color`, or a HardwareError here."""
        if self.streams != STREAMS or color_intrinsics is None:
            self._source.stop()
            missing = ", ".join(sorted(STREAMS - self.streams)) or "colour intrinsics"
            raise HardwareError(f"{which} has no {missing} stream (it gave {sorted(self.streams)}); need both")
        self._intrinsics = intrinsics_from_profile(color_intrinsics)
        self._align = rs.align(rs.stream.color)
        for _ in range(warmup_frames):
            self._source.wait_for_frames(self.timeout_ms)

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def capture(self) -> RGBDFrame:
        try:
            frames = self._source.wait_for_frames(self.timeout_ms)
        except RuntimeError as exc:
            raise HardwareError(f"RealSense gave no frame within {self.timeout_ms} ms ({exc})") from None
        # Read the pose as close to the exposure as possible: the arm should be at rest anyway.
        T_base_tool = self.robot.tool_pose() if self.robot is not None else np.eye(4)
        aligned = self._align.process(frames)
        depth_frame, color_frame = aligned.get_depth_frame(), aligned.get_color_frame()
        if not depth_frame or not color_frame:
            raise HardwareError("RealSense frame set is missing its depth or colour frame")
        depth = depth_to_metres(np.asanyarray(depth_frame.get_data()), self.depth_scale, self.max_depth)
        rgb = color_to_rgb(np.asanyarray(color_frame.get_data()), "rgb8")
        stamp = float(frames.get_timestamp()) / 1000.0 if hasattr(frames, "get_timestamp") else time.time()
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=self._intrinsics, T_base_tool=T_base_tool, timestamp=stamp)

    def close(self) -> None:
        self._source.stop()

    def __enter__(self) -> RealSenseCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
