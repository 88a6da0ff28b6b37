"""Safety checks of a planned sequence, run before the first motion of it.

Every straight move is checked along its whole length, not only at its end: the flange and the TCP are sampled
every few millimetres (position interpolated linearly, orientation by slerp, as a Cartesian move runs) and must
stay inside the workspace box and outside every keep-out box. The TCP may enter a keep-out zone on a step marked
`enters_hole` (the push puts the closed fingers a few millimetres into the hole mouth); the flange never may.
Speeds and accelerations must be within the `MotionLimits`, the tool must not turn faster than the joint speed
cap, every target and a few points along each move must be reachable, and gripper widths within the stroke.
A violation raises `SafetyViolation` naming the step and the reason; nothing has moved at that point.
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from graspfill import cell_limits
from graspfill.config import Box, CellSpec
from graspfill.control.types import GripperGeometry, InHand, Step
from graspfill.errors import Cause, SafetyViolation
from graspfill.frames import Matrix4, make_transform, rotation_angle_between
from graspfill.interfaces import Robot

_EPS = 1e-9
BASE_RADIUS = 0.12
"""A held cartridge's ends stay this far from the robot's base axis (they would strike the shoulder and upper
arm, which no other check sees: the arm's own links are the robot's business, a long part in the hand is ours).
Used for a robot that cannot check a held part against its links itself (see `held_base_radius`)."""


def held_base_radius(robot: object) -> float:
    """BASE_RADIUS, or 0 for a robot whose `collision_free` takes `held_cylinder` (the simulated UR3): the
    controller then checks the held cartridge against the arm's real links (`TaskController._clear`), which
    is exact where this radius is a conservative stand-in that refuses holes near the base."""
    check = getattr(robot, "collision_free", None)
    if check is None:
        return BASE_RADIUS
    try:
        parameters = inspect.signature(check).parameters
    except (TypeError, ValueError):
        return BASE_RADIUS
    return 0.0 if "held_cylinder" in parameters else BASE_RADIUS


ROTATION_TOLERANCE = 1e-6
"""Largest |R Rᵀ - I| entry and |det R - 1| of a pose's rotation: what float arithmetic leaves on a rigid pose,
far below any shear or scale that would mean the pose is not one."""
MAX_POSITION = 10.0
"""Largest |coordinate| of a pose, metres: a UR3 reaches half a metre; beyond this no pose is one in the cell."""
UNIT_TOLERANCE = 1e-6
"""Largest | |n| - 1 | of a face plane's normal."""


def require_rigid(T: object, what: str) -> NDArray[np.float64]:
    """The pose as a float 4x4, or SafetyViolation when it is not a finite rigid transform: NaN would slip past
    every comparison below, and a sheared rotation is no pose a robot can take."""
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise SafetyViolation(f"{what} is not a finite 4x4 pose")
    if float(np.abs(M[:3, 3]).max()) > MAX_POSITION:
        raise SafetyViolation(f"{what} lies {np.abs(M[:3, 3]).max():.3g} m from the base, beyond {MAX_POSITION:g} m")
    R = M[:3, :3]
    # Entries of a rotation are at most 1: a larger one is refused before squaring it could overflow.
    err = float(np.abs(R).max()) - 1.0
    if err <= ROTATION_TOLERANCE:
        err = max(float(np.abs(R @ R.T - np.eye(3)).max()), abs(float(np.linalg.det(R)) - 1.0))
    if err > ROTATION_TOLERANCE or not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-9):
        raise SafetyViolation(
            f"{what} is not a rigid pose: its rotation is off orthonormal with det 1 by {err:.2g} "
            f"(tolerance {ROTATION_TOLERANCE:g})"
        )
    return M


