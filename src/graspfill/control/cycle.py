"""The charging run: survey the face, then one cycle per cartridge until the holes or the cartridges run out.

A cycle is the phases in turn: survey the platform and choose a pick (`survey`), pick and verify (`pick`), carry
to P3 and measure in the hand (`transfer`), insert and push (`insert`). A phase that fails records a
`FailureKind` in the cycle's outcome; what that ends (the cycle, the run, or the run with the arm left in place)
is `records.STOPPING`, decided by kind.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from graspfill.control.chain import BaseHole
from graspfill.control.execute import Blocked, ProtectiveStop
from graspfill.control.operator import StopRequested
from graspfill.control.phases.insert import fill
from graspfill.control.phases.pick import check_width, pick_and_verify, put_back
from graspfill.control.phases.survey import Pick, Refusal, find_pick
from graspfill.control.phases.transfer import carry_to_p3
from graspfill.control.phases.views import go_home, look_at_face
from graspfill.control.reach import survey_here
from graspfill.control.records import CartridgeOutcome, FailureKind, RunReport, Stopping, stopping_for
from graspfill.control.recovery import Recovery, recoveries_for
from graspfill.control.rig import Rig
from graspfill.control.state import CycleState, Hand, Interrupted
from graspfill.control.types import InfeasiblePlan, Step, StepName
from graspfill.errors import GraspfillError, HardwareError, SafetyViolation, UnreachableError
from graspfill.frames import Matrix4


@dataclass(frozen=True)
class Home:
    """Where the run started (or was told home is), and the arm's configuration there when known."""

    T: Matrix4
    q: np.ndarray | None = None


def run(rig: Rig, state: CycleState, home: Home, max_cycles: int | None = None) -> RunReport:
    """Charge every detected hole; never raises for what happens in a cycle."""
    report = RunReport()
    robot_t0 = rig.robot.elapsed()
    limit = max_cycles if max_cycles is not None else rig.config.max_cycles
    try:
        with rig.hooks.phase("face"):
            state, report.holes = look_at_face(rig, state)
    except ProtectiveStop as exc:
        _stop(report, FailureKind.PROTECTIVE_STOP, str(exc))
        return finish(rig, state, report, robot_t0, None)
    except StopRequested as exc:
        _stop(report, *_classified(exc))
        return finish(rig, state, report, robot_t0, None if exc.in_place else home)
    except GraspfillError as exc:
        report.stopped = f"could not look at the face: {exc}"
        return finish(rig, state, report, robot_t0, None)
    if rig.hooks.on_holes:
        rig.hooks.on_holes(list(report.holes))
    rig.hooks.emit("holes_placed", holes=report.holes)
    if not report.holes:
        report.stopped = "no hole detected on the face"
        return finish(rig, state, report, robot_t0, home)
    skipped: set[int] = set()
    if rig.config.reach_survey:
        try:
            with rig.hooks.phase("reach"):
                state, survey = survey_here(rig, state, report.holes)
        except ProtectiveStop as exc:
            _stop(report, FailureKind.PROTECTIVE_STOP, str(exc))
            return finish(rig, state, report, robot_t0, None)
        except StopRequested as exc:
            _stop(report, *_classified(exc))
            return finish(rig, state, report, robot_t0, None if exc.in_place else home)
        report.survey = survey
        if rig.hooks.on_survey:
            rig.hooks.on_survey(survey)
        report.refused = {h.index: h.reason or "refused" for h in survey.refused}
        skipped |= set(report.refused)
        if len(skipped) >= len(report.holes):
            report.stopped = f"the reach survey refused all {len(report.holes)} detected holes (see the survey)"
            return finish(rig, state, report, robot_t0, home)
    index, failed_in_a_row = 0, 0
    while limit is None or index < limit:
        unavailable = set(report.filled_holes) | skipped
        if len(unavailable) >= len(report.holes):
            break
        state, outcome, holding = run_cycle(rig, state, index, report.holes, unavailable)
        report.outcomes.append(outcome)
        if rig.hooks.on_outcome:
            rig.hooks.on_outcome(outcome)
        index += 1
        if outcome.fill_done and outcome.hole_index is not None:
            report.filled_holes.append(outcome.hole_index)
        elif outcome.hole_index is not None and outcome.grasp_ok:
            skipped.add(outcome.hole_index)  # the insertion failed for this hole: do not try it again
        if outcome.failure is not None:
            rule = stopping_for(outcome.failure, holding)
            if rule is Stopping.RUN_IN_PLACE:
                _stop(report, outcome.failure, outcome.reason or outcome.failure.value)
                return finish(rig, state, report, robot_t0, None)
            if rule is Stopping.RUN:
                _stop(report, outcome.failure, outcome.reason or outcome.failure.value)
                break
        if outcome.fill_done:
            failed_in_a_row = 0
        elif not _refused_for_its_hole(outcome, holding):
            failed_in_a_row += 1
        if failed_in_a_row >= rig.config.max_failed_cycles_in_a_row:
            report.stopped = f"{failed_in_a_row} cycles in a row charged nothing (last: {outcome.reason})"
            break
    else:
        report.stopped = f"stopped after {limit} cycles (limit)"
    if report.stopped is None and len(report.filled_holes) < len(report.holes):
        left = len(report.holes) - len(report.filled_holes)
        refused = f", {len(report.refused)} of them refused up front" if report.refused else ""
        report.stopped = f"{left} hole(s) left uncharged{refused}"
    return finish(rig, state, report, robot_t0, home)


