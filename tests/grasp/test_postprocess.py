import math

import numpy as np
import pytest

from graspfill.grasp.postprocess import PostprocessSettings, angle_maps, grasp_rectangle, grasps_from_maps
from graspfill.grasp.preprocess import (
    DEPTH_SCALE_M,
    decode_width,
    encode_width,
    network_input,
    normalise_depth,
    prepare_view,
    target_maps,
)
from graspfill.grasp.rectangles import GraspRectangle


def planted_maps(size: int, grasps: list[tuple[float, float, float, float, float]]) -> np.ndarray:
    """Maps with Gaussian quality blobs at (x, y) and constant angle/width inside each blob."""
    maps = np.zeros((4, size, size), np.float32)
    yy, xx = np.mgrid[:size, :size]
    for x, y, angle, width, quality in grasps:
        blob = quality * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 3.0**2))
        near = blob > 0.05
        maps[0] = np.maximum(maps[0], blob)
        cos2, sin2 = angle_maps(angle)
        maps[1][near], maps[2][near] = cos2, sin2
        maps[3][near] = encode_width(width, size)
    return maps


def test_recovers_planted_grasps_best_first() -> None:
    maps = planted_maps(96, [(30, 40, math.radians(80), 24.0, 0.7), (70, 60, math.radians(-35), 12.0, 0.95)])
    grasps = grasps_from_maps(maps, PostprocessSettings(max_grasps=5, quality_threshold=0.2))
    assert len(grasps) == 2
    best, second = grasps
    assert (best.x, best.y) == (70, 60) and (second.x, second.y) == (30, 40)
    assert best.angle == pytest.approx(math.radians(-35), abs=1e-3)
    assert second.angle == pytest.approx(math.radians(80), abs=1e-3)
    assert best.width == pytest.approx(12.0, rel=1e-3) and second.width == pytest.approx(24.0, rel=1e-3)
    assert best.quality > second.quality


def test_angle_near_the_wrap_is_not_averaged_to_zero() -> None:
    # Half the blob says +89 deg, half -89 deg: smoothing sin/cos keeps the angle near +-90, not 0.
    maps = planted_maps(64, [(32, 32, math.radians(89), 10.0, 0.9)])
    cos2, sin2 = angle_maps(math.radians(-89))
    maps[1][:, :32], maps[2][:, :32] = cos2, sin2
    (grasp,) = grasps_from_maps(maps)
    assert abs(grasp.angle) > math.radians(85)
    assert -math.pi / 2 < grasp.angle <= math.pi / 2


def test_threshold_and_min_distance() -> None:
    maps = planted_maps(64, [(20, 20, 0.0, 10.0, 0.15), (40, 40, 0.0, 10.0, 0.8), (44, 40, 0.0, 10.0, 0.79)])
    grasps = grasps_from_maps(maps, PostprocessSettings(min_distance=8, quality_threshold=0.2))
    assert len(grasps) == 1  # the 0.15 peak is below threshold; the neighbour is within min_distance


def test_width_encoding_round_trips_and_targets_use_it() -> None:
    assert decode_width(encode_width(37.0, 224), 224) == pytest.approx(37.0)
    rect = GraspRectangle((32, 32), math.radians(30), 30.0, 8.0)
    maps = target_maps([rect], 64)
    inside = maps[0] > 0.5
    assert inside[32, 32] and not inside[2, 2]
    assert decode_width(maps[3][32, 32], 64) == pytest.approx(30.0)
    assert 0.5 * math.atan2(maps[2][32, 32], maps[1][32, 32]) == pytest.approx(math.radians(30))
    # The marked region is the central third along the opening: about 10 x 8 px.
    assert 60 <= inside.sum() <= 110


def test_target_maps_then_postprocess_recover_the_rectangle() -> None:
    rect = GraspRectangle((40, 24), math.radians(-60), 30.0, 12.0)
    (grasp,) = grasps_from_maps(target_maps([rect], 64), PostprocessSettings(max_grasps=1))
    assert grasp_rectangle(grasp).matches(rect)
    assert grasp.width == pytest.approx(30.0, rel=0.05)


def test_depth_normalisation_fills_invalid_pixels_and_scales() -> None:
    depth = np.full((8, 8), 0.5, np.float32)
    depth[2, 2] = 0.5 - DEPTH_SCALE_M / 2
    depth[0, 0] = 0.0
    out = normalise_depth(depth)
    mean = depth[depth > 0].mean()  # all within DEPTH_SCALE_M of the median: the plain mean
    assert out[0, 0] == pytest.approx(0.0)
    assert out[2, 2] == pytest.approx((depth[2, 2] - mean) / DEPTH_SCALE_M)
    assert out.dtype == np.float32


def test_depth_normalisation_is_not_moved_by_a_far_floor() -> None:
    # A view taking in the floor beyond the platform's edge: the platform must still read 0, as in training, not
    # sit below the mean that the floor pulls down (the floor lies further than DEPTH_SCALE_M from the median).
    depth = np.full((10, 10), 0.30, np.float32)
    depth[:3] = 0.75
    out = normalise_depth(depth)
    assert out[5, 5] == pytest.approx(0.0, abs=1e-5)
    assert out[0, 0] == pytest.approx(1.0)


def test_view_is_the_centred_square_and_maps_back() -> None:
    rgb = np.zeros((48, 64, 3), np.uint8)
    depth = np.ones((48, 64), np.float32)
    rgb_in, depth_in, view = prepare_view(rgb, depth, 24)
    assert rgb_in.shape == (24, 24, 3) and depth_in.shape == (24, 24)
    assert view.offset == (8, 0) and view.side == 48 and view.scale == 0.5
    assert view.to_image(12, 12, 10) == pytest.approx((32.0, 24.0, 20.0))
    x = network_input(rgb_in, depth_in, 4)
    assert x.shape == (4, 24, 24)
