"""The task controller: the facade that builds the rig and the cycle's first state, and runs or dry-runs a job.

It sees only the protocols of `graspfill.interfaces` (Robot, Gripper, Camera, GraspDetector, HoleDetector), a
localiser that places a hole box in 3-D, and the calibrated camera mount. Per cartridge it records what happened
in a `CartridgeOutcome`; nothing raises out of a cycle. Scoring against ground truth is the caller's business,
through the `Hooks` called after the lift and after the push.

Beyond the paper (which runs the waypoints open loop): every grasp is verified by the width the gripper closed
to and again after the lift; the cartridge's pose in the hand is measured with the wrist camera and the
insertion re-aimed with it; failures are recovered as `recovery.RECOVERIES` says, and what cannot succeed is
recorded with its `FailureKind`; every sequence is safety-checked before its first motion.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from graspfill.config import CellSpec
from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.cycle import Home, run
from graspfill.control.feasibility import Scene
from graspfill.control.matching import match_grasps_to_holes
from graspfill.control.perceive import grasps_from_frame, holes_from_frame
from graspfill.control.phases.survey import platform_views
from graspfill.control.reach import ReachSurvey, plan_cycle, start_at, survey_reach
from graspfill.control.records import DryRun, Hooks, RunReport
from graspfill.control.rig import Localiser, Rig
from graspfill.control.routing import route
from graspfill.control.safety import FacePlane
from graspfill.control.settings import ControllerConfig
from graspfill.control.state import CycleState, PlatformView
from graspfill.control.types import InfeasiblePlan, StepName
from graspfill.errors import SafetyViolation
from graspfill.frames import Matrix4
from graspfill.interfaces import Camera, GraspDetector, Gripper, HoleDetector, RGBDFrame, Robot


class TaskController:
    """Charges holes with cartridges: one call of `run` does every cycle until the holes or cartridges run out."""

    def __init__(
        self,
        robot: Robot,
        gripper: Gripper,
        camera: Camera,
        grasp_detector: GraspDetector,
        hole_detector: HoleDetector,
        localiser: Localiser,
        T_tool_camera: Matrix4,
        cell: CellSpec,
        config: ControllerConfig | None = None,
        hooks: Hooks | None = None,
        T_home: Matrix4 | None = None,
    ) -> None:
        self.config = config or ControllerConfig()
        self.rig = Rig.build(
            robot, gripper, camera, grasp_detector, hole_detector, localiser, T_tool_camera, cell, self.config,
            hooks or Hooks(),
        )  # fmt: skip
        self.T_home = None if T_home is None else np.asarray(T_home, dtype=float)

    @property
    def P1(self) -> Matrix4:
        return self.rig.P1

    @property
    def P2(self) -> Matrix4:
        return self.rig.P2

    def initial_state(self) -> CycleState:
        """Before the face is seen: the face as the cell describes it (its inward normal before tilt)."""
        cell = self.rig.cell
        face = FacePlane(np.asarray(cell.face_center, dtype=float), np.asarray(cell.face_inward))
        return CycleState(scene=Scene(face=face))

    def run(self, max_cycles: int | None = None) -> RunReport:
        """Charge every detected hole; never raises for what happens in a cycle."""
        if self.T_home is None:
            home = Home(self.rig.robot.tool_pose(), self.rig.feasibility.abilities.joints())
        else:
            home = Home(self.T_home)
        self.rig.clock.total = 0.0
        return run(self.rig, self.initial_state(), home, max_cycles)

    def holes_from_frame(self, frame: RGBDFrame) -> list[BaseHole]:
        return holes_from_frame(self.rig, frame)

    def grasps_from_frame(self, frame: RGBDFrame) -> list[BaseGrasp]:
        return grasps_from_frame(self.rig, frame)

    def platform_views(self) -> list[Matrix4]:
        return platform_views(self.rig)

    def dry_run(self, face_frame: RGBDFrame | None = None, platform_frame: RGBDFrame | None = None) -> DryRun:
        """Plan and safety-check without moving anything, with the planners `run` uses.

        The viewing waypoints are always planned and checked. With a face frame and a platform frame (captured
        earlier at P1 and P2, or rendered there), each matched grasp's cycle is planned as the run would plan it
        from P2: the pick (`choose_pick`), the move to P3 from its lift (`plan_clearance`) and the fill from P3
        (`plan_fill`), with the cartridge as the pick plans it in the hand. Every refusal is collected rather
        than raised."""
        rig = self.rig
        violations: list[str] = []
        state = self.initial_state()
        start = rig.robot.tool_pose()
        views = [
            rig.runner.move_step(StepName.FACE_VIEW_P1, rig.P1),
            rig.runner.move_step(StepName.PLATFORM_VIEW_P2, rig.P2),
        ]
        try:
            views = route(views, start, rig.cell, rig.geometry, rig.robot, rig.params.max_rotation_rate,
                          face=state.scene.face, rotation_radius=rig.feasibility.abilities.rotation_radius)  # fmt: skip
        except SafetyViolation as exc:
            violations.append(str(exc))
        holes = holes_from_frame(rig, face_frame) if face_frame is not None else []
        grasps = grasps_from_frame(rig, platform_frame) if platform_frame is not None else []
        if holes:
            face = FacePlane.from_holes([h.point for h in holes], [h.axis for h in holes])
            state = replace(state, scene=replace(state.scene, face=face))
        state = replace(state, platform=PlatformView(platform_frame, tuple(grasps)))
        at_p2 = start_at(rig, rig.P2)
        cycles = []
        for match in match_grasps_to_holes(grasps, holes, rig.params, rig.geometry):
            try:
                cycles.append(plan_cycle(rig, state, match, at_p2))
            except (SafetyViolation, InfeasiblePlan) as exc:
                violations.append(f"hole {match.hole_index}: {exc}")
        survey = None
        if holes and platform_frame is not None:
            survey = survey_reach(rig, state, holes, grasps, platform_frame, at_p2)
        return DryRun(view_steps=views, cycles=cycles, violations=violations, holes=holes, grasps=grasps,
                      survey=survey)  # fmt: skip

    def survey(self, face_frame: RGBDFrame, platform_frame: RGBDFrame | None) -> ReachSurvey:
        """The reach survey (`control.reach`) of the holes seen in `face_frame` and the cartridges seen in
        `platform_frame` (captured at P1 and P2), planned from P2; nothing moves."""
        rig = self.rig
        holes = holes_from_frame(rig, face_frame)
        grasps = grasps_from_frame(rig, platform_frame) if platform_frame is not None else []
        state = self.initial_state()
        if holes:
            face = FacePlane.from_holes([h.point for h in holes], [h.axis for h in holes])
            state = replace(state, scene=replace(state.scene, face=face))
        note = None if platform_frame is not None else "no platform frame: holes planned with stand-ins"
        return survey_reach(rig, state, holes, grasps, platform_frame, start_at(rig, rig.P2), note=note)