def require_face(face: FacePlane | None) -> None:
    """A face plane with a NaN normal would switch the face check off (every depth comparison false)."""
    if face is None:
        return
    point, normal = np.asarray(face.point, dtype=float), np.asarray(face.normal, dtype=float)
    if point.shape != (3,) or normal.shape != (3,) or not (np.all(np.isfinite(point)) and np.all(np.isfinite(normal))):
        raise SafetyViolation("the face plane's point or normal is not a finite 3-vector")
    if float(np.abs(point).max()) > MAX_POSITION:
        raise SafetyViolation(f"the face plane's point lies beyond {MAX_POSITION:g} m of the base")
    length = float(np.linalg.norm(normal)) if float(np.abs(normal).max()) <= 2.0 else float("inf")
    if abs(length - 1.0) > UNIT_TOLERANCE:
        raise SafetyViolation(f"the face plane's normal has length {length:.6g}, not 1")
    if not (np.isfinite(face.margin) and face.margin >= 0.0):
        raise SafetyViolation(f"the face plane's margin must be finite and >= 0, got {face.margin}")
    if face.half_width is not None and not (np.isfinite(face.half_width) and face.half_width > 0.0):
        raise SafetyViolation(f"the face plane's half width must be finite and > 0, got {face.half_width}")


def _fmt(p: NDArray[np.float64]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ") m"


def _box_text(box: Box) -> str:
    return f"min {tuple(round(v, 3) for v in box.min)} max {tuple(round(v, 3) for v in box.max)}"


def _below_floor(p: NDArray[np.float64], box: Box) -> str:
    return f" (below its floor at z = {box.min[2]:.3f} m)" if float(p[2]) < box.min[2] else ""


@dataclass(frozen=True)
class FacePlane:
    """The tunnel face as a plane the hand must stay in front of: `normal` points into the rock."""

    point: NDArray[np.float64]
    normal: NDArray[np.float64]
    margin: float = 0.005
    half_width: float | None = None
    """How far across the plane from `point` the face is known to extend (None: everywhere, a tunnel wall)."""

    @classmethod
    def from_holes(
        cls, points: Sequence[NDArray[np.float64]], axes: Sequence[NDArray[np.float64]], margin: float = 0.005
    ) -> FacePlane:
        """The face through the detected filling points, square to their mean insertion axis, known to extend
        0.25 m beyond the outermost hole."""
        n = np.mean(np.asarray(axes, dtype=float), axis=0)
        n = n / np.linalg.norm(n)
        centre = np.mean(np.asarray(points, dtype=float), axis=0)
        offsets = np.asarray(points, dtype=float) - centre
        spread = float(np.max(np.linalg.norm(offsets - np.outer(offsets @ n, n), axis=1)))
        return cls(point=centre, normal=n, margin=margin, half_width=spread + 0.25)

    def covers(self, p: NDArray[np.float64]) -> bool:
        """Whether `p` lies in front of (or behind) the known part of the face."""
        if self.half_width is None:
            return True
        d = np.asarray(p, dtype=float) - self.point
        return float(np.linalg.norm(d - np.dot(d, self.normal) * self.normal)) <= self.half_width

    def depth(self, p: NDArray[np.float64]) -> float:
        """Signed distance of a point beyond the face surface (negative: in front of it)."""
        return float(np.dot(np.asarray(p, dtype=float) - self.point, self.normal))


_INTERPOLATED: dict[bytes, list[Matrix4]] = {}
INTERPOLATED_KEPT = 4_000
"""Straight moves whose samples `interpolate_poses` keeps (it is emptied when full)."""


def interpolate_poses(T_a: Matrix4, T_b: Matrix4, n: int) -> list[Matrix4]:
    """n + 1 poses from T_a to T_b: linear in position, slerp in orientation (a Cartesian straight move).

    Kept by the ends and `n`: the safety check and the follow check sample the same move, and a plan's later
    moves are sampled again for every candidate before them (each call gets its own copies)."""
    key = np.asarray(T_a, dtype=float).tobytes() + np.asarray(T_b, dtype=float).tobytes() + str(int(n)).encode()
    poses = _INTERPOLATED.get(key)
    if poses is None:
        if len(_INTERPOLATED) >= INTERPOLATED_KEPT:
            _INTERPOLATED.clear()
        poses = _INTERPOLATED[key] = _interpolated(T_a, T_b, n)
    return [T.copy() for T in poses]


def _interpolated(T_a: Matrix4, T_b: Matrix4, n: int) -> list[Matrix4]:
    ts = np.linspace(0.0, 1.0, n + 1)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T_a[:3, :3], T_b[:3, :3]])))
    rotations = slerp(ts).as_matrix()
    return [make_transform(R, (1 - t) * T_a[:3, 3] + t * T_b[:3, 3]) for t, R in zip(ts, rotations, strict=True)]


