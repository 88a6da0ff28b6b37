"""The two hole localisers on exact synthetic depth of a tilted face with a bored hole."""

from __future__ import annotations

import numpy as np
import pytest
from holes_synth import render_face_with_hole, tilted_normal

from graspfill.errors import LocalizationError
from graspfill.frames import Intrinsics
from graspfill.holes.localize import LocalizerOptions, localize, localize_paper, localize_plane
from graspfill.interfaces import HoleDetection

INTR = Intrinsics.from_fovy(np.radians(42.5), 640, 480)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


@pytest.mark.parametrize(("tilt", "azimuth"), [(0.0, 0.0), (15.0, 30.0), (30.0, 120.0), (45.0, -60.0)])
def test_plane_method_recovers_point_and_axis(tilt: float, azimuth: float) -> None:
    center = np.array([0.02, -0.015, 0.30])
    normal = tilted_normal(tilt, azimuth)
    depth, box = render_face_with_hole(INTR, center, normal, diameter=0.014)
    estimate, plane = localize_plane(HoleDetection(box=box, confidence=0.9), depth, INTR)
    assert np.linalg.norm(estimate.point - center) < 1e-3
    assert _angle_deg(estimate.axis, normal) < 1.0
    assert abs(plane.tilt_deg - _angle_deg(normal, np.array([0.0, 0.0, 1.0]))) < 1.0
    assert estimate.axis[2] > 0  # into the face, away from the camera
    deeper, _ = localize_plane(
        HoleDetection(box=box, confidence=0.9), depth, INTR, LocalizerOptions(compensation_m=0.05)
    )
    np.testing.assert_allclose(deeper.point, estimate.point + 0.05 * estimate.axis, atol=1e-9)
    assert estimate.diameter == pytest.approx(0.014, abs=0.5e-3)
    assert estimate.method == "plane"


def test_plane_method_ignores_invalid_pixels_and_outliers() -> None:
    rng = np.random.default_rng(3)
    center, normal = np.array([0.0, 0.01, 0.32]), tilted_normal(30.0, 200.0)
    depth, box = render_face_with_hole(INTR, center, normal, diameter=0.014)
    depth[rng.random(depth.shape) < 0.3] = 0.0  # D435-style dropouts
    outliers = rng.random(depth.shape) < 0.1
    depth[outliers] *= 0.9  # a rock protrusion / flying pixels
    depth += (rng.normal(0.0, 0.0003, depth.shape) * (depth > 0)).astype(np.float32)
    estimate = localize(HoleDetection(box=box, confidence=0.9), depth, INTR)
    assert np.linalg.norm(estimate.point - center) < 1e-3
    assert _angle_deg(estimate.axis, normal) < 1.0


def test_paper_method_square_on_face() -> None:
    center = np.array([-0.01, 0.02, 0.30])
    depth, box = render_face_with_hole(INTR, center, tilted_normal(0.0), diameter=0.014)
    estimate = localize_paper(HoleDetection(box=box, confidence=0.9), depth, INTR)
    assert np.linalg.norm(estimate.point - center) < 1e-3
    np.testing.assert_allclose(estimate.axis, [0.0, 0.0, 1.0])
    assert estimate.diameter == pytest.approx(0.014, abs=0.5e-3)
    deeper = localize_paper(
        HoleDetection(box=box, confidence=0.9), depth, INTR, LocalizerOptions(method="paper", compensation_m=0.05)
    )
    assert deeper.point[2] == pytest.approx(estimate.point[2] + 0.05)


def test_paper_method_on_tilted_face_misses_the_axis_by_the_tilt() -> None:
    """What the robust method is for: the paper's axis is the optical axis whatever the face does."""
    center, normal = np.array([0.0, 0.0, 0.30]), tilted_normal(30.0)
    depth, box = render_face_with_hole(INTR, center, normal, diameter=0.014)
    detection = HoleDetection(box=box, confidence=0.9)
    paper = localize_paper(detection, depth, INTR)
    assert np.linalg.norm(paper.point - center) < 3e-3  # the point is still close ...
    assert _angle_deg(paper.axis, normal) == pytest.approx(30.0, abs=0.5)  # ... the axis is not


@pytest.mark.parametrize("method", ["plane", "paper"])
def test_all_invalid_depth_patch_raises(method: str) -> None:
    center = np.array([0.0, 0.0, 0.30])
    depth, box = render_face_with_hole(INTR, center, tilted_normal(10.0), diameter=0.014)
    x1, y1, x2, y2 = box
    w, h = x2 - x1, y2 - y1
    depth[int(y1 - 2 * h) : int(y2 + 2 * h), int(x1 - 2 * w) : int(x2 + 2 * w)] = 0.0
    with pytest.raises(LocalizationError, match="valid depth"):
        localize(HoleDetection(box=box, confidence=0.9), depth, INTR, LocalizerOptions(method=method))


def test_non_planar_surroundings_raise_instead_of_guessing() -> None:
    rng = np.random.default_rng(0)
    depth, box = render_face_with_hole(INTR, np.array([0.0, 0.0, 0.3]), tilted_normal(0.0), diameter=0.014)
    depth = (0.2 + 0.3 * rng.random(depth.shape)).astype(np.float32)  # no surface at all, just clutter
    with pytest.raises(LocalizationError, match="plane"):
        localize_plane(HoleDetection(box=box, confidence=0.9), depth, INTR)
