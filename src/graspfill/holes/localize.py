"""From a hole box and the aligned depth image to the filling point and the hole axis in the camera frame.

Two estimators:
- `paper`: the paper's estimate. The face depth is the mean depth at the four box corners (which lie on the face
  around the hole), plus a compensation depth; the box centre pixel is deprojected at that depth. The axis is the
  optical axis, i.e. the face is assumed square to the camera.
- `plane` (default): fit the face plane to the valid depth in an elliptical ring around the hole (RANSAC, then
  least squares on the inliers), take its normal, oriented into the face, as the hole axis, and intersect the ray
  through the box centre with the plane. It stays right when the face is inclined, where `paper` places the point
  off the centre ray's true depth and gives an axis off by the whole inclination.

Invalid depth (0) is never used; too little valid depth raises `LocalizationError` rather than guessing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from graspfill.errors import InputError, LocalizationError
from graspfill.frames import Intrinsics
from graspfill.interfaces import HoleDetection, HoleEstimate, RGBDFrame

Method = Literal["plane", "paper"]
OPTICAL_AXIS = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class LocalizerOptions:
    method: Method = "plane"
    compensation_m: float = 0.0
    """The paper's compensation depth: added to the surface depth by `paper`, and along the axis by `plane`
    (0: the filling point is the hole mouth)."""
    corner_window_px: int = 2
    """Half-size of the window whose valid depths give each box corner's depth (median)."""
    min_valid_corners: int = 3
    """The paper's estimate needs at least this many of the four corners with valid depth."""
    ring_inner: float = 1.3
    ring_outer: float = 2.2
    """Ring around the hole for the plane fit, in units of the box half-width/half-height (1 = the box ellipse)."""
    min_ring_pixels: int = 30
    ransac_threshold_m: float = 0.0025
    ransac_iterations: int = 200
    min_inlier_fraction: float = 0.5
    max_incidence_deg: float = 80.0
    """Reject a plane seen this close to edge-on: the ray intersection becomes ill-conditioned."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in ("plane", "paper"):
            raise InputError(f"localisation method must be 'plane' or 'paper', got {self.method!r}")
        if not 0 < self.ring_inner < self.ring_outer:
            raise InputError(f"ring must satisfy 0 < inner < outer, got {self.ring_inner}, {self.ring_outer}")


@dataclass(frozen=True)
class PlaneFit:
    normal: NDArray[np.float64]
    """Unit normal pointing into the face (away from the camera: positive z)."""
    centroid: NDArray[np.float64]
    inliers: int
    points: int
    rms_m: float

    @property
    def tilt_deg(self) -> float:
        """Angle between the face normal and the optical axis."""
        return float(np.degrees(np.arccos(np.clip(self.normal[2], -1.0, 1.0))))


def _check_inputs(detection: HoleDetection, depth: np.ndarray, intrinsics: Intrinsics) -> None:
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise InputError(f"depth must be an (H, W) float array in metres, got {getattr(depth, 'shape', None)}")
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise InputError(
            f"depth is {depth.shape[1]}x{depth.shape[0]} but the intrinsics are for "
            f"{intrinsics.width}x{intrinsics.height}"
        )
    x1, y1, x2, y2 = detection.box
    if not (x2 > x1 and y2 > y1):
        raise InputError(f"hole box {detection.box} is empty")
    if x2 < 0 or y2 < 0 or x1 > depth.shape[1] - 1 or y1 > depth.shape[0] - 1:
        raise LocalizationError(f"hole box {detection.box} lies outside the {depth.shape[1]}x{depth.shape[0]} image")


def _valid(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def corner_depths(depth: np.ndarray, box: tuple[float, float, float, float], window: int) -> list[float]:
    """Median valid depth around each of the four box corners; corners without valid depth are left out."""
    h, w = depth.shape
    x1, y1, x2, y2 = box
    found = []
    for u, v in ((x1, y1), (x2, y1), (x1, y2), (x2, y2)):
        cu, cv = round(u), round(v)
        patch = depth[max(0, cv - window) : min(h, cv + window + 1), max(0, cu - window) : min(w, cu + window + 1)]
        values = patch[_valid(patch)]
        if values.size:
            found.append(float(np.median(values)))
    return found


def localize_paper(
    detection: HoleDetection, depth: np.ndarray, intrinsics: Intrinsics, options: LocalizerOptions | None = None
) -> HoleEstimate:
    """The paper's estimate: centre pixel at (mean corner depth + compensation), axis along the optical axis."""
    opts = options or LocalizerOptions(method="paper")
    _check_inputs(detection, depth, intrinsics)
    depths = corner_depths(depth, detection.box, opts.corner_window_px)
    if len(depths) < opts.min_valid_corners:
        raise LocalizationError(
            f"only {len(depths)} of 4 box corners of hole {_fmt_box(detection)} have valid depth "
            f"(need {opts.min_valid_corners})"
        )
    surface = float(np.mean(depths))
    point = intrinsics.deproject(detection.center, surface + opts.compensation_m).reshape(3)
    w, h = detection.size
    diameter = max(w / intrinsics.fx, h / intrinsics.fy) * surface  # the major axis is not foreshortened
    return HoleEstimate(point=point, axis=OPTICAL_AXIS.copy(), detection=detection, method="paper", diameter=diameter)


