"""The frame chain of the paper's eq. 6: G_base = T_base_tool · T_tool_camera · T_camera_image · G_image.

An image grasp (x, y, θ, w, q) with its depth becomes a `BaseGrasp` (point, yaw of the opening direction about
the vertical, opening in metres); a camera-frame `HoleEstimate` becomes a `BaseHole` (filling point, insertion
axis, diameter). `T_base_tool` is the flange pose stamped on the frame at capture; `T_tool_camera` comes from the
hand-eye calibration, never from the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from graspfill.errors import InputError, LocalizationError
from graspfill.frames import Intrinsics, Matrix4, compose, invert, transform_points, transform_vectors
from graspfill.interfaces import HoleEstimate, ImageGrasp, RGBDFrame


@dataclass(frozen=True)
class BaseGrasp:
    """A top-down grasp in the robot base frame."""

    position: NDArray[np.float64]
    """Point on the object's visible surface under the grasp centre, metres."""
    yaw: float
    """Angle of the opening direction about base +z, from base +x, in (-pi/2, pi/2] (the jaws are symmetric)."""
    opening: float
    """Opening the network asks for, metres (the object's width across the jaws)."""
    quality: float
    depth: float
    """Camera depth read at the grasp centre, metres."""
    image: ImageGrasp | None = field(default=None, compare=False)
    extent: tuple[float, float] | None = None
    """How far the grasped object continues from `position` along -axis_direction and +axis_direction (its
    ends), metres, read from the depth image; None when unknown."""

    @property
    def opening_direction(self) -> NDArray[np.float64]:
        return np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])

    @property
    def axis_direction(self) -> NDArray[np.float64]:
        """Horizontal direction across the jaws: the axis of a cylinder grasped across its diameter."""
        return np.array([-np.sin(self.yaw), np.cos(self.yaw), 0.0])

    def to_dict(self) -> dict[str, object]:
        return {
            "position": [float(v) for v in self.position],
            "yaw": float(self.yaw),
            "opening": float(self.opening),
            "quality": float(self.quality),
            "depth": float(self.depth),
            "extent": None if self.extent is None else [float(v) for v in self.extent],
        }


@dataclass(frozen=True)
class BaseHole:
    """A blast hole in the base frame."""

    point: NDArray[np.float64]
    """Filling point: the hole's centre on the face surface, metres."""
    axis: NDArray[np.float64]
    """Unit vector pointing into the hole."""
    diameter: float | None
    confidence: float = 0.0
    cut_off: bool = False
    """Its detection ran off the frame's edge: the box, so the size and the centre read from it, are short of the
    hole's (`views.look_at_face` looks again with the hole in the middle of the frame)."""

    def to_dict(self) -> dict[str, object]:
        return {
            "point": [float(v) for v in self.point],
            "axis": [float(v) for v in self.axis],
            "diameter": None if self.diameter is None else float(self.diameter),
            "confidence": float(self.confidence),
            "cut_off": self.cut_off,
        }


def wrap_half_turn(angle: float) -> float:
    """An angle mapped into (-pi/2, pi/2]: a parallel gripper opening along d is the same as along -d."""
    a = (angle + np.pi / 2) % np.pi - np.pi / 2
    return float(np.pi / 2 if np.isclose(a, -np.pi / 2) else a)


def depth_at(depth: NDArray[np.floating], x: float, y: float, radius_px: int = 3) -> float:
    """Median of the valid (> 0) depth pixels in a (2r+1)-pixel square around (x, y).

    The median ignores the odd missing or flying pixel at an edge that a single read would take.
    """
    if depth.ndim != 2:
        raise InputError(f"depth must be an (H, W) image, got shape {depth.shape}")
    h, w = depth.shape
    u, v = round(float(x)), round(float(y))
    if not (0 <= u < w and 0 <= v < h):
        raise LocalizationError(f"pixel ({x:.1f}, {y:.1f}) lies outside the {w}x{h} depth image")
    patch = depth[max(0, v - radius_px) : v + radius_px + 1, max(0, u - radius_px) : u + radius_px + 1]
    valid = patch[np.isfinite(patch) & (patch > 0)]
    if valid.size == 0:
        raise LocalizationError(
            f"no valid depth within {radius_px} px of ({x:.1f}, {y:.1f}): the grasp point cannot be placed in 3-D"
        )
    return float(np.median(valid))


