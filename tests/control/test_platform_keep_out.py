"""The space over the platform on a transit: the empty hand keeps out of it too, not only the upper arm.

Cartridges lie there where the last view does not show them any more (a pick nudges its neighbours): field seed
107's base-first turn back to P2 swept the empty hand's camera housing through one at hole height (638 N), with
only the cartridges of the last view to keep off."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
from sim_controller import sim_controller

from graspfill.config import load_scenario
from graspfill.control.feasibility import Scene
from graspfill.control.types import Step, StepName
from graspfill.errors import Cause

ROOT = Path(__file__).resolve().parents[2]


def test_a_transit_keeps_the_empty_hand_off_the_platform_and_a_pick_may_go_in() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "field.yaml")
    with sim_controller(scenario, 107) as (ctrl, devices):
        cell, robot = devices.sim_cell, devices.robot
        feasibility = ctrl.rig.feasibility
        # The hand low over the platform's middle, looking down as at a pick, 3 cm over its top.
        T_tcp = np.array(ctrl.P2, dtype=float)
        T_tcp[:3, 3] = np.asarray(scenario.cell.platform_center, dtype=float) + np.array([0.0, 0.0, 0.03])
        T_low = T_tcp @ np.linalg.inv(cell.arm.T_tool_tcp)
        q_p2 = robot.inverse_kinematics(ctrl.P2, robot.joint_positions())
        q_low = robot.inverse_kinematics(T_low, q_p2)
        assert q_p2 is not None and q_low is not None
        scene = Scene(face=None)  # nothing seen on the platform
        transit = Step(name=StepName.PLATFORM_VIEW_P2, action="move", T_base_tool=T_low, transit=True)
        pick = Step(name=StepName.PICK, action="move", T_base_tool=T_low, held_may_touch=True)
        refusal = feasibility.problem_at(transit, q_low, None, scene)
        assert refusal is not None and refusal.cause is Cause.COLLISION
        assert feasibility.problem_at(pick, q_low, None, scene) is None
        # Swept through on the way between two high poses: refused as a transit, let through as a work move.
        q_far = q_p2.copy()
        q_far[0] += 1.0
        down_and_across = [q_p2, q_low, q_far]
        assert not all(
            feasibility.joint_move_ok(transit, a, b, None, scene) for a, b in itertools.pairwise(down_and_across)
        )
        assert feasibility.joint_move_ok(pick, q_p2, q_low, None, scene)
