"""Where the cartridge really sits in the gripper, from the wrist camera's near depth pixels.

A cartridge gripped 1.5 degrees off misses the hole by millimetres at its tip, so before inserting, the wrist
camera (which looks along the flange axis past the fingers) sees the held cartridge as the nearest surface. Its
pixels near the TCP, between the fingers (|x| below 0.7 of the radius, so the finger pads are left out), are
placed in the TCP frame and a cylinder of the known diameter (the width the gripper closed to) is fitted to them
(`scipy.optimize.least_squares`, robust loss). The axis gives the tilt and offset; the visible extent along the
axis gives how far each end sticks out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from graspfill.control.types import GripperGeometry, InHand
from graspfill.errors import LocalizationError
from graspfill.frames import Matrix4, compose, invert, make_transform, rot_x, transform_points
from graspfill.interfaces import RGBDFrame


@dataclass(frozen=True)
class InHandMeasurement:
    in_hand: InHand
    n_points: int
    rms_mm: float
    tilt_deg: float
    """Angle between the fitted axis and where it should be (TCP y, or tipped by the grip's planned pitch)."""
    offset_mm: float
    """Distance of the fitted axis from the TCP."""

    @property
    def T_tool_cartridge(self) -> Matrix4:
        return self.in_hand.T_tool_cartridge

    def to_dict(self) -> dict[str, float | int]:
        return {
            "n_points": self.n_points,
            "rms_mm": round(self.rms_mm, 3),
            "tilt_deg": round(self.tilt_deg, 3),
            "offset_mm": round(self.offset_mm, 3),
            "front_mm": round(self.in_hand.front_length * 1000, 1),
            "rear_mm": round(self.in_hand.rear_length * 1000, 1),
        }


def _line_residuals(params: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    x0, z0, ax, az = params
    d = np.array([ax, 1.0, az])
    d /= np.linalg.norm(d)
    rel = points - np.array([x0, 0.0, z0])
    perp = rel - np.outer(rel @ d, d)
    return np.linalg.norm(perp, axis=1) - radius


def _end_in_view(p_tcp: np.ndarray, frame: RGBDFrame, T_camera_tcp: Matrix4) -> bool:
    """Whether the camera sees past a cartridge end: the point just beyond it is in the image and what is there
    is farther away (background), not nearer (a finger hiding the end), missing, or off the image."""
    p = transform_points(T_camera_tcp, p_tcp)
    if p[2] <= 0:
        return False
    u, v = frame.intrinsics.project(p)
    h, w = frame.depth.shape
    if not (1 <= u < w - 1 and 1 <= v < h - 1):
        return False
    patch = frame.depth[int(v) - 1 : int(v) + 2, int(u) - 1 : int(u) + 2]
    valid = patch[patch > 0]
    # No depth there may be the sensor's minimum range as well as the sky: not evidence of an end.
    return valid.size > 0 and float(np.median(valid)) > p[2] + 0.01


def measure_in_hand(
    frame: RGBDFrame,
    T_tool_camera: Matrix4,
    geometry: GripperGeometry,
    diameter: float,
    expected_length: float | None = None,
    expected_front: float | None = None,
    front_sign: float = 1.0,
    max_length: float = 0.5,
    min_points: int = 40,
    stride: int = 2,
    max_rms: float = 0.001,
    pitch: float = 0.0,
) -> InHandMeasurement:
    """Fit the held cartridge's axis in a wrist-camera frame; `diameter` is the width the gripper closed to.

    With `expected_length` (the cartridge kind's length) and `expected_front` (how far the planned grasp left it
    sticking out along TCP y times `front_sign`), the ends are placed as planned unless the view says otherwise.

    Raises LocalizationError when too few cartridge pixels are seen or the fit is poor (the caller then falls
    back to the nominal in-hand pose or regrasps).

    `pitch` is the grip's planned pitch (`InHand.pitch`): the fit runs in the TCP frame tipped by it, where the
    cartridge should lie along y as a square grip's does, and the result keeps it.
    """
    if not diameter > 0:
        raise LocalizationError(f"cannot fit a cartridge of diameter {diameter}")
    r = diameter / 2.0
    depth = frame.depth[::stride, ::stride]
    vs, us = np.nonzero(depth > 0)
    if vs.size == 0:
        raise LocalizationError("the in-hand frame has no valid depth")
    pixels = np.column_stack([us * stride, vs * stride]).astype(float)
    points_camera = frame.intrinsics.deproject(pixels, depth[vs, us])
    # The expected axis frame: the TCP frame, tipped about its x-axis by the grip's pitch (front end down).
    T_tcp_expected = make_transform(rot_x(front_sign * pitch))
    T_expected_camera = compose(invert(T_tcp_expected), invert(geometry.T_tool_tcp), T_tool_camera)
    p = transform_points(T_expected_camera, points_camera)
    # Between the fingers, around the expected axis height, within one cartridge length of the TCP.
    keep = (np.abs(p[:, 0]) < 0.7 * r) & (p[:, 2] > -2.0 * r - 0.01) & (p[:, 2] < 0.01) & (np.abs(p[:, 1]) < max_length)
    pts = p[keep]
    if len(pts) < min_points:
        raise LocalizationError(
            f"only {len(pts)} cartridge pixels near the gripper (need {min_points}): the cartridge is not in view"
        )
    # Start from straight lines through the visible surface, then fit the cylinder.
    A = np.column_stack([np.ones(len(pts)), pts[:, 1]])
    (x0, ax), *_ = np.linalg.lstsq(A, pts[:, 0], rcond=None)
    (z0, az), *_ = np.linalg.lstsq(A, pts[:, 2], rcond=None)
    start = np.array([x0, z0 + r, ax, az])
    fit = least_squares(_line_residuals, start, args=(pts, r), loss="soft_l1", f_scale=0.001)
    # Other surfaces near the fingers (a pad's edge, the hand) are outliers: keep the points on the cylinder, refit.
    residuals = _line_residuals(fit.x, pts, r)
    inliers = np.abs(residuals) < max(0.0015, 3.0 * float(np.median(np.abs(residuals))))
    if inliers.sum() < max(min_points, 0.5 * len(pts)):
        raise LocalizationError(
            f"only {int(inliers.sum())} of {len(pts)} pixels near the gripper lie on one cylinder: the view of the "
            "held cartridge is unclear"
        )
    pts = pts[inliers]
    fit = least_squares(_line_residuals, fit.x, args=(pts, r), loss="soft_l1", f_scale=0.0005)
    x0, z0, ax, az = fit.x
    residuals = _line_residuals(fit.x, pts, r)
    rms = float(np.sqrt(np.mean(residuals**2)))
    if rms > max_rms:
        raise LocalizationError(f"the cylinder fit to the held cartridge is poor (RMS {rms * 1000:.1f} mm)")
    d = np.array([ax, 1.0, az])
    d /= np.linalg.norm(d)
    p0 = np.array([x0, 0.0, z0])
    origin = p0 - np.dot(p0, d) * d  # the axis point level with the TCP
    if d[1] * front_sign < 0:
        d = -d  # towards the planned front end: TCP +y (front_sign +1) or -y
    t = (pts - origin) @ d
    seen_front, seen_rear = float(t.max()), float(-t.min())
    T_camera_expected = invert(T_expected_camera)
    ends_seen = [
        _end_in_view(pts[t >= seen_front - 0.003].mean(axis=0) + 0.008 * d, frame, T_camera_expected),
        _end_in_view(pts[t <= -seen_rear + 0.003].mean(axis=0) - 0.008 * d, frame, T_camera_expected),
    ]
    front, rear = seen_front, seen_rear
    if expected_length is not None:
        if ends_seen[0] and not ends_seen[1]:
            rear = max(seen_rear, expected_length - seen_front)
        elif ends_seen[1] and not ends_seen[0]:
            front = max(seen_front, expected_length - seen_rear)
        elif not any(ends_seen):
            # Both ends hidden: the planned split of the known length, moved just enough to agree with the view.
            prior = expected_front if expected_front is not None else expected_length / 2
            front = float(np.clip(prior, seen_front, max(seen_front, expected_length - seen_rear)))
            rear = max(seen_rear, expected_length - front)
    if expected_front is None and front < rear:
        d, front, rear = -d, rear, front  # the longer end goes in first
    y = d
    z = np.array([0.0, 0.0, 1.0]) - y[2] * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    T_tcp_cartridge = make_transform(np.column_stack([x, y, z]), origin)
    in_hand = InHand(
        T_tool_cartridge=np.asarray(geometry.T_tool_tcp) @ T_tcp_expected @ T_tcp_cartridge,
        front_length=front,
        rear_length=rear,
        diameter=diameter,
        measured=True,
        pitch=pitch,
    )
    tilt = float(np.rad2deg(np.arccos(min(1.0, abs(d[1])))))
    return InHandMeasurement(
        in_hand=in_hand,
        n_points=len(pts),
        rms_mm=rms * 1000,
        tilt_deg=tilt,
        offset_mm=float(np.linalg.norm(origin) * 1000),
    )
