"""From graspfill's types to Foxglove's messages: poses as frame transforms, frames as images, detections as
image annotations, base-frame holes and grasps as poses. Pure functions; times are seconds of robot time."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from foxglove.messages import (
    CameraCalibration,
    Color,
    CompressedImage,
    FrameTransform,
    ImageAnnotations,
    Point2,
    PointsAnnotation,
    PointsAnnotationType,
    Quaternion,
    RawImage,
    TextAnnotation,
    Timestamp,
    Vector3,
)
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from graspfill.drawing import grasp_corners
from graspfill.frames import Intrinsics, Matrix4, make_transform

HOLE_COLOUR = Color(r=0.1, g=0.9, b=0.2, a=1.0)
BEST_GRASP_COLOUR = Color(r=1.0, g=0.1, b=0.1, a=1.0)
GRASP_COLOUR = Color(r=0.0, g=0.6, b=1.0, a=1.0)
JPEG_QUALITY = 80


def ns(t: float) -> int:
    """Seconds to integer nanoseconds (an MCAP log time)."""
    return max(0, round(t * 1e9))


def stamp(t: float) -> Timestamp:
    n = ns(t)
    return Timestamp(n // 1_000_000_000, n % 1_000_000_000)


def frame_transform(parent: str, child: str, T: Matrix4, t: float) -> FrameTransform:
    """The pose `T` of frame `child` in frame `parent` (a 4x4 homogeneous transform)."""
    T = np.asarray(T, dtype=float)
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return FrameTransform(
        timestamp=stamp(t),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        rotation=Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)),
    )


def grasp_pose(position: Sequence[float], yaw: float) -> Matrix4:
    """A top-down grasp as a frame in the TCP convention of `control.poses`: x along the opening, z down (the
    approach), origin on the cartridge's top surface."""
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return make_transform(np.column_stack([x, np.cross(z, x), z]), position)


def hole_pose(point: Sequence[float], axis: Sequence[float]) -> Matrix4:
    """A hole as a frame: origin at the filling point, z into the hole, x horizontal where z allows."""
    z = np.asarray(axis, dtype=float)
    z = z / np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    if np.linalg.norm(x) < 1e-6:  # a vertical hole: any horizontal x
        x = np.array([1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    return make_transform(np.column_stack([x, np.cross(z, x), z]), point)


def compressed_image(rgb: NDArray[np.uint8], frame_id: str, t: float) -> CompressedImage:
    """An RGB image as JPEG."""
    import cv2

    ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError(f"could not JPEG-encode a {rgb.shape} image")
    return CompressedImage(timestamp=stamp(t), frame_id=frame_id, data=data.tobytes(), format="jpeg")


def depth_image(depth: NDArray[np.floating], frame_id: str, t: float) -> RawImage:
    """Depth in metres as 16-bit millimetres (16UC1, 0 = no reading), half the bytes of float32."""
    mm = np.clip(np.round(np.asarray(depth, dtype=np.float64) * 1000.0), 0, 65535).astype("<u2")
    h, w = mm.shape
    return RawImage(
        timestamp=stamp(t), frame_id=frame_id, width=w, height=h, encoding="16UC1", step=2 * w, data=mm.tobytes()
    )


def calibration(intrinsics: Intrinsics, frame_id: str, t: float) -> CameraCalibration:
    """A pinhole camera without distortion (the simulated camera; the RealSense colour stream is rectified)."""
    k = intrinsics
    K = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]
    return CameraCalibration(
        timestamp=stamp(t),
        frame_id=frame_id,
        width=k.width,
        height=k.height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=K,
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def _loop(points: Any, colour: Color, thickness: float, t: float) -> PointsAnnotation:
    return PointsAnnotation(
        timestamp=stamp(t),
        type=PointsAnnotationType.LineLoop,
        points=[Point2(x=float(x), y=float(y)) for x, y in points],
        outline_color=colour,
        thickness=thickness,
    )


def _label(x: float, y: float, text: str, colour: Color, t: float) -> TextAnnotation:
    return TextAnnotation(
        timestamp=stamp(t),
        position=Point2(x=float(x), y=float(y)),
        text=text,
        font_size=14.0,
        text_color=colour,
        background_color=Color(r=0.0, g=0.0, b=0.0, a=0.5),
    )


def annotations(kind: str, detections: Sequence[Any], t: float) -> ImageAnnotations:
    """Hole boxes (`kind` "holes", with their confidence) or grasp rectangles (the best in red, with quality)."""
    loops, texts = [], []
    for rank, det in enumerate(detections):
        if kind == "holes":
            x1, y1, x2, y2 = det.box
            loops.append(_loop([(x1, y1), (x2, y1), (x2, y2), (x1, y2)], HOLE_COLOUR, 2.0, t))
            texts.append(_label(x1, y1 - 4, f"hole {det.confidence:.2f}", HOLE_COLOUR, t))
        else:
            colour = BEST_GRASP_COLOUR if rank == 0 else GRASP_COLOUR
            loops.append(_loop(grasp_corners(det), colour, 2.0 if rank == 0 else 1.0, t))
            if rank < 5:
                texts.append(_label(det.x + 4, det.y - 4, f"{det.quality:.2f}", colour, t))
    return ImageAnnotations(timestamp=stamp(t), points=loops, texts=texts)
