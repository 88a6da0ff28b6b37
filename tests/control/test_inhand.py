"""The cartridge's pose in the hand, fitted from a ray-cast wrist-camera depth image."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import GEOMETRY, INTRINSICS, T_TOOL_CAMERA, raycast_cylinders

from graspfill.control.inhand import measure_in_hand
from graspfill.errors import LocalizationError
from graspfill.frames import invert, make_transform, rot_x, rot_z
from graspfill.interfaces import RGBDFrame


def in_hand_frame(T_tcp_cartridge: np.ndarray, diameter: float = 0.032, length: float = 0.12) -> RGBDFrame:
    T_camera_cartridge = invert(T_TOOL_CAMERA) @ GEOMETRY.T_tool_tcp @ T_tcp_cartridge
    cylinder = (T_camera_cartridge[:3, 3], T_camera_cartridge[:3, 1], diameter / 2, length / 2)
    # A floor 0.6 m in front of the camera behind the cartridge, so its ends are seen against a background.
    depth = raycast_cylinders(INTRINSICS, [cylinder], (np.array([0.0, 0.0, 0.6]), np.array([0.0, 0.0, 1.0])))
    rgb = np.zeros((*depth.shape, 3), np.uint8)
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=INTRINSICS, T_base_tool=np.eye(4))


@pytest.mark.parametrize(("tilt_deg", "yaw_deg", "dz", "dy"), [(0.0, 0.0, 0.0, 0.0), (1.5, 0.0, 0.002, 0.015),
                                                              (-3.0, 2.0, -0.003, -0.02)])  # fmt: skip
def test_the_fitted_axis_matches_the_true_grip(tilt_deg: float, yaw_deg: float, dz: float, dy: float) -> None:
    R = rot_x(np.deg2rad(tilt_deg)) @ rot_z(np.deg2rad(yaw_deg))
    T_true = make_transform(R, (0.0, dy, dz))
    m = measure_in_hand(in_hand_frame(T_true), T_TOOL_CAMERA, GEOMETRY, diameter=0.032, expected_length=0.12)
    T_tcp = invert(GEOMETRY.T_tool_tcp) @ m.T_tool_cartridge
    axis_true = T_true[:3, 1]
    axis = T_tcp[:3, 1]
    assert np.degrees(np.arccos(min(1.0, abs(axis @ axis_true)))) < 0.2
    # The fitted origin lies on the true axis (within 0.3 mm).
    rel = T_tcp[:3, 3] - T_true[:3, 3]
    assert np.linalg.norm(rel - (rel @ axis_true) * axis_true) < 3e-4
    assert m.tilt_deg == pytest.approx(np.degrees(np.arccos(abs(axis_true[1]))), abs=0.2)
    # The cartridge's centre is dy along the TCP y: the longer end goes in first.
    assert m.in_hand.front_length == pytest.approx(0.06 + abs(dy), abs=0.004)
    assert m.in_hand.rear_length == pytest.approx(0.06 - abs(dy), abs=0.004)
    assert m.in_hand.measured and m.rms_mm < 0.2


def test_no_cartridge_in_view_is_a_localization_error() -> None:
    far = make_transform(translation=(0.0, 0.0, 0.5))  # nowhere near the fingers
    with pytest.raises(LocalizationError, match="cartridge pixels"):
        measure_in_hand(in_hand_frame(far), T_TOOL_CAMERA, GEOMETRY, diameter=0.032)


def test_a_pitched_grip_is_measured_against_its_planned_pitch() -> None:
    # Planned: the front end tipped 10 deg towards the fingertips; really 1 deg more and 1 mm lower.
    pitch = np.deg2rad(10.0)
    T_true = make_transform(rot_x(pitch + np.deg2rad(1.0)), (0.0, 0.0, 0.001))
    frame = in_hand_frame(T_true)
    m = measure_in_hand(frame, T_TOOL_CAMERA, GEOMETRY, diameter=0.032, expected_length=0.12, pitch=pitch)
    T_tcp = invert(GEOMETRY.T_tool_tcp) @ m.T_tool_cartridge
    assert np.degrees(np.arccos(min(1.0, abs(T_tcp[:3, 1] @ T_true[:3, 1])))) < 0.3
    assert m.tilt_deg == pytest.approx(1.0, abs=0.3)  # off the planned pitch, not off square
    assert m.in_hand.pitch == pitch
    # Read as if square, the same view is 11 deg off (a grip the controller would call turned).
    square = measure_in_hand(frame, T_TOOL_CAMERA, GEOMETRY, diameter=0.032, expected_length=0.12)
    assert square.tilt_deg > 8.0
