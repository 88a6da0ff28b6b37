"""The run log's channels, written to `run.mcap` and, with a live port, served over the Foxglove WebSocket protocol.

One foxglove-sdk `Context` per run binds the channels to both sinks, so the file and the live view carry the same
messages. Every message is logged at robot time (`Robot.elapsed()`: simulated time in the cell, the host's clock
since the robot connected on hardware), the same value as the message's own timestamp.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import (
    CameraCalibrationChannel,
    CompressedImageChannel,
    FrameTransformsChannel,
    ImageAnnotationsChannel,
    JointStatesChannel,
    LogChannel,
    RawImageChannel,
)
from foxglove.mcap import MCAPWriteOptions
from foxglove.messages import FrameTransforms, JointState, JointStates, Log, LogLevel
from numpy.typing import NDArray

from graspfill.errors import ConfigError
from graspfill.frames import Intrinsics, Matrix4
from graspfill.runlog import convert

LOG_FILE = "run.mcap"
UR_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
"""The UR's joint names, as its URDF (and ROS) has them."""

GRIPPER_SCHEMA = {
    "title": "graspfill.Gripper",
    "type": "object",
    "properties": {
        "width_m": {"type": "number", "description": "opening between the pads"},
        "object_detected": {"type": "boolean"},
        "moving": {"type": "boolean"},
        "force_n": {"type": ["number", "null"], "description": "grip force commanded (0 open; null: unknown)"},
    },
}
SAFETY_SCHEMA = {
    "title": "graspfill.Safety",
    "type": "object",
    "properties": {
        "mode": {"type": "string", "description": "the robot's safety mode (NORMAL, PROTECTIVE_STOP, ...)"},
        "protective_stop": {"type": "boolean"},
    },
}

TOPICS: dict[str, str] = {
    "/wrist/image": "foxglove.CompressedImage",
    "/wrist/calibration": "foxglove.CameraCalibration",
    "/wrist/depth": "foxglove.RawImage",
    "/wrist/annotations": "foxglove.ImageAnnotations",
    "/overview/image": "foxglove.CompressedImage",
    "/overview/calibration": "foxglove.CameraCalibration",
    "/tf": "foxglove.FrameTransforms",
    "/joint_states": "foxglove.JointStates",
    "/gripper": "graspfill.Gripper",
    "/safety": "graspfill.Safety",
    "/events": "foxglove.Log",
}
"""Every channel of a run log with its schema (the overview camera's only where the cell has one: simulated)."""

LEVELS = {"debug": LogLevel.Debug, "info": LogLevel.Info, "warning": LogLevel.Warning, "error": LogLevel.Error}


@dataclass(frozen=True)
class Live:
    """Where the live view listens: loopback by default; port 0 takes a free one."""

    port: int = 8765
    host: str = "127.0.0.1"

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"live port must be 0-65535, got {self.port}")
        if self.host not in ("127.0.0.1", "localhost", "::1"):
            raise ConfigError(f"the live view serves loopback only (it has no authentication), got {self.host!r}")


