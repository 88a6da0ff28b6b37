import math

import numpy as np
import pytest

from graspfill.grasp.rectangles import GraspRectangle, PixelConfusion, grasp_success, wrap_angle


def rect(x=50.0, y=50.0, angle=0.0, width=40.0, height=20.0) -> GraspRectangle:
    return GraspRectangle(center=(x, y), angle=angle, width=width, height=height)


def test_identical_rectangles_match_with_iou_one() -> None:
    a = rect(angle=0.3)
    assert a.iou(rect(angle=0.3)) == pytest.approx(1.0)
    assert a.angle_difference(rect(angle=0.3)) == pytest.approx(0.0)
    assert a.matches(rect(angle=0.3))


def test_ninety_degrees_apart_overlap_but_do_not_match() -> None:
    a, b = rect(angle=0.0), rect(angle=math.pi / 2)
    # 40x20 and 20x40 about one centre: intersection 20x20 = 400, union 800 + 800 - 400.
    assert a.iou(b) == pytest.approx(400 / 1200)
    assert a.angle_difference(b) == pytest.approx(math.pi / 2)
    assert not a.matches(b)


def test_angle_wraps_at_plus_minus_half_pi() -> None:
    a, b = rect(angle=math.radians(89)), rect(angle=math.radians(-89))
    assert a.angle_difference(b) == pytest.approx(math.radians(2))
    assert a.matches(b)
    assert rect(angle=math.pi / 2 + 0.1).angle == pytest.approx(-math.pi / 2 + 0.1)
    assert rect(angle=-math.pi / 2).angle == pytest.approx(math.pi / 2)
    assert wrap_angle(math.pi) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(("shift", "expected"), [(23.5, True), (24.5, False)])
def test_iou_just_above_and_below_a_quarter(shift: float, expected: bool) -> None:
    # Same-size rectangles shifted along the opening: IoU = (w - d) / (w + d), which is 0.25 at d = 0.6 w = 24.
    a, b = rect(), rect(x=50.0 + shift)
    assert a.iou(b) == pytest.approx((40 - shift) / (40 + shift))
    assert (a.iou(b) > 0.25) is expected
    assert a.matches(b) is expected


def test_angle_threshold_is_thirty_degrees() -> None:
    assert rect().matches(rect(angle=math.radians(29)))
    assert not rect().matches(rect(angle=math.radians(31)))


def test_corners_follow_the_opening_and_round_trip() -> None:
    a = rect(x=10, y=20, angle=math.radians(30), width=40, height=10)
    corners = a.corners()
    opening = corners[1] - corners[0]
    # Positive angles turn from +x towards +y (image down).
    assert opening[1] > 0 and math.atan2(opening[1], opening[0]) == pytest.approx(math.radians(30))
    b = GraspRectangle.from_corners(corners)
    assert b.center == pytest.approx(a.center) and b.angle == pytest.approx(a.angle)
    assert (b.width, b.height) == pytest.approx((40, 10))


def test_similarity_transform_moves_scales_and_turns() -> None:
    import cv2

    affine = cv2.getRotationMatrix2D((0.0, 0.0), 90.0, 2.0)  # OpenCV: +90 turns counter-clockwise as displayed
    moved = rect(x=10, y=0, angle=0.0).transformed(affine)
    assert moved.center == pytest.approx((0.0, -20.0), abs=1e-9)
    assert moved.angle == pytest.approx(math.pi / 2)  # == -pi/2 for a grasp
    assert (moved.width, moved.height) == pytest.approx((80, 40))


def test_grasp_success_uses_the_top_k_predictions() -> None:
    truth = [rect(x=200, y=200)]
    predicted = [rect(), rect(x=200, y=201)]
    assert not grasp_success(predicted, truth, top_k=1)
    assert grasp_success(predicted, truth, top_k=2)
    assert not grasp_success([], truth)


def test_pixel_confusion_counts_a_hand_worked_case() -> None:
    quality = np.array([[0.9, 0.1, 0.6], [0.4, 0.7, 0.2]])
    truth = np.array([[1, 0, 0], [1, 1, 0]], dtype=bool)
    c = PixelConfusion()
    c.add(quality, truth, threshold=0.5)
    assert (c.tp, c.fp, c.fn, c.tn) == (2, 1, 1, 2)
    assert c.accuracy == pytest.approx(4 / 6)
    assert c.precision == pytest.approx(2 / 3) and c.recall == pytest.approx(2 / 3) and c.f1 == pytest.approx(2 / 3)
    c.add(np.zeros((2, 3)), np.zeros((2, 3), dtype=bool))  # a second image adds six true negatives
    assert c.tn == 8 and c.accuracy == pytest.approx(10 / 12)
