"""The interfaces perception and control see: `Camera`, `Robot`, `Gripper`, and the detections they exchange.

The simulated cell (`graspfill.sim`) and the hardware backends (`graspfill.hardware`) implement the three
protocols; `graspfill.grasp`, `graspfill.holes`, `graspfill.calib` and `graspfill.control` only ever see these
types, so swapping the simulation for a real UR3 changes which objects are built, nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from graspfill.errors import InputError
from graspfill.frames import Intrinsics, Matrix4, check_transform


@dataclass(frozen=True)
class RGBDFrame:
    """One capture: colour, depth aligned to it, intrinsics and the tool pose at the moment of capture.

    - `rgb`: (H, W, 3) uint8.
    - `depth`: (H, W) float32, metres along the optical axis; 0 marks an invalid pixel (never NaN).
    - `T_base_tool`: the flange pose when the image was taken (eye-in-hand: needed to place detections).
    """

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    intrinsics: Intrinsics
    T_base_tool: Matrix4
    timestamp: float = 0.0

    def __post_init__(self) -> None:
        validate_rgbd(self.rgb, self.depth, self.intrinsics)
        check_transform(self.T_base_tool, "T_base_tool")


def validate_rgbd(rgb: np.ndarray, depth: np.ndarray, intrinsics: Intrinsics | None = None) -> None:
    """Raise InputError with a one-line reason if an RGB-D pair cannot be used."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        shape = getattr(rgb, "shape", None)
        raise InputError(f"RGB image must be an (H, W, 3) array, got shape {shape}")
    if rgb.dtype != np.uint8:
        raise InputError(f"RGB image must be uint8, got {rgb.dtype}")
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        raise InputError(f"depth must be an (H, W) array, got shape {getattr(depth, 'shape', None)}")
    if depth.shape != rgb.shape[:2]:
        raise InputError(f"depth shape {depth.shape} does not match the RGB image {rgb.shape[:2]}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise InputError(f"depth must be float metres, got {depth.dtype}")
    if np.isnan(depth).any():
        raise InputError("depth contains NaN: mark invalid pixels with 0")
    if not np.any(depth > 0):
        raise InputError("depth has no valid pixel (all zero or negative)")
    if intrinsics is not None and (intrinsics.width, intrinsics.height) != (rgb.shape[1], rgb.shape[0]):
        raise InputError(
            f"intrinsics are for {intrinsics.width}x{intrinsics.height} but the image is {rgb.shape[1]}x{rgb.shape[0]}"
        )


@dataclass(frozen=True)
class ImageGrasp:
    """A grasp in the image: centre pixel, angle of the opening direction from the image x-axis in (-pi/2, pi/2],
    opening width in pixels, and the network's quality in [0, 1]."""

    x: float
    y: float
    angle: float
    width: float
    quality: float
    length: float = 0.0
    """Jaw size across the opening, in pixels (0 when unknown)."""


@dataclass(frozen=True)
class HoleDetection:
    """A blast hole in the image: box (x1, y1, x2, y2) in pixels and the detector's confidence."""

    box: tuple[float, float, float, float]
    confidence: float

    @property
    def center(self) -> tuple[float, float]:
        x1, y1, x2, y2 = self.box
        return ((x1 + x2) / 2.0, (y1 + y2) / 2.0)

    @property
    def size(self) -> tuple[float, float]:
        x1, y1, x2, y2 = self.box
        return (x2 - x1, y2 - y1)


@dataclass(frozen=True)
class HoleEstimate:
    """A hole placed in 3-D in the camera frame: the filling point on the face surface and the insertion axis
    (unit vector pointing into the hole)."""

    point: NDArray[np.float64]
    axis: NDArray[np.float64]
    detection: HoleDetection
    method: str = "plane"
    diameter: float | None = None
    """Estimated hole diameter in metres, from the box size and the depth."""


@dataclass(frozen=True)
class GripperState:
    width: float
    """Current opening in metres."""
    object_detected: bool = False
    moving: bool = False


@runtime_checkable
class Camera(Protocol):
    """An RGB-D camera on the wrist."""

    def capture(self) -> RGBDFrame: ...

    @property
    def intrinsics(self) -> Intrinsics: ...


@runtime_checkable
class Robot(Protocol):
    """A six-axis arm. Poses are `T_base_tool` (flange in the base frame), 4x4, metres.

    Optional, used where a robot has them (the simulated arm and the UR driver do): `move_linear_path(targets,
    speeds, acceleration)` runs straight moves one after another without stopping between them, and
    `rotation_radius` (m) says how its straight moves pace a turn (see control.steps.limit_rotation_rate)."""

    def tool_pose(self) -> Matrix4: ...

    def joint_positions(self) -> NDArray[np.float64]: ...

    def move_linear(self, T_base_tool: Matrix4, speed: float, acceleration: float) -> None:
        """Straight-line Cartesian move of the flange. Raises UnreachableError before any motion."""
        ...

    def move_joints(self, q: NDArray[np.float64], speed: float, acceleration: float) -> None: ...

    def is_reachable(self, T_base_tool: Matrix4) -> bool: ...

    def is_protective_stopped(self) -> bool: ...

    def reset_protective_stop(self) -> None:
        """Clear a protective stop so motion can resume (hardware may refuse: a person must check the cause)."""
        ...

    def stop(self) -> None: ...

    def elapsed(self) -> float:
        """Seconds of robot time since the robot was created (simulated time in the cell, wall time on hardware)."""
        ...


@runtime_checkable
class Gripper(Protocol):
    """A parallel two-finger gripper.

    Optional, used where a gripper has them (the simulated 2F-85 and the Robotiq driver do): `start_open(width,
    speed)` commands an opening and returns at once, `wait()` waits for the fingers to stop and returns the width,
    so the fingers open while the arm moves."""

    max_width: float

    def open(self, width: float | None = None, speed: float | None = None) -> float:
        """Open to `width` metres (fully when None); returns the width reached."""
        ...

    def close(self, force: float | None = None, speed: float | None = None) -> float:
        """Close until blocked or fully closed, with at most `force` newtons; returns the width reached."""
        ...

    def state(self) -> GripperState: ...


class CollisionModel(Protocol):
    """A model of the arm and the cell that answers collision queries for a robot that cannot
    (`graspfill.sim.planning.CellModel`)."""

    def collision_free(self, q: NDArray[np.float64], **kwargs: Any) -> bool: ...

    def joint_path_clear(self, q_from: NDArray[np.float64], q_to: NDArray[np.float64]) -> bool: ...


@dataclass
class Detections:
    """What perception found in one frame, with timing."""

    holes: list[HoleEstimate] = field(default_factory=list)
    grasps: list[ImageGrasp] = field(default_factory=list)
    compute_s: float = 0.0


class GraspDetector(Protocol):
    """Image grasps from an RGB-D frame, best first (in-process network or the remote service)."""

    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]: ...


class HoleDetector(Protocol):
    """Hole boxes from an RGB-D frame, most confident first (in-process network or the remote service)."""

    def detect_holes(self, frame: RGBDFrame) -> list[HoleDetection]: ...
