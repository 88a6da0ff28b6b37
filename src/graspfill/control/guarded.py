"""Checked moves for work outside the charging cycle (the hand-eye calibration's views over the board).

Each move is planned and checked as every move of a cycle is (`Feasibility`: the workspace box and keep-out zones
of `graspfill.cell_limits`, the face, the speed caps, reach and the arm's follow on one IK branch and, where the
robot can tell, its collisions with the cell), then run by the step runner; a refused move raises
`SafetyViolation` with nothing moved, a protective stop `errors.ProtectiveStop` with its cause.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspfill import errors
from graspfill.config import CellSpec
from graspfill.control.abilities import GripperAbilities, RobotAbilities
from graspfill.control.execute import ProtectiveStop, StepRunner
from graspfill.control.feasibility import Feasibility, Scene
from graspfill.control.pacing import Clock, Pacing
from graspfill.control.safety import FacePlane
from graspfill.control.settings import ControllerConfig
from graspfill.control.state import Hand
from graspfill.control.types import GripperGeometry, Step
from graspfill.frames import Matrix4
from graspfill.interfaces import Gripper, Robot


@dataclass(frozen=True)
class CheckedMoves:
    """Straight moves of the empty hand, each checked before it runs (a refused one raises SafetyViolation)."""

    runner: StepRunner
    scene: Scene

    @classmethod
    def for_cell(
        cls,
        robot: Robot,
        cell: CellSpec,
        geometry: GripperGeometry | None = None,
        gripper: Gripper | None = None,
        config: ControllerConfig | None = None,
    ) -> CheckedMoves:
        """The checks of a run in `cell` for `robot` (the hand as `geometry` describes it, `gripper` for its
        opening), the face where the cell describes it (before any hole is seen)."""
        config = config or ControllerConfig(geometry=geometry or GripperGeometry())
        abilities = RobotAbilities.of(robot)
        pacing = Pacing(cell, config)
        width = float(gripper.max_width) if gripper is not None else config.geometry.max_opening
        feasibility = Feasibility(robot, abilities, cell, config, pacing, Clock(), width)
        runner = StepRunner(robot, gripper, abilities, GripperAbilities.of(gripper), feasibility, pacing, config)  # type: ignore[arg-type]
        face = FacePlane(np.asarray(cell.face_center, dtype=float), np.asarray(cell.face_inward))
        return cls(runner, Scene(face=face))

    def move_to(self, T: Matrix4, speed: float, acceleration: float, name: str = "calibration_view") -> None:
        """Check the straight move from where the arm is to `T` and run it; SafetyViolation, and nothing moved,
        when refused. It is not re-routed (no joint path, no detour round the base): the caller has its own way
        round (the calibration's pose over the board), and a detour's search asks the robot about hundreds of
        poses (6 s through the RTDE stand-in, where the watchdog allows 0.5 s without a kick)."""
        limits = self.runner.feasibility.cell.limits
        step = Step(
            name=name,
            action="move",
            T_base_tool=np.asarray(T, dtype=float),
            speed=min(speed, limits.max_tcp_speed),
            acceleration=min(acceleration, limits.max_tcp_acceleration),
        )
        try:
            self.runner.go([step], Hand.empty(), self.scene)
        except ProtectiveStop as exc:  # outside a run's cycle nothing recovers from it: the caller's one-line error
            raise errors.ProtectiveStop(f"{exc}: find the cause, then clear the stop on the robot and retry") from exc