class RunLog:
    """The channels of one run, written to `path` (None: no file) and served live when `live` is given."""

    def __init__(self, path: Path | None, live: Live | None = None) -> None:
        if path is None and live is None:
            raise ConfigError("a run log needs a file, a live view or both")
        self.context = ctx = foxglove.Context()  # kept: the channels close when their context goes
        self.path = None if path is None else Path(path)
        self._writer = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # zstd without worker threads of its own: none competing with the drivers' threads (the UR watchdog).
            options = MCAPWriteOptions(compression_threads=0)
            self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=ctx, writer_options=options)
        self.server = None
        if live is not None:
            try:
                self.server = foxglove.start_server(name="graspfill", host=live.host, port=live.port, context=ctx)
            except RuntimeError as exc:  # the SDK's FoxgloveError: the port is taken, most often
                if self._writer is not None:
                    self._writer.close()
                raise ConfigError(f"the live view cannot listen on {live.host}:{live.port} ({exc}): pick another "
                                  "--live-port, or 0 for any free one") from None  # fmt: skip
        self._images = {cam: CompressedImageChannel(f"/{cam}/image", context=ctx) for cam in ("wrist", "overview")}
        self._calibrations = {
            cam: CameraCalibrationChannel(f"/{cam}/calibration", context=ctx) for cam in ("wrist", "overview")
        }
        self._depth = RawImageChannel("/wrist/depth", context=ctx)
        self._annotations = ImageAnnotationsChannel("/wrist/annotations", context=ctx)
        self._tf = FrameTransformsChannel("/tf", context=ctx)
        self._joints = JointStatesChannel("/joint_states", context=ctx)
        self._gripper = foxglove.Channel("/gripper", schema=GRIPPER_SCHEMA, context=ctx)
        self._safety = foxglove.Channel("/safety", schema=SAFETY_SCHEMA, context=ctx)
        self._events = LogChannel("/events", context=ctx)
        self.closed = False

    @property
    def live_port(self) -> int | None:
        return None if self.server is None else self.server.port

    def image(self, camera: str, rgb: NDArray[np.uint8], intrinsics: Intrinsics, t: float) -> None:
        """A colour image of `camera` ("wrist" or "overview") with its calibration, both in the frame `camera`."""
        self._images[camera].log(convert.compressed_image(rgb, camera, t), log_time=convert.ns(t))
        self._calibrations[camera].log(convert.calibration(intrinsics, camera, t), log_time=convert.ns(t))

    def depth(self, depth: NDArray[np.floating], t: float) -> None:
        self._depth.log(convert.depth_image(depth, "wrist", t), log_time=convert.ns(t))

    def annotations(self, kind: str, detections: list[Any], t: float) -> None:
        """Detections on the wrist image taken at `t` (the same stamp, so a viewer pairs them)."""
        self._annotations.log(convert.annotations(kind, detections, t), log_time=convert.ns(t))

    def transforms(self, poses: list[tuple[str, str, Matrix4]], t: float) -> None:
        """(parent, child, T_parent_child) poses of the frame tree at `t`."""
        message = FrameTransforms(transforms=[convert.frame_transform(p, c, T, t) for p, c, T in poses])
        self._tf.log(message, log_time=convert.ns(t))

    def joints(self, q: NDArray[np.float64], t: float) -> None:
        names = UR_JOINTS if len(q) == len(UR_JOINTS) else tuple(f"joint_{i}" for i in range(len(q)))
        joints = [JointState(name=n, position=float(v)) for n, v in zip(names, q, strict=True)]
        self._joints.log(JointStates(timestamp=convert.stamp(t), joints=joints), log_time=convert.ns(t))

    def gripper(self, width: float, object_detected: bool, moving: bool, force: float | None, t: float) -> None:
        message = {"width_m": width, "object_detected": object_detected, "moving": moving, "force_n": force}
        self._gripper.log(message, log_time=convert.ns(t))

    def safety(self, mode: str, protective_stop: bool, t: float) -> None:
        self._safety.log({"mode": mode, "protective_stop": protective_stop}, log_time=convert.ns(t))

    def event(self, message: str, t: float, *, name: str = "graspfill", level: str = "info") -> None:
        """A line for the timeline: a phase, a motion, a cycle's end with its failure kind."""
        log = Log(timestamp=convert.stamp(t), level=LEVELS[level], message=message, name=name)
        self._events.log(log, log_time=convert.ns(t))

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """Key-value strings in the file (scenario, seed, backend); nothing live."""
        if self._writer is not None:
            self._writer.write_metadata(name, values)

    def close(self) -> None:
        """Finish the file and stop the live view (idempotent)."""
        if self.closed:
            return
        self.closed = True
        if self._writer is not None:
            self._writer.close()
        if self.server is not None:
            self.server.stop()
