"""Eye-in-hand calibration with a ChArUco board: where the wrist camera sits on the tool flange (`T_tool_camera`).

The arm visits a spread of poses over a board lying still in the cell; at each one the wrist camera finds the
board (`cv2.aruco.CharucoDetector` + `solvePnP`), and `cv2.calibrateHandEye` solves AX = XB from the pairs
(T_base_tool, T_camera_board). The solution is checked by placing the board in the base frame from every view:
with a right mount those placements agree, and their spread is the residual reported.

Board frame (OpenCV's): origin at the top-left corner of the printed image, x along the image columns, y along
the rows, z into the board. A board lying face up with its image columns along base +x therefore has
z pointing down (`board_pose_in_base`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from graspfill.config import CalibrationResult, CharucoSpec, Scenario
from graspfill.errors import CalibrationError, InputError, SafetyViolation
from graspfill.frames import Intrinsics, Matrix4, compose, invert, look_at, make_transform
from graspfill.interfaces import Camera, RGBDFrame, Robot

METHODS: dict[str, int] = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}

Mover = Callable[[Matrix4, float, float], None]
"""Moves the arm straight to a flange pose at (speed, acceleration), raising SafetyViolation (UnreachableError
among them) with nothing moved when the move is refused: `graspfill.control.guarded.CheckedMoves.move_to` checks
each as a cycle's moves are checked; a robot's own `move_linear` only where nothing else is in the cell (tests)."""

# A camera looking along the tool z-axis, 6 cm off the flange axis: a guess good enough to aim the views.
NOMINAL_T_TOOL_CAMERA: Matrix4 = make_transform(translation=(0.0, -0.06, 0.03))


def make_board(spec: CharucoSpec) -> cv2.aruco.CharucoBoard:
    """OpenCV's board object for a spec (sizes in metres, so poses come out in metres)."""
    name = spec.dictionary
    if not hasattr(cv2.aruco, name):
        raise CalibrationError(f"unknown ArUco dictionary {name!r}: use one of cv2.aruco's DICT_* names")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    return cv2.aruco.CharucoBoard(tuple(spec.squares), spec.square_mm / 1000.0, spec.marker_mm / 1000.0, dictionary)


def board_size(spec: CharucoSpec) -> tuple[float, float]:
    """Board width (along its x) and height (along its y) in metres."""
    return spec.squares[0] * spec.square_mm / 1000.0, spec.squares[1] * spec.square_mm / 1000.0


def board_image(spec: CharucoSpec, px_per_mm: float = 4.0) -> NDArray[np.uint8]:
    """The printable board, exactly the board's extent (no margin), grey uint8 (rows along board y)."""
    if px_per_mm <= 0:
        raise InputError(f"px_per_mm must be positive, got {px_per_mm}")
    width_m, height_m = board_size(spec)
    size = (round(width_m * 1000 * px_per_mm), round(height_m * 1000 * px_per_mm))
    return make_board(spec).generateImage(size, marginSize=0)


def board_pose_in_base(board_center: Sequence[float], spec: CharucoSpec) -> Matrix4:
    """T_base_board of a board lying face up centred on `board_center`, image columns along base +x."""
    width_m, height_m = board_size(spec)
    R = np.diag([1.0, -1.0, -1.0])  # board x = base x, board y = -base y, board z = down
    corner = np.asarray(board_center, dtype=float) + np.array([-width_m / 2, height_m / 2, 0.0])
    return make_transform(R, corner)


@dataclass(frozen=True)
class BoardDetection:
    """The board found in one image."""

    T_camera_board: Matrix4
    n_corners: int
    reprojection_error_px: float
    """RMS distance between the detected corners and the corners projected from the solved pose."""


def detect_board(
    frame: RGBDFrame | NDArray[np.uint8],
    spec: CharucoSpec,
    min_corners: int = 6,
    intrinsics: Intrinsics | None = None,
) -> BoardDetection | None:
    """Find the ChArUco board in a frame: its pose in the camera frame, or None when too few corners are seen.

    `frame` is an RGBDFrame (its intrinsics are used) or an image with `intrinsics` given. Lens distortion is
    taken as zero (the simulated camera and aligned RealSense streams are rectified).
    """
    if isinstance(frame, RGBDFrame):
        image, intrinsics = frame.rgb, frame.intrinsics
    else:
        image = frame
        if intrinsics is None:
            raise InputError("detect_board needs intrinsics when given a bare image")
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    board = make_board(spec)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if corners is None or ids is None or len(ids) < max(4, min_corners):
        return None
    object_points, image_points = board.matchImagePoints(corners.reshape(-1, 1, 2), ids.reshape(-1, 1))
    object_points = object_points.reshape(-1, 3).astype(np.float64)
    image_points = image_points.reshape(-1, 2).astype(np.float64)
    K = intrinsics.matrix
    dist = np.zeros(5)
    ok, rvec, tvec = cv2.solvePnP(object_points, image_points, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(object_points, image_points, K, dist, rvec, tvec)
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, K, dist)
    error = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - image_points) ** 2, axis=1))))
    T = make_transform(cv2.Rodrigues(rvec)[0], tvec.reshape(3))
    return BoardDetection(T_camera_board=T, n_corners=len(ids), reprojection_error_px=error)


