"""The reach survey before the first motion (control.reach), and what the run does with it and with refusals."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
from fakes import (
    CELL,
    FACE_X,
    GEOMETRY,
    T_TOOL_CAMERA,
    FakeCamera,
    FakeGraspDetector,
    FakeGripper,
    FakeHoleDetector,
    FakeRobot,
    face_localiser,
    make_world,
)
from test_controller import _frames_from_p1_and_p2, build

from graspfill.control import cycle, reach
from graspfill.control.controller import TaskController
from graspfill.control.execute import StepRunner
from graspfill.control.phases import insert
from graspfill.control.phases.transfer import MAX_P3, same_pose
from graspfill.control.records import FailureKind
from graspfill.control.recovery import Recovery
from graspfill.control.settings import ControllerConfig
from graspfill.control.types import CycleParams, InfeasiblePlan, StepName
from graspfill.errors import Cause, SafetyViolation
from graspfill.interfaces import HoleDetection

REACH_Y = 0.03
"""The short arm below reaches no pose further than this along base y: the second hole (y = +0.05) is beyond."""


# One roll about the hole axis and one standoff: a refused hole is refused sooner (every candidate is tried).
FEW = replace(CycleParams(), rolls_deg=(0.0,), standoff_fallbacks=())


class ShortArm(FakeRobot):
    def is_reachable(self, T_base_tool) -> bool:
        return super().is_reachable(T_base_tool) and float(np.asarray(T_base_tool)[1, 3]) < REACH_Y


def test_the_survey_refuses_an_unreachable_hole_with_its_reason_before_anything_moves() -> None:
    world = make_world(2)
    controller, robot, gripper = build(world, robot=ShortArm(), params=FEW)
    survey = controller.survey(*_frames_from_p1_and_p2(world, controller))
    assert robot.moves == [] and gripper.actions == []  # planned, checked, nothing moved
    near, far = sorted(survey.holes, key=lambda h: h.point[1])
    assert near.chargeable and near.reason is None and near.planned_with.startswith("cartridge")
    assert not far.chargeable and far.cause is Cause.REACH
    assert "out of the arm's reach" in far.reason and "move the face nearer the robot" in far.reason
    assert survey.pickable == [0, 1]  # both cartridges seen can be picked (for the near hole)
    text = survey.format()
    assert "NO" in text and "1 of 2 holes chargeable" in text and far.reason in text
    json.dumps(survey.to_dict())  # what run.json and plan.json record


def test_the_run_charges_what_the_survey_allows_and_records_the_rest_as_refused_up_front() -> None:
    world = make_world(2)
    surveys = []
    controller, _, _ = build(world, robot=ShortArm(), params=FEW)
    controller.rig.hooks.on_survey = surveys.append
    report = controller.run()
    (survey,) = surveys
    far = next(h.index for h in survey.refused)
    assert report.refused.keys() == {far} and len(report.filled_holes) == 1
    assert all(o.hole_index != far for o in report.outcomes)  # never tried
    (uncharged,) = report.uncharged
    assert uncharged.hole_index == far and uncharged.kind is FailureKind.REFUSED_UP_FRONT
    assert "out of the arm's reach" in uncharged.reason and not uncharged.attempted
    assert "refused up front" in report.stopped
    record = report.to_dict()
    assert record["survey"]["holes_refused"] == 1 and record["uncharged"][0]["kind"] == "refused_up_front"


def test_a_refused_recovery_with_the_hand_empty_leaves_the_other_holes_to_be_charged(monkeypatch) -> None:
    # The first fill's rear end is not where believed and the recovery's move (taking it further in) is refused:
    # the cartridge was let go of in the hole, so only that cycle ends and the next cartridge charges the other.
    world = make_world(2)
    world.rear_found_within = 0.0
    refused = []

    def take_refused(*args, **kwargs):
        refused.append(1)
        world.rear_found_within = None
        raise SafetyViolation("step 'close_further_in_1': refused (test)")

    monkeypatch.setattr(insert, "take_further_in", take_refused)
    controller, _, _ = build(world)
    report = controller.run()
    first, second = report.outcomes[:2]
    assert refused == [1]
    assert first.failure is FailureKind.MOVE_REFUSED and "refused (test)" in first.reason
    assert second.fill_done and second.hole_index != first.hole_index
    assert report.stop_kind is None
    assert [u.hole_index for u in report.uncharged] == [first.hole_index]
    assert report.uncharged[0].kind is FailureKind.MOVE_REFUSED and report.uncharged[0].attempted


def test_a_move_refused_with_a_cartridge_held_puts_it_back_and_the_run_goes_on(monkeypatch) -> None:
    world = make_world(2)
    real = cycle.carry_to_p3
    calls = []

    def first_refused(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise SafetyViolation("step 'clearance_P3': every candidate refused (test)")
        return real(*args, **kwargs)

    monkeypatch.setattr(cycle, "carry_to_p3", first_refused)
    controller, _, _ = build(world)
    asked, go = [], StepRunner.go

    def recorded(self, steps, *args, **kwargs):
        asked.append([s.name for s in steps])
        return go(self, steps, *args, **kwargs)

    monkeypatch.setattr(StepRunner, "go", recorded)
    report = controller.run()
    # Put back from the lift, over the pick already: down to it, no move to where the arm stands.
    assert [StepName.NEAR_PICK, StepName.PICK] in asked
    assert not any(StepName.ABOVE_PICK in names and StepName.PICK in names for names in asked)
    first = report.outcomes[0]
    assert first.failure is FailureKind.MOVE_REFUSED and first.recoveries == [Recovery.PUT_BACK.value]
    assert first.reason.endswith("the cartridge was put back")
    assert sorted(report.filled_holes) == [0, 1] and report.stop_kind is None
    assert report.uncharged == []


def test_a_move_refused_with_a_cartridge_held_and_no_way_to_put_it_back_says_why_each_hole_was_left(
    monkeypatch,
) -> None:
    world = make_world(2)

    def refused(*args, **kwargs):
        raise SafetyViolation("step 'clearance_P3': every candidate refused (test)")

    def no_put_back(rig, state, pick):
        raise SafetyViolation("step 'near_pick': refused (test)")

    monkeypatch.setattr(cycle, "carry_to_p3", refused)
    monkeypatch.setattr(cycle, "put_back", no_put_back)
    controller, _, _ = build(world)
    report = controller.run()
    assert len(report.outcomes) == 1 and report.stop_kind is FailureKind.MOVE_REFUSED
    tried = report.outcomes[0].hole_index
    by_hole = {u.hole_index: u for u in report.uncharged}
    assert set(by_hole) == {0, 1}
    assert by_hole[tried].kind is FailureKind.MOVE_REFUSED and by_hole[tried].attempted
    other = by_hole[1 - tried]
    assert other.kind is FailureKind.NOT_ATTEMPTED and not other.attempted
    assert "never tried" in other.reason and "move_refused" in other.reason


class EdgeHoleDetector(FakeHoleDetector):
    """Boxes as a real detector draws them: cut off by the frame's edge."""

    def detect_holes(self, frame):
        w, h = frame.intrinsics.width, frame.intrinsics.height
        out = []
        for d in super().detect_holes(frame):
            x1, y1, x2, y2 = d.box
            box = (max(x1, 0.0), max(y1, 0.0), min(x2, w - 1.0), min(y2, h - 1.0))
            if box[0] < box[2] and box[1] < box[3]:
                out.append(HoleDetection(box, d.confidence))
        return out