def ring_points(
    detection: HoleDetection, depth: np.ndarray, intrinsics: Intrinsics, inner: float, outer: float
) -> NDArray[np.float64]:
    """Camera-frame points of the valid depth pixels in the elliptical ring around the box."""
    h, w = depth.shape
    cu, cv = detection.center
    a = max(detection.size[0] / 2.0, 1.0)
    b = max(detection.size[1] / 2.0, 1.0)
    u0, u1 = max(0, int(np.floor(cu - outer * a))), min(w, int(np.ceil(cu + outer * a)) + 1)
    v0, v1 = max(0, int(np.floor(cv - outer * b))), min(h, int(np.ceil(cv + outer * b)) + 1)
    if u0 >= u1 or v0 >= v1:
        return np.empty((0, 3))
    vv, uu = np.mgrid[v0:v1, u0:u1]
    r = np.hypot((uu - cu) / a, (vv - cv) / b)
    patch = depth[v0:v1, u0:u1]
    mask = (r >= inner) & (r <= outer) & _valid(patch)
    pixels = np.column_stack([uu[mask], vv[mask]]).astype(float)
    return intrinsics.deproject(pixels, patch[mask].astype(float))


def _lstsq_plane(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    return vt[-1], centroid


def fit_plane(
    points: NDArray[np.float64],
    threshold: float,
    iterations: int = 200,
    min_inlier_fraction: float = 0.5,
    seed: int = 0,
) -> PlaneFit:
    """RANSAC on 3-point samples, then least squares on the inliers (twice, as the refit can gain inliers)."""
    n = len(points)
    if n < 3:
        raise LocalizationError(f"cannot fit a plane to {n} points")
    rng = np.random.default_rng(seed)
    best_count, best_mask = -1, np.zeros(n, bool)
    samples = rng.integers(0, n, size=(iterations, 3))
    for i, j, k in samples:
        normal = np.cross(points[j] - points[i], points[k] - points[i])
        norm = np.linalg.norm(normal)
        if norm < 1e-12:
            continue
        mask = np.abs((points - points[i]) @ (normal / norm)) < threshold
        count = int(mask.sum())
        if count > best_count:
            best_count, best_mask = count, mask
    if best_count < 3:
        raise LocalizationError("the depth around the hole does not contain a plane (degenerate samples)")
    mask = best_mask
    for _ in range(2):
        normal, centroid = _lstsq_plane(points[mask])
        mask = np.abs((points - centroid) @ normal) < threshold
        if mask.sum() < 3:
            raise LocalizationError("the face plane fit lost its inliers on refinement")
    normal, centroid = _lstsq_plane(points[mask])
    inliers = int(mask.sum())
    if inliers < min_inlier_fraction * n:
        raise LocalizationError(
            f"only {inliers} of {n} depth points around the hole lie on one plane "
            f"(need {min_inlier_fraction:.0%}); the face is not flat there or the depth is too noisy"
        )
    if normal[2] < 0:  # into the face = away from the camera
        normal = -normal
    rms = float(np.sqrt(np.mean(((points[mask] - centroid) @ normal) ** 2)))
    return PlaneFit(normal=normal, centroid=centroid, inliers=inliers, points=n, rms_m=rms)


def circle_image_box(
    center: NDArray[np.float64], normal: NDArray[np.float64], diameter: float, intrinsics: Intrinsics
) -> tuple[float, float, float, float]:
    """Image bounding box (x1, y1, x2, y2) of a circle of `diameter` at `center` in a plane with `normal`."""
    normal = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    t = np.linspace(0.0, 2.0 * np.pi, 90, endpoint=False)
    rim = np.asarray(center, dtype=float) + 0.5 * diameter * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))
    uv = intrinsics.project(rim)
    return (float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()))