def _away_up(center: Sequence[float]) -> NDArray[np.float64]:
    """Image "up" pointing away from the robot base, so the flange is never twisted back over itself."""
    c = np.asarray(center, dtype=float)
    away = c[:2] / (np.linalg.norm(c[:2]) or 1.0)
    return np.array([away[0], away[1], 0.0])


def plan_views(
    board_center: Sequence[float],
    n: int,
    T_tool_camera_nominal: Matrix4 = NOMINAL_T_TOOL_CAMERA,
    distance_range: tuple[float, float] = (0.22, 0.32),
    tilt_range_deg: tuple[float, float] = (15.0, 35.0),
    roll_range_deg: float = 30.0,
    rng: np.random.Generator | None = None,
    avoid_toward: Sequence[float] | None = None,
) -> list[Matrix4]:
    """Flange poses whose camera (on the nominal mount) looks at the board from a spread of directions.

    `avoid_toward` is a point (e.g. the tunnel face) the views must not lean towards: the cameras then stay in
    the half-circle of azimuths turned away from it, so the hand never reaches over the board into it.

    The cameras sit on a spherical cap over the board: azimuths spread evenly around it (golden-angle steps, so
    any prefix of the list is spread too), tilt from the vertical and distance drawn from the ranges, and a roll
    about the optical axis, so the relative motions rotate about several non-parallel axes, which AX = XB needs.
    """
    if n < 3:
        raise CalibrationError(f"hand-eye calibration needs at least 3 views, {n} were asked for")
    rng = rng if rng is not None else np.random.default_rng(0)
    center = np.asarray(board_center, dtype=float)
    up = _away_up(center)
    poses = []
    golden = (3.0 - np.sqrt(5.0)) / 2.0  # golden-angle step as a fraction of the arc
    start, arc = rng.uniform(0, 2 * np.pi), 2 * np.pi
    if avoid_toward is not None:
        toward = np.asarray(avoid_toward, dtype=float)[:2] - center[:2]
        start, arc = float(np.arctan2(toward[1], toward[0])) + np.pi / 2, np.pi
    for i in range(n):
        azimuth = start + arc * ((0.5 + i * golden) % 1.0)
        tilt = np.deg2rad(rng.uniform(*tilt_range_deg))
        distance = rng.uniform(*distance_range)
        direction = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])
        target = center + np.append(rng.uniform(-0.01, 0.01, 2), 0.0)
        T_base_camera = look_at(target + distance * direction, target, up)
        roll = np.deg2rad(rng.uniform(-roll_range_deg, roll_range_deg))
        T_base_camera = T_base_camera @ make_transform(Rotation.from_euler("z", roll).as_matrix())
        poses.append(T_base_camera @ invert(T_tool_camera_nominal))
    return poses


@dataclass(frozen=True)
class View:
    """One calibration view: the flange pose at capture and the board seen (None when not found)."""

    T_base_tool: Matrix4
    detection: BoardDetection | None


def collect_views(
    robot: Robot,
    camera: Camera,
    poses: Sequence[Matrix4],
    spec: CharucoSpec,
    speed: float = 0.25,
    acceleration: float = 1.2,
    via: Matrix4 | None = None,
    move: Mover | None = None,
) -> list[View]:
    """Visit the poses, capture and detect the board at each.

    Each move is made by `move` (default: the robot's own `move_linear`), which refuses one it cannot make
    safely; a pose that is unreachable, or whose move from the last one is refused, is tried again through `via`
    (a pose over the board) and skipped if that is refused too. The flange pose recorded is the one stamped on
    the frame at capture, not the commanded one.
    """
    go = move or robot.move_linear
    views = []
    for T in poses:
        if not robot.is_reachable(T):
            continue
        try:
            go(T, speed, acceleration)
        except SafetyViolation:
            if via is None:
                continue
            try:
                go(via, speed, acceleration)
                go(T, speed, acceleration)
            except SafetyViolation:
                continue
        if robot.is_protective_stopped():
            raise CalibrationError("the robot reported a protective stop during calibration: clear it and retry")
        frame = camera.capture()
        views.append(View(T_base_tool=frame.T_base_tool, detection=detect_board(frame, spec)))
    return views


