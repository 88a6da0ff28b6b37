"""The frame chain (eq. 6) against hand-computed geometry."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import raycast_cylinders

from graspfill.control.chain import depth_at, extent_along_axis, grasp_to_base, hole_to_base, wrap_half_turn
from graspfill.errors import LocalizationError
from graspfill.frames import Intrinsics, invert, make_transform, rot_x, rot_z
from graspfill.interfaces import HoleDetection, HoleEstimate, ImageGrasp, RGBDFrame

K = Intrinsics(fx=600.0, fy=600.0, cx=319.5, cy=239.5, width=640, height=480)
# Flange 0.5 m up, tool z pointing down; the camera 0.1 m further along the tool z-axis, same axes as the tool.
T_BASE_TOOL_DOWN = make_transform(np.diag([1.0, -1.0, -1.0]), (0.1, -0.3, 0.5))
T_TOOL_CAMERA = make_transform(translation=(0.0, 0.0, 0.1))


def test_grasp_under_a_downward_camera() -> None:
    # 60 px right of the principal point at 0.4 m: 60 / 600 * 0.4 = 0.04 m along camera x = base x.
    grasp = ImageGrasp(x=379.5, y=239.5, angle=0.0, width=30.0, quality=0.9)
    g = grasp_to_base(grasp, 0.4, K, T_BASE_TOOL_DOWN, T_TOOL_CAMERA)
    np.testing.assert_allclose(g.position, [0.14, -0.3, 0.0], atol=1e-12)
    assert g.opening == pytest.approx(30 / 600 * 0.4)
    assert g.yaw == pytest.approx(0.0)
    assert g.quality == 0.9


def test_image_angle_maps_to_yaw_with_the_camera_y_flip() -> None:
    # Image (cos, sin) = (1, 1)/sqrt2 is camera (x, y); camera y is base -y, so the base direction is (1, -1).
    g = grasp_to_base(ImageGrasp(320, 240, np.pi / 4, 20, 0.5), 0.4, K, T_BASE_TOOL_DOWN, T_TOOL_CAMERA)
    assert g.yaw == pytest.approx(-np.pi / 4)
    # Image pi/2 (opening along the rows) is base -y, the same grasp as +y: yaw pi/2 by the (-pi/2, pi/2] rule.
    g = grasp_to_base(ImageGrasp(320, 240, np.pi / 2, 20, 0.5), 0.4, K, T_BASE_TOOL_DOWN, T_TOOL_CAMERA)
    assert g.yaw == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(g.axis_direction, [-1.0, 0.0, 0.0], atol=1e-12)


def test_tool_yaw_rotates_the_grasp() -> None:
    # The same image grasp seen with the flange turned 90 deg about the vertical turns 90 deg in the base.
    T_turned = T_BASE_TOOL_DOWN @ make_transform(rot_z(np.pi / 2))
    g = grasp_to_base(ImageGrasp(379.5, 239.5, 0.0, 30.0, 0.9), 0.4, K, T_turned, T_TOOL_CAMERA)
    # Camera x = tool x, so the point moves 0.04 m along the turned tool x-axis.
    direction = T_turned[:3, :3] @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(g.position, np.array([0.1, -0.3, 0.0]) + 0.04 * direction, atol=1e-12)
    assert g.yaw == pytest.approx(wrap_half_turn(np.arctan2(direction[1], direction[0])))
    assert abs(g.yaw) == pytest.approx(np.pi / 2)


def test_opening_under_a_tilted_camera_is_the_metric_jaw_distance() -> None:
    # A camera rolled 30 deg about its x-axis still gives the true distance between the two jaw points.
    T_tool_camera = make_transform(rot_x(np.deg2rad(30.0)), (0.0, 0.0, 0.1))
    g = grasp_to_base(ImageGrasp(320, 240, 0.0, 60.0, 0.9), 0.3, K, T_BASE_TOOL_DOWN, T_tool_camera)
    assert g.opening == pytest.approx(60 / 600 * 0.3)


def test_depth_is_the_median_of_valid_pixels() -> None:
    depth = np.zeros((480, 640), np.float32)
    depth[237:244, 317:324] = 0.35
    depth[240, 320] = 2.0  # a flying pixel
    depth[238, 318] = 0.0  # a hole in the depth
    assert depth_at(depth, 320, 240) == pytest.approx(0.35)
    g = grasp_to_base(ImageGrasp(320, 240, 0.0, 30.0, 0.9), depth, K, T_BASE_TOOL_DOWN, T_TOOL_CAMERA)
    assert g.depth == pytest.approx(0.35)
    with pytest.raises(LocalizationError, match="no valid depth"):
        depth_at(depth, 100, 100)
    with pytest.raises(LocalizationError, match="outside"):
        depth_at(depth, 700, 100)


def test_hole_in_front_of_a_horizontal_camera() -> None:
    # Camera looking along base +x: camera x = base -y, camera y = base -z, camera z = base +x.
    R = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    T_base_tool = make_transform(R, (0.1, 0.0, 0.2))
    estimate = HoleEstimate(
        point=np.array([0.01, 0.02, 0.3]),
        axis=np.array([0.0, 0.0, 2.0]),
        detection=HoleDetection((0, 0, 10, 10), 0.8),
        diameter=0.04,
    )
    hole = hole_to_base(estimate, T_base_tool, T_TOOL_CAMERA)
    # Camera at (0.2, 0, 0.2); +0.3 along x, -0.01 along y, -0.02 along z.
    np.testing.assert_allclose(hole.point, [0.5, -0.01, 0.18], atol=1e-12)
    np.testing.assert_allclose(hole.axis, [1.0, 0.0, 0.0], atol=1e-12)
    assert hole.diameter == 0.04 and hole.confidence == 0.8
    # An axis handed back pointing at the camera is turned to point into the face.
    flipped = HoleEstimate(estimate.point, -estimate.axis, estimate.detection, diameter=0.04)
    np.testing.assert_allclose(hole_to_base(flipped, T_base_tool, T_TOOL_CAMERA).axis, [1.0, 0.0, 0.0], atol=1e-12)


def test_wrap_half_turn() -> None:
    assert wrap_half_turn(np.pi) == pytest.approx(0.0)
    assert wrap_half_turn(-np.pi / 2) == pytest.approx(np.pi / 2)
    assert wrap_half_turn(3 * np.pi / 4) == pytest.approx(-np.pi / 4)


def test_extent_along_the_axis_finds_the_cartridge_ends_in_the_depth_image() -> None:
    K_small = Intrinsics.from_fovy(np.deg2rad(42.5), 320, 240)
    T_base_camera = T_BASE_TOOL_DOWN @ T_TOOL_CAMERA  # 0.4 m up, looking down
    T_camera_base = invert(T_base_camera)
    # A 32 mm cartridge lying along base y from y = -0.04 to 0.08 on the platform (z = 0).
    centre = T_camera_base @ np.array([0.1, -0.3 + 0.02, 0.016, 1.0])
    axis = T_camera_base[:3, :3] @ np.array([0.0, 1.0, 0.0])
    plane = (T_camera_base[:3, 3], T_camera_base[:3, 2])
    depth = raycast_cylinders(K_small, [(centre[:3], axis, 0.016, 0.06)], plane)
    frame = RGBDFrame(np.zeros((240, 320, 3), np.uint8), depth, K_small, T_BASE_TOOL_DOWN)
    u, v = K_small.project((T_camera_base @ np.array([0.1, -0.3, 0.032, 1.0]))[:3])
    g = grasp_to_base(ImageGrasp(u, v, 0.0, 20.0, 0.9), depth, K_small, T_BASE_TOOL_DOWN, T_TOOL_CAMERA)
    np.testing.assert_allclose(g.position, [0.1, -0.3, 0.032], atol=1.5e-3)
    back, forward = extent_along_axis(g, frame, T_TOOL_CAMERA)
    # axis_direction for yaw 0 is +y: 4 cm to the end behind, 8 cm to the end ahead (2 mm sampling).
    assert back == pytest.approx(0.04, abs=0.004)
    assert forward == pytest.approx(0.08, abs=0.004)
    # A line that runs out of the image before the cartridge ends gives no extent.
    long_depth = raycast_cylinders(K_small, [(centre[:3], axis, 0.016, 0.5)], plane)
    assert extent_along_axis(g, RGBDFrame(frame.rgb, long_depth, K_small, T_BASE_TOOL_DOWN), T_TOOL_CAMERA) is None


def test_pixels_without_depth_are_no_end_of_the_cartridge() -> None:
    K_small = Intrinsics.from_fovy(np.deg2rad(42.5), 320, 240)
    T_camera_base = invert(T_BASE_TOOL_DOWN @ T_TOOL_CAMERA)
    centre = T_camera_base @ np.array([0.1, -0.3 + 0.02, 0.016, 1.0])  # from y = -0.04 to 0.08 as above
    axis = T_camera_base[:3, :3] @ np.array([0.0, 1.0, 0.0])
    depth = raycast_cylinders(K_small, [(centre[:3], axis, 0.016, 0.06)], (T_camera_base[:3, 3], T_camera_base[:3, 2]))
    u, v = K_small.project((T_camera_base @ np.array([0.1, -0.3, 0.032, 1.0]))[:3])
    g = grasp_to_base(ImageGrasp(u, v, 0.0, 20.0, 0.9), depth, K_small, T_BASE_TOOL_DOWN, T_TOOL_CAMERA)

    def blind(y0: float, y1: float) -> np.ndarray:
        out = depth.copy()
        for y in np.arange(y0, y1, 0.001):
            pu, pv = np.rint(K_small.project((T_camera_base @ np.array([0.1, -0.3 + y, 0.032, 1.0]))[:3])).astype(int)
            out[pv - 1 : pv + 2, pu - 1 : pu + 2] = 0.0
        return out

    def extent(d: np.ndarray, **kw):
        return extent_along_axis(g, RGBDFrame(np.zeros((240, 320, 3), np.uint8), d, K_small, T_BASE_TOOL_DOWN),
                                 T_TOOL_CAMERA, **kw)  # fmt: skip

    # A shadow 2 cm long over the cartridge ahead of the grasp: that side is unknown, not ended there (it was
    # taken for the end: 66 mm of a 200 mm cartridge, field seed 101); with the length known the end behind
    # places it.
    assert extent(blind(0.03, 0.05)) is None
    back, forward = extent(blind(0.03, 0.05), length=0.12)
    assert back == pytest.approx(0.04, abs=0.004) and forward == pytest.approx(0.08, abs=0.004)
    # A few lost pixels on the way (about 5 mm) are passed over.
    back, forward = extent(blind(0.03, 0.032))
    assert back == pytest.approx(0.04, abs=0.004) and forward == pytest.approx(0.08, abs=0.004)


def test_extent_with_a_known_length_needs_one_end_in_view() -> None:
    K_small = Intrinsics.from_fovy(np.deg2rad(42.5), 320, 240)
    T_camera_base = invert(T_BASE_TOOL_DOWN @ T_TOOL_CAMERA)
    axis = T_camera_base[:3, :3] @ np.array([0.0, 1.0, 0.0])
    plane = (T_camera_base[:3, 3], T_camera_base[:3, 2])
    # A 0.6 m cartridge whose near end is 4 cm behind the grasp and whose far end is well out of the image.
    centre = T_camera_base @ np.array([0.1, -0.3 + 0.26, 0.016, 1.0])
    depth = raycast_cylinders(K_small, [(centre[:3], axis, 0.016, 0.30)], plane)
    frame = RGBDFrame(np.zeros((240, 320, 3), np.uint8), depth, K_small, T_BASE_TOOL_DOWN)
    u, v = K_small.project((T_camera_base @ np.array([0.1, -0.3, 0.032, 1.0]))[:3])
    g = grasp_to_base(ImageGrasp(u, v, 0.0, 20.0, 0.9), depth, K_small, T_BASE_TOOL_DOWN, T_TOOL_CAMERA)
    assert extent_along_axis(g, frame, T_TOOL_CAMERA) is None  # length unknown: the far end is not seen
    back, forward = extent_along_axis(g, frame, T_TOOL_CAMERA, length=0.60)
    assert back == pytest.approx(0.04, abs=0.004)
    assert forward == pytest.approx(0.56, abs=0.004)
    # Asked for both ends (as the controller asks first), one end is not enough.
    assert extent_along_axis(g, frame, T_TOOL_CAMERA, length=0.60, one_end_enough=False) is None
    # An end seen farther away than the whole known length (the walk ran on into a cartridge lying end to end
    # with this one) is not trusted.
    assert extent_along_axis(g, frame, T_TOOL_CAMERA, length=0.005) is None


def test_extent_stops_at_something_nearer_than_the_ridge() -> None:
    # The robot's own finger seen over the cartridge hides it: that side is unknown, not an end.
    K_small = Intrinsics.from_fovy(np.deg2rad(42.5), 320, 240)
    T_camera_base = invert(T_BASE_TOOL_DOWN @ T_TOOL_CAMERA)
    axis = T_camera_base[:3, :3] @ np.array([0.0, 1.0, 0.0])
    plane = (T_camera_base[:3, 3], T_camera_base[:3, 2])
    centre = T_camera_base @ np.array([0.1, -0.3 + 0.02, 0.016, 1.0])
    depth = raycast_cylinders(K_small, [(centre[:3], axis, 0.016, 0.06)], plane)
    frame = RGBDFrame(np.zeros((240, 320, 3), np.uint8), depth, K_small, T_BASE_TOOL_DOWN)
    u, v = K_small.project((T_camera_base @ np.array([0.1, -0.3, 0.032, 1.0]))[:3])
    g = grasp_to_base(ImageGrasp(u, v, 0.0, 20.0, 0.9), depth, K_small, T_BASE_TOOL_DOWN, T_TOOL_CAMERA)
    finger_at = T_camera_base @ np.array([0.1, -0.3 + 0.06, 0.032, 1.0])
    fu, fv = np.rint(K_small.project(finger_at[:3])).astype(int)
    occluded = depth.copy()
    occluded[fv - 12 : fv + 12, fu - 12 : fu + 12] = 0.15  # 15 cm from the camera
    hidden = RGBDFrame(frame.rgb, occluded, K_small, T_BASE_TOOL_DOWN)
    assert extent_along_axis(g, hidden, T_TOOL_CAMERA) is None
    back, forward = extent_along_axis(g, hidden, T_TOOL_CAMERA, length=0.12)
    assert back == pytest.approx(0.04, abs=0.004)
    assert forward == pytest.approx(0.08, abs=0.004)


def _oblique_platform_scene(neighbour_gap: float | None = None) -> tuple[RGBDFrame, np.ndarray]:
    """A Ø32 mm cartridge along base y at x = 0.1 on the platform (z = 0), seen by a camera 0.3 m up and 0.12 m
    to its side, looking down and inwards (as the wrist camera sees a pick); optionally a parallel neighbour
    `neighbour_gap` away on the far side. Returns the frame and T_base_camera."""
    from graspfill.frames import look_at

    K_cam = Intrinsics.from_fovy(np.deg2rad(42.5), 640, 480)
    T_base_camera = look_at(np.array([0.22, -0.3, 0.3]), np.array([0.1, -0.3, 0.0]), up=(0.0, 1.0, 0.0))
    T_camera_base = invert(T_base_camera)
    axis = T_camera_base[:3, :3] @ np.array([0.0, 1.0, 0.0])
    cylinders = [((T_camera_base @ np.array([0.1, -0.3, 0.016, 1.0]))[:3], axis, 0.016, 0.1)]
    if neighbour_gap is not None:
        x = 0.1 - 0.032 - neighbour_gap
        cylinders.append(((T_camera_base @ np.array([x, -0.3, 0.016, 1.0]))[:3], axis, 0.016, 0.1))
    plane = (T_camera_base[:3, 3], T_camera_base[:3, 2])
    depth = raycast_cylinders(K_cam, cylinders, plane)
    T_base_tool = T_base_camera @ invert(T_TOOL_CAMERA)
    return RGBDFrame(np.zeros((480, 640, 3), np.uint8), depth, K_cam, T_base_tool), T_base_camera


def test_a_grasp_is_moved_onto_the_axis_of_the_cylinder_under_it() -> None:
    from dataclasses import replace

    from graspfill.control.chain import BaseGrasp, refine_on_cylinder

    frame, _ = _oblique_platform_scene()
    # The network's rectangle: 7 mm off the axis and turned 6 deg.
    grasp = BaseGrasp(np.array([0.1 + 0.007, -0.3, 0.031]), np.deg2rad(6.0), 0.032, 0.9, 0.3)
    refined = refine_on_cylinder(grasp, frame, T_TOOL_CAMERA, 0.032, 0.0)
    assert refined.position[0] == pytest.approx(0.1, abs=0.001)
    assert refined.position[2] == pytest.approx(0.032, abs=1e-9)
    assert abs(np.rad2deg(refined.yaw)) < 1.0
    # Nothing cylinder-like there (bare platform): left as it was.
    bare = replace(grasp, position=np.array([0.1, -0.2 + 0.15, 0.0]))
    assert refine_on_cylinder(bare, frame, T_TOOL_CAMERA, 0.032, 0.0) is bare


def test_finger_room_sees_past_the_cartridge_flank_but_not_a_neighbour() -> None:
    from graspfill.control.matching import fingers_have_room
    from graspfill.control.types import GripperGeometry

    geometry = GripperGeometry(finger_thickness=0.012, pad_half_length=0.011)
    # Opening along base x (TCP x), cartridge axis along base y (TCP y), approach down.
    T_pick_tcp = make_transform(np.column_stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]), (0.1, -0.3, 0.016))
    clear, _ = _oblique_platform_scene()
    # Seen from the side, the ray to the platform beside the far flank meets the cartridge first: no obstacle.
    assert fingers_have_room(T_pick_tcp, 0.032, 0.042, clear, T_TOOL_CAMERA, geometry)
    crowded, _ = _oblique_platform_scene(neighbour_gap=0.012)  # a neighbour where the far finger goes down
    assert not fingers_have_room(T_pick_tcp, 0.032, 0.042, crowded, T_TOOL_CAMERA, geometry)
    roomy, _ = _oblique_platform_scene(neighbour_gap=0.030)
    assert fingers_have_room(T_pick_tcp, 0.032, 0.042, roomy, T_TOOL_CAMERA, geometry)
