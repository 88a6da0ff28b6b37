"""Routing a checked sequence: a transit the safety check refuses goes as a checked joint move or round the base.

`route` is `safety.check_steps` for sequences with transits: a transit whose straight move fails is tried as a
joint move (`joint_path_clear`, for a robot with kinematics), then through the via poses of `detour_candidates`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from graspfill.config import CellSpec
from graspfill.control.safety import (
    FacePlane,
    check_move,
    check_poses,
    check_steps,
    held_base_radius,
    interpolate_poses,
    require_face,
    require_rigid,
)
from graspfill.control.steps import limit_rotation_rate
from graspfill.control.types import GripperGeometry, InHand, Step
from graspfill.errors import SafetyViolation
from graspfill.frames import Matrix4, make_transform
from graspfill.interfaces import Robot


def _around_the_base(
    a: Matrix4, b: Matrix4, extra_radius: Sequence[float], rises: Sequence[float]
) -> Iterator[Matrix4]:
    ra, rb = float(np.hypot(*a[:2, 3])), float(np.hypot(*b[:2, 3]))
    az_a, az_b = float(np.arctan2(a[1, 3], a[0, 3])), float(np.arctan2(b[1, 3], b[0, 3]))
    az = az_a + ((az_b - az_a + np.pi) % (2 * np.pi) - np.pi) / 2
    R = interpolate_poses(a, b, 2)[1][:3, :3]
    z = (a[2, 3] + b[2, 3]) / 2
    for extra in extra_radius:
        for rise in rises:
            r = max(ra, rb) + extra
            yield make_transform(R, (r * np.cos(az), r * np.sin(az), z + rise))


def detour_candidates(
    T_from: Matrix4,
    T_to: Matrix4,
    extra_radius: Sequence[float] = (0.0, 0.05, 0.10, 0.15),
    rises: Sequence[float] = (0.0, 0.10),
    backs: Sequence[float] = (0.08, 0.15),
) -> Iterator[list[Matrix4]]:
    """Via poses for a transit whose straight line fails: round the base axis (where a UR has no solution) at
    the middle azimuth and at least the farther end's radius, optionally higher, turned halfway; or first backed
    away from where the tool points (out of a work area such as the face), then round the base."""
    a, b = np.asarray(T_from, dtype=float), np.asarray(T_to, dtype=float)
    for V in _around_the_base(a, b, extra_radius, rises):
        yield [V]
    pointing = np.array([a[0, 2], a[1, 2], 0.0])
    pointing = pointing / np.linalg.norm(pointing) if np.linalg.norm(pointing) > 0.3 else np.zeros(3)
    for back in backs:
        for rise in (0.05, 0.15):
            retreat = a.copy()
            retreat[:3, 3] += -back * pointing + np.array([0.0, 0.0, rise])
            yield [retreat]
            for V in _around_the_base(retreat, b, extra_radius, rises):
                yield [retreat, V]


def route(
    steps: Sequence[Step],
    T_start: Matrix4,
    cell: CellSpec,
    geometry: GripperGeometry = GripperGeometry(),
    robot: Robot | None = None,
    max_rotation_rate: float | None = None,
    resolution: float = 0.005,
    reach_samples: int = 2,
    face: FacePlane | None = None,
    held: InHand | None = None,
    allow_joint_moves: bool = True,
    q_start: NDArray[np.float64] | None = None,
    rotation_radius: float = 0.0,
) -> list[Step]:
    """Like `check_steps`, but a `transit` move that fails is tried as a joint move (when allowed and the robot
    has kinematics: `joint_path_clear`, from `q_start` when the arm's configuration at `T_start` is known and
    the move is the first), then through a detour (`detour_candidates`),
    inserted as a step named `<name>_via`. Moves that would turn faster than `max_rotation_rate` are slowed
    first (`rotation_radius`: see `limit_rotation_rate`). Returns the steps to run; raises SafetyViolation when
    no way passes."""

    def paced(moves: list[Step], T_from: Matrix4) -> list[Step]:
        if max_rotation_rate is None:
            return moves
        return limit_rotation_rate(moves, T_from, max_rotation_rate, rotation_radius)

    out: list[Step] = []
    T_prev = require_rigid(T_start, "the start pose")
    require_face(face)
    q_prev = q_start
    for step in steps:
        if step.action != "move":
            check_steps([step], T_prev, cell, geometry, robot, resolution, reach_samples, face, held)
            out.append(step)
            continue
        (step,) = paced([step], T_prev)
        try:
            check_move(step, T_prev, cell, geometry, robot, resolution, reach_samples, face, held)
            out.append(step)
        except SafetyViolation as first:
            if not step.transit:
                raise
            if (
                allow_joint_moves
                and robot is not None
                and joint_path_clear(robot, T_prev, step, cell, geometry, face, held, q_from=q_prev)
            ):
                out.append(replace(step, joint_move=True))
                T_prev, q_prev = step.target, None
                continue
            for vias in detour_candidates(T_prev, step.target):
                names = [f"{step.name}_via{i + 1}" for i in range(len(vias))]
                moves = [
                    replace(step, name=n, T_base_tool=V, via_of=step.name) for n, V in zip(names, vias, strict=True)
                ]
                moves = paced([*moves, step], T_prev)
                try:
                    check_steps(moves, T_prev, cell, geometry, robot, resolution, reach_samples, face, held)
                except SafetyViolation:
                    continue
                out += moves
                break
            else:
                raise SafetyViolation(
                    f"{first}; no detour round the base passes either", cause=first.cause, step=first.step,
                    point=first.point,
                ) from None  # fmt: skip
        T_prev, q_prev = step.target, None
    return out


def joint_path_poses(robot: object, q_from: NDArray[np.float64], q_to: NDArray[np.float64], n: int) -> list[Matrix4]:
    """Flange poses along a straight joint-space move, from the robot's forward kinematics."""
    fk = robot.forward_kinematics  # type: ignore[attr-defined]
    return [np.asarray(fk(q_from + s * (q_to - q_from)), dtype=float) for s in np.linspace(0.0, 1.0, n + 1)]


