"""What the phases of the cycle work with: devices, perception, planner and settings, fixed for a run."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspfill.config import CellSpec
from graspfill.control.abilities import GripperAbilities, Joints, RobotAbilities
from graspfill.control.execute import StepRunner
from graspfill.control.feasibility import Feasibility
from graspfill.control.pacing import Clock, Pacing
from graspfill.control.poses import face_view_pose, platform_view_pose
from graspfill.control.records import Hooks
from graspfill.control.settings import ControllerConfig
from graspfill.control.types import CycleParams, GripperGeometry
from graspfill.frames import Matrix4
from graspfill.interfaces import (
    Camera,
    GraspDetector,
    Gripper,
    HoleDetection,
    HoleDetector,
    HoleEstimate,
    RGBDFrame,
    Robot,
)

Start = tuple[Matrix4, Joints | None]
"""Where a plan starts: the flange pose and the arm's configuration there (None where the robot cannot tell)."""

Localiser = Callable[[HoleDetection, RGBDFrame], HoleEstimate]
"""Places a hole box in 3-D in the camera frame (e.g. graspfill.holes.localize)."""


@dataclass(frozen=True)
class Rig:
    robot: Robot
    gripper: Gripper
    camera: Camera
    grasp_detector: GraspDetector
    hole_detector: HoleDetector
    localiser: Localiser
    T_tool_camera: Matrix4
    cell: CellSpec
    config: ControllerConfig
    hooks: Hooks
    feasibility: Feasibility
    runner: StepRunner
    clock: Clock
    P1: Matrix4 = field(repr=False)
    """The face viewing waypoint."""
    P2: Matrix4 = field(repr=False)
    """The platform viewing waypoint."""

    @classmethod
    def build(
        cls,
        robot: Robot,
        gripper: Gripper,
        camera: Camera,
        grasp_detector: GraspDetector,
        hole_detector: HoleDetector,
        localiser: Localiser,
        T_tool_camera: Matrix4,
        cell: CellSpec,
        config: ControllerConfig,
        hooks: Hooks,
        clock: Clock | None = None,
    ) -> Rig:
        clock = clock or Clock()
        T_tool_camera = np.asarray(T_tool_camera, dtype=float)
        robot_abilities = RobotAbilities.of(robot)
        pacing = Pacing(cell, config)
        feasibility = Feasibility(robot, robot_abilities, cell, config, pacing, clock, float(gripper.max_width))
        runner = StepRunner(
            robot, gripper, robot_abilities, GripperAbilities.of(gripper), feasibility, pacing, config, hooks
        )
        return cls(
            robot=robot,
            gripper=gripper,
            camera=camera,
            grasp_detector=grasp_detector,
            hole_detector=hole_detector,
            localiser=localiser,
            T_tool_camera=T_tool_camera,
            cell=cell,
            config=config,
            hooks=hooks,
            feasibility=feasibility,
            runner=runner,
            clock=clock,
            P1=face_view_pose(cell, T_tool_camera),
            P2=platform_view_pose(cell, T_tool_camera),
        )

    @property
    def geometry(self) -> GripperGeometry:
        return self.config.geometry

    @property
    def params(self) -> CycleParams:
        return self.config.params

    def here(self) -> Start:
        """Where the arm is now."""
        return self.robot.tool_pose(), self.feasibility.abilities.joints()

    def timed(self, fn: Callable[[], Any]) -> Any:
        return self.clock.timed(fn)
