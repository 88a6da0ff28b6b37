"""Conversions between the project's types (`RGBDFrame`, `ImageGrasp`, `HoleDetection`, `HoleEstimate`) and the
messages of `graspfill.proto`, shared by the server and the client so both sides read the bytes the same way."""

from __future__ import annotations

import math

import numpy as np

from graspfill.errors import InputError
from graspfill.frames import Intrinsics, check_transform
from graspfill.interfaces import HoleDetection, HoleEstimate, ImageGrasp, RGBDFrame, validate_rgbd
from graspfill.service._generated import graspfill_pb2 as pb

DEFAULT_MAX_PIXELS = 1920 * 1200
"""Largest frame the server accepts (a D435i colour stream is at most 1920x1080)."""
MAX_DEPTH_M = 20.0
"""Largest depth accepted, metres: twice a D435i's useful range; a larger value is a unit or encoding error."""
MAX_FOCAL_PX = 100_000.0
"""Largest focal length accepted, pixels (a 1920-pixel image at a 1° field of view has ~110 000)."""
MAX_TRANSLATION_M = 100.0
"""Largest |translation| of T_base_tool accepted, metres."""


def check_intrinsics(fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> Intrinsics:
    """Intrinsics whose every number is finite and physical: focal lengths in (0, MAX_FOCAL_PX] pixels and the
    principal point inside the image; anything else is an InputError naming the value."""
    for name, value in (("fx", fx), ("fy", fy)):
        if not (math.isfinite(value) and 0.0 < value <= MAX_FOCAL_PX):
            raise InputError(
                f"intrinsics {name} must be a finite focal length in (0, {MAX_FOCAL_PX:g}] px, got {value}"
            )
    if width <= 0 or height <= 0:
        raise InputError(f"intrinsics image size must be positive, got {width}x{height}")
    for name, value, size in (("cx", cx, width), ("cy", cy, height)):
        if not (math.isfinite(value) and 0.0 <= value < size):
            raise InputError(f"intrinsics {name} must lie inside the {width}x{height} image, got {value}")
    return Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy, width=width, height=height)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def frame_to_message(frame: RGBDFrame) -> pb.Frame:
    """Pack an RGB-D frame: raw uint8 RGB and little-endian float32 depth, row-major."""
    h, w = frame.depth.shape
    k = frame.intrinsics
    return pb.Frame(
        height=h,
        width=w,
        rgb=np.ascontiguousarray(frame.rgb, dtype=np.uint8).tobytes(),
        depth=np.ascontiguousarray(frame.depth, dtype="<f4").tobytes(),
        intrinsics=pb.Intrinsics(fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, width=k.width, height=k.height),
        T_base_tool=np.asarray(frame.T_base_tool, dtype=float).reshape(-1).tolist(),
        timestamp=frame.timestamp,
    )


def message_to_frame(msg: pb.Frame, max_pixels: int = DEFAULT_MAX_PIXELS) -> RGBDFrame:
    """Unpack and validate a frame; every problem is an InputError with a one-line reason."""
    h, w = int(msg.height), int(msg.width)
    if h <= 0 or w <= 0:
        raise InputError(f"frame size must be positive, got {w}x{h}")
    if h * w > max_pixels:
        raise InputError(f"frame of {w}x{h} = {h * w} pixels is too large (at most {max_pixels})")
    if len(msg.rgb) != h * w * 3:
        raise InputError(
            f"rgb has {len(msg.rgb)} bytes but a {w}x{h} uint8 RGB image needs {h * w * 3} (dtype or shape is wrong)"
        )
    if len(msg.depth) != h * w * 4:
        raise InputError(
            f"depth has {len(msg.depth)} bytes but a {w}x{h} float32 depth map needs {h * w * 4} "
            "(dtype or shape is wrong)"
        )
    if not msg.HasField("intrinsics"):
        raise InputError("frame has no intrinsics")
    k = msg.intrinsics
    intrinsics = check_intrinsics(k.fx, k.fy, k.cx, k.cy, k.width, k.height)
    if not math.isfinite(msg.timestamp):
        raise InputError(f"timestamp must be finite, got {msg.timestamp}")
    rgb = np.frombuffer(msg.rgb, dtype=np.uint8).reshape(h, w, 3)
    depth = np.frombuffer(msg.depth, dtype="<f4").reshape(h, w).astype(np.float32)
    if not np.isfinite(depth).all():
        raise InputError("depth contains NaN or infinite values: mark invalid pixels with 0")
    if depth.min() < 0.0 or depth.max() > MAX_DEPTH_M:
        raise InputError(
            f"depth must lie in [0, {MAX_DEPTH_M:g}] m (0 marks invalid pixels), got [{depth.min():g}, {depth.max():g}]"
        )
    validate_rgbd(rgb, depth, intrinsics)
    if len(msg.T_base_tool) == 0:
        T_base_tool = np.eye(4)
    elif len(msg.T_base_tool) == 16:
        try:
            T_base_tool = check_transform(np.asarray(msg.T_base_tool, dtype=float).reshape(4, 4), "T_base_tool")
        except ValueError as exc:
            raise InputError(str(exc)) from None
        if np.abs(T_base_tool[:3, 3]).max() > MAX_TRANSLATION_M:
            raise InputError(f"T_base_tool's translation must be within {MAX_TRANSLATION_M:g} m of the base")
    else:
        raise InputError(f"T_base_tool must have 16 values (row-major 4x4) or none, got {len(msg.T_base_tool)}")
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=intrinsics, T_base_tool=T_base_tool, timestamp=msg.timestamp)


