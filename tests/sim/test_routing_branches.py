"""A transit whose joint path in the arm's own configuration is refused goes by another of its IK branches, with
the hand empty only (`control.routing.route`), on the simulated UR3's kinematics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspfill.config import load_scenario
from graspfill.control.poses import face_view_pose
from graspfill.control.routing import joint_path_clear, route
from graspfill.control.safety import FacePlane
from graspfill.control.types import GripperGeometry, InHand, Step, StepName
from graspfill.errors import SafetyViolation
from graspfill.frames import make_transform
from graspfill.sim.robot import make_sim_robot
from graspfill.sim.scene import build_cell

ROOT = Path(__file__).resolve().parents[2]
SEED = 9305
FACE = {"face_center": (0.2825, 0.2372, -0.0031), "face_yaw_deg": -4.96}
"""A variety cell (seed 9305's first draw) whose face is turned -5 deg: from home, the joint path to P1 in the
arm's own configuration sweeps the flange into the face wall, and the straight way passes the arm's unreachable
core. (The variety now draws this face again: its wall stands 0.086 m from the home flange, under
HOME_WALL_CLEARANCE; the arm does not touch it at home.)"""


def test_a_view_refused_in_the_arm_s_configuration_is_reached_on_another_branch_with_the_hand_empty() -> None:
    drawn = load_scenario(ROOT / "scenarios" / "variety.yaml").for_seed(SEED)
    scenario = drawn.model_copy(update={"cell": drawn.cell.model_copy(update=FACE)})
    cell = build_cell(scenario, SEED)
    robot, _ = make_sim_robot(cell.model, cell.data, cell.arm)
    robot.set_joint_positions(robot.home_q)
    spec, geometry = scenario.cell, GripperGeometry.from_arm(cell.arm)
    face = FacePlane(np.asarray(spec.face_center, dtype=float), np.asarray(spec.face_inward))
    P1 = face_view_pose(spec, cell.arm.T_tool_camera_nominal)
    step = Step(StepName.FACE_VIEW_P1, "move", P1, speed=0.5, acceleration=1.0, transit=True)
    start = robot.tool_pose()
    assert not joint_path_clear(robot, start, step, spec, geometry, face)  # in the arm's own configuration
    assert joint_path_clear(robot, start, step, spec, geometry, face, any_branch=True)
    (planned,) = route([step], start, spec, geometry, robot, face=face)
    assert planned.joint_move and planned.name == StepName.FACE_VIEW_P1
    # With a cartridge in the hand the arm does not change its configuration on the way (it swings the
    # cartridge round): the move is refused, as before.
    held = InHand(make_transform(translation=(0.0, 0.0, 0.15)), front_length=0.1, rear_length=0.1, diameter=0.032)
    with pytest.raises(SafetyViolation, match="no detour round the base passes either"):
        route([step], start, spec, geometry, robot, face=face, held=held)