PUT_BACK_BY_THE_FILL = (FailureKind.FILL_REFUSED, FailureKind.TURNED_IN_GRIP, FailureKind.INSERTION_BLOCKED)
"""The fill's failures after which the cartridge is set down where it was picked (`phases.insert.fill`)."""

REFUSED_FOR_THE_HOLE = (FailureKind.FILL_REFUSED, FailureKind.MOVE_REFUSED, FailureKind.UNREACHABLE)
"""Failures of a plan to one hole, refused before the arm moved to it: with the cartridge put back, the cell is as
it was, and the hole is not tried again."""


def _refused_for_its_hole(outcome: CartridgeOutcome, holding: bool) -> bool:
    """A cycle that ended on a refused plan to its hole with the cartridge put back (the hole is then skipped): it
    does not count toward `max_failed_cycles_in_a_row`, which is there to stop a run that keeps losing something.
    Each such cycle takes one hole out, so they are bounded by the holes. Measured: field seed 107 ended after two
    holes refused so, with a chargeable hole never tried."""
    return (
        not holding and outcome.grasp_ok and outcome.hole_index is not None and outcome.failure in REFUSED_FOR_THE_HOLE
    )


def _stop(report: RunReport, kind: FailureKind, why: str) -> None:
    report.stopped, report.stop_kind = why, kind
    report.protective_stop = report.protective_stop or kind is FailureKind.PROTECTIVE_STOP


def finish(rig: Rig, state: CycleState, report: RunReport, robot_t0: float, home: Home | None) -> RunReport:
    for _ in range(2):  # a stop asked for on the way home ends the run there, and the way home is taken again
        if home is None:
            break
        try:
            with rig.hooks.phase("home"):
                go_home(rig, state, home.T, home.q)
            break
        except ProtectiveStop as exc:
            _stop(report, FailureKind.PROTECTIVE_STOP, str(exc))
            break
        except StopRequested as exc:
            _stop(report, *_classified(exc))
            home = None if exc.in_place else home
        except GraspfillError as exc:
            note = f"could not return home: {exc}"
            report.stopped = f"{report.stopped}; {note}" if report.stopped else note
            break
    report.robot_s = rig.robot.elapsed() - robot_t0
    report.compute_s = rig.clock.total
    return report