def grasp_to_base(
    grasp: ImageGrasp,
    depth_m: float | NDArray[np.floating],
    intrinsics: Intrinsics,
    T_base_tool_at_capture: Matrix4,
    T_tool_camera: Matrix4,
    radius_px: int = 3,
) -> BaseGrasp:
    """Eq. 6 for a grasp: deproject the centre and both jaw ends at the grasp depth, carry them to the base.

    `depth_m` is the depth in metres, or the depth image to read it from around the grasp centre. The opening
    is the distance between the two jaw-end points, so a camera that is not square to the platform still gives
    the right width, and the yaw is the opening direction projected on the horizontal plane.
    """
    depth = depth_m if np.isscalar(depth_m) else depth_at(np.asarray(depth_m), grasp.x, grasp.y, radius_px)
    depth = float(depth)  # type: ignore[arg-type]
    if not (np.isfinite(depth) and depth > 0):
        raise LocalizationError(f"grasp depth must be a positive number of metres, got {depth}")
    half = 0.5 * grasp.width * np.array([np.cos(grasp.angle), np.sin(grasp.angle)])
    centre = np.array([grasp.x, grasp.y])
    pixels = np.stack([centre, centre - half, centre + half])
    points_camera = intrinsics.deproject(pixels, depth)
    T_base_camera = compose(T_base_tool_at_capture, T_tool_camera)
    points_base = transform_points(T_base_camera, points_camera)
    opening_vec = points_base[2] - points_base[1]
    return BaseGrasp(
        position=points_base[0],
        yaw=wrap_half_turn(float(np.arctan2(opening_vec[1], opening_vec[0]))),
        opening=float(np.linalg.norm(opening_vec)),
        quality=float(grasp.quality),
        depth=depth,
        image=grasp,
    )


def extent_along_axis(
    grasp: BaseGrasp,
    frame: RGBDFrame,
    T_tool_camera: Matrix4,
    max_reach: float = 0.40,
    step: float = 0.002,
    tolerance: float | None = None,
    length: float | None = None,
    length_tolerance: float = 0.03,
    one_end_enough: bool = True,
    max_gap: float = 0.008,
) -> tuple[float, float] | None:
    """Where the object under a grasp ends, each way along its axis (the direction across the jaws).

    Points are stepped along the top ridge of a lying cylinder (the grasp point's height) and projected into the
    depth image; the object goes on while the measured depth matches the ridge's expected depth within
    `tolerance` (default: a third of the opening, at least 4 mm). Two misses in a row end it. Where the line
    leaves the image, or passes under something nearer the camera than the ridge (nothing lying on the platform
    is higher than a cartridge's top: it is the robot's own fingers), that side is unknown. Pixels without depth
    tell neither way: passed over where few (a stereo camera loses some at every edge), and a run of them longer
    than `max_gap` makes the side unknown (seen: a shadow over a field cartridge's middle, taken for its end, the
    cartridge then 66 mm "long" and never picked, field seed 101).

    With the object's `length` known (the controller knows the cartridge kinds it loads), one end seen is enough:
    the other is `length` away. Ends that disagree with `length` by more than `length_tolerance` (the walk ran on
    into a cartridge lying end to end with this one) give None, as does no end seen at all. With `one_end_enough`
    False, both ends must be seen: a walk that ran on into a neighbour past the one end it saw cannot be told from
    the real end.
    """
    T_camera_base = invert(compose(frame.T_base_tool, T_tool_camera))
    tol = tolerance if tolerance is not None else max(0.004, grasp.opening / 3.0)
    ts = np.arange(step, max_reach, step)
    h, w = frame.depth.shape
    ends: list[float | None] = []
    for sign in (-1.0, 1.0):
        points = grasp.position + sign * ts[:, None] * grasp.axis_direction
        cam = transform_points(T_camera_base, points)
        if np.any(cam[:, 2] <= 0):
            return None
        uv = np.rint(frame.intrinsics.project(cam)).astype(int)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        measured = np.zeros(len(ts))
        measured[inside] = frame.depth[uv[inside, 1], uv[inside, 0]]
        on = (measured > 0) & (np.abs(measured - cam[:, 2]) < tol)
        hidden = ~inside | ((measured > 0) & (measured < cam[:, 2] - tol))
        ends.append(_walk_end(ts, on, hidden, measured > 0, max_gap))
    back, forward = ends
    if back is not None and forward is not None:
        if length is not None and abs(back + forward - length) > length_tolerance:
            return None
        return back, forward
    if length is None or (back is None and forward is None) or not one_end_enough:
        return None
    seen = back if back is not None else forward
    assert seen is not None
    if seen > length + length_tolerance:
        return None
    other = max(0.0, length - seen)
    return (seen, other) if back is not None else (other, seen)


