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

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from graspfill.config import Box, CellSpec
from graspfill.control.plan import GripperGeometry, Step
from graspfill.errors import SafetyViolation
from graspfill.frames import Matrix4, make_transform, rotation_angle_between
from graspfill.interfaces import Robot

_EPS = 1e-9


def _fmt(p: NDArray[np.float64]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ") m"


def _box_text(box: Box) -> str:
    return f"min {tuple(round(v, 3) for v in box.min)} max {tuple(round(v, 3) for v in box.max)}"


def interpolate_poses(T_a: Matrix4, T_b: Matrix4, n: int) -> list[Matrix4]:
    """n + 1 poses from T_a to T_b: linear in position, slerp in orientation (a Cartesian straight move)."""
    ts = np.linspace(0.0, 1.0, n + 1)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T_a[:3, :3], T_b[:3, :3]])))
    rotations = slerp(ts).as_matrix()
    return [make_transform(R, (1 - t) * T_a[:3, 3] + t * T_b[:3, 3]) for t, R in zip(ts, rotations, strict=True)]


def check_move(
    step: Step,
    T_from: Matrix4,
    cell: CellSpec,
    geometry: GripperGeometry,
    robot: Robot | None = None,
    resolution: float = 0.005,
    reach_samples: int = 2,
) -> None:
    """Check one straight move from `T_from` to the step's target; raise SafetyViolation naming the step."""
    name = step.name
    T_to = step.T_base_tool
    if T_to is None:
        raise SafetyViolation(f"step '{name}': a move without a target pose")
    T_to = np.asarray(T_to, dtype=float)
    if not np.all(np.isfinite(T_to)):
        raise SafetyViolation(f"step '{name}': the target pose is not finite")
    limits = cell.limits
    if not (0 < step.speed <= limits.max_tcp_speed + _EPS):
        raise SafetyViolation(
            f"step '{name}': speed {step.speed:.3f} m/s is outside (0, {limits.max_tcp_speed}] m/s (max_tcp_speed)"
        )
    if not (0 < step.acceleration <= limits.max_tcp_acceleration + _EPS):
        raise SafetyViolation(
            f"step '{name}': acceleration {step.acceleration:.3f} m/s^2 is outside "
            f"(0, {limits.max_tcp_acceleration}] m/s^2 (max_tcp_acceleration)"
        )
    length = float(np.linalg.norm(T_to[:3, 3] - T_from[:3, 3]))
    angle = rotation_angle_between(T_from[:3, :3], T_to[:3, :3])
    if angle > 1e-3:
        if length < 1e-3:
            raise SafetyViolation(
                f"step '{name}': turns the tool {np.rad2deg(angle):.1f} deg on a straight move of "
                f"{length * 1000:.1f} mm: the rotation speed is unbounded"
            )
        rate = angle * step.speed / length
        if rate > limits.max_joint_speed + _EPS:
            raise SafetyViolation(
                f"step '{name}': the tool turns at {rate:.2f} rad/s, above max_joint_speed {limits.max_joint_speed}"
            )
    n = max(1, int(np.ceil(length / resolution)), int(np.ceil(angle / np.deg2rad(2.0))))
    poses = interpolate_poses(np.asarray(T_from, dtype=float), T_to, n)
    T_tool_tcp = np.asarray(geometry.T_tool_tcp)
    for T in poses:
        flange = T[:3, 3]
        tcp = (T @ T_tool_tcp)[:3, 3]
        for label, p in (("flange", flange), ("TCP", tcp)):
            if not cell.workspace.contains(p):
                raise SafetyViolation(
                    f"step '{name}': the {label} at {_fmt(p)} leaves the workspace box {_box_text(cell.workspace)}"
                )
            if label == "TCP" and step.enters_hole:
                continue
            for k, box in enumerate(cell.keep_out):
                if box.contains(p):
                    raise SafetyViolation(
                        f"step '{name}': the {label} at {_fmt(p)} enters keep-out zone {k} {_box_text(box)}"
                    )
    if robot is not None:
        idx = np.unique(np.linspace(0, len(poses) - 1, reach_samples + 2).round().astype(int))[1:]
        for i in idx:
            if not robot.is_reachable(poses[i]):
                where = "target" if i == len(poses) - 1 else f"point {i / (len(poses) - 1):.0%} of the way"
                raise SafetyViolation(f"step '{name}': the {where} at {_fmt(poses[i][:3, 3])} is not reachable")


def check_steps(
    steps: Sequence[Step],
    T_start: Matrix4,
    cell: CellSpec,
    geometry: GripperGeometry = GripperGeometry(),
    robot: Robot | None = None,
    resolution: float = 0.005,
    reach_samples: int = 2,
) -> None:
    """Check a whole sequence, starting from the flange pose `T_start`, before any of it runs."""
    T_prev = np.asarray(T_start, dtype=float)
    for step in steps:
        if step.action == "move":
            check_move(step, T_prev, cell, geometry, robot, resolution, reach_samples)
            T_prev = np.asarray(step.T_base_tool, dtype=float)
        elif step.action == "open":
            if step.width is not None and not (0.0 <= step.width <= geometry.max_opening + _EPS):
                raise SafetyViolation(
                    f"step '{step.name}': opening {step.width * 1000:.1f} mm is outside the gripper's stroke "
                    f"0-{geometry.max_opening * 1000:.0f} mm"
                )
        elif step.action != "close":
            raise SafetyViolation(f"step '{step.name}': unknown action {step.action!r}")