def test_a_hole_cut_off_by_the_frame_s_edge_is_looked_at_again_in_the_middle_of_the_frame() -> None:
    # Two holes, one low enough that at P1 the frame's lower edge cuts its box (a three-row face's bottom row).
    world = make_world(2)
    world.holes[1].point = np.array([FACE_X, 0.05, 0.2 - 0.105])
    robot = FakeRobot()
    camera = FakeCamera(world, robot)
    config = ControllerConfig(geometry=GEOMETRY, cartridge_sizes=((0.032, 0.12),), trusted_in_hand_min_points=200)
    controller = TaskController(
        robot, FakeGripper(world, robot), camera, FakeGraspDetector(world), EdgeHoleDetector(world), face_localiser,
        T_TOOL_CAMERA, CELL, config,
    )  # fmt: skip
    # From P1 alone the low hole's box is cut, its centre (and the point placed from it) too high.
    scout = FakeRobot()
    scout.move_linear(controller.P1, 0.1, 1.0)
    first = FakeCamera(world, scout).capture()
    (cut,) = [h for h in controller.holes_from_frame(first) if h.cut_off]
    assert float(np.linalg.norm(cut.point - world.holes[1].point)) > 0.005
    report = controller.run(max_cycles=2)
    low = min(report.holes, key=lambda h: h.point[2])
    assert not low.cut_off and float(np.linalg.norm(low.point - world.holes[1].point)) < 0.002
    assert sorted(report.filled_holes) == [0, 1]


def test_holes_of_the_drilling_plan_not_seen_at_p1_are_looked_for_where_the_plan_puts_them() -> None:
    # A column of three holes 0.14 m apart: at P1 (0.3 m from the face) the frame takes in the middle one only.
    world = make_world(3)
    for k, hole in enumerate(world.holes):
        hole.point = np.array([FACE_X, 0.0, 0.2 + (1 - k) * 0.14])

    def controller_with(grid):
        robot = FakeRobot()
        config = ControllerConfig(geometry=GEOMETRY, cartridge_sizes=((0.032, 0.12),), hole_grid=grid,
                                  reach_survey=False)  # fmt: skip
        return TaskController(
            robot, FakeGripper(world, robot), FakeCamera(world, robot), FakeGraspDetector(world),
            EdgeHoleDetector(world), face_localiser, T_TOOL_CAMERA, CELL, config,
        )  # fmt: skip

    controller = controller_with((3, 1, 0.14))
    scout = FakeRobot()
    scout.move_linear(controller.P1, 0.1, 1.0)
    assert len(controller.holes_from_frame(FakeCamera(world, scout).capture())) == 1
    report = controller.run(max_cycles=0)
    seen = sorted(report.holes, key=lambda h: -h.point[2])
    assert len(seen) == 3 and not any(h.cut_off for h in seen)
    for hole, truth in zip(seen, world.holes, strict=True):
        assert float(np.linalg.norm(hole.point - truth.point)) < 0.002
    # Without the plan, the run knows of the one hole P1 shows.
    assert len(controller_with(None).run(max_cycles=0).holes) == 1