def _walk_end(
    ts: NDArray[np.float64], on: NDArray[np.bool_], hidden: NDArray[np.bool_], valid: NDArray[np.bool_], max_gap: float
) -> float | None:
    """Where a walk along the ridge ends (the last sample on it before two valid misses in a row), or None where
    it is hidden or blind for longer than `max_gap` first, or runs on to the end of the samples."""
    last_on, misses, blind_from = 0.0, 0, None
    for t, is_on, is_hidden, is_valid in zip(ts, on, hidden, valid, strict=True):
        if is_hidden:
            return None
        if not is_valid:
            blind_from = t if blind_from is None else blind_from
            if t - blind_from >= max_gap:
                return None
            continue
        blind_from = None
        if is_on:
            last_on, misses = float(t), 0
            continue
        misses += 1
        if misses == 2:
            return last_on
    return None


def window_points(
    frame: RGBDFrame, box: tuple[float, float, float, float], stride: int = 1
) -> NDArray[np.float64] | None:
    """Camera-frame points of the valid depth pixels in an image box (u0, v0, u1, v1), clipped to the image,
    every `stride` pixels; None when the box lies off the image."""
    h, w = frame.depth.shape
    u0, v0 = max(int(np.floor(box[0])), 0), max(int(np.floor(box[1])), 0)
    u1, v1 = min(int(np.ceil(box[2])), w - 1), min(int(np.ceil(box[3])), h - 1)
    if u1 < u0 or v1 < v0:
        return None
    vv, uu = np.mgrid[v0 : v1 + 1 : stride, u0 : u1 + 1 : stride]
    depth = frame.depth[vv, uu]
    valid = np.isfinite(depth) & (depth > 0)
    return frame.intrinsics.deproject(np.column_stack([uu[valid], vv[valid]]), depth[valid])


