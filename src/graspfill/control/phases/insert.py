"""The fill: from P3 to the standoff, re-aimed; the insertion along the hole axis, the release, the push to depth.

The recoveries of `recovery.RECOVERIES` for a refused fill, a blocked insertion, a cartridge turned in the grip
and a rear end not found are tried here, in the table's order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from graspfill.control.chain import BaseHole
from graspfill.control.execute import Blocked
from graspfill.control.matching import fits
from graspfill.control.phases.fill_plan import plan_fill
from graspfill.control.phases.measure import too_far_off, trusted_measure
from graspfill.control.phases.pick import call_hook, put_back
from graspfill.control.phases.push import take_further_in
from graspfill.control.phases.transfer import from_another_p3
from graspfill.control.phases.views import redetect
from graspfill.control.records import CartridgeOutcome, FailureKind
from graspfill.control.recovery import Recovery, recoveries_for
from graspfill.control.rig import Rig
from graspfill.control.safety import held_ends
from graspfill.control.state import CycleState, Hand, Interrupted
from graspfill.control.types import InfeasiblePlan, InHand, Match, Step, StepName
from graspfill.errors import SafetyViolation, UnreachableError
from graspfill.frames import Matrix4


class TurnedInGrip(Blocked):
    """A trusted reading in the hand, at the hole, finds the cartridge too far off to insert: put it back."""


class ReaimRefused(Blocked):
    """The fill could not be planned again from the standoff with the cartridge as measured there (`held`)."""

    def __init__(self, message: str, held: InHand) -> None:
        super().__init__(message)
        self.held = held


class Dropped(Exception):
    """The fingers closed past where the cartridge was: it left the hand on the way to the hole."""


@dataclass(frozen=True)
class FillTarget:
    index: int
    hole: BaseHole
    steps: list[Step]


def fill(
    rig: Rig,
    state: CycleState,
    outcome: CartridgeOutcome,
    match: Match,
    in_hand: InHand,
    pick: Sequence[Step],
    others: Sequence[tuple[int, BaseHole]] = (),
) -> CycleState:
    """From P3: re-aimed approach, insertion, release, back off, close, push to depth, retract; the outcome
    records what happened and the state is returned as the cycle leaves it."""
    cfg, runner = rig.config, rig.runner
    hole = match.hole
    T_lift = pick[-1].target
    for attempt in range(cfg.max_insert_attempts):
        outcome.insert_retries = attempt
        try:
            steps = plan_fill(rig, state, hole, in_hand, T_lift, allow_detour=attempt > 0 or not others)
        except (SafetyViolation, InfeasiblePlan) as exc:
            holes = [(match.hole_index, hole), *others]
            state, target = _refused_fill(rig, state, outcome, in_hand, T_lift, holes, first_attempt=attempt == 0)
            if target is None:
                outcome.fail(FailureKind.FILL_REFUSED, f"fill refused before moving: {exc}")
                return put_back(rig, state, pick)
            hole, steps = target.hole, target.steps
            match = Match(match.grasp, hole, match.grasp_index, target.index)
            outcome.hole_index, outcome.hole = target.index, hole.to_dict()
        state = replace(state, back_via=state.p3)
        try:
            state, steps, in_hand = approach_and_reaim(rig, state, outcome, hole, in_hand, T_lift, steps)
            release = next(i for i, s in enumerate(steps) if s.name == StepName.RELEASE)
            after_release = next(i for i, s in enumerate(steps) if s.name == StepName.BACK_OFF)
            runner.run(steps[:release], state.hand, state.scene, check_reached=(StepName.INSERT,))
        except Dropped as exc:
            outcome.fail(FailureKind.DROPPED, f"fill failed: {exc}")
            state = state.with_hand(Hand.empty())
            runner.carry(0.0)
            _leave(rig, state, [runner.move_step(StepName.CLEARANCE_P3, _p3(state))])
            return replace(state, back_via=None)
        except Blocked as exc:
            if isinstance(exc, ReaimRefused):
                state = state.with_hand(Hand.holding(exc.held))
            state, in_hand = _back_out(rig, state, outcome, in_hand, steps[0].target)
            if isinstance(exc, TurnedInGrip):
                outcome.fail(FailureKind.TURNED_IN_GRIP, f"fill given up at the hole: {exc}")
                return put_back(rig, state, pick)
            if attempt + 1 >= cfg.max_insert_attempts:
                reason = f"insertion failed {cfg.max_insert_attempts} times: {exc}"
                outcome.fail(FailureKind.INSERTION_BLOCKED, reason)
                return put_back(rig, state, pick)
            state, hole = redetect(rig, state, hole)
            runner.go([runner.move_step(StepName.CLEARANCE_P3, _p3(state))], state.hand, state.scene)
            in_hand, outcome.in_hand = trusted_measure(rig, in_hand)
            state = state.with_hand(Hand.holding(in_hand))
            continue
        state = _let_go(rig, state, steps[release:after_release])
        try:
            state = _push(rig, state, outcome, hole, in_hand, steps[after_release:])
        except Interrupted:
            raise
        except Exception as exc:  # the hand is empty from the release on: the stopping rule must know it
            raise Interrupted(state, exc) from exc
        if outcome.failure is None:
            outcome.fill_done = True
            event_match = Match(match.grasp, hole, match.grasp_index, match.hole_index)
            outcome.scores.update(call_hook(rig, rig.hooks.after_push, outcome, event_match, None))
        return state
    raise AssertionError("unreachable")  # (the last attempt returns)


def _let_go(rig: Rig, state: CycleState, steps: list[Step]) -> CycleState:
    """The release, letting go and backing off: from the release on the hand is empty, whatever stops the back-off
    (seen: an error after the release classified with the cartridge still believed in the hand ended the run with
    the other holes left)."""
    runner = rig.runner
    try:
        runner.run(steps, state.hand, state.scene)
    except Exception as exc:
        raise Interrupted(state.with_hand(Hand.empty()), exc) from exc
    runner.carry(0.0)
    return state.with_hand(Hand.empty())


def _push(
    rig: Rig, state: CycleState, outcome: CartridgeOutcome, hole: BaseHole, in_hand: InHand, steps: list[Step]
) -> CycleState:
    """Back off, take the rear end, push to depth, retract (`steps`, from the back-off on). Where the fingers
    close on nothing behind the released cartridge the rear end is looked for further in (`TAKE_FURTHER_IN`)."""
    runner = rig.runner
    take = next((i for i, s in enumerate(steps) if s.name == StepName.CLOSE_ON_REAR), len(steps) - 1)
    width = runner.run(steps[: take + 1], state.hand, state.scene)
    rest = steps[take + 1 :]
    if steps[take].name == StepName.CLOSE_ON_REAR and width is not None and width < rig.config.min_grasp_width / 2.0:
        # The fingers met where the rear end should have been. Either the cartridge sat further in the hand
        # than believed, so its rear end lies deeper (held 8 mm from its rear end, the in-hand view unusable,
        # the plan's 21 mm taken), or it left the hole after the release (a 7 mm cartridge held 33 mm off its
        # middle fell to the floor, and the push went on against nothing).
        found = None
        if Recovery.TAKE_FURTHER_IN in recoveries_for(FailureKind.LOST_AT_HOLE):
            found = take_further_in(rig, state, hole, in_hand, steps[take - 1], steps[take + 1 :])
        if found is None:
            outcome.fail(
                FailureKind.LOST_AT_HOLE, "fill failed: nothing between the fingers at the hole mouth after the release"
            )
            retract = next(s for s in steps if s.name == StepName.RETRACT)
            opening = Step(name=StepName.OPEN_AFTER_MISS, action="open", width=rig.geometry.max_opening)
            _leave(rig, state, [opening, retract])
            return state
        rest = found
        outcome.recoveries.append(Recovery.TAKE_FURTHER_IN.value)
    runner.run(rest, state.hand, state.scene)
    return state


def _back_out(
    rig: Rig, state: CycleState, outcome: CartridgeOutcome, in_hand: InHand, T_mouth: Matrix4
) -> tuple[CycleState, InHand]:
    """Out along the axis from a blocked insertion (the cartridge starts in the hole mouth), measure in the hand
    there (a blocked insertion can push the cartridge along the grip, by 10 cm seen, before anything is carried
    past the arm with a wrong belief), back to P3."""
    runner = rig.runner
    back = replace(
        runner.move_step(StepName.BACK_OUT, T_mouth, rig.cell.limits.approach_speed * 2), held_may_touch=True
    )
    runner.go([back], state.hand, state.scene)
    in_hand, outcome.in_hand = trusted_measure(rig, in_hand)
    state = state.with_hand(Hand.holding(in_hand))
    runner.go([runner.move_step(StepName.CLEARANCE_P3, _p3(state))], state.hand, state.scene)
    return replace(state, back_via=None), in_hand


def _refused_fill(
    rig: Rig,
    state: CycleState,
    outcome: CartridgeOutcome,
    in_hand: InHand,
    T_lift: Matrix4,
    holes: Sequence[tuple[int, BaseHole]],
    first_attempt: bool,
) -> tuple[CycleState, FillTarget | None]:
    """The recoveries of a fill refused from this P3 (`holes`: the matched one first), in the table's order."""
    (this_index, this_hole), others = holes[0], holes[1:]
    for recovery in recoveries_for(FailureKind.FILL_REFUSED, first_attempt):
        target = None
        if recovery is Recovery.OTHER_HOLE:
            target = other_hole(rig, state, in_hand, T_lift, others, this_hole.point, allow_detour=False)
        elif recovery is Recovery.WITH_DETOUR and rig.config.detour_with_cartridge:
            try:
                target = FillTarget(this_index, this_hole, plan_fill(rig, state, this_hole, in_hand, T_lift))
            except (SafetyViolation, InfeasiblePlan):
                target = other_hole(rig, state, in_hand, T_lift, others, this_hole.point)
        elif recovery is Recovery.ANOTHER_P3:
            moved = from_another_p3(rig, state, in_hand, T_lift, holes)
            if moved is not None:
                move, (index, hole, steps) = moved
                rig.runner.run(move, state.hand, state.scene)
                state = replace(state, p3=move[-1].target)
                target = FillTarget(index, hole, steps)
        if target is not None:
            outcome.recoveries.append(recovery.value)
            return state, target
    return state, None