def run_cycle(
    rig: Rig, state: CycleState, index: int, holes: list[BaseHole], unavailable: set[int]
) -> tuple[CycleState, CartridgeOutcome, bool]:
    """One cartridge: its outcome, the state after it, and whether the hand still holds a cartridge."""
    outcome = CartridgeOutcome(index=index)
    t_robot, c0 = rig.robot.elapsed(), rig.clock.total
    try:
        state = charge_one(rig, state, outcome, holes, unavailable)
    except Interrupted as interrupted:
        state = interrupted.state
        kind, detail = _classified(interrupted.cause)
        outcome.fail(kind, detail)
    outcome.cycle_robot_s = rig.robot.elapsed() - t_robot
    outcome.compute_s = rig.clock.total - c0
    return state, outcome, state.hand.gripping


def _classified(exc: BaseException) -> tuple[FailureKind, str]:
    """The failure kind and detail of an error that ended a cycle."""
    if isinstance(exc, ProtectiveStop):
        return FailureKind.PROTECTIVE_STOP, str(exc)
    if isinstance(exc, StopRequested):
        return (FailureKind.OPERATOR_HALT if exc.in_place else FailureKind.OPERATOR_STOP), exc.reason
    if isinstance(exc, Blocked):
        return FailureKind.BLOCKED, f"stopped: {exc}"
    if isinstance(exc, SafetyViolation):
        return FailureKind.MOVE_REFUSED, f"stopped: safety check refused a recovery move: {exc}"
    if isinstance(exc, UnreachableError):
        return FailureKind.UNREACHABLE, f"stopped: UnreachableError: {exc}"
    if isinstance(exc, HardwareError):
        return FailureKind.HARDWARE_FAULT, f"stopped: {type(exc).__name__}: {exc}"
    if isinstance(exc, GraspfillError):
        return FailureKind.INTERNAL_ERROR, f"stopped: {type(exc).__name__}: {exc}"
    # A bug or a driver fault: record it, end the run, keep the cell still.
    return FailureKind.INTERNAL_ERROR, f"stopped: internal error {type(exc).__name__}: {exc}"


def _put_back_after(
    rig: Rig, state: CycleState, outcome: CartridgeOutcome, pick: list[Step], exc: BaseException
) -> CycleState:
    """A move refused with a cartridge in the hand (a recovery's, a transfer's): where the recovery table says so
    for its kind, put the cartridge back where it was picked (checked from where the arm is, as every put-back
    is) and end only the cycle, so that the other holes are still charged; else, or where the put-back is
    refused too, the error ends the cycle with the hand full (the stopping rule then ends the run)."""
    kind, detail = _classified(exc)
    if Recovery.PUT_BACK not in recoveries_for(kind):
        raise Interrupted(state, exc) from exc
    try:
        with rig.hooks.phase("put_back", outcome.index):
            state = put_back(rig, state, pick)
    except Interrupted:
        raise
    except Exception as again:
        raise Interrupted(state, exc) from again
    outcome.fail(kind, f"{detail}; the cartridge was put back")
    outcome.recoveries.append(Recovery.PUT_BACK.value)
    return state