def depth_at(depth: np.ndarray, u: float, v: float, radius: int = 2) -> float:
    """Median of the valid depth in a (2r+1)^2 window around pixel (u, v); 0 when none is valid."""
    h, w = depth.shape
    col, row = round(u), round(v)
    if not (0 <= col < w and 0 <= row < h):
        return 0.0
    window = depth[max(0, row - radius) : row + radius + 1, max(0, col - radius) : col + radius + 1]
    valid = window[window > 0]
    return float(np.median(valid)) if valid.size else 0.0


def grasp_to_message(grasp: ImageGrasp, frame: RGBDFrame | None = None) -> pb.Grasp | None:
    """An image grasp, placed in the camera frame when the frame has valid depth at its centre; None when one of its
    numbers is not finite (a placement that is not finite is left out, the grasp kept)."""
    if not _finite(grasp.x, grasp.y, grasp.angle, grasp.width, grasp.quality, grasp.length):
        return None
    msg = pb.Grasp(
        x=grasp.x, y=grasp.y, angle=grasp.angle, width=grasp.width, quality=grasp.quality, length=grasp.length
    )
    if frame is not None:
        z = depth_at(frame.depth, grasp.x, grasp.y)
        if z > 0:
            p = frame.intrinsics.deproject([grasp.x, grasp.y], z).reshape(3)
            # Pixel width to metres at that depth, along the opening direction.
            k = frame.intrinsics
            pixel_size = np.hypot(np.cos(grasp.angle) / k.fx, np.sin(grasp.angle) / k.fy)
            width_m = float(grasp.width * z * pixel_size)
            if _finite(*p, width_m):
                msg.has_position = True
                msg.position.CopyFrom(pb.Vector3(x=p[0], y=p[1], z=p[2]))
                msg.width_m = width_m
    return msg


def message_to_grasp(msg: pb.Grasp) -> ImageGrasp:
    return ImageGrasp(x=msg.x, y=msg.y, angle=msg.angle, width=msg.width, quality=msg.quality, length=msg.length)


def detection_to_message(
    detection: HoleDetection, estimate: HoleEstimate | None = None, error: str = ""
) -> pb.Hole | None:
    """A hole box and, when given and finite, its camera-frame placement; None when the box is not finite."""
    x1, y1, x2, y2 = detection.box
    if not _finite(x1, y1, x2, y2, detection.confidence):
        return None
    msg = pb.Hole(x1=x1, y1=y1, x2=x2, y2=y2, confidence=detection.confidence, localization_error=error)
    if estimate is not None:
        p, a = np.asarray(estimate.point, dtype=float), np.asarray(estimate.axis, dtype=float)
        if not _finite(*p, *a, float(estimate.diameter or 0.0)):
            msg.localization_error = "the placement was not finite"
            return msg
        msg.localized = True
        msg.point.CopyFrom(pb.Vector3(x=p[0], y=p[1], z=p[2]))
        msg.axis.CopyFrom(pb.Vector3(x=a[0], y=a[1], z=a[2]))
        msg.diameter = float(estimate.diameter or 0.0)
        msg.method = estimate.method
    return msg


def message_to_detection(msg: pb.Hole) -> HoleDetection:
    return HoleDetection(box=(msg.x1, msg.y1, msg.x2, msg.y2), confidence=msg.confidence)


def message_to_estimate(msg: pb.Hole) -> HoleEstimate | None:
    """The camera-frame hole placement, or None when the server could not (or was not asked to) place it."""
    if not msg.localized:
        return None
    return HoleEstimate(
        point=np.array([msg.point.x, msg.point.y, msg.point.z]),
        axis=np.array([msg.axis.x, msg.axis.y, msg.axis.z]),
        detection=message_to_detection(msg),
        method=msg.method or "remote",
        diameter=msg.diameter or None,
    )
