"""The workspace box and keep-out zones derived from the cell's geometry (graspfill.cell_limits)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from graspfill import cell_limits
from graspfill.config import Box, CellSpec, load_scenario
from graspfill.control.safety import FacePlane, check_steps
from graspfill.control.types import GripperGeometry, Step
from graspfill.errors import Cause, SafetyViolation
from graspfill.frames import make_transform
from graspfill.ur3 import ur3_forward_kinematics

ROOT = Path(__file__).resolve().parents[1]
DOWN = np.diag([1.0, -1.0, -1.0])
GEOMETRY = GripperGeometry()


def test_the_arm_s_reach_figures_are_the_ur3_s() -> None:
    rng = np.random.default_rng(0)
    flange = np.array([ur3_forward_kinematics(q)[:3, 3] for q in rng.uniform(-np.pi, np.pi, (20000, 6))])
    assert np.hypot(flange[:, 0], flange[:, 1]).max() < cell_limits.ARM_REACH
    assert np.hypot(flange[:, 0], flange[:, 1]).max() > cell_limits.ARM_REACH - 0.02
    assert flange[:, 2].max() < cell_limits.ARM_HEIGHT
    assert flange[:, 2].max() > cell_limits.ARM_HEIGHT - 0.03


def test_the_limits_follow_the_cell() -> None:
    cell = CellSpec(platform_center=(0.0, -0.3, 0.0), face_center=(0.3, 0.24, 0.03))
    assert cell_limits.floor_z(cell) == pytest.approx(-0.45)  # as the simulated cell builds it
    box = cell_limits.workspace(cell)
    assert box.min[2] == pytest.approx(-0.45 + cell_limits.FLOOR_MARGIN)
    side = cell_limits.ARM_REACH + cell_limits.HAND_REACH
    assert box.max[:2] == pytest.approx((side, side)) and box.min[:2] == pytest.approx((-side, -side))
    # A lower face lowers the floor with it; a stated floor is used as stated.
    assert cell_limits.workspace(cell.model_copy(update={"face_center": (0.3, 0.24, -0.2)})).min[2] == pytest.approx(
        -0.65 + cell_limits.FLOOR_MARGIN
    )
    assert cell_limits.floor_z(cell.model_copy(update={"floor_z": -0.3})) == pytest.approx(-0.3)
    # The platform's table and the robot's mount are kept out of, after the cell's own zones.
    own = Box(min=(0.5, 0.5, 0.0), max=(0.6, 0.6, 0.1))
    zones = cell_limits.keep_out(cell.model_copy(update={"keep_out": [own]}))
    assert zones[0] == own
    table, mount = zones[1], zones[2]
    assert table.contains((0.25, -0.45, -0.01)) and not table.contains((0.25, -0.45, 0.005))
    assert table.max[2] == pytest.approx(0.0) and table.min[2] == pytest.approx(-0.45)
    assert mount.contains((0.0, 0.0, -0.2)) and not mount.contains((0.0, 0.0, 0.05))
    # A cell with its own box keeps it.
    fence = Box(min=(-0.4, -0.4, -0.1), max=(0.4, 0.4, 0.6))
    assert cell_limits.workspace(cell.model_copy(update={"workspace": fence})) == fence
    described = cell_limits.describe(cell)
    assert described["workspace_from"] == "derived" and len(described["keep_out"]) == 2


def _move(name: str, T: np.ndarray, **kw) -> Step:
    return Step(name=name, action="move", T_base_tool=T, speed=0.1, acceleration=1.0, **kw)


def test_a_waypoint_below_the_floor_or_inside_the_face_is_refused() -> None:
    cell = CellSpec(platform_center=(0.0, -0.3, 0.0), face_center=(0.3, 0.24, 0.03))
    face = FacePlane(np.array([0.3, 0.24, 0.03]), np.array([1.0, 0.0, 0.0]))
    start = make_transform(DOWN, (0.15, 0.2, 0.3))
    # 0.12 m under the face's centre, in front of it: inside the box (the old floor at -0.05 refused it).
    low = make_transform(DOWN, (0.15, 0.2, -0.09 + 0.15))
    check_steps([_move("low", low)], start, cell, GEOMETRY, face=face)
    with pytest.raises(SafetyViolation, match="below its floor") as exc:
        check_steps([_move("too_low", make_transform(DOWN, (0.15, 0.2, -0.27)))], start, cell, GEOMETRY, face=face)
    assert exc.value.cause is Cause.WORKSPACE
    into = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # the TCP pointing into the face
    with pytest.raises(SafetyViolation, match="of the face") as exc:
        check_steps([_move("into", make_transform(into, (0.2, 0.2, 0.0)))], start, cell, GEOMETRY, face=face)
    assert exc.value.cause is Cause.FACE


@pytest.mark.slow
def test_the_derived_box_admits_the_bottom_row_fills_of_a_three_row_face() -> None:
    # The field cell with a third row of holes (seed 100): the bottom row's fills, planned with the controller's
    # own planners from a pick on the platform, pass every check; with the old fixed box (floor at z = -0.05)
    # the same steps are refused for leaving it, and moved below the floor or into the face they still are.
    from sim_controller import sim_controller

    from graspfill.control.chain import BaseGrasp, BaseHole
    from graspfill.control.feasibility import Scene
    from graspfill.control.phases.fill_plan import plan_fill
    from graspfill.control.phases.transfer import plan_clearance
    from graspfill.control.state import CycleState, Hand
    from graspfill.control.steps import plan_pick

    field = load_scenario(ROOT / "scenarios" / "field.yaml")
    scenario = field.model_copy(
        update={"face": field.face.model_copy(update={"holes": field.face.holes.model_copy(update={"rows": 3})})}
    )
    with sim_controller(scenario, 100) as (ctrl, devices):
        cell, robot = devices.sim_cell, devices.robot
        rig = ctrl.rig
        holes = [BaseHole(h.rim_center, h.axis, h.diameter) for h in cell.truth.holes]
        bottom = [h for h, t in zip(holes, cell.truth.holes, strict=True) if t.row == 2]
        scene = Scene(face=FacePlane.from_holes([h.point for h in holes], [h.axis for h in holes]))
        q_home = robot.joint_positions()
        x, y, z = scenario.cell.platform_center
        grasp = BaseGrasp(np.array([x, y, z + 0.032]), 0.0, 0.032, 1.0, scenario.cell.view_distance)
        for hole in bottom:
            robot.set_joint_positions(q_home)
            robot.set_joint_positions(robot.inverse_kinematics(ctrl.P2, robot.joint_positions()))
            pick, hand = plan_pick(grasp, 0.2, rig.geometry, rig.params, scenario.cell.limits, ctrl.P2[:3, :3],
                                   front_toward=hole.point)  # fmt: skip
            checked = rig.feasibility.check(pick, ctrl.P2, None, scene)
            _, q_lift = rig.feasibility.follow(checked, ctrl.P2, robot.joint_positions(), None, scene)
            state = CycleState(scene=scene).with_hand(Hand.holding(hand))
            state, p3, q_p3 = plan_clearance(rig, state, hole, hand, pick[-1].target, start=(pick[-1].target, q_lift))
            fill = plan_fill(rig, state, hole, hand, pick[-1].target, start=(p3[-1].target, q_p3))
            moves = [s for s in fill if s.action == "move"]
            lowest = min(moves, key=lambda s: (s.target @ rig.geometry.T_tool_tcp)[2, 3])
            assert (lowest.target @ rig.geometry.T_tool_tcp)[2, 3] < -0.05  # below the old box's floor
            old = scenario.cell.model_copy(update={"workspace": Box(min=(-0.55, -0.55, -0.05), max=(0.6, 0.55, 0.75))})
            with pytest.raises(SafetyViolation, match="leaves the workspace box") as exc:
                check_steps(fill, p3[-1].target, old, rig.geometry, face=scene.face)
            assert exc.value.cause is Cause.WORKSPACE
            # The same plan moved below the derived floor, or along the hole's axis into the rock, is refused.
            floor = cell_limits.workspace(scenario.cell).min[2]
            sunk = lowest.target.copy()
            sunk[2, 3] = floor - 0.01  # the flange itself under the box's floor
            with pytest.raises(SafetyViolation, match="below its floor") as exc:
                check_steps([replace(lowest, T_base_tool=sunk)], lowest.target, scenario.cell, rig.geometry)
            assert exc.value.cause is Cause.WORKSPACE
            deep = lowest.target.copy()
            deep[:3, 3] += hole.axis * 0.3
            with pytest.raises(SafetyViolation) as exc:
                check_steps([replace(lowest, T_base_tool=deep, enters_hole=False)], lowest.target, scenario.cell,
                            rig.geometry, face=scene.face)  # fmt: skip
            assert exc.value.cause is Cause.FACE