def held_radius(held: InHand) -> float:
    return held.diameter / 2.0


def held_ends(T_base_tool: Matrix4, held: InHand) -> NDArray[np.float64]:
    """(2, 3): the front and rear end of a held cartridge, in the base frame, with the flange at `T_base_tool`."""
    ends = np.array([[0.0, held.front_length, 0.0, 1.0], [0.0, -held.rear_length, 0.0, 1.0]])
    return (np.asarray(T_base_tool) @ np.asarray(held.T_tool_cartridge) @ ends.T).T[:, :3]


def check_poses(
    step: Step,
    poses: Sequence[Matrix4],
    cell: CellSpec,
    geometry: GripperGeometry,
    face: FacePlane | None = None,
    held: InHand | None = None,
    base_radius: float = BASE_RADIUS,
) -> None:
    """Flange, TCP (and, with a face, fingertip) positions of sampled flange poses inside the workspace, outside
    the keep-out zones and in front of the face, and the ends of a held cartridge clear of the robot's base axis;
    raise SafetyViolation naming the step."""
    name = step.name
    require_face(face)
    if len(poses) and not np.all(np.isfinite(np.asarray(poses, dtype=float))):
        raise SafetyViolation(f"step '{name}': a pose along the move is not finite")
    T_tool_tcp = np.asarray(geometry.T_tool_tcp)
    box_in, zones = cell_limits.workspace(cell), cell_limits.keep_out(cell)
    if _all_clear(step, poses, T_tool_tcp, geometry, box_in, zones, face, held, base_radius):
        return  # (the loop below finds the first violation and words it; most moves have none)
    # A held end already too near the face where the move starts (a reading in the hand found the cartridge
    # further out than believed when the move there was planned) may move away from it, not nearer.
    start_depth = [-np.inf, -np.inf]
    if held is not None and face is not None and len(poses):
        start_depth = [face.depth(p) for p in held_ends(poses[0], held)]
    for T in poses:
        if held is not None:
            for label, p, d0 in zip(("front", "rear"), held_ends(T, held), start_depth, strict=True):
                if float(np.hypot(p[0], p[1])) < base_radius:
                    raise SafetyViolation(
                        f"step '{name}': the held cartridge's {label} end at {_fmt(p)} comes within "
                        f"{base_radius * 1000:.0f} mm of the robot's base axis",
                        cause=Cause.HELD_NEAR_BASE,
                        step=name,
                        point=p,
                    )
                # Only the insertion takes the cartridge into the face; anywhere else its ends stay in front.
                # (Within the known face: the plane extended past it would claim open space over the platform.)
                if (
                    face is not None
                    and not step.held_may_touch
                    and face.covers(p)
                    and face.depth(p) > -face.margin - held_radius(held)
                    and face.depth(p) > d0 + 1e-4
                ):
                    raise SafetyViolation(
                        f"step '{name}': the held cartridge's {label} end at {_fmt(p)} comes within "
                        f"{face.margin * 1000:.0f} mm of the face",
                        cause=Cause.HELD_AT_FACE,
                        step=name,
                        point=p,
                    )
        T_tcp = T @ T_tool_tcp
        flange, tcp = T[:3, 3], T_tcp[:3, 3]
        if face is not None:
            tips = tcp + geometry.fingertip_below_tcp * T_tcp[:3, 2]
            for label, p in (("flange", flange), ("TCP", tcp), ("fingertips", tips)):
                if label != "flange" and step.enters_hole:
                    continue
                if face.depth(p) > -face.margin:
                    raise SafetyViolation(
                        f"step '{name}': the {label} at {_fmt(p)} comes within {face.margin * 1000:.0f} mm of the face",
                        cause=Cause.FACE,
                        step=name,
                        point=p,
                    )
        for label, p in (("flange", flange), ("TCP", tcp)):
            if not box_in.contains(p):
                raise SafetyViolation(
                    f"step '{name}': the {label} at {_fmt(p)} leaves the workspace box {_box_text(box_in)}"
                    f"{_below_floor(p, box_in)}",
                    cause=Cause.WORKSPACE,
                    step=name,
                    point=p,
                )
            if label == "TCP" and step.enters_hole:
                continue
            for k, box in enumerate(zones):
                if box.contains(p):
                    raise SafetyViolation(
                        f"step '{name}': the {label} at {_fmt(p)} enters keep-out zone {k} "
                        f"({cell_limits.keep_out_name(cell, k)}) {_box_text(box)}",
                        cause=Cause.KEEP_OUT,
                        step=name,
                        point=p,
                    )