def rotation_spread(T_base_tool_list: Sequence[Matrix4]) -> tuple[float, float]:
    """(largest relative rotation, rotation about a second independent axis), both in degrees.

    The second number is the RMS rotation left after removing the dominant rotation axis of all pairwise
    relative motions; near zero means every motion turns about one axis, which leaves AX = XB underdetermined.
    """
    rotations = [np.asarray(T)[:3, :3] for T in T_base_tool_list]
    rotvecs = []
    for i in range(len(rotations)):
        for j in range(i + 1, len(rotations)):
            rotvecs.append(Rotation.from_matrix(rotations[i].T @ rotations[j]).as_rotvec())
    if not rotvecs:
        return 0.0, 0.0
    M = np.asarray(rotvecs)
    largest = float(np.rad2deg(np.max(np.linalg.norm(M, axis=1))))
    singular = np.linalg.svd(M, compute_uv=False)
    second = float(np.rad2deg(singular[1] / np.sqrt(len(M)))) if len(singular) > 1 else 0.0
    return largest, second


def solve_handeye(
    T_base_tool_list: Sequence[Matrix4],
    T_camera_board_list: Sequence[Matrix4],
    method: str = "park",
    min_rotation_deg: float = 10.0,
    min_second_axis_deg: float = 2.0,
) -> Matrix4:
    """T_tool_camera from paired flange and board poses with cv2.calibrateHandEye (eye-in-hand)."""
    if method not in METHODS:
        raise CalibrationError(f"unknown hand-eye method {method!r}: use one of {', '.join(METHODS)}")
    if len(T_base_tool_list) != len(T_camera_board_list):
        raise CalibrationError(
            f"{len(T_base_tool_list)} flange poses but {len(T_camera_board_list)} board poses: they must pair up"
        )
    if len(T_base_tool_list) < 3:
        raise CalibrationError(
            f"only {len(T_base_tool_list)} views with the board detected (need at least 3): plan more views"
        )
    largest, second = rotation_spread(T_base_tool_list)
    if largest < min_rotation_deg or second < min_second_axis_deg:
        raise CalibrationError(
            f"degenerate pose set: views differ by at most {largest:.1f} deg with {second:.2f} deg about a second "
            f"axis (need >= {min_rotation_deg:g} and >= {min_second_axis_deg:g}): tilt the camera towards the "
            "board from several directions (widen tilt_range_deg, more views, vary the roll)"
        )
    R_g2b = [np.asarray(T)[:3, :3] for T in T_base_tool_list]
    t_g2b = [np.asarray(T)[:3, 3].reshape(3, 1) for T in T_base_tool_list]
    R_t2c = [np.asarray(T)[:3, :3] for T in T_camera_board_list]
    t_t2c = [np.asarray(T)[:3, 3].reshape(3, 1) for T in T_camera_board_list]
    R, t = cv2.calibrateHandEye(R_g2b, t_g2b, R_t2c, t_t2c, method=METHODS[method])
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise CalibrationError(f"the {method} solver returned no solution: add views with more rotation")
    # Re-orthonormalise: some solvers return a rotation a few 1e-9 off orthonormal.
    R = Rotation.from_matrix(R).as_matrix()
    return make_transform(R, t.reshape(3))


def consistency(
    T_base_tool_list: Sequence[Matrix4], T_camera_board_list: Sequence[Matrix4], T_tool_camera: Matrix4
) -> tuple[float, float]:
    """RMS spread of the board's pose in the base frame over the views: (mm, degrees). The board never moved,
    so with a right mount every view places it at the same pose."""
    poses = [compose(Tb, T_tool_camera, Tc) for Tb, Tc in zip(T_base_tool_list, T_camera_board_list, strict=True)]
    positions = np.array([T[:3, 3] for T in poses])
    spread_mm = float(np.sqrt(np.mean(np.sum((positions - positions.mean(axis=0)) ** 2, axis=1))) * 1000.0)
    rotations = Rotation.from_matrix(np.array([T[:3, :3] for T in poses]))
    mean = rotations.mean()
    angles = (mean.inv() * rotations).magnitude()
    spread_deg = float(np.rad2deg(np.sqrt(np.mean(angles**2))))
    return spread_mm, spread_deg


