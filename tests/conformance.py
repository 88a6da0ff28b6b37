"""Checks that a device honours its protocol in behaviour, not only in method names (isinstance on a
runtime-checkable Protocol checks names alone)."""

from __future__ import annotations

import numpy as np

from graspfill.interfaces import Camera, Gripper, GripperState, RGBDFrame, Robot


def assert_robot_behaves(robot: object) -> None:
    assert isinstance(robot, Robot)
    T = np.asarray(robot.tool_pose(), dtype=float)
    assert T.shape == (4, 4) and np.isfinite(T).all()
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
    assert np.linalg.det(T[:3, :3]) > 0.0 and np.allclose(T[3], (0, 0, 0, 1))
    q = np.asarray(robot.joint_positions(), dtype=float)
    assert q.shape == (6,) and np.isfinite(q).all()
    assert robot.is_reachable(T) is True  # where it stands
    assert robot.is_protective_stopped() is False
    assert isinstance(robot.elapsed(), float) and robot.elapsed() >= 0.0


def assert_gripper_behaves(gripper: object) -> None:
    assert isinstance(gripper, Gripper)
    assert 0.0 < float(gripper.max_width) <= 0.2
    state = gripper.state()
    assert isinstance(state, GripperState) and 0.0 <= state.width <= gripper.max_width + 1e-9


def assert_camera_behaves(camera: object) -> None:
    assert isinstance(camera, Camera)
    frame = camera.capture()
    assert isinstance(frame, RGBDFrame)
    h, w = frame.depth.shape
    assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
    intrinsics = camera.intrinsics() if callable(camera.intrinsics) else camera.intrinsics
    assert (intrinsics.width, intrinsics.height) == (w, h)
    assert np.isfinite(frame.depth).all() and (frame.depth >= 0).all()