def _all_clear(
    step: Step,
    poses: Sequence[Matrix4],
    T_tool_tcp: NDArray[np.float64],
    geometry: GripperGeometry,
    box_in: Box,
    zones: Sequence[Box],
    face: FacePlane | None,
    held: InHand | None,
    base_radius: float,
) -> bool:
    """Whether no check of `check_poses` fails at any pose, all poses at once (True: nothing to report)."""
    if not len(poses):
        return True
    T = np.asarray(poses, dtype=float)
    flange = T[:, :3, 3]
    T_tcp = T @ T_tool_tcp
    tcp = T_tcp[:, :3, 3]

    def inside(points: NDArray[np.float64], box: Box) -> NDArray[np.bool_]:
        return np.all((points >= np.asarray(box.min)) & (points <= np.asarray(box.max)), axis=1)

    if not (inside(flange, box_in).all() and inside(tcp, box_in).all()):
        return False
    for box in zones:
        if inside(flange, box).any() or (not step.enters_hole and inside(tcp, box).any()):
            return False
    if face is not None:
        n, p0 = np.asarray(face.normal, dtype=float), np.asarray(face.point, dtype=float)
        points = [flange] if step.enters_hole else [flange, tcp, tcp + geometry.fingertip_below_tcp * T_tcp[:, :3, 2]]
        if any(((q - p0) @ n > -face.margin).any() for q in points):
            return False
    if held is not None:
        ends = np.array([[0.0, held.front_length, 0.0, 1.0], [0.0, -held.rear_length, 0.0, 1.0]])
        E = (T @ np.asarray(held.T_tool_cartridge) @ ends.T).transpose(0, 2, 1)[:, :, :3]  # (n, 2, 3)
        if (np.hypot(E[..., 0], E[..., 1]) < base_radius).any():
            return False
        if face is not None and not step.held_may_touch:
            n, p0 = np.asarray(face.normal, dtype=float), np.asarray(face.point, dtype=float)
            depth = (E - p0) @ n
            near = depth > -face.margin - held_radius(held)
            if face.half_width is not None:
                d = E - p0
                lateral = np.linalg.norm(d - depth[..., None] * n, axis=-1)
                near &= lateral <= face.half_width
            if (near & (depth > depth[:1] + 1e-4)).any():
                return False
    return True