def solve_from_views(
    views: Sequence[View], method: str = "park", min_detections: int = 5, n_planned: int | None = None
) -> CalibrationResult:
    """Solve and check the mount from collected views."""
    detected = [v for v in views if v.detection is not None]
    planned = n_planned if n_planned is not None else len(views)
    if len(detected) < max(3, min_detections):
        raise CalibrationError(
            f"the board was detected in only {len(detected)} of {planned} planned views (need "
            f"{max(3, min_detections)}): check the board is in view and evenly lit, move the views closer "
            "(distance_range) or plan more of them"
        )
    T_base_tool_list = [v.T_base_tool for v in detected]
    T_camera_board_list = [v.detection.T_camera_board for v in detected]  # type: ignore[union-attr]
    T_tool_camera = solve_handeye(T_base_tool_list, T_camera_board_list, method)
    spread_mm, spread_deg = consistency(T_base_tool_list, T_camera_board_list, T_tool_camera)
    return CalibrationResult(
        T_tool_camera=T_tool_camera.tolist(),
        method=method,
        n_views=len(detected),
        residual_translation_mm=spread_mm,
        residual_rotation_deg=spread_deg,
    )


def calibrate(
    robot: Robot,
    camera: Camera,
    spec: CharucoSpec,
    board_center: Sequence[float],
    n_views: int = 15,
    method: str = "park",
    rng: np.random.Generator | None = None,
    T_tool_camera_nominal: Matrix4 = NOMINAL_T_TOOL_CAMERA,
    speed: float = 0.25,
    acceleration: float = 1.2,
    plan_distance_range: tuple[float, float] = (0.22, 0.32),
    tilt_range_deg: tuple[float, float] = (15.0, 35.0),
    avoid_toward: Sequence[float] | None = None,
    move: Mover | None = None,
) -> CalibrationResult:
    """Plan views over the board, visit them, detect the board and solve for T_tool_camera.

    The arm returns to where it started. `avoid_toward` keeps the views on the side of the board away from an
    obstacle (pass the cell's face centre). `move` makes each move (see `collect_views`). Raises
    CalibrationError when too few views see the board or the views do not rotate enough to determine the mount.
    """
    start = robot.tool_pose()
    poses = plan_views(
        board_center,
        n_views,
        T_tool_camera_nominal,
        plan_distance_range,
        tilt_range_deg,
        rng=rng,
        avoid_toward=avoid_toward,
    )
    reachable = sum(robot.is_reachable(T) for T in poses)
    if reachable < 3:
        raise CalibrationError(
            f"only {reachable} of {n_views} calibration views are reachable: move the board closer to the arm"
        )
    distance = float(np.mean(plan_distance_range))
    above = np.asarray(board_center, dtype=float) + np.array([0.0, 0.0, distance])
    hover = look_at(above, board_center, _away_up(board_center))
    views = collect_views(
        robot, camera, poses, spec, speed, acceleration, via=hover @ invert(T_tool_camera_nominal), move=move
    )
    with contextlib.suppress(SafetyViolation):  # calibration is done; if the way back is refused, the caller moves on
        (move or robot.move_linear)(start, speed, acceleration)
    return solve_from_views(views, method, n_planned=n_views)


def calibrate_scenario(
    robot: Robot,
    camera: Camera,
    scenario: Scenario,
    seed: int,
    *,
    views: int = 15,
    method: str = "park",
    T_tool_camera_nominal: Matrix4 = NOMINAL_T_TOOL_CAMERA,
    move: Mover | None = None,
) -> CalibrationResult:
    """`calibrate` over the board where the scenario's cell puts it, the views leaning away from the face.

    Every move is checked as a cycle's are (`move`; default: `graspfill.control.guarded.CheckedMoves` for the
    scenario's cell with a nominal hand): the views, the way through the pose over the board, the way back.
    The same on every backend (simulated, HIL, a real UR): only the devices and the nominal mount differ."""
    if move is None:
        from graspfill.control.guarded import CheckedMoves

        move = CheckedMoves.for_cell(robot, scenario.cell).move_to
    return calibrate(
        robot,
        camera,
        scenario.cell.board,
        scenario.cell.board_center,
        n_views=views,
        method=method,
        rng=np.random.default_rng([seed, 0xCA1B]),
        T_tool_camera_nominal=T_tool_camera_nominal,
        # Lean the views away from the face's plane, not just its centre: the face is a wall, and a view on its
        # side of the board put the wrist camera into it (face 0.1 m beyond the board, field seed 100).
        avoid_toward=np.asarray(scenario.cell.board_center) + np.asarray(scenario.cell.face_inward),
        move=move,
    )


def mount_error(T_estimated: Matrix4, T_true: Matrix4) -> tuple[float, float]:
    """(translation error in mm, rotation error in degrees) between two mounts (for the simulated cell)."""
    delta = invert(np.asarray(T_true)) @ np.asarray(T_estimated)
    return float(np.linalg.norm(delta[:3, 3]) * 1000.0), float(
        np.rad2deg(Rotation.from_matrix(delta[:3, :3]).magnitude())
    )