def charge_one(
    rig: Rig, state: CycleState, outcome: CartridgeOutcome, holes: list[BaseHole], unavailable: set[int]
) -> CycleState:
    """Survey, pick and verify, transfer and measure, fill; a failed grasp is put back and tried again (up to
    `max_grasp_attempts`). Errors the cycle does not recover from are raised as `Interrupted` with the state
    as it was when they happened."""
    cfg, phase, cycle = rig.config, rig.hooks.phase, outcome.index
    failures: list[str] = []
    found: Pick | Refusal | None = None
    try:
        for attempt in range(cfg.max_grasp_attempts):
            outcome.grasp_retries = attempt
            with phase("survey", cycle):
                state, found = find_pick(rig, state, holes, unavailable)
            if isinstance(found, Refusal):
                outcome.fail(found.kind, found.detail)
                return state
            match = found.match
            outcome.hole_index, outcome.expected_diameter = match.hole_index, match.grasp.opening
            outcome.grasp, outcome.hole = match.grasp.to_dict(), match.hole.to_dict()
            rig.hooks.emit("pick_chosen", cycle=cycle, hole_index=match.hole_index, hole=match.hole, grasp=match.grasp)
            with phase("pick", cycle):
                state, picked = pick_and_verify(rig, state, found, outcome)
            problem = picked.problem
            if problem is None:
                assert picked.width is not None
                nominal = replace(found.planned_hand, diameter=picked.width)
                state = state.with_hand(Hand.holding(nominal))
                try:
                    with phase("transfer", cycle):
                        state, outcome.in_hand, problem = carry_to_p3(
                            rig, state, match.hole, nominal, found.steps[-1].target
                        )
                except InfeasiblePlan as exc:  # no transfer to this hole can be planned for this grasp
                    outcome.grasp_ok = True
                    outcome.fail(FailureKind.FILL_REFUSED, f"fill refused before moving: {exc}")
                    with phase("put_back", cycle):
                        return put_back(rig, state, found.steps)
            if problem is None:
                outcome.grasp_ok = True
                others = [(i, h) for i, h in enumerate(holes) if i not in unavailable and i != match.hole_index]
                assert state.hand.in_hand is not None
                with phase("fill", cycle):
                    state = fill(rig, state, outcome, match, state.hand.in_hand, found.steps, others)
                if outcome.failure in PUT_BACK_BY_THE_FILL:
                    return state
                return replace(state, platform=state.platform.without(match.grasp))  # no longer where it lay
            failures.append(problem)
            with phase("put_back", cycle):
                state = put_back(rig, state, found.steps)
    except Interrupted as interrupted:
        pick = found if isinstance(found, Pick) else None
        if isinstance(interrupted.cause, StopRequested):  # (a phase that knew the hand's state passed it on)
            raise Interrupted(*_after_stop(rig, interrupted.state, pick, interrupted.cause)) from interrupted
        if interrupted.state.hand.gripping and pick is not None:
            return _put_back_after(rig, interrupted.state, outcome, pick.steps, interrupted.cause)
        raise
    except StopRequested as stop:
        pick = found if isinstance(found, Pick) else None
        raise Interrupted(*_after_stop(rig, state, pick, stop)) from stop
    except Exception as exc:
        if state.hand.gripping and isinstance(found, Pick):
            return _put_back_after(rig, state, outcome, found.steps, exc)
        raise Interrupted(state, exc) from exc
    outcome.fail(FailureKind.GRASP_FAILED, f"grasp failed {cfg.max_grasp_attempts} times: " + "; ".join(failures))
    return state


def _after_stop(rig: Rig, state: CycleState, pick: Pick | None, stop: StopRequested) -> tuple[CycleState, Exception]:
    """After a stop in a cycle: a cartridge the fingers hold (they stand at its width) is put back where it was
    picked, through this cycle's P3 where the way there is refused. Returns the state and what ended the cycle:
    the stop, or what ended the put-back in place (a protective stop, a motion refused while stopping)."""
    if stop.in_place or pick is None or check_width(rig, rig.gripper.state().width, pick.match.grasp.opening):
        return state, stop
    state = state.with_hand(Hand.holding(state.hand.in_hand or pick.planned_hand))
    ways = [[]] if state.p3 is None else [[], [rig.runner.move_step(StepName.CLEARANCE_P3, state.p3)]]
    refusals = []
    for way in ways:
        try:
            if way:
                rig.runner.go(way, state.hand, state.scene)
            return put_back(rig, state, pick.steps), StopRequested(f"{stop.reason}; the cartridge was put back")
        except (ProtectiveStop, StopRequested) as exc:
            return state, exc
        except (SafetyViolation, UnreachableError, Blocked) as exc:
            refusals.append(str(exc))
    return state, StopRequested(f"{stop.reason}; the cartridge is still held (put back refused: {refusals[-1]})")