def check_move(
    step: Step,
    T_from: Matrix4,
    cell: CellSpec,
    geometry: GripperGeometry,
    robot: Robot | None = None,
    resolution: float = 0.005,
    reach_samples: int = 2,
    face: FacePlane | None = None,
    held: InHand | None = None,
) -> None:
    """Check one straight move from `T_from` to the step's target; raise SafetyViolation naming the step."""
    name = step.name
    T_to = step.T_base_tool
    if T_to is None:
        raise SafetyViolation(f"step '{name}': a move without a target pose")
    T_to = require_rigid(T_to, f"step '{name}': the target pose")
    T_from = require_rigid(T_from, f"step '{name}': the pose it starts from")
    require_face(face)
    limits = cell.limits
    if not (0 < step.speed <= limits.max_tcp_speed + _EPS):
        raise SafetyViolation(
            f"step '{name}': speed {step.speed:.3f} m/s is outside (0, {limits.max_tcp_speed}] m/s (max_tcp_speed)",
            cause=Cause.SPEED,
            step=name,
        )
    if not (0 < step.acceleration <= limits.max_tcp_acceleration + _EPS):
        raise SafetyViolation(
            f"step '{name}': acceleration {step.acceleration:.3f} m/s^2 is outside "
            f"(0, {limits.max_tcp_acceleration}] m/s^2 (max_tcp_acceleration)",
            cause=Cause.SPEED,
            step=name,
        )
    length = float(np.linalg.norm(T_to[:3, 3] - T_from[:3, 3]))
    angle = rotation_angle_between(T_from[:3, :3], T_to[:3, :3])
    if angle > 1e-3:
        if length < 1e-3:
            raise SafetyViolation(
                f"step '{name}': turns the tool {np.rad2deg(angle):.1f} deg on a straight move of "
                f"{length * 1000:.1f} mm: the rotation speed is unbounded",
                cause=Cause.SPEED,
                step=name,
            )
        rate = angle * step.speed / length
        if rate > limits.max_joint_speed + _EPS:
            raise SafetyViolation(
                f"step '{name}': the tool turns at {rate:.2f} rad/s, above max_joint_speed {limits.max_joint_speed}",
                cause=Cause.SPEED,
                step=name,
            )
    n = max(1, int(np.ceil(length / resolution)), int(np.ceil(angle / np.deg2rad(2.0))))
    poses = interpolate_poses(np.asarray(T_from, dtype=float), T_to, n)
    check_poses(step, poses, cell, geometry, face, held, held_base_radius(robot))
    if robot is not None:
        # At least `reach_samples` points inside the move, and one every 2 cm (IK is cheap next to a collision).
        n_reach = max(reach_samples, int(np.ceil(length / 0.02)), int(np.ceil(angle / np.deg2rad(10.0))))
        idx = np.unique(np.linspace(0, len(poses) - 1, n_reach + 2).round().astype(int))[1:]
        for i in idx:
            if not robot.is_reachable(poses[i]):
                where = "target" if i == len(poses) - 1 else f"point {i / (len(poses) - 1):.0%} of the way"
                raise SafetyViolation(
                    f"step '{name}': the {where} at {_fmt(poses[i][:3, 3])} is not reachable",
                    cause=Cause.REACH,
                    step=name,
                    point=poses[i][:3, 3],
                )


def check_steps(
    steps: Sequence[Step],
    T_start: Matrix4,
    cell: CellSpec,
    geometry: GripperGeometry = GripperGeometry(),
    robot: Robot | None = None,
    resolution: float = 0.005,
    reach_samples: int = 2,
    face: FacePlane | None = None,
    held: InHand | None = None,
) -> None:
    """Check a whole sequence, starting from the flange pose `T_start`, before any of it runs."""
    T_prev = require_rigid(T_start, "the start pose")
    require_face(face)
    for step in steps:
        if step.action == "move":
            check_move(step, T_prev, cell, geometry, robot, resolution, reach_samples, face, held)
            T_prev = np.asarray(step.T_base_tool, dtype=float)
        elif step.action == "open":
            if step.width is not None and not (0.0 <= step.width <= geometry.max_opening + _EPS):
                raise SafetyViolation(
                    f"step '{step.name}': opening {step.width * 1000:.1f} mm is outside the gripper's stroke "
                    f"0-{geometry.max_opening * 1000:.0f} mm"
                )
        elif step.action != "close":
            raise SafetyViolation(f"step '{step.name}': unknown action {step.action!r}")