def other_hole(
    rig: Rig,
    state: CycleState,
    in_hand: InHand,
    T_lift: Matrix4,
    others: Sequence[tuple[int, BaseHole]],
    near: np.ndarray,
    allow_detour: bool = True,
) -> FillTarget | None:
    """The nearest other free hole the held cartridge fits and a safe fill can be planned for."""
    fitting = [(i, h) for i, h in others if fits(in_hand.diameter, h, rig.params)]
    for i, h in sorted(fitting, key=lambda ih: float(np.linalg.norm(ih[1].point - near))):
        try:
            return FillTarget(i, h, plan_fill(rig, state, h, in_hand, T_lift, allow_detour))
        except (SafetyViolation, InfeasiblePlan):
            continue
    return None


def approach_and_reaim(
    rig: Rig,
    state: CycleState,
    outcome: CartridgeOutcome,
    hole: BaseHole,
    in_hand: InHand,
    T_lift: Matrix4,
    steps: list[Step],
) -> tuple[CycleState, list[Step], InHand]:
    """Go to the hole's standoff (the fill's first step), look at the cartridge in the hand again there and,
    when a trusted reading puts its front end more than `reaim_tolerance` from where it was believed to be (the
    transfer can turn it in the grip: 4-8 deg seen in the cell), plan the fill again from here with it. Returns
    the state, the steps still to run and the in-hand pose they assume; raises Dropped (the hand is empty),
    TurnedInGrip, or ReaimRefused when the re-aimed fill cannot be planned (the caller backs out and retries)."""
    cfg = rig.config
    rig.runner.run(steps[:1], state.hand, state.scene)
    width = float(rig.gripper.state().width)
    if width < cfg.min_grasp_width:  # (seen at lab scale: a 7 mm cartridge slid out of the pads)
        raise Dropped(f"the cartridge left the hand on the way to the hole (fingers at {width * 1000:.1f} mm)")
    rest = steps[1:]
    if not cfg.measure_in_hand:
        return state, rest, in_hand
    measured, info = trusted_measure(rig, in_hand)
    if not info.get("measured"):
        return state, rest, in_hand
    turned = too_far_off(rig, info)
    if turned:  # (seen: 28 deg after a detour round the base; inserted as believed, it struck the face)
        outcome.in_hand = {**info, "at": "standoff"}
        raise TurnedInGrip(f"{turned} after the transfer")
    flange = np.eye(4)  # the front ends in the flange frame
    moved = float(np.linalg.norm(held_ends(flange, measured)[0] - held_ends(flange, in_hand)[0]))
    moved_mm = round(moved * 1000.0, 2)
    outcome.in_hand = {**(outcome.in_hand or {}), "front_moved_in_transfer_mm": moved_mm}
    if moved <= cfg.reaim_tolerance:
        return state, rest, in_hand
    if moved > cfg.max_transfer_slide:
        outcome.in_hand["note"] = "standoff reading not used: its front end too far from P3's"
        return state, rest, in_hand
    outcome.in_hand = {**info, "reaimed_at": "standoff", "front_moved_in_transfer_mm": moved_mm}
    state = state.with_hand(Hand.holding(measured))
    try:
        # From the standoff itself: a joint path "to" it swung a held field cartridge into the platform (a
        # protective stop that ended the run); the re-aimed standoff is a few mm away.
        return state, plan_fill(rig, state, hole, measured, T_lift, joint_way_in=False), measured
    except (SafetyViolation, InfeasiblePlan) as exc:
        raise ReaimRefused(f"re-aiming at the standoff: {exc}", measured) from None


def _leave(rig: Rig, state: CycleState, steps: list[Step]) -> None:
    """Move away with the hand empty after a failed fill; a refusal ends the cycle with the state as it is."""
    try:
        rig.runner.go(steps, state.hand, state.scene)
    except (SafetyViolation, UnreachableError) as exc:
        raise Interrupted(state, exc) from exc


def _p3(state: CycleState) -> Matrix4:
    if state.p3 is None:
        raise SafetyViolation("no clearance waypoint P3 has been planned in this cycle")
    return state.p3
