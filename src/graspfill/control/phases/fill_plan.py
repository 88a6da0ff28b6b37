"""Planning a fill from P3: the standoff, the insertion along the hole axis, the release and the push to depth.

Every candidate is checked and followed on the arm before it is chosen; what is tried, in order: the paper's
0.2 m standoff, then shorter ones; the roll about the hole axis P3 was planned with, then the others; for the
push, the roll whose turn to the rear end moves the joints least.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from graspfill.control.abilities import Joints
from graspfill.control.chain import BaseHole
from graspfill.control.execute import is_detour
from graspfill.control.feasibility import Obstacle, joint_travel
from graspfill.control.poses import released_cartridge
from graspfill.control.rig import Rig
from graspfill.control.state import CycleState
from graspfill.control.steps import push_steps, transfer_and_fill_steps
from graspfill.control.types import InHand, Step, StepName
from graspfill.errors import Cause, SafetyViolation, more_telling
from graspfill.frames import Matrix4


def rolls_to_try(rig: Rig, state: CycleState) -> list[float]:
    """The rolls about the hole axis (degrees): the one P3 was planned with first, then the configured ones."""
    hint = [state.roll_hint] if state.roll_hint is not None else []
    return [*hint, *(r for r in rig.params.rolls_deg if r not in hint)]


def plan_fill(
    rig: Rig,
    state: CycleState,
    hole: BaseHole,
    in_hand: InHand,
    T_lift: Matrix4,
    allow_detour: bool = True,
    joint_way_in: bool = True,
    start: tuple[Matrix4, Joints | None] | None = None,
) -> list[Step]:
    """The checked fill steps from P3: the paper's 0.2 m standoff, or a shorter one where the arm cannot reach
    that far out in front of the hole; the first roll about the hole axis whose insertion passes the checks and
    can be followed by the arm, then the first roll whose push to depth can, from where the insertion ends.
    `joint_way_in` False: no joint path to the standoff (planning from the standoff itself). `start`: (flange
    pose, arm configuration) to plan from instead of where the arm is."""
    params, limits, geometry = rig.params, rig.cell.limits, rig.geometry
    error: SafetyViolation | None = None
    standoffs = [params.standoff, *(s for s in params.standoff_fallbacks if s < params.standoff)]
    rolls = [float(np.deg2rad(r)) for r in rolls_to_try(rig, state)] or [0.0]
    T_now, q_now = start if start is not None else (rig.robot.tool_pose(), rig.feasibility.abilities.joints())
    push_failures = 0
    fallback: list[Step] | None = None
    for standoff in standoffs:
        if push_failures >= 2:
            break
        at = replace(params, standoff=standoff)
        for roll in rolls:
            chosen, planned = rig.timed(
                lambda r=roll, p=at: transfer_and_fill_steps(hole, in_hand, T_lift, geometry, p, limits, insert_roll=r)
            )
            n_insert = next(i for i, s in enumerate(planned) if s.name == StepName.BACK_OFF) + 1
            insertion, q_end, refused = insertion_from(rig, state, planned[1:n_insert], T_now, q_now, joint_way_in)
            if refused is not None:
                error = more_telling(error, refused)
            if not insertion:
                continue
            T_end = insertion[-1].target
            best: tuple[float, list[Step]] | None = None
            released = released_cartridge(hole, chosen, geometry, at)
            for push_roll in [float(np.deg2rad(r)) for r in params.push_rolls_deg] or [0.0]:
                push = rig.timed(lambda r=push_roll, p=at, c=chosen: push_steps(hole, c, geometry, p, limits, roll=r))
                try:
                    checked = checked_push(rig, state, push, T_end, q_end, released)
                except SafetyViolation as exc:
                    error = more_telling(error, exc)
                    continue
                # The roll whose turn moves the joints least: a long joint move swings the open hand wide, near
                # the part of the cartridge that sticks out of the hole.
                cost = joint_travel(checked, q_end)
                if best is None or cost < best[0]:
                    best = (cost, checked)
                if cost == 0.0:
                    break
            if best is not None:
                plan = [*insertion, *best[1]]
                if not is_detour(insertion):
                    return plan
                # A detour round the base swings the cartridge sticking out of the hand past the arm (seen: into
                # it): keep looking for a way in without one, this plan as the last resort.
                fallback = fallback or plan
                break
            push_failures += 1
            if push_failures >= 2:  # the push hardly depends on the insertion's roll: do not try them all
                break
    if fallback is not None:
        if allow_detour and rig.config.detour_with_cartridge:
            return fallback
        raise SafetyViolation(
            "this hole is reached only through a detour round the base with the cartridge held",
            cause=Cause.DETOUR,
            step=StepName.IN_FRONT_OF_HOLE,
        )
    raise error or SafetyViolation("no roll about the hole axis configured (CycleParams.rolls_deg is empty)")


def insertion_from(
    rig: Rig,
    state: CycleState,
    insertion: Sequence[Step],
    T_start: Matrix4,
    q_start: Joints | None,
    joint_way_in: bool = True,
) -> tuple[list[Step], Joints | None, SafetyViolation | None]:
    """The insertion (standoff to back-off) checked and followed from `T_start`, the arm at `q_start`; where it
    needs a detour round the base or cannot be made, with a joint path to the standoff instead
    (`joint_way_to_standoff`, unless `joint_way_in` is False). Returns the steps (empty when none passes), the
    arm's configuration at their end and the first refusal."""
    feasibility, held = rig.feasibility, state.hand.in_hand
    error = None
    try:
        steps = feasibility.check(insertion, T_start, held, state.scene)
        steps, q_end = feasibility.follow(steps, T_start, q_start, held, state.scene)
    except SafetyViolation as exc:
        steps, q_end, error = [], q_start, exc
    if joint_way_in and (not steps or is_detour(steps)):
        direct = joint_way_to_standoff(rig, state, insertion, T_start, q_start)
        if direct is not None:
            steps, q_end = direct
    return steps, q_end, error


