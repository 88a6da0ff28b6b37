"""The push to depth after the release, and taking the rear end further in when the fingers closed on nothing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from graspfill.control.chain import BaseHole
from graspfill.control.poses import released_cartridge
from graspfill.control.rig import Rig
from graspfill.control.state import CycleState
from graspfill.control.types import InHand, Step, StepName
from graspfill.errors import SafetyViolation


def take_further_in(
    rig: Rig, state: CycleState, hole: BaseHole, in_hand: InHand, take: Step, after_take: list[Step]
) -> list[Step] | None:
    """After the fingers closed on nothing behind a released cartridge: open and close again a pad's length
    further in each time, up to where the slide would take the tips (`face_clearance` short of the face); a rear
    end deeper than believed lies between the pads on one of them. Returns the steps still to run from the
    slide on (it pushes the cartridge in as far as a take where planned would have), or None: nothing between
    the fingers at any, or the moves are refused (the caller gives the fill up)."""
    slid = next((i for i, s in enumerate(after_take) if s.name == StepName.SLIDE_IN), None)
    if slid is None or take.T_base_tool is None:
        return None
    T_take, T_slid = np.asarray(take.target), np.asarray(after_take[slid].target)
    distance = float(np.linalg.norm(T_slid[:3, 3] - T_take[:3, 3]))
    if distance < 1e-4:  # the take was already where the slide ends: nowhere further in to look
        return None
    # Bands a little shorter than the pads so that each overlaps the one before.
    band = 0.75 * 2.0 * rig.geometry.pad_reach
    fractions = [min(1.0, k * band / distance) for k in range(1, int(np.ceil(distance / band)) + 1)]
    moves = []
    for k, f in enumerate(fractions):
        T = T_take.copy()
        T[:3, 3] = T_take[:3, 3] + f * (T_slid[:3, 3] - T_take[:3, 3])
        moves.append(replace(after_take[slid], name=f"take_further_in_{k + 1}", T_base_tool=T))
    # As the first take: the arm keeps off the released cartridge, the open fingers may touch it.
    released = released_cartridge(hole, in_hand, rig.geometry, rig.params)
    scene = state.scene.with_obstacles([released, *state.scene.obstacles])
    feasibility = rig.feasibility
    try:
        moves = feasibility.check(moves, rig.robot.tool_pose(), None, scene, allow_joint_moves=False)
        moves, _ = feasibility.follow(moves, rig.robot.tool_pose(), feasibility.abilities.joints(), None, scene)
    except SafetyViolation:
        return None
    for move in moves:
        if move.action != "move":
            continue
        width = rig.runner.run(
            [
                Step(name=StepName.OPEN_TO_TAKE_FURTHER_IN, action="open", width=rig.geometry.max_opening),
                move,
                Step(name=StepName.CLOSE_FURTHER_IN, action="close", width=in_hand.diameter),
            ],
            state.hand,
            state.scene,
        )
        if width is not None and width >= rig.config.min_grasp_width / 2.0:
            # The slide pushes it in from here (nothing left to slide when taken where the slide ends).
            return after_take[slid + 1 :] if move is moves[-1] else after_take[slid:]
    return None
