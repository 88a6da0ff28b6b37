"""Eye-in-hand calibration against synthetic views of a ChArUco board rendered with a pinhole model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conformance import assert_camera_behaves, assert_robot_behaves
from scipy.spatial.transform import Rotation

from graspfill.calib.handeye import (
    METHODS,
    board_image,
    board_pose_in_base,
    calibrate,
    detect_board,
    mount_error,
    plan_views,
    solve_handeye,
)
from graspfill.config import CharucoSpec
from graspfill.errors import CalibrationError
from graspfill.frames import Intrinsics, compose, invert, make_transform, rot_x, rot_z
from graspfill.interfaces import RGBDFrame

SPEC = CharucoSpec()
BOARD_CENTER = (0.20, -0.25, 0.0)
PX_PER_MM = 3.0
# The "true" mount the calibration must find: off the flange axis and tilted a few degrees.
T_TOOL_CAMERA_TRUE = make_transform(rot_z(np.deg2rad(3.0)) @ rot_x(np.deg2rad(-8.0)), (0.004, -0.065, 0.035))


class KinematicRobot:
    """Moves instantly; reports its flange pose with optional small noise, as a real controller would."""

    def __init__(self, rng: np.random.Generator, pose_noise_mm: float = 0.0, pose_noise_deg: float = 0.0) -> None:
        self.true_pose = make_transform(translation=(0.2, -0.2, 0.4)) @ make_transform(np.diag([1.0, -1.0, -1.0]))
        self.rng = rng
        self.noise = (pose_noise_mm / 1000.0, np.deg2rad(pose_noise_deg))
        self.moves = 0

    def tool_pose(self) -> np.ndarray:
        dt = self.rng.normal(0, self.noise[0], 3) if self.noise[0] else np.zeros(3)
        dr = Rotation.from_rotvec(self.rng.normal(0, self.noise[1], 3)).as_matrix() if self.noise[1] else np.eye(3)
        return make_transform(dr, dt) @ self.true_pose

    def joint_positions(self) -> np.ndarray:
        return np.zeros(6)

    def move_linear(self, T_base_tool: np.ndarray, speed: float, acceleration: float) -> None:
        self.true_pose = np.asarray(T_base_tool, dtype=float).copy()
        self.moves += 1

    def move_joints(self, q: np.ndarray, speed: float, acceleration: float) -> None:
        raise NotImplementedError

    def is_reachable(self, T_base_tool: np.ndarray) -> bool:
        return bool(np.linalg.norm(np.asarray(T_base_tool)[:3, 3]) < 0.6)

    def is_protective_stopped(self) -> bool:
        return False

    def reset_protective_stop(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def elapsed(self) -> float:
        return 0.0


class BoardCamera:
    """Renders the board lying in the cell through a pinhole camera (cv2.warpPerspective), with blur and noise."""

    def __init__(self, robot: KinematicRobot, rng: np.random.Generator, noise_sigma: float = 2.0) -> None:
        self.robot = robot
        self.rng = rng
        self.noise_sigma = noise_sigma
        self._intrinsics = Intrinsics.from_fovy(np.deg2rad(42.5), 640, 480)
        self.board = board_image(SPEC, PX_PER_MM)
        self.T_base_board = board_pose_in_base(BOARD_CENTER, SPEC)
        self.background = rng.integers(60, 200, size=(480, 640)).astype(np.uint8)
        self.background = cv2.GaussianBlur(self.background, (0, 0), 3.0)

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def render(self, T_base_camera: np.ndarray) -> np.ndarray:
        T_camera_board = invert(T_base_camera) @ self.T_base_board
        s = 1.0 / (PX_PER_MM * 1000.0)  # metres per board-image pixel; pixel centres at (i + 0.5) * s
        A = np.array([[s, 0.0, 0.5 * s], [0.0, s, 0.5 * s], [0.0, 0.0, 1.0]])
        Rt = np.column_stack([T_camera_board[:3, 0], T_camera_board[:3, 1], T_camera_board[:3, 3]])
        H = self.intrinsics.matrix @ Rt @ A
        size = (self.intrinsics.width, self.intrinsics.height)
        warped = cv2.warpPerspective(self.board, H, size, flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.full_like(self.board, 255), H, size, flags=cv2.INTER_LINEAR) / 255.0
        image = mask * warped + (1.0 - mask) * self.background
        image = cv2.GaussianBlur(image, (0, 0), 0.6) + self.rng.normal(0, self.noise_sigma, image.shape)
        return np.clip(image, 0, 255).astype(np.uint8)

    def capture(self) -> RGBDFrame:
        gray = self.render(self.robot.true_pose @ T_TOOL_CAMERA_TRUE)
        rgb = np.repeat(gray[:, :, None], 3, axis=2)
        depth = np.full(gray.shape, 0.3, dtype=np.float32)
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=self.intrinsics, T_base_tool=self.robot.tool_pose())


def test_fakes_satisfy_the_protocols() -> None:
    rng = np.random.default_rng(0)
    robot = KinematicRobot(rng)
    assert_robot_behaves(robot)
    assert_camera_behaves(BoardCamera(robot, rng))


def test_detect_board_recovers_the_rendered_pose() -> None:
    rng = np.random.default_rng(1)
    robot = KinematicRobot(rng)
    camera = BoardCamera(robot, rng)
    pose = plan_views(BOARD_CENTER, 3, T_TOOL_CAMERA_TRUE, rng=rng)[0]
    robot.move_linear(pose, 0.1, 1.0)
    detection = detect_board(camera.capture(), SPEC)
    assert detection is not None
    assert detection.n_corners >= 15
    assert detection.reprojection_error_px < 0.5
    T_true = invert(pose @ T_TOOL_CAMERA_TRUE) @ camera.T_base_board
    t_err, r_err = mount_error(detection.T_camera_board, T_true)
    assert t_err < 1.5 and r_err < 0.5


def test_detect_board_returns_none_without_a_board() -> None:
    rng = np.random.default_rng(2)
    blank = rng.integers(0, 255, size=(480, 640, 3)).astype(np.uint8)
    frame = RGBDFrame(blank, np.ones((480, 640), np.float32), Intrinsics.from_fovy(0.75, 640, 480), np.eye(4))
    assert detect_board(frame, SPEC) is None


def test_calibrate_park_finds_the_mount_within_1mm_and_0p2deg() -> None:
    rng = np.random.default_rng(3)
    robot = KinematicRobot(rng, pose_noise_mm=0.1, pose_noise_deg=0.01)
    camera = BoardCamera(robot, rng)
    # Aim with a nominal mount that is off the true one, as a first calibration would be.
    result = calibrate(robot, camera, SPEC, BOARD_CENTER, n_views=15, method="park", rng=rng)
    t_err, r_err = mount_error(result.matrix(), T_TOOL_CAMERA_TRUE)
    assert t_err < 1.0, f"translation error {t_err:.3f} mm"
    assert r_err < 0.2, f"rotation error {r_err:.3f} deg"
    assert result.n_views >= 12
    assert result.residual_translation_mm is not None and result.residual_translation_mm < 2.0
    assert result.residual_rotation_deg is not None and result.residual_rotation_deg < 0.3


def test_every_method_solves_ideal_pairs() -> None:
    rng = np.random.default_rng(4)
    T_base_board = board_pose_in_base(BOARD_CENTER, SPEC)
    poses = plan_views(BOARD_CENTER, 12, T_TOOL_CAMERA_TRUE, rng=rng)
    boards = [invert(compose(T, T_TOOL_CAMERA_TRUE)) @ T_base_board for T in poses]
    for method in METHODS:
        t_err, r_err = mount_error(solve_handeye(poses, boards, method), T_TOOL_CAMERA_TRUE)
        assert t_err < 0.01 and r_err < 0.001, method


def test_degenerate_pose_set_raises() -> None:
    # Views that only slide over the board, never rotating: AX = XB has no unique solution.
    T_base_board = board_pose_in_base(BOARD_CENTER, SPEC)
    start = plan_views(BOARD_CENTER, 3, T_TOOL_CAMERA_TRUE, rng=np.random.default_rng(5))[0]
    poses = [make_transform(translation=(0.02 * i, 0.01 * i, 0.0)) @ start for i in range(8)]
    boards = [invert(compose(T, T_TOOL_CAMERA_TRUE)) @ T_base_board for T in poses]
    with pytest.raises(CalibrationError, match="degenerate pose set"):
        solve_handeye(poses, boards, "park")
    # Rotations about a single axis only are degenerate too.
    poses = [start @ make_transform(rot_z(np.deg2rad(10.0 * i))) for i in range(8)]
    boards = [invert(compose(T, T_TOOL_CAMERA_TRUE)) @ T_base_board for T in poses]
    with pytest.raises(CalibrationError, match="second"):
        solve_handeye(poses, boards, "tsai")


def test_too_few_detections_raise_with_advice() -> None:
    rng = np.random.default_rng(6)
    robot = KinematicRobot(rng)
    camera = BoardCamera(robot, rng)
    # The board lies 0.5 m from where the views aim: nothing is detected.
    with pytest.raises(CalibrationError, match="detected in only 0 of 6"):
        calibrate(robot, camera, SPEC, (0.20, 0.25, 0.0), n_views=6, rng=rng)


def test_unknown_method_is_a_calibration_error() -> None:
    with pytest.raises(CalibrationError, match="unknown hand-eye method"):
        solve_handeye([np.eye(4)] * 3, [np.eye(4)] * 3, "magic")


def test_views_can_keep_away_from_an_obstacle() -> None:
    face = np.array([0.42, 0.0, 0.2])
    poses = plan_views(BOARD_CENTER, 12, T_TOOL_CAMERA_TRUE, rng=np.random.default_rng(7), avoid_toward=face)
    toward = face[:2] - np.asarray(BOARD_CENTER)[:2]
    for T in poses:
        camera = (T @ T_TOOL_CAMERA_TRUE)[:3, 3]
        assert np.dot(camera[:2] - np.asarray(BOARD_CENTER)[:2], toward) <= 1e-9
    # Still enough rotation spread to solve.
    T_base_board = board_pose_in_base(BOARD_CENTER, SPEC)
    boards = [invert(compose(T, T_TOOL_CAMERA_TRUE)) @ T_base_board for T in poses]
    t_err, _ = mount_error(solve_handeye(poses, boards, "park"), T_TOOL_CAMERA_TRUE)
    assert t_err < 0.01