def joint_path_clear(
    robot: object,
    T_from: Matrix4,
    step: Step,
    cell: CellSpec,
    geometry: GripperGeometry,
    face: FacePlane | None,
    held: InHand | None = None,
    q_from: NDArray[np.float64] | None = None,
) -> bool:
    """Whether a joint move from `T_from` (the arm in configuration `q_from` there, when known) to the step's
    target passes the pose checks, for a robot that offers `inverse_kinematics(T, q_seed)` and
    `forward_kinematics(q)` (False when it does not)."""
    ik = joint_solver(robot)
    if ik is None or not hasattr(robot, "joint_positions"):
        return False
    q0 = q_from if q_from is not None else ik(T_from, robot.joint_positions())  # type: ignore[attr-defined]
    q1 = None if q0 is None else ik(step.target, q0)
    if q0 is None or q1 is None:
        return False
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    n = max(10, int(np.ceil(float(np.abs(q1 - q0).max()) / 0.05)))
    try:
        check_poses(step, joint_path_poses(robot, q0, q1, n), cell, geometry, face, held, held_base_radius(robot))
    except SafetyViolation:
        return False
    return True


def joint_solver(robot: object) -> Callable[[Matrix4, NDArray[np.float64]], NDArray[np.float64] | None] | None:
    """IK for joint moves, preferring a solution in the seed's arm configuration (shoulder, elbow, wrist) so a
    joint move never flips the arm over: the robot's `ik_branches` when it has one, else `inverse_kinematics`;
    None when the robot has no IK or no forward kinematics to check the path with."""
    if not hasattr(robot, "forward_kinematics"):
        return None
    branches = getattr(robot, "ik_branches", None)
    if branches is not None:

        def first_branch(T: Matrix4, seed: NDArray[np.float64]) -> NDArray[np.float64] | None:
            solutions = branches(T, seed)
            return None if not solutions else np.asarray(solutions[0], dtype=float)

        return first_branch
    return getattr(robot, "inverse_kinematics", None)
