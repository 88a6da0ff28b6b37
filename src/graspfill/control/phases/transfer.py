"""The transfer: from the lift to the clearance waypoint P3, already in the insertion's orientation.

P3 is searched over the rolls about the hole axis and the rises over the lift, over the chord's midpoint first
and round the base at the middle azimuth (`clearance_on_arc`) when that does better; each candidate is checked,
followed on the arm, and costed by the time to the standoff it gives.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from graspfill.control.abilities import Joints
from graspfill.control.chain import BaseHole
from graspfill.control.execute import is_detour
from graspfill.control.matching import fits
from graspfill.control.phases.fill_plan import insertion_from, plan_fill, rolls_to_try
from graspfill.control.phases.measure import too_far_off, trusted_measure
from graspfill.control.rig import Rig, Start
from graspfill.control.state import CycleState, Hand
from graspfill.control.steps import transfer_and_fill_steps
from graspfill.control.types import CycleParams, InfeasiblePlan, InHand, Step, StepName
from graspfill.errors import Cause, SafetyViolation, more_telling
from graspfill.frames import Matrix4, rotation_angle_between


def transfer_plan(rig: Rig, hole: BaseHole, in_hand: InHand, T_lift: Matrix4, params: CycleParams,
                  roll_deg: float) -> list[Step]:  # fmt: skip
    """The planned transfer and fill for one P3 candidate (P3 first), unchecked."""
    _, planned = rig.timed(
        lambda: transfer_and_fill_steps(
            hole, in_hand, T_lift, rig.geometry, params, rig.cell.limits, insert_roll=float(np.deg2rad(roll_deg))
        )
    )
    return planned


def plan_clearance(
    rig: Rig,
    state: CycleState,
    hole: BaseHole,
    nominal: InHand,
    T_lift: Matrix4,
    start: Start | None = None,
    first_way: bool = False,
    skip: Sequence[Matrix4] = (),
) -> tuple[CycleState, list[Step], Joints | None]:
    """The checked move to P3 from `start` (default: where the arm is, at the lift): the first roll about the
    hole axis (and rise over the lift) for which P3 can be reached and the arm can follow it; the fill is
    planned again from there with the in-hand measurement, trying this roll first (the state's `roll_hint`).
    Returns the state, the steps and the arm's configuration at P3. `first_way`: the first candidate that goes
    on into the hole straight, not the quickest (the reach survey asks whether there is a way, not which).
    `skip`: P3 poses already tried (the survey's next way when the fill from those failed)."""
    feasibility = rig.feasibility
    error: SafetyViolation | None = None
    rises = (rig.params.clearance_rise, 0.0, -0.05)
    best: tuple[float, float, list[Step], Joints | None] | None = None
    T_now, q_now = start or rig.here()
    candidates = [(roll, rise, arc) for arc in (False, True) for roll in rig.params.rolls_deg or (0.0,)
                  for rise in rises]  # fmt: skip
    tried: set[tuple[float, bool]] = set()
    for roll_deg, rise, on_arc in candidates:
        if on_arc and best is not None and best[0] < 10.0:
            break  # P3 over the chord reaches the hole without a detour: no need for the arc
        if (roll_deg, on_arc) in tried:
            continue  # this roll already has its P3 (the first rise that worked)
        params = replace(rig.params, clearance_rise=rise, clearance_on_arc=on_arc)
        planned = transfer_plan(rig, hole, nominal, T_lift, params, roll_deg)
        if any(same_pose(planned[0].target, T) for T in skip):
            continue
        try:
            steps = feasibility.check([planned[0]], T_now, state.hand.in_hand, state.scene)
            if not rig.config.detour_with_cartridge and is_detour(steps):
                # (seen: the via move turned the cartridge 19 deg in the grip and into the face)
                raise SafetyViolation(
                    "step 'clearance_P3': reached only through a detour round the base",
                    cause=Cause.DETOUR,
                    step=StepName.CLEARANCE_P3,
                )
            steps, q_p3 = feasibility.follow(steps, T_now, q_now, state.hand.in_hand, state.scene)
        except SafetyViolation as exc:
            error = more_telling(error, exc)
            continue
        # On from P3 into the hole as the fill planning will go (`insertion_from`), with no detour round the
        # base: a detour swings the cartridge sticking out of the hand past the arm (seen: into it).
        n_insert = next(i for i, s in enumerate(planned) if s.name == StepName.BACK_OFF) + 1
        onward, _, _ = insertion_from(rig, state, planned[1:n_insert], steps[-1].target, q_p3)
        # No way on without a detour: the fill planning decides (another standoff or hole); a joint move to the
        # standoff is checked but swings the cartridge more than a straight one.
        detour_cost = 10.0 if not onward or is_detour(onward) else (1.0 if onward[0].joint_move else 0.0)
        # The roll that gets the cartridge to the standoff soonest: a long wrist turn (or a change of the arm's
        # branch on the way on, 5 s at the held joint rates) also sweeps a cartridge held near its end round the
        # forearm. P3 lower than planned only where no higher one will do: chosen by time alone, a P3 9 cm below
        # the lift swept the fingertips into a cartridge the camera had not seen (212 N).
        low_cost = 0.0 if rise >= rig.params.clearance_rise else (2.0 if rise >= 0.0 else 10.0)
        holding = state.hand.gripping
        cost = (
            feasibility.estimated_seconds(steps, T_now, q_now, holding)
            + feasibility.estimated_seconds(onward, steps[-1].target, q_p3, holding)
            + detour_cost
            + low_cost
        )
        if best is None or cost < best[0]:
            best = (cost, float(roll_deg), steps, q_p3)
        tried.add((roll_deg, on_arc))
        if first_way and detour_cost == 0.0:
            break
    if best is None:
        if error is None and skip:
            raise SafetyViolation("no P3 left to try", cause=Cause.FOLLOW, step=StepName.CLEARANCE_P3)
        raise error or SafetyViolation("no roll about the hole axis configured (CycleParams.rolls_deg is empty)")
    return replace(state, roll_hint=best[1]), best[2], best[3]


def same_pose(T_a: Matrix4, T_b: Matrix4, metres: float = 0.02, degrees: float = 5.0) -> bool:
    """Whether two flange poses are the same way to the hole (within 2 cm and 5 deg)."""
    A, B = np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float)
    near = float(np.linalg.norm(A[:3, 3] - B[:3, 3])) < metres
    return near and np.rad2deg(rotation_angle_between(A[:3, :3], B[:3, :3])) < degrees


def carry_to_p3(
    rig: Rig, state: CycleState, hole: BaseHole, nominal: InHand, T_lift: Matrix4
) -> tuple[CycleState, dict[str, Any], str | None]:
    """Carry the cartridge, held as `nominal` says (the state's hand), to P3 and measure it in the hand there.
    Returns the state (the hand with the measured pose), the reading, and a problem (held too far off to
    insert) or None. Raises InfeasiblePlan or SafetyViolation when no P3 can be planned (nothing has moved)."""
    state, p3, _ = plan_clearance(rig, state, hole, nominal, T_lift)
    state = replace(state, p3=p3[-1].target)
    rig.runner.run(p3, state.hand, state.scene)
    in_hand, info = trusted_measure(rig, nominal)
    return state.with_hand(Hand.holding(in_hand)), info, too_far_off(rig, info)


def from_another_p3(
    rig: Rig, state: CycleState, in_hand: InHand, T_lift: Matrix4, holes: Sequence[tuple[int, BaseHole]]
) -> tuple[list[Step], tuple[int, BaseHole, list[Step]]] | None:
    """Where no fill can be planned from this P3: the checked move to the other P3 (`clearance_on_arc` toggled:
    round the base at the middle azimuth instead of over the chord's midpoint, or back) and the first of the
    holes the held cartridge fits, in turn, with a fill planned from there; None when none is. (Seen: P3 chosen
    over the chord for its insertion, the push from the hole refused for every roll, three cartridges put back
    in one field cell.)"""
    feasibility = rig.feasibility
    here, q_here = rig.robot.tool_pose(), feasibility.abilities.joints()
    params = replace(rig.params, clearance_on_arc=not rig.params.clearance_on_arc)
    rolls = rolls_to_try(rig, state) or [0.0]
    for index, hole in holes:
        if not fits(in_hand.diameter, hole, rig.params):
            continue
        for roll_deg in rolls:  # the first roll whose P3 the arm can go to with the cartridge
            planned = transfer_plan(rig, hole, in_hand, T_lift, params, roll_deg)
            if float(np.linalg.norm(planned[0].target[:3, 3] - here[:3, 3])) < 0.02:
                break  # the same P3 as this one
            try:
                move = feasibility.check([planned[0]], here, state.hand.in_hand, state.scene)
                if is_detour(move):
                    continue
                move, q_p3 = feasibility.follow(move, here, q_here, state.hand.in_hand, state.scene)
            except SafetyViolation:
                continue
            try:
                fill = plan_fill(rig, state, hole, in_hand, T_lift, allow_detour=False, start=(move[-1].target, q_p3))
            except (SafetyViolation, InfeasiblePlan):
                break  # every roll is tried from there: the next hole
            return move, (index, hole, fill)
        if index == holes[0][0]:
            found = _from_the_next_p3s(rig, state, hole, in_hand, T_lift, (here, q_here))
            if found is not None:
                return found[0], (index, hole, found[1])
    return None


MAX_P3 = 4
"""P3 poses tried for one hole before its fill is given up: the survey's and the run's (`from_another_p3`)."""


def _from_the_next_p3s(
    rig: Rig, state: CycleState, hole: BaseHole, in_hand: InHand, T_lift: Matrix4, here: Start
) -> tuple[list[Step], list[Step]] | None:
    """The next P3s by the clearance's own order (`plan_clearance` with those tried skipped), up to MAX_P3 in
    all, and the fill from the first that has one: (the move there, the fill), or None. The reach survey asks
    the same of a hole before it refuses it, so the run charges what the survey passed."""
    tried = [here[0]]
    while len(tried) < MAX_P3:
        try:
            at_p3, move, q_p3 = plan_clearance(rig, state, hole, in_hand, T_lift, start=here, skip=tried)
        except SafetyViolation:
            return None
        if is_detour(move):
            return None
        try:
            return move, plan_fill(rig, at_p3, hole, in_hand, T_lift, allow_detour=False, start=(move[-1].target, q_p3))
        except (SafetyViolation, InfeasiblePlan):
            tried.append(move[-1].target)
    return None
