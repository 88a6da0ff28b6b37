"""The cycle's poses: views, where the released cartridge lies, the hand's reach, the grip's shift and pitch."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from handmade import GEOMETRY, PARAMS, hole

from graspfill.config import CellSpec
from graspfill.control.chain import BaseGrasp
from graspfill.control.poses import (
    face_view_pose,
    grasp_shift,
    insertion_depths,
    nominal_in_hand,
    pick_shifts,
    platform_view_pose,
    released_cartridge,
    tcp_from_tool,
)
from graspfill.control.steps import (
    plan_pick,
)
from graspfill.control.types import GripperGeometry, InHand
from graspfill.frames import look_at, make_transform, rot_y


def test_the_released_cartridge_lies_on_the_hole_axis_from_where_the_insertion_leaves_it() -> None:
    axis = rot_y(np.deg2rad(20.0)) @ np.array([1.0, 0.0, 0.0])
    h = hole(0.05, axis=axis)
    in_hand = nominal_in_hand(0.032, 0.12, GEOMETRY)
    r, half, T = released_cartridge(h, in_hand, GEOMETRY, PARAMS)
    np.testing.assert_allclose(T[:3, 2], axis, atol=1e-12)  # the cylinder's axis is the hole's
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    rear = float((T[:3, 3] - half * axis - h.point) @ axis)
    _, s_rear = insertion_depths(in_hand, GEOMETRY, PARAMS)
    assert rear == pytest.approx(s_rear) and half == pytest.approx(0.06)
    np.testing.assert_allclose(np.cross(T[:3, 3] - h.point, axis), 0.0, atol=1e-12)
    assert r == pytest.approx(0.016 + 0.004)


def test_viewing_points_look_at_the_face_and_the_platform() -> None:
    cell = CellSpec()
    T_tool_camera = look_at((-0.06, 0.0, 0.03), (0.0, 0.0, 0.15), up=(-1.0, 0.0, 0.0))
    for T_tool, target, direction in (
        (face_view_pose(cell, T_tool_camera), cell.face_center, (1.0, 0.0, 0.0)),
        (platform_view_pose(cell, T_tool_camera), cell.platform_center, (0.0, 0.0, -1.0)),
    ):
        T_cam = T_tool @ T_tool_camera
        np.testing.assert_allclose(T_cam[:3, 2], direction, atol=1e-12)
        np.testing.assert_allclose(T_cam[:3, 3] + cell.view_distance * np.asarray(direction), target, atol=1e-12)


def test_the_hand_reach_grows_with_the_cartridge_tilt_in_the_grip() -> None:
    from graspfill.control.poses import hand_reach_along_cartridge

    square = nominal_in_hand(0.032, 0.2, GEOMETRY)
    assert hand_reach_along_cartridge(square, GEOMETRY) == pytest.approx(GEOMETRY.reach(1.0))
    # Its front end pitched 3 deg towards the flange: the flange corner 0.16 m up comes forward by 0.16 sin 3 deg.
    tilted = replace(square, T_tool_cartridge=square.T_tool_cartridge @ make_transform(rot_x_deg(-3.0)))
    grown = hand_reach_along_cartridge(tilted, GEOMETRY)
    assert grown == pytest.approx(GEOMETRY.reach(1.0) * np.cos(np.deg2rad(3)) + 0.16 * np.sin(np.deg2rad(3)), abs=1e-4)


def rot_x_deg(deg: float) -> np.ndarray:
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


SIM_LIKE_HAND = SimpleNamespace(
    finger_width=0.006, tip_z=0.16, tcp_z=0.1548, half_extent_x=0.038, finger_thickness=0.002, pad_thickness=0.001,
    outline=((0.0, 0.024, 0.038), (0.024, 0.100, 0.030), (0.100, 0.160, 0.003)),
)  # fmt: skip


def sim_like_geometry() -> GripperGeometry:
    camera = make_transform(translation=(-0.07, 0.0, 0.035))
    arm = SimpleNamespace(gripper=SIM_LIKE_HAND, T_tool_tcp=make_transform(translation=(0, 0, 0.1548)),
                          max_width=0.085, T_tool_camera_nominal=camera)  # fmt: skip
    return GripperGeometry.from_arm(arm)


def test_a_short_cartridge_is_gripped_pitched_so_that_half_of_it_goes_in() -> None:
    from graspfill.control.poses import grasp_pitch, hand_reach_along_cartridge

    g = sim_like_geometry()
    length, d = 0.08, 0.007

    def inside(hand: InHand) -> float:
        return hand.front_length - hand_reach_along_cartridge(hand, g) - PARAMS.face_clearance

    # Held square at its very end, the 38 mm coupling lets only 32 of its 80 mm in: it would tip out.
    shift = grasp_shift(length, g, PARAMS)
    square = nominal_in_hand(d, length, g, flip=True, shift=shift)
    assert inside(square) < 0.5 * length
    pitch = grasp_pitch(length, d, g, PARAMS)
    assert np.rad2deg(pitch) == pytest.approx(10.0)  # the first of grasp_pitches_deg that is enough
    lying = BaseGrasp(np.array([0.0, -0.3, d]), yaw=0.0, opening=d, quality=0.9, depth=0.3, extent=(0.04, 0.04))
    steps, hand = plan_pick(lying, length, g, PARAMS)
    assert hand.pitch == pitch and inside(hand) >= 0.5 * length
    T_tool = next(s for s in steps if s.name == "pick").target
    T_tcp = tcp_from_tool(T_tool, g)
    assert abs(T_tcp[2, 0]) < 1e-12  # the fingers still open horizontally, across the cartridge
    # The believed cartridge lies where the cartridge lies: its axis horizontal along the grasp, at its height.
    T_cart = T_tool @ hand.T_tool_cartridge
    assert abs(T_cart[2, 1]) < 1e-12 and abs(T_cart[0, 1]) < 1e-12
    assert T_cart[2, 3] == pytest.approx(d / 2)
    # The fingertips' lowest corner stays above the platform (z = 0).
    corners = [T_tcp @ [x, y, g.fingertip_below_tcp, 1.0] for x in (-0.004, 0.004) for y in (-0.003, 0.003)]
    assert min(c[2] for c in corners) >= PARAMS.platform_clearance - 1e-9
    # A long cartridge goes half in held square; and a hand without an outline gains nothing by leaning.
    assert grasp_pitch(0.2, 0.032, g, PARAMS) == 0.0
    assert grasp_pitch(length, d, GEOMETRY, PARAMS) == 0.0


def test_pick_shifts_stop_short_of_the_rear_end_and_behind_the_middle() -> None:
    # Field: planned 41 mm behind the middle, the pads' edge may come to 15 mm from the rear end (70 mm back):
    # the 4 cm slide is cut to 29 mm; the -2 cm one stays; one that would pass the middle is dropped.
    assert pick_shifts(0.041, (0.02, -0.02, 0.04), rear_most=0.07) == pytest.approx([0.041, 0.061, 0.021, 0.07])
    assert pick_shifts(0.01, (0.02, -0.02), rear_most=0.07) == pytest.approx([0.01, 0.03])
    # A short cartridge planned at its rear-most grip already: slides back go nowhere, each shift is tried once.
    assert pick_shifts(0.02, (0.02, -0.02, 0.04), rear_most=0.012) == pytest.approx([0.02, 0.0])
