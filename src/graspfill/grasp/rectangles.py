"""Grasp rectangles, their IoU, the rectangle metric and the pixel-wise confusion metrics.

Conventions (the same everywhere in `graspfill.grasp`):

- Image coordinates: x to the right, y down (pixels), as in OpenCV.
- `angle` is the direction of the gripper's *opening* (the line the fingers travel along), in radians from the
  image x-axis, positive towards +y (clockwise as displayed). It equals the rotation of the gripper about the
  camera's optical axis (OpenCV camera frame: z forward). A grasp is symmetric under a half turn, so angles are
  wrapped into (-pi/2, pi/2].
- `width` is the opening measured along `angle`; `height` is the jaw size across it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon

IOU_THRESHOLD = 0.25
ANGLE_THRESHOLD = math.pi / 6


def wrap_angle(angle: float) -> float:
    """Wrap an angle into (-pi/2, pi/2] (a parallel-jaw grasp is the same after a half turn)."""
    wrapped = math.remainder(angle, math.pi)  # in [-pi/2, pi/2]
    return math.pi / 2 if wrapped <= -math.pi / 2 + 1e-12 else wrapped


@dataclass(frozen=True)
class GraspRectangle:
    """An oriented grasp rectangle in image pixels (see the module docstring for the conventions)."""

    center: tuple[float, float]
    angle: float
    width: float
    height: float
    _polygon: Polygon | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", (float(self.center[0]), float(self.center[1])))
        object.__setattr__(self, "angle", wrap_angle(float(self.angle)))
        object.__setattr__(self, "width", float(self.width))
        object.__setattr__(self, "height", float(self.height))

    @classmethod
    def from_corners(cls, corners: NDArray[np.floating] | Sequence[Sequence[float]]) -> GraspRectangle:
        """From four (x, y) corners in order; the edge corner0 -> corner1 runs along the opening (Cornell order)."""
        points = np.asarray(corners, dtype=np.float64).reshape(4, 2)
        opening = points[1] - points[0]
        jaw = points[2] - points[1]
        return cls(
            center=tuple(points.mean(axis=0)),
            angle=math.atan2(opening[1], opening[0]),
            width=float(np.hypot(*opening)),
            height=float(np.hypot(*jaw)),
        )

    def corners(self) -> NDArray[np.float64]:
        """The four (x, y) corners; corner0 -> corner1 runs along the opening direction."""
        along = np.array([math.cos(self.angle), math.sin(self.angle)]) * (self.width / 2.0)
        across = np.array([-math.sin(self.angle), math.cos(self.angle)]) * (self.height / 2.0)
        c = np.array(self.center)
        return np.stack([c - along - across, c + along - across, c + along + across, c - along + across])

    def polygon(self) -> Polygon:
        """The rectangle as a shapely polygon (cached: IoU is evaluated many times per image)."""
        if self._polygon is None:
            object.__setattr__(self, "_polygon", Polygon(self.corners()))
        assert self._polygon is not None
        return self._polygon

    def iou(self, other: GraspRectangle) -> float:
        """Exact intersection over union of the two rectangles' polygons."""
        a, b = self.polygon(), other.polygon()
        inter = a.intersection(b).area
        union = a.area + b.area - inter
        return float(inter / union) if union > 0 else 0.0

    def angle_difference(self, other: GraspRectangle) -> float:
        """Absolute angle difference modulo pi, in [0, pi/2]."""
        return abs(math.remainder(self.angle - other.angle, math.pi))

    def matches(
        self, other: GraspRectangle, iou_threshold: float = IOU_THRESHOLD, angle_threshold: float = ANGLE_THRESHOLD
    ) -> bool:
        """The rectangle metric: IoU above `iou_threshold` and angle difference below `angle_threshold`."""
        return self.angle_difference(other) < angle_threshold and self.iou(other) > iou_threshold

    def scaled(self, factor: float, offset: tuple[float, float] = (0.0, 0.0)) -> GraspRectangle:
        """The rectangle after the image map p -> p * factor + offset (crop and resize)."""
        return GraspRectangle(
            center=(self.center[0] * factor + offset[0], self.center[1] * factor + offset[1]),
            angle=self.angle,
            width=self.width * factor,
            height=self.height * factor,
        )

    def transformed(self, affine: NDArray[np.floating]) -> GraspRectangle:
        """The rectangle under a 2x3 similarity transform (rotation, uniform scale, translation) of the image."""
        A = np.asarray(affine, dtype=np.float64)
        scale = math.sqrt(abs(np.linalg.det(A[:, :2])))
        cx, cy = A[:, :2] @ np.array(self.center) + A[:, 2]
        return GraspRectangle(
            center=(cx, cy),
            angle=self.angle + math.atan2(A[1, 0], A[0, 0]),
            width=self.width * scale,
            height=self.height * scale,
        )


def grasp_success(
    predicted: Sequence[GraspRectangle],
    ground_truth: Iterable[GraspRectangle],
    top_k: int = 1,
    iou_threshold: float = IOU_THRESHOLD,
    angle_threshold: float = ANGLE_THRESHOLD,
) -> bool:
    """The rectangle metric for one image: any of the first `top_k` predictions matches any ground-truth rectangle.

    `predicted` must be ranked best first. No prediction is a failure.
    """
    truth = list(ground_truth)
    return any(p.matches(g, iou_threshold, angle_threshold) for p in predicted[:top_k] for g in truth)


@dataclass
class PixelConfusion:
    """Pixel counts of the thresholded quality map against the ground-truth grasp mask, summed over images.

    TP: predicted quality >= threshold on a ground-truth grasp pixel; FP: >= threshold off it; FN: below threshold
    on it; TN: below threshold off it. The metrics are the paper's equations 8-11 on these counts (micro average
    over every pixel of every image at network resolution).
    """

    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0

    def add(self, quality: NDArray[np.floating], truth_mask: NDArray[np.bool_], threshold: float = 0.5) -> None:
        """Count one image: `quality` and `truth_mask` are (H, W) at the same resolution."""
        if quality.shape != truth_mask.shape:
            raise ValueError(f"quality map {quality.shape} and ground-truth mask {truth_mask.shape} differ in shape")
        predicted = np.asarray(quality) >= threshold
        truth = np.asarray(truth_mask, dtype=bool)
        self.tp += int(np.count_nonzero(predicted & truth))
        self.fp += int(np.count_nonzero(predicted & ~truth))
        self.fn += int(np.count_nonzero(~predicted & truth))
        self.tn += int(np.count_nonzero(~predicted & ~truth))

    @property
    def accuracy(self) -> float:
        total = self.tp + self.fp + self.fn + self.tn
        return (self.tp + self.tn) / total if total else 0.0

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    def as_dict(self) -> dict[str, float | int]:
        return {
            "accuracy": self.accuracy,
            "precision": self.precision,
            "recall": self.recall,
            "f1": self.f1,
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "tn": self.tn,
        }
