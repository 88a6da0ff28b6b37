"""Every entry of the recovery table (`graspfill.control.recovery.RECOVERIES`), made to happen on the fake cell."""

from __future__ import annotations

from dataclasses import replace

import pytest
from fakes import CELL, FACE_X, GEOMETRY, FakeRobot, make_world
from test_controller import build

from graspfill.config import Box
from graspfill.control.phases import insert
from graspfill.control.records import FailureKind, Stopping, stopping_for
from graspfill.control.recovery import RECOVERIES, Recovery, recoveries_for
from graspfill.control.types import CycleParams
from graspfill.errors import SafetyViolation

# A keep-out box round the way into the first hole (y = -0.05) and nowhere near the second (y = +0.05).
IN_FRONT_OF_HOLE_0 = Box(min=(FACE_X - 0.16, -0.10, 0.12), max=(FACE_X - 0.02, -0.03, 0.28))


def test_the_table_lists_a_recovery_for_each_recoverable_kind_and_keeps_the_hole_after_an_insertion() -> None:
    assert recoveries_for(FailureKind.FILL_REFUSED)[-1] is Recovery.PUT_BACK
    assert Recovery.OTHER_HOLE not in recoveries_for(FailureKind.FILL_REFUSED, first_attempt=False)
    assert Recovery.ANOTHER_P3 in recoveries_for(FailureKind.FILL_REFUSED, first_attempt=False)
    assert recoveries_for(FailureKind.PROTECTIVE_STOP) == ()
    assert set(RECOVERIES) <= set(FailureKind)


def test_a_refused_move_ends_the_cycle_with_the_hand_empty_and_the_run_with_a_cartridge_held() -> None:
    assert stopping_for(FailureKind.MOVE_REFUSED, holding=False) is Stopping.CYCLE
    assert stopping_for(FailureKind.MOVE_REFUSED, holding=True) is Stopping.RUN
    assert stopping_for(FailureKind.PROTECTIVE_STOP, holding=False) is Stopping.RUN_IN_PLACE
    assert stopping_for(FailureKind.PLATFORM_EMPTY, holding=False) is Stopping.RUN


def test_a_fill_refused_at_its_hole_charges_another_free_hole_then_puts_the_last_cartridge_back() -> None:
    world = make_world(2)
    # One roll about the hole axis and one standoff: the refusals come sooner, and they are what is tested.
    params = replace(CycleParams(), rolls_deg=(0.0,), standoff_fallbacks=())
    cell = CELL.model_copy(update={"keep_out": [IN_FRONT_OF_HOLE_0]})
    # Without the reach survey, which refuses hole 0 up front (test_reach.py): here the refusal comes at run time.
    controller, _, _ = build(world, cell=cell, params=params, reach_survey=False)
    report = controller.run()
    assert report.filled_holes == [1]
    moved, refused = report.outcomes
    # The first cartridge, matched to hole 0, went to the free hole instead; hole 0 then refused every way and
    # the second cartridge was set down again.
    assert moved.recoveries == [Recovery.OTHER_HOLE.value] and moved.fill_done and moved.hole_index == 1
    assert refused.failure is FailureKind.FILL_REFUSED and refused.hole_index == 0
    assert refused.reason.startswith("fill refused before moving") and "keep-out zone 0" in refused.reason
    assert sorted(c.state for c in world.cartridges) == ["inserted", "platform"]


def test_a_fill_refused_from_this_p3_is_planned_from_the_other_p3(monkeypatch) -> None:
    # Every plan from the first P3 refused (the fill planner seen by `insert` raises): the other P3's plan works.
    refusals = []

    def refused(*args, **kwargs):
        refusals.append(args[2])
        raise SafetyViolation("step 'push': refused (test)")

    monkeypatch.setattr(insert, "plan_fill", refused)
    world = make_world(1)
    controller, _, _ = build(world, max_cycles=1)
    outcome = controller.run().outcomes[0]
    assert refusals and outcome.fill_done, outcome.reason
    assert outcome.recoveries == [Recovery.ANOTHER_P3.value]
    assert world.cartridges[0].state == "inserted"


def test_a_blocked_insertion_is_backed_out_and_tried_again() -> None:
    world = make_world(1)
    controller, _robot, _gripper = build(world, robot=FakeRobot(blocked_at_face=1), max_cycles=1)
    outcome = controller.run().outcomes[0]
    assert outcome.fill_done and outcome.failure is None, outcome.reason
    assert outcome.insert_retries == 1
    assert world.cartridges[0].state == "inserted"


def test_an_insertion_blocked_every_time_puts_the_cartridge_back() -> None:
    world = make_world(1)
    controller, robot, _gripper = build(world, robot=FakeRobot(blocked_at_face=10), max_cycles=1)
    outcome = controller.run().outcomes[0]
    assert outcome.failure is FailureKind.INSERTION_BLOCKED and not outcome.fill_done
    assert outcome.reason.startswith("insertion failed 2 times: step 'insert' stopped")
    assert world.cartridges[0].state == "platform"  # put back where it was picked
    # Out along the axis each time before anything else moved.
    backs = [T for _, T, *_ in robot.moves if (T @ GEOMETRY.T_tool_tcp)[0, 3] < FACE_X - 0.1]
    assert backs


def test_a_cartridge_turned_in_the_grip_on_the_way_is_put_back_not_inserted() -> None:
    world = make_world(1)
    world.turns_in_transfer_deg = 15.0
    controller, _, gripper = build(world, max_cycles=1, sure_in_hand_points=100)
    outcome = controller.run().outcomes[0]
    assert outcome.failure is FailureKind.TURNED_IN_GRIP, outcome.reason
    assert "after the transfer" in outcome.reason and "deg" in outcome.reason
    assert world.cartridges[0].state == "platform"
    assert not gripper.closes_at_face  # nothing went into the hole


@pytest.mark.parametrize("kind", list(RECOVERIES))
def test_every_listed_recovery_has_a_test_above(kind: FailureKind) -> None:
    covered = {
        FailureKind.GRASP_FAILED: "test_controller.py::test_a_failing_grasp_is_retried_then_skipped_with_a_reason",
        FailureKind.FILL_REFUSED: "test_a_fill_refused_at_its_hole_charges_another_free_hole",
        FailureKind.INSERTION_BLOCKED: "test_a_blocked_insertion_is_backed_out_and_tried_again",
        FailureKind.TURNED_IN_GRIP: "test_a_cartridge_turned_in_the_grip_on_the_way_is_put_back_not_inserted",
        FailureKind.LOST_AT_HOLE: "test_controller.py::test_a_rear_end_deeper_than_believed_is_taken_further_in",
        FailureKind.MOVE_REFUSED: "test_reach.py::test_a_move_refused_with_a_cartridge_held_puts_it_back_and_the_run",
        FailureKind.UNREACHABLE: "test_reach.py::test_a_move_refused_with_a_cartridge_held_puts_it_back_and_the_run",
    }
    assert kind in covered


def test_a_cartridge_turned_a_little_on_the_way_is_re_aimed_at_the_standoff_and_inserted() -> None:
    world = make_world(1)
    world.turns_in_transfer_deg = 3.0  # its front end some millimetres off where P3's reading put it
    controller, _, _ = build(world, max_cycles=1, sure_in_hand_points=100)
    outcome = controller.run().outcomes[0]
    assert outcome.fill_done and outcome.failure is None, outcome.reason
    assert outcome.in_hand.get("reaimed_at") == "standoff"
    assert outcome.in_hand["front_moved_in_transfer_mm"] > controller.config.reaim_tolerance * 1000
