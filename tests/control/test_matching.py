"""Matching grasps to holes, and the other cartridges round a pick, on hand-made detections."""

from __future__ import annotations

import numpy as np
import pytest
from handmade import GEOMETRY, PARAMS, grasp, hole

from graspfill.control.chain import BaseGrasp
from graspfill.control.matching import match_grasps_to_holes, suppress_duplicate_grasps
from graspfill.control.types import CycleParams


def test_matching_takes_grasps_by_quality_one_to_one_to_the_nearest_fitting_hole() -> None:
    grasps = [grasp(0.0, -0.30, 0.5), grasp(0.0, 0.05, 0.9), grasp(0.05, 0.0, 0.7)]
    holes = [hole(-0.10), hole(0.06), hole(0.0, diameter=0.030)]  # the last is narrower than any cartridge
    matches = match_grasps_to_holes(grasps, holes, PARAMS, GEOMETRY)
    assert [(m.grasp_index, m.hole_index) for m in matches] == [(1, 1), (2, 0)]
    # The best grasp took the hole nearest to it; the weakest found no free hole that fits.
    assert all(m.hole_index != 2 for m in matches)


def test_matching_respects_clearance_limits_and_unknown_diameters() -> None:
    g = [grasp(0.0, 0.0, 0.9, opening=0.040)]
    assert match_grasps_to_holes(g, [hole(0.0, diameter=0.041)], PARAMS, GEOMETRY) == []  # 1 mm < 2 mm clearance
    assert len(match_grasps_to_holes(g, [hole(0.0, diameter=None)], PARAMS, GEOMETRY)) == 1
    tight = CycleParams(max_clearance=0.01)
    assert match_grasps_to_holes(g, [hole(0.0, diameter=0.070)], tight, GEOMETRY) == []
    # Filled holes are not offered again; a grasp wider than the gripper is never used.
    assert match_grasps_to_holes(g, [hole(0.0)], PARAMS, GEOMETRY, skip_holes=[0]) == []
    assert match_grasps_to_holes([grasp(0, 0, 0.9, opening=0.09)], [hole(0.0, 0.2)], PARAMS, GEOMETRY) == []


def test_duplicate_grasps_on_one_cartridge_are_suppressed() -> None:
    # yaw 0: opening along x, the cartridge axis along y. Two grasps 8 cm apart along the same axis are one
    # cartridge; a grasp 4 cm to the side is the neighbouring cartridge.
    a = grasp(0.0, 0.00, 0.9)
    same = grasp(0.002, 0.08, 0.8)
    neighbour = grasp(0.04, 0.00, 0.7)
    kept = suppress_duplicate_grasps([same, neighbour, a], axis_reach=0.1)
    assert kept == [a, neighbour]


def test_other_cartridges_seen_become_obstacles_and_the_target_does_not() -> None:
    from graspfill.control.matching import seen_cartridges

    target = BaseGrasp(np.array([0.0, -0.3, 0.032]), 0.0, 0.032, 0.9, 0.3, extent=(0.05, 0.15))
    same = BaseGrasp(np.array([0.0, -0.24, 0.032]), 0.0, 0.032, 0.8, 0.3)  # further along the same cartridge
    other = BaseGrasp(np.array([0.1, -0.3, 0.032]), 0.0, 0.032, 0.7, 0.3, extent=(0.1, 0.1))
    cylinders = seen_cartridges([target, same, other], target, lambda d: 0.2, 0.0)
    assert len(cylinders) == 1
    radius, half, T = cylinders[0]
    assert radius == pytest.approx(0.016) and half == pytest.approx(0.1)
    np.testing.assert_allclose(T[:3, 3], [0.1, -0.3, 0.016], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], other.axis_direction, atol=1e-12)  # cylinder z along the cartridge