def joint_way_to_standoff(
    rig: Rig, state: CycleState, insertion: Sequence[Step], T_start: Matrix4, q_start: Joints | None
) -> tuple[list[Step], Joints | None] | None:
    """The insertion with its first move (P3 to the standoff) as a checked joint path (with a cartridge held,
    the base turned first) where the straight move has to go round the base or cannot be made at all: a
    detour's via moves turned the cartridge in the grip (16-28 deg in field campaigns). The rest is checked
    from the standoff. None when no joint path from which the rest can be followed passes the checks."""
    feasibility, held = rig.feasibility, state.hand.in_hand
    if q_start is None or feasibility.abilities.joint_ik is None or not insertion or not insertion[0].transit:
        return None  # (without kinematics the joint move would be left to a run-time detour)
    first = replace(insertion[0], joint_move=True, joint_target=None)
    try:
        rest = feasibility.check(insertion[1:], first.target, held, state.scene)
        return feasibility.follow([first, *rest], T_start, q_start, held, state.scene)
    except SafetyViolation:
        return None


def checked_push(
    rig: Rig,
    state: CycleState,
    push: list[Step],
    T_end: Matrix4,
    q_end: Joints | None,
    released: Obstacle,
) -> list[Step]:
    """The push steps checked and followed from where the insertion ends. Until the hand takes the rear end the
    arm must keep off the cartridge it let go of, sticking out of the hole (seen: the forearm on it while the
    hand turned to its rear end); the fingers may touch it. From there on it moves with the hand."""
    feasibility = rig.feasibility
    split = next((i for i, s in enumerate(push) if s.action == "close"), len(push))
    take = next((i for i, s in enumerate(push[:split]) if s.name == StepName.TAKE_REAR), split)
    platform = list(state.scene.obstacles)
    r, h, T_released = released
    # Turning to the rear end and lining up behind it, the open fingers keep off it as well, with room for its
    # droop (seen: a fingertip swept into it at 200 N, a protective stop); taking it, they close round it.
    turning = state.scene.with_obstacles([(r + rig.config.released_margin, h, T_released), *platform], True)
    turn = feasibility.check(push[:take], T_end, None, turning, q_start=q_end)
    turn, q_behind = feasibility.follow(turn, T_end, q_end, None, turning)
    taking_scene = state.scene.with_obstacles([released, *platform])
    T_behind = next((s.target for s in reversed(turn) if s.action == "move"), T_end)
    taking = feasibility.check(push[take:split], T_behind, None, taking_scene, q_start=q_behind)
    taking, q_taken = feasibility.follow(taking, T_behind, q_behind, None, taking_scene)
    first = [*turn, *taking]
    T_taken = next((s.target for s in reversed(first) if s.action == "move"), T_end)
    rest = feasibility.check(push[split:], T_taken, None, state.scene, q_start=q_taken)
    rest, _ = feasibility.follow(rest, T_taken, q_taken, None, state.scene)
    return [*first, *rest]