def circle_box_size(
    center: NDArray[np.float64], normal: NDArray[np.float64], diameter: float, intrinsics: Intrinsics
) -> tuple[float, float]:
    """Width and height in pixels of the image bounding box of a circle lying in a plane with `normal`."""
    x1, y1, x2, y2 = circle_image_box(center, normal, diameter, intrinsics)
    return x2 - x1, y2 - y1


def diameter_on_plane(
    detection: HoleDetection, point: NDArray[np.float64], normal: NDArray[np.float64], intrinsics: Intrinsics
) -> float:
    """The diameter of a circle on the face plane whose image has the detection's box size (fixed point, 3 steps)."""
    w, h = detection.size
    diameter = max(w / intrinsics.fx, h / intrinsics.fy) * float(point[2])
    for _ in range(3):  # image size is almost linear in the diameter for holes much smaller than the distance
        bw, bh = circle_box_size(point, normal, diameter, intrinsics)
        diameter *= 0.5 * (w / bw + h / bh)
    return float(diameter)


def localize_plane(
    detection: HoleDetection, depth: np.ndarray, intrinsics: Intrinsics, options: LocalizerOptions | None = None
) -> tuple[HoleEstimate, PlaneFit]:
    """The robust estimate: face plane from the ring around the hole, centre ray intersected with it."""
    opts = options or LocalizerOptions()
    _check_inputs(detection, depth, intrinsics)
    points = ring_points(detection, depth, intrinsics, opts.ring_inner, opts.ring_outer)
    if len(points) < opts.min_ring_pixels:
        raise LocalizationError(
            f"only {len(points)} valid depth pixels in the ring around hole {_fmt_box(detection)} "
            f"(need {opts.min_ring_pixels})"
        )
    plane = fit_plane(points, opts.ransac_threshold_m, opts.ransac_iterations, opts.min_inlier_fraction, opts.seed)
    ray = intrinsics.ray(detection.center)
    cos_incidence = float(ray @ plane.normal)
    if cos_incidence < np.cos(np.radians(opts.max_incidence_deg)):
        raise LocalizationError(
            f"the face around hole {_fmt_box(detection)} is seen almost edge-on "
            f"({np.degrees(np.arccos(np.clip(cos_incidence, -1, 1))):.0f} deg from the ray)"
        )
    mouth = ray * float(plane.centroid @ plane.normal) / cos_incidence
    diameter = diameter_on_plane(detection, mouth, plane.normal, intrinsics)
    point = mouth + opts.compensation_m * plane.normal
    estimate = HoleEstimate(point=point, axis=plane.normal, detection=detection, method="plane", diameter=diameter)
    return estimate, plane


def localize(
    detection: HoleDetection, depth: np.ndarray, intrinsics: Intrinsics, options: LocalizerOptions | None = None
) -> HoleEstimate:
    """Place one detection in 3-D with the method the options name (the plane fit by default)."""
    opts = options or LocalizerOptions()
    if opts.method == "paper":
        return localize_paper(detection, depth, intrinsics, opts)
    return localize_plane(detection, depth, intrinsics, opts)[0]


class HoleLocalizer:
    """Places hole detections of an RGB-D frame in the camera frame."""

    def __init__(self, options: LocalizerOptions | None = None) -> None:
        self.options = options or LocalizerOptions()

    def localize(self, detection: HoleDetection, frame: RGBDFrame) -> HoleEstimate:
        return localize(detection, frame.depth, frame.intrinsics, self.options)

    def localize_all(self, detections: list[HoleDetection], frame: RGBDFrame) -> list[HoleEstimate]:
        """Every detection that can be placed, in the given order; the ones without enough depth are skipped."""
        placed = []
        for detection in detections:
            try:
                placed.append(self.localize(detection, frame))
            except LocalizationError:
                continue
        return placed


def _fmt_box(detection: HoleDetection) -> str:
    return "(" + ", ".join(f"{v:.0f}" for v in detection.box) + ")"
