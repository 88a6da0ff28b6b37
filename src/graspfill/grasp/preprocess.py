"""The one place where images become network input and grasp rectangles become training targets.

Training, evaluation and live inference all call `prepare_view` and `network_input`, so the depth normalisation,
the RGB normalisation, the square view and the width encoding cannot drift apart (the public GR-ConvNet code
normalises width with one constant in training and another at inference, and crops evaluation images around
the ground-truth grasps; neither happens here).

- View: by default (every model without `px_per_diameter`, which is every model shipped before it) the largest
  centred square of the image, resized to the network's input size. Never derived from labels.
- Scale-aware view (a model whose `model.json` / checkpoint records `px_per_diameter` = P): the crop is chosen
  from the depth, the intrinsics and the cartridge kinds so that a cartridge's diameter spans about P input pixels
  whatever the cartridge and the camera distance (see "The scale rule" below).
- Depth: the centre is the mean of the valid pixels (not 0, negative or non-finite) within DEPTH_SCALE_M of their
  median; invalid pixels take it; then `clip((d - centre) / DEPTH_SCALE_M, -1, 1)`. Where a view takes in the floor
  beyond the platform's edge, the floor's depth moved the plain mean by centimetres and the platform no longer
  looked like the platforms trained on (a lone cartridge at the lab platform's edge went undetected in every view);
  where all lies within DEPTH_SCALE_M, as in the training images, the centre is the plain mean (the median itself
  cost GRCNN 10 points of held-out field accuracy: its Ø32 mm cartridges pull the mean off the platform).
- RGB: `rgb / 255 - mean` (per image, over all pixels and channels).
- Width: `width_px / input_size`, clipped to [0, 1] (a fraction of the input side, so it does not depend on the
  resolution the network runs at). `decode_width` is the exact inverse.

The scale rule (`crop_side`, `plan_views`, `prepare_views`)
-----------------------------------------------------------
A network learns a grasp at the size it saw it. At the shipped 160 px input, the full 480 px square of a
640x480 frame from 0.3 m shows a field cartridge (Ø32 mm) about 22 input pixels wide and a lab one (Ø7 mm) about
5: one network has to learn two objects 4.6x apart in size, and after the network's 4x down-sampling a 5 px
cartridge is about one pixel wide. A scale-aware model fixes the number of input pixels per diameter, P:

    z     = median depth of the valid pixels of the centred square (the platform; metres)
    f     = sqrt(fx * fy) of the frame's intrinsics (pixels)
    d     = the thinnest cartridge kind of the cell (metres; a thicker kind then spans more than P, never less)
    side  = clamp(round(d * f / z * input_size / P), ceil(input_size / MAX_UPSAMPLE), min(H, W))

The crop is `side` frame pixels square, resized to `input_size`. Why each part:
- d * f / z is the diameter in frame pixels (pinhole); input_size / side is the resize factor; solving
  d * f / z * input_size / side = P gives the side. Only the depth, the intrinsics and the cell's known kinds
  enter, never a label, so training, evaluation and a live cell compute the same crop. The median, not a mean:
  the platform fills most of a view, and a few metres of floor or a row of invalid pixels do not move it.
- The upper clamp is the old view: a scale that would want more than the frame gets the full centred square,
  exactly the old input; so does a crop within `SNAP_TO_SQUARE` (10 %) of it (one view with a diameter 10 % off
  P costs a quarter of the 2x2 tiles an exact crop would need). A model with P <= 22 at 160 px therefore sees
  field frames (Ø32 mm from 0.3 m: 22 px in the full square) as today's models do and zooms in on lab frames.
- The lower clamp (`MAX_UPSAMPLE` = 2) stops the crop from inventing detail: beyond twice the camera's own
  resolution a larger P only blurs.
- Where the crop is smaller than the centred square, the square is covered by a grid of such crops
  (`tile_views`: n per axis, the fewest with `TILE_OVERLAP` = 25 % overlap between neighbours, spread evenly), so
  nothing the old view showed is lost; every tile is one network input of `input_size`, run as one batch. Grasps
  of all tiles are mapped to frame pixels and merged (`postprocess.grasps_in_image`). The cost is one forward
  pass per tile: the lab at P = 12, 160 px: side ~190 px of 480, 3x3 tiles; P = 8: side ~290, 2x2 tiles.
  Pick P with that in mind (`benchmarks/grasp_speed.py --batch N` times a frame of N tiles as one call).
- Training takes one tile of each image per draw (chosen at random when augmenting, else the middle one);
  evaluation and live detection run every tile and merge. The width target stays `width / input_size` of the
  tile, so with P fixed the opening a network learns is the same number of input pixels at every scale.
- A depth with no valid pixel or a NaN, a missing or non-positive diameter, or intrinsics of another image size
  are an `InputError` with a one-line reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from graspfill.errors import InputError
from graspfill.frames import Intrinsics
from graspfill.grasp.rectangles import GraspRectangle

DEPTH_SCALE_M = 0.2
"""Depth deviation from the depth centre (metres) that maps to +-1 at the network input."""

DEPTH_CENTRE = "mean-within-scale-of-median"
"""The depth value subtracted before scaling (see the module's docstring)."""

WIDTH_NORMALISATION = "fraction-of-input-side"
"""How the width map is encoded: width in input pixels divided by the input side (stored in model.json)."""

QUALITY_REGION_FRACTION = 1.0 / 3.0
"""Training targets mark the central third of each rectangle along its opening as graspable (GG-CNN's choice)."""

SCALE_RULE = "thinnest-diameter-at-median-depth/1"
"""The scale rule of the module docstring; recorded with `px_per_diameter` in a scale-aware model."""

MAX_UPSAMPLE = 2.0
"""A scale-aware crop is at least input_size / MAX_UPSAMPLE frame pixels (no more than 2x up-sampling)."""

SNAP_TO_SQUARE = 0.9
"""A scale-aware crop of at least this fraction of the centred square is the square itself (one view, not 4)."""

TILE_OVERLAP = 0.25
"""Neighbouring tiles of a scale-aware view overlap by at least this fraction of their side."""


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


@dataclass(frozen=True)
class ScaleContext:
    """What a scale-aware view needs besides the images: the camera and the cell's cartridge kinds."""

    intrinsics: Intrinsics
    """Of the image the crop is taken from (its width and height must be the image's)."""
    diameters_m: tuple[float, ...]
    """Diameters of the cartridge kinds the cell handles, metres (the scenario's `cartridges`)."""

    def __post_init__(self) -> None:
        if not self.diameters_m:
            raise InputError("scale-aware view: the cartridge diameter is unknown (give the cell's cartridge kinds)")
        for d in self.diameters_m:
            if not (math.isfinite(d) and 0.0 < d < 1.0):
                raise InputError(f"scale-aware view: cartridge diameter must be in (0, 1) m, got {d}")


def check_px_per_diameter(px_per_diameter: float | None) -> None:
    if px_per_diameter is not None and not (math.isfinite(px_per_diameter) and 1.0 <= px_per_diameter <= 1000.0):
        raise InputError(f"px_per_diameter must be a number of input pixels in [1, 1000], got {px_per_diameter}")


def platform_depth(depth: NDArray[np.floating]) -> float:
    """The median of the valid (> 0) depths of the centred square, metres: the platform's distance."""
    d = np.asarray(depth)
    if d.ndim != 2:
        raise InputError(f"depth must be an (H, W) array, got shape {d.shape}")
    sq = square_view(d.shape[0], d.shape[1], 1)
    x0, y0 = int(sq.offset[0]), int(sq.offset[1])
    d = d[y0 : y0 + sq.side, x0 : x0 + sq.side]
    if np.isnan(d).any():
        raise InputError("depth contains NaN: mark invalid pixels with 0")
    valid = d[np.isfinite(d) & (d > 0)]
    if valid.size == 0:
        raise InputError("depth has no valid pixel (all zero, negative or non-finite)")
    return float(np.median(valid))


def crop_side(depth: NDArray[np.floating], context: ScaleContext, input_size: int, px_per_diameter: float) -> int:
    """Side in frame pixels of the square crop that shows the thinnest cartridge `px_per_diameter` input pixels
    wide (the rule in the module docstring)."""
    check_px_per_diameter(px_per_diameter)
    height, width = np.asarray(depth).shape[:2]
    k = context.intrinsics
    if (k.width, k.height) != (width, height):
        raise InputError(f"intrinsics are for {k.width}x{k.height} but the image is {width}x{height}")
    z = platform_depth(depth)
    diameter_px = min(context.diameters_m) * math.sqrt(k.fx * k.fy) / z
    ideal = diameter_px * input_size / px_per_diameter
    lowest = math.ceil(input_size / MAX_UPSAMPLE)
    square = min(height, width)
    side = min(max(round(ideal), lowest), square)
    return int(square if side >= SNAP_TO_SQUARE * square else side)


def tile_views(height: int, width: int, input_size: int, side: int) -> list[View]:
    """Square crops of `side` covering the image's centred square (one, the square itself, when side reaches
    it), row by row; neighbours overlap by at least `TILE_OVERLAP`."""
    square = square_view(height, width, input_size)
    if side >= square.side:
        return [square]
    step = side * (1.0 - TILE_OVERLAP)
    n = math.ceil((square.side - side) / step) + 1
    starts = [round(i * (square.side - side) / (n - 1)) for i in range(n)]
    x0, y0 = square.offset
    return [View(offset=(x0 + sx, y0 + sy), side=side, input_size=input_size) for sy in starts for sx in starts]


def plan_views(
    depth: NDArray[np.floating],
    input_size: int,
    px_per_diameter: float | None = None,
    context: ScaleContext | None = None,
) -> list[View]:
    """The views one image is cut into: the centred square (`px_per_diameter` None: every older model), or the
    scale-aware tiles (then `context` is required)."""
    height, width = np.asarray(depth).shape[:2]
    if px_per_diameter is None:
        return [square_view(height, width, input_size)]
    if context is None:
        raise InputError(
            f"the model is scale-aware (px_per_diameter={px_per_diameter:g}): it needs the camera intrinsics and "
            "the cell's cartridge diameters"
        )
    return tile_views(height, width, input_size, crop_side(depth, context, input_size, px_per_diameter))


def crop_view(
    rgb: NDArray[np.uint8], depth: NDArray[np.floating], view: View
) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
    """The RGB-D pair inside `view`, resized to its input size."""
    x0, y0 = int(view.offset[0]), int(view.offset[1])
    rgb_sq = rgb[y0 : y0 + view.side, x0 : x0 + view.side]
    depth_sq = depth[y0 : y0 + view.side, x0 : x0 + view.side].astype(np.float32)
    size = view.input_size
    if view.side != size:
        interp = cv2.INTER_AREA if view.side > size else cv2.INTER_LINEAR
        rgb_sq = cv2.resize(rgb_sq, (size, size), interpolation=interp)
        # Nearest keeps invalid (0) pixels from being averaged into fake depths at object edges.
        depth_sq = cv2.resize(depth_sq, (size, size), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(rgb_sq), np.ascontiguousarray(depth_sq)


def prepare_views(
    rgb: NDArray[np.uint8],
    depth: NDArray[np.floating],
    input_size: int,
    px_per_diameter: float | None = None,
    context: ScaleContext | None = None,
) -> list[tuple[NDArray[np.uint8], NDArray[np.float32], View]]:
    """THE preprocessing step of training, evaluation and live detection: an RGB-D pair -> the network's views
    (resized crops) and how each maps back to the image. One view, the centred square, unless the model is
    scale-aware (`px_per_diameter` set); see the module docstring."""
    if rgb.shape[:2] != depth.shape[:2]:
        raise InputError(f"depth shape {depth.shape[:2]} does not match the RGB image {rgb.shape[:2]}")
    views = plan_views(depth, input_size, px_per_diameter, context)
    return [(*crop_view(rgb, depth, view), view) for view in views]


def prepare_view(
    rgb: NDArray[np.uint8], depth: NDArray[np.floating], input_size: int
) -> tuple[NDArray[np.uint8], NDArray[np.float32], View]:
    """Centre-crop an RGB-D pair to a square and resize it to `input_size`: `prepare_views` of a model that is
    not scale-aware (its only view)."""
    (only,) = prepare_views(rgb, depth, input_size)
    return only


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