def test_the_survey_goes_on_to_the_next_p3_before_it_refuses_a_hole(monkeypatch) -> None:
    """A fill refused from the first P3 is planned from the next (as the run's recovery does) before the hole
    is refused; refused from every P3, the hole is refused with the first refusal's reason."""
    world = make_world(2)
    controller, _, _ = build(world, params=FEW)
    frames = _frames_from_p1_and_p2(world, controller)
    real = reach.plan_fill
    starts: list[np.ndarray] = []

    def refused_from(first_n: int):
        def plan_fill(rig, state, hole, in_hand, T_lift, allow_detour=True, joint_way_in=True, start=None):
            starts.append(start[0])
            if len(starts) <= first_n:
                raise SafetyViolation("step 'push': the arm would strike the cell", cause=Cause.COLLISION, step="push")
            return real(rig, state, hole, in_hand, T_lift, allow_detour, joint_way_in, start)

        return plan_fill

    monkeypatch.setattr(reach, "plan_fill", refused_from(1))
    holes = controller.survey(*frames).holes
    assert all(h.chargeable for h in holes)
    assert len(starts) == 1 + len(holes) and not same_pose(starts[0], starts[1])  # the first hole from two P3s

    starts.clear()
    monkeypatch.setattr(reach, "plan_fill", refused_from(10**6))
    survey = controller.survey(*frames)
    assert not any(h.chargeable for h in survey.holes)
    assert all(h.cause is Cause.COLLISION and "strike the cell" in h.reason for h in survey.holes)
    # Each hole: every P3 there is, up to MAX_P3, for each of the two cartridges tried (not only the first
    # P3 and the quickest).
    distinct: list[np.ndarray] = []
    for T in starts:
        if not any(same_pose(T, U) for U in distinct):
            distinct.append(T)
    assert len(distinct) > 2 and len(starts) <= MAX_P3 * 2 * len(survey.holes)


def test_a_cartridge_is_picked_only_for_a_hole_it_has_a_way_to(monkeypatch) -> None:
    """The planner finds no way from any lift to P3 for the first hole (the nearest to the best cartridge): that
    cartridge is picked for the next hole instead, not picked, refused at the lift and put back (variety seed
    9405: so two cycles running, then the run ended with holes it had ways to)."""
    from graspfill.control.phases import survey, transfer

    planner = transfer.plan_clearance

    def no_way_to_the_first_hole(rig, state, hole, *args, **kw):
        if abs(float(hole.point[1]) - -0.05) < 0.01:
            raise SafetyViolation("step 'clearance_P3': no way there", cause=Cause.REACH, step=StepName.CLEARANCE_P3)
        return planner(rig, state, hole, *args, **kw)

    monkeypatch.setattr(transfer, "plan_clearance", no_way_to_the_first_hole)
    monkeypatch.setattr(survey, "plan_clearance", no_way_to_the_first_hole, raising=False)
    world = make_world(2)
    controller, _, _ = build(world, params=FEW, reach_survey=False)
    report = controller.run(max_cycles=1)
    (first,) = report.outcomes
    assert first.fill_done and first.failure is None and first.hole_index == 1 and first.recoveries == []


def test_holes_refused_at_run_time_do_not_end_the_run_before_the_others_are_tried(monkeypatch) -> None:
    """The first two holes' fills are refused at the lift (the cartridge put back each time, the hole not tried
    again): the run goes on to the third instead of ending on "2 cycles in a row charged nothing" (field seed
    107 so left a chargeable hole never tried)."""
    from graspfill.control.phases import transfer

    planner = transfer.plan_clearance  # the pick's own check (survey.way_to_p3) keeps the real planner

    def refused_at_the_lift(rig, state, hole, *args, **kw):
        if float(hole.point[1]) < 0.1:
            raise InfeasiblePlan("no fill from P3 with the cartridge as measured")
        return planner(rig, state, hole, *args, **kw)

    monkeypatch.setattr(transfer, "plan_clearance", refused_at_the_lift)
    world = make_world(3)
    controller, _, _ = build(world, params=FEW, reach_survey=False)
    report = controller.run()
    kinds = [o.failure for o in report.outcomes]
    assert kinds[:2] == [FailureKind.FILL_REFUSED, FailureKind.FILL_REFUSED]
    assert report.filled_holes == [2] and "in a row" not in (report.stopped or "")
    assert not [u for u in report.uncharged if u.kind is FailureKind.NOT_ATTEMPTED]