def refine_on_cylinder(
    grasp: BaseGrasp,
    frame: RGBDFrame,
    T_tool_camera: Matrix4,
    diameter: float,
    platform_z: float,
    along: float = 0.04,
    max_yaw_change_deg: float = 15.0,
    min_points: int = 60,
    max_median_mm: float = 1.0,
) -> BaseGrasp:
    """The grasp moved onto the axis of the cartridge under it: a cylinder of the known `diameter` lying on the
    platform (axis `diameter / 2` above `platform_z`) is fitted to the depth points within `along` of the grasp
    along its axis and a radius and a few millimetres across it (`scipy.optimize.least_squares`, robust loss),
    for its lateral offset and yaw. The network's rectangle centre is often 5-8 mm off the axis; closing the
    fingers centres the cartridge anyway, but an open finger planned from the wrong centre lands on its flank.

    Returns the grasp unchanged when too few points are seen or they fit no such cylinder."""
    r = diameter / 2.0
    T_base_camera = compose(frame.T_base_tool, T_tool_camera)
    centre_cam = transform_points(invert(T_base_camera), grasp.position[None, :])[0]
    if centre_cam[2] <= 0:
        return grasp
    u, v = frame.intrinsics.project(centre_cam)
    half_px = int(np.ceil(frame.intrinsics.fx * (along + r) / centre_cam[2]))
    window = window_points(frame, (u - half_px, v - half_px, u + half_px, v + half_px), stride=2)
    if window is None or len(window) < min_points:
        return grasp
    pts = transform_points(T_base_camera, window)
    a, n = grasp.axis_direction, grasp.opening_direction
    rel = pts - np.array([grasp.position[0], grasp.position[1], platform_z + r])
    t, c, z = rel @ a, rel @ n, rel[:, 2]
    keep = (np.abs(t) <= along) & (np.abs(c) <= r + 0.006) & (z > -0.6 * r) & (z < r + 0.005)
    if int(keep.sum()) < min_points:
        return grasp
    t, c, z = t[keep], c[keep], z[keep]

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        offset, yaw = x
        lateral = c * np.cos(yaw) + t * np.sin(yaw) - offset  # along the turned opening direction
        return np.hypot(lateral, z) - r

    limit = np.deg2rad(max_yaw_change_deg)
    fit = least_squares(residuals, [0.0, 0.0], bounds=([-r, -limit], [r, limit]), loss="soft_l1", f_scale=0.001)
    if float(np.median(np.abs(residuals(fit.x)))) * 1000.0 > max_median_mm:
        return grasp
    offset, dyaw = (float(v) for v in fit.x)
    position = grasp.position + offset * (np.cos(dyaw) * n + np.sin(dyaw) * a)
    position[2] = platform_z + 2.0 * r  # the top of the fitted cylinder
    return replace(grasp, position=position, yaw=wrap_half_turn(grasp.yaw + dyaw))


def grasps_to_base(
    grasps: list[ImageGrasp], frame: RGBDFrame, T_tool_camera: Matrix4, radius_px: int = 3, with_extent: bool = True
) -> tuple[list[BaseGrasp], list[str]]:
    """Every image grasp of a frame in the base frame, with the object's extent along its axis; grasps without
    valid depth are left out with a reason."""
    placed, dropped = [], []
    for g in grasps:
        try:
            b = grasp_to_base(g, frame.depth, frame.intrinsics, frame.T_base_tool, T_tool_camera, radius_px)
        except LocalizationError as exc:
            dropped.append(str(exc))
            continue
        if with_extent:
            b = replace(b, extent=extent_along_axis(b, frame, T_tool_camera))
        placed.append(b)
    return placed, dropped


def hole_to_base(hole: HoleEstimate, T_base_tool: Matrix4, T_tool_camera: Matrix4) -> BaseHole:
    """Eq. 6 for a hole: the filling point and insertion axis from the camera frame to the base frame.

    The axis is normalised and, if a localiser returned it pointing back at the camera, flipped so that it
    always points into the face.
    """
    point_camera = np.asarray(hole.point, dtype=float).reshape(3)
    axis_camera = np.asarray(hole.axis, dtype=float).reshape(3)
    norm = np.linalg.norm(axis_camera)
    if not (np.all(np.isfinite(point_camera)) and np.isfinite(norm) and norm > 1e-9):
        raise LocalizationError("hole estimate has a non-finite point or a zero-length axis")
    axis_camera = axis_camera / norm
    if np.dot(axis_camera, point_camera) < 0:  # the camera sits at the origin, in front of the face
        axis_camera = -axis_camera
    T_base_camera = compose(T_base_tool, T_tool_camera)
    return BaseHole(
        point=transform_points(T_base_camera, point_camera),
        axis=transform_vectors(T_base_camera, axis_camera),
        diameter=hole.diameter,
        confidence=float(hole.detection.confidence),
    )
