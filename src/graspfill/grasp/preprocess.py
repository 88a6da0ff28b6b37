"""The one place where images become network input and grasp rectangles become training targets.

Training, evaluation and live inference all call `prepare_view` and `network_input`, so the depth normalisation,
the RGB normalisation, the square view and the width encoding cannot drift apart (the public GR-ConvNet code
normalises width with one constant in training and another at inference, and crops evaluation images around
the ground-truth grasps; neither happens here).

- View: the largest centred square of the image, resized to the network's input size. Never derived from labels.
- Depth: the centre is the mean of the valid pixels (not 0, negative or non-finite) within DEPTH_SCALE_M of their
  median; invalid pixels take it; then `clip((d - centre) / DEPTH_SCALE_M, -1, 1)`. Where a view takes in the floor
  beyond the platform's edge, the floor's depth moved the plain mean by centimetres and the platform no longer
  looked like the platforms trained on (a lone cartridge at the lab platform's edge went undetected in every view);
  where all lies within DEPTH_SCALE_M, as in the training images, the centre is the plain mean (the median itself
  cost GRCNN 10 points of held-out field accuracy: its Ø32 mm cartridges pull the mean off the platform).
- RGB: `rgb / 255 - mean` (per image, over all pixels and channels).
- Width: `width_px / input_size`, clipped to [0, 1] (a fraction of the input side, so it does not depend on the
  resolution the network runs at). `decode_width` is the exact inverse.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from graspfill.errors import InputError
from graspfill.grasp.rectangles import GraspRectangle

DEPTH_SCALE_M = 0.2
"""Depth deviation from the depth centre (metres) that maps to +-1 at the network input."""

DEPTH_CENTRE = "mean-within-scale-of-median"
"""The depth value subtracted before scaling (see the module's docstring)."""

WIDTH_NORMALISATION = "fraction-of-input-side"
"""How the width map is encoded: width in input pixels divided by the input side (stored in model.json)."""

QUALITY_REGION_FRACTION = 1.0 / 3.0
"""Training targets mark the central third of each rectangle along its opening as graspable (GG-CNN's choice)."""


def normalisation_constants() -> dict[str, float | str]:
    """What a saved model records so that a mismatching loader can be refused."""
    return {
        "depth_scale_m": DEPTH_SCALE_M,
        "depth_centre": DEPTH_CENTRE,
        "width": WIDTH_NORMALISATION,
        "rgb": "x/255-mean",
    }


@dataclass(frozen=True)
class View:
    """How an input image maps to the network input: input = (image - offset) * scale."""

    offset: tuple[float, float]
    """(x, y) of the square's top-left corner in the original image."""
    side: int
    """Side of the square in original pixels."""
    input_size: int

    @property
    def scale(self) -> float:
        return self.input_size / self.side

    def to_input(self, rect: GraspRectangle) -> GraspRectangle:
        s = self.scale
        return rect.scaled(s, (-self.offset[0] * s, -self.offset[1] * s))

    def to_image(self, x: float, y: float, length: float = 0.0) -> tuple[float, float, float]:
        """Input pixel (x, y) and a length in input pixels back to the original image."""
        inv = 1.0 / self.scale
        return x * inv + self.offset[0], y * inv + self.offset[1], length * inv


def square_view(height: int, width: int, input_size: int) -> View:
    side = min(height, width)
    return View(offset=((width - side) // 2, (height - side) // 2), side=side, input_size=input_size)


def prepare_view(
    rgb: NDArray[np.uint8], depth: NDArray[np.floating], input_size: int
) -> tuple[NDArray[np.uint8], NDArray[np.float32], View]:
    """Centre-crop an RGB-D pair to a square and resize it to `input_size` (same for training, eval and live)."""
    if rgb.shape[:2] != depth.shape[:2]:
        raise InputError(f"depth shape {depth.shape[:2]} does not match the RGB image {rgb.shape[:2]}")
    view = square_view(rgb.shape[0], rgb.shape[1], input_size)
    x0, y0 = int(view.offset[0]), int(view.offset[1])
    rgb_sq = rgb[y0 : y0 + view.side, x0 : x0 + view.side]
    depth_sq = depth[y0 : y0 + view.side, x0 : x0 + view.side].astype(np.float32)
    if view.side != input_size:
        interp = cv2.INTER_AREA if view.side > input_size else cv2.INTER_LINEAR
        rgb_sq = cv2.resize(rgb_sq, (input_size, input_size), interpolation=interp)
        # Nearest keeps invalid (0) pixels from being averaged into fake depths at object edges.
        depth_sq = cv2.resize(depth_sq, (input_size, input_size), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(rgb_sq), np.ascontiguousarray(depth_sq), view


def normalise_depth(depth: NDArray[np.floating]) -> NDArray[np.float32]:
    """Depth in metres (0 = invalid) -> network depth channel. The only depth normalisation in the project."""
    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        raise InputError("depth has no valid pixel (all zero, negative or non-finite)")
    values = d[valid]
    median = float(np.median(values))
    centre = float(values[np.abs(values - median) <= DEPTH_SCALE_M].mean())
    filled = np.where(valid, d, centre)
    return np.clip((filled - centre) / DEPTH_SCALE_M, -1.0, 1.0).astype(np.float32)


def normalise_rgb(rgb: NDArray[np.uint8]) -> NDArray[np.float32]:
    """(H, W, 3) uint8 -> (3, H, W) float32 with the image mean removed."""
    x = rgb.astype(np.float32) / 255.0
    x -= x.mean()
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def network_input(rgb: NDArray[np.uint8], depth: NDArray[np.floating], in_channels: int) -> NDArray[np.float32]:
    """(C, H, W) network input from an already prepared view: 1 = depth, 3 = RGB, 4 = RGB + depth."""
    if in_channels == 1:
        return normalise_depth(depth)[None]
    if in_channels == 3:
        return normalise_rgb(rgb)
    if in_channels == 4:
        return np.concatenate([normalise_rgb(rgb), normalise_depth(depth)[None]], axis=0)
    raise InputError(f"in_channels must be 1 (depth), 3 (RGB) or 4 (RGB-D), got {in_channels}")


def encode_width(width_px: NDArray[np.floating] | float, input_size: int) -> NDArray[np.float32]:
    """Opening width in input pixels -> width-map value (the training target)."""
    return np.clip(np.asarray(width_px, dtype=np.float32) / float(input_size), 0.0, 1.0)


def decode_width(width_value: NDArray[np.floating] | float, input_size: int) -> NDArray[np.float32]:
    """Width-map value -> opening width in input pixels (exact inverse of `encode_width` on [0, 1])."""
    return np.clip(np.asarray(width_value, dtype=np.float32), 0.0, None) * float(input_size)


def target_maps(rectangles: Sequence[GraspRectangle], input_size: int) -> NDArray[np.float32]:
    """(4, S, S) training targets: quality, cos 2θ, sin 2θ, encoded width, drawn from rectangles in input pixels.

    Each rectangle marks the central `QUALITY_REGION_FRACTION` of its length along the opening, full jaw size
    across; where rectangles overlap the later one wins.
    """
    maps = np.zeros((4, input_size, input_size), dtype=np.float32)
    for rect in rectangles:
        region = GraspRectangle(rect.center, rect.angle, rect.width * QUALITY_REGION_FRACTION, rect.height)
        mask = np.zeros((input_size, input_size), dtype=np.uint8)
        cv2.fillPoly(mask, [np.round(region.corners()).astype(np.int32)], 1)
        inside = mask.astype(bool)
        maps[0][inside] = 1.0
        maps[1][inside] = math.cos(2 * rect.angle)
        maps[2][inside] = math.sin(2 * rect.angle)
        maps[3][inside] = encode_width(rect.width, input_size)
    return maps
