"""Picking and verifying a grasp, and putting a cartridge back where it was picked."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from graspfill.control.phases.survey import Pick
from graspfill.control.records import CartridgeOutcome, CycleEvent, Hook
from graspfill.control.rig import Rig
from graspfill.control.state import CycleState, Hand, Interrupted
from graspfill.control.types import Match, Step, StepName
from graspfill.frames import Matrix4, rotation_angle_between


@dataclass(frozen=True)
class Picked:
    """A pick that ran: the width the fingers closed to, and what is wrong with the grasp (None: it holds)."""

    width: float | None
    problem: str | None


def pick_and_verify(rig: Rig, state: CycleState, pick: Pick, outcome: CartridgeOutcome) -> tuple[CycleState, Picked]:
    """Run the pick to the close, check the width reached, lift, and check that nothing slipped in the lift."""
    cfg, steps = rig.config, pick.steps
    close_at = next(i for i, s in enumerate(steps) if s.action == "close")
    width = rig.runner.run(steps[: close_at + 1], state.hand, state.scene)
    if width is not None and width >= cfg.min_grasp_width:
        state = state.with_hand(Hand.holding())
        rig.runner.carry(cfg.mass_for(pick.match.grasp.opening))
    outcome.width_reached = width
    problem = check_width(rig, width, pick.match.grasp.opening)
    if problem is None:
        try:
            rig.runner.run(steps[close_at + 1 :], state.hand, state.scene)
        except Exception as exc:  # closed on it: the stopping rule must know the hand is full
            raise Interrupted(state, exc) from exc
        after = rig.gripper.state().width
        if abs(after - (width or 0.0)) > cfg.slip_tolerance or after < cfg.min_grasp_width:
            problem = f"the cartridge slipped in the lift (width {(width or 0.0) * 1000:.1f} -> {after * 1000:.1f} mm)"
    outcome.scores.update(call_hook(rig, rig.hooks.after_lift, outcome, pick.match, width))
    return state, Picked(width, problem)


def check_width(rig: Rig, width: float | None, expected: float) -> str | None:
    """What is wrong with a grasp that closed to `width` where the cartridge is `expected` wide (None: fine)."""
    if width is None:
        return "the gripper reported no width"
    if width < rig.config.min_grasp_width:
        return f"the fingers closed to {width * 1000:.1f} mm: nothing was grasped"
    if abs(width - expected) > rig.config.width_tolerance:
        return f"closed to {width * 1000:.1f} mm, expected {expected * 1000:.1f} mm"
    return None


def put_back(rig: Rig, state: CycleState, pick: Sequence[Step]) -> CycleState:
    """After a failed grasp or fill: set down whatever is held where it was picked, open, go back up."""
    # The pick's moves as planned, not as they were checked from P2: an arm configuration chosen then for a joint
    # move is no good from here (seen: a joint move from P3 to it swung the wrist into the face).
    by_name = {s.name: replace(s, joint_move=False, joint_target=None) for s in pick}
    # Set down, the cartridge meets the platform: the last move may bring it there.
    by_name[StepName.PICK] = replace(by_name[StepName.PICK], held_may_touch=True)
    runner = rig.runner
    current = rig.robot.tool_pose()
    low = by_name[StepName.PICK].target
    if float(np.linalg.norm(current[:3, 3] - low[:3, 3])) > 0.01:
        down = [by_name[StepName.ABOVE_PICK], by_name[StepName.NEAR_PICK], by_name[StepName.PICK]]
        # From the lift the arm is over the pick already: no move there to check (seen: the held cartridge's
        # margin refused the move to where the arm stood, and the run ended with it in the hand).
        if _at(current, down[0].target):
            down = down[1:]
        runner.go(down, state.hand, state.scene)
    open_step = Step(name=StepName.OPEN_TO_PUT_BACK, action="open", width=by_name[StepName.OPEN_FOR_PICK].width)
    runner.run([open_step], state.hand, state.scene)
    state = state.with_hand(Hand.empty())
    runner.carry(0.0)
    try:
        runner.go([by_name[StepName.LIFT]], state.hand, state.scene)
    except Exception as exc:  # set down and let go: the hand is empty, whatever stops the lift
        raise Interrupted(state, exc) from exc
    return state


def _at(T_a: Matrix4, T_b: Matrix4, metres: float = 1e-3, radians: float = 1e-3) -> bool:
    A, B = np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float)
    near = float(np.linalg.norm(A[:3, 3] - B[:3, 3])) < metres
    return near and rotation_angle_between(A[:3, :3], B[:3, :3]) < radians


def call_hook(
    rig: Rig, hook: Hook | None, outcome: CartridgeOutcome, match: Match, width: float | None
) -> dict[str, Any]:
    """A caller's hook (scoring, drawing); what it raises is recorded, never allowed to break the cycle."""
    if hook is None:
        return {}
    event = CycleEvent(outcome.index, match.hole_index, match.hole, match.grasp, width, rig.robot.tool_pose())
    try:
        return dict(hook(event) or {})
    except Exception as exc:  # a scoring hook must not break the cell's cycle
        return {"hook_error": f"{type(exc).__name__}: {exc}"}
