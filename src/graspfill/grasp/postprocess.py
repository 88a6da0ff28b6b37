"""Network output maps -> ranked image grasps.

Quality is smoothed with a Gaussian and its local maxima above a threshold, at least `min_distance` pixels
apart, become grasps, best first. The angle is ½·atan2(sin 2θ, cos 2θ) of the *smoothed* sin and cos maps
(smoothing the angle itself would average across the ±π/2 wrap), and the width is decoded with
`graspfill.grasp.preprocess.decode_width`, the inverse of the encoding the training targets used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter
from skimage.feature import peak_local_max

from graspfill.errors import InputError
from graspfill.grasp.preprocess import View, decode_width
from graspfill.grasp.rectangles import GraspRectangle, wrap_angle
from graspfill.interfaces import ImageGrasp

JAW_RATIO = 0.5
"""Jaw size reported for a detected grasp as a fraction of its opening (the maps carry no jaw size)."""


@dataclass(frozen=True)
class PostprocessSettings:
    """How maps become grasps."""

    max_grasps: int = 5
    min_distance: int = 5
    """Minimum distance between two peaks, in input pixels."""
    quality_threshold: float = 0.2
    quality_sigma: float = 2.0
    angle_sigma: float = 2.0
    width_sigma: float = 1.0


@dataclass(frozen=True)
class DecodedMaps:
    quality: NDArray[np.float32]
    angle: NDArray[np.float32]
    width_px: NDArray[np.float32]


def decode_maps(maps: NDArray[np.floating], settings: PostprocessSettings | None = None) -> DecodedMaps:
    """(4, H, W) raw network output -> smoothed quality in [0, 1], angle in (-pi/2, pi/2], width in input pixels."""
    s = settings or PostprocessSettings()
    maps = np.asarray(maps, dtype=np.float32)
    if maps.ndim != 3 or maps.shape[0] != 4:
        raise InputError(f"grasp maps must be (4, H, W), got {maps.shape}")
    input_size = maps.shape[-1]
    quality = np.clip(gaussian_filter(maps[0], s.quality_sigma), 0.0, 1.0)
    cos2 = gaussian_filter(maps[1], s.angle_sigma)
    sin2 = gaussian_filter(maps[2], s.angle_sigma)
    angle = 0.5 * np.arctan2(sin2, cos2)
    angle = np.where(angle <= -np.pi / 2, np.pi / 2, angle)  # (-pi/2, pi/2]
    width = decode_width(gaussian_filter(maps[3], s.width_sigma), input_size)
    return DecodedMaps(quality.astype(np.float32), angle.astype(np.float32), width.astype(np.float32))


def grasps_from_maps(maps: NDArray[np.floating], settings: PostprocessSettings | None = None) -> list[ImageGrasp]:
    """Ranked grasps (best first) in input-pixel coordinates from one image's (4, H, W) output."""
    s = settings or PostprocessSettings()
    decoded = decode_maps(maps, s)
    peaks = peak_local_max(
        decoded.quality,
        min_distance=max(1, s.min_distance),
        threshold_abs=s.quality_threshold,
        num_peaks=s.max_grasps,
        exclude_border=False,
    )
    grasps = []
    for row, col in peaks:
        width = float(decoded.width_px[row, col])
        grasps.append(
            ImageGrasp(
                x=float(col),
                y=float(row),
                angle=wrap_angle(float(decoded.angle[row, col])),
                width=width,
                quality=float(decoded.quality[row, col]),
                length=width * JAW_RATIO,
            )
        )
    grasps.sort(key=lambda g: g.quality, reverse=True)
    return grasps


def grasp_rectangle(grasp: ImageGrasp) -> GraspRectangle:
    """The rectangle a detected grasp stands for (jaw size = `length`, else `JAW_RATIO` of the opening)."""
    height = grasp.length if grasp.length > 0 else grasp.width * JAW_RATIO
    return GraspRectangle(center=(grasp.x, grasp.y), angle=grasp.angle, width=grasp.width, height=height)


def angle_maps(angle: float) -> tuple[float, float]:
    """(cos 2θ, sin 2θ) of an angle: the encoding of the two angle maps."""
    return math.cos(2 * angle), math.sin(2 * angle)


def to_image(grasp: ImageGrasp, view: View) -> ImageGrasp:
    """A grasp in a view's input pixels -> the same grasp in the original image's pixels (angle unchanged: a view
    is a crop and a uniform resize)."""
    x, y, width = view.to_image(grasp.x, grasp.y, grasp.width)
    return ImageGrasp(x=x, y=y, angle=grasp.angle, width=width, quality=grasp.quality, length=grasp.length / view.scale)


def grasps_in_image(
    maps: Sequence[NDArray[np.floating]], views: Sequence[View], settings: PostprocessSettings | None = None
) -> list[ImageGrasp]:
    """Ranked grasps in image pixels from the output maps of every view of one image (best first).

    One view: its grasps mapped back, nothing else (every model that is not scale-aware). Several (the tiles of a
    scale-aware view): all tiles' grasps by descending quality, each kept unless a better one lies within
    `min_distance` input pixels of it (tiles overlap, so one cartridge is often seen twice), at most `max_grasps`.
    """
    s = settings or PostprocessSettings()
    if len(maps) != len(views):
        raise InputError(f"{len(maps)} output maps for {len(views)} views")
    found = [to_image(g, view) for m, view in zip(maps, views, strict=True) for g in grasps_from_maps(m, s)]
    if len(views) == 1:
        return found
    found.sort(key=lambda g: g.quality, reverse=True)
    radius = max(1, s.min_distance) / min(v.scale for v in views)
    kept: list[ImageGrasp] = []
    for g in found:
        if all(math.hypot(g.x - k.x, g.y - k.y) > radius for k in kept):
            kept.append(g)
            if len(kept) == s.max_grasps:
                break
    return kept
