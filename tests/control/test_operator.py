"""The operator's hold on a run, on the fake cell: pause after the current motion, resume, stop, and --step."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from fakes import FakeRobot, make_world
from test_controller import build

from graspfill.control.operator import OperatorGate, StopRequested
from graspfill.control.records import FailureKind, Hooks
from graspfill.control.state import Hand
from graspfill.control.types import Step, StepName
from graspfill.errors import SafetyViolation
from graspfill.frames import make_transform

HOME = FakeRobot().pose


def _in_thread(fn):
    box: dict = {}
    thread = threading.Thread(target=lambda: box.setdefault("result", fn()), daemon=True)
    thread.start()
    return thread, box


def _wait_until(predicate, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


def test_pause_holds_the_robot_after_its_current_motion_until_resume() -> None:
    world = make_world(1)
    gate = OperatorGate(poll_s=0.02)
    seen: list[str] = []

    def on_motion(step: Step) -> None:
        seen.append(step.name)
        if step.name == StepName.LIFT and not gate.view().paused and seen.count(StepName.LIFT) == 1:
            gate.pause()  # asked for while the lift runs: it ends, and nothing starts after it

    gate.observe(on_motion)
    controller, robot, _ = build(world, hooks=Hooks(gate=gate))
    thread, box = _in_thread(controller.run)
    _wait_until(lambda: gate.view().held)
    clock, moves = robot.clock, len(robot.moves)
    time.sleep(0.2)
    assert robot.clock == clock and len(robot.moves) == moves  # held: the robot's clock stands still
    assert seen[-1] == StepName.LIFT and gate.view().next_step.name != StepName.LIFT
    np.testing.assert_allclose(robot.tool_pose(), robot.moves[-1][1])  # the lift itself ran to its end
    gate.resume()
    thread.join(10)
    report = box["result"]
    assert report.filled_holes == [0] and report.stop_kind is None
    assert robot.clock > clock


def test_stop_while_holding_puts_the_cartridge_back_and_goes_home() -> None:
    world = make_world(2)
    gate = OperatorGate()
    gate.observe(lambda step: step.name == StepName.LIFT and gate.request_stop("stop from the console"))
    controller, robot, gripper = build(world, hooks=Hooks(gate=gate))
    report = controller.run()
    assert report.stop_kind is FailureKind.OPERATOR_STOP
    assert report.stopped == "stop from the console; the cartridge was put back"
    (outcome,) = report.outcomes
    assert outcome.failure is FailureKind.OPERATOR_STOP and not outcome.fill_done
    assert [c.state for c in world.cartridges] == ["platform", "platform"]
    assert gripper.actions[-1] == "open"
    np.testing.assert_allclose(robot.tool_pose(), HOME, atol=1e-9)


def test_a_stop_asked_for_at_the_hole_lets_the_fill_end_first() -> None:
    world = make_world(2)
    gate = OperatorGate()
    gate.observe(lambda step: step.name == StepName.INSERT and gate.request_stop("stop"))
    controller, robot, _ = build(world, hooks=Hooks(gate=gate))
    report = controller.run()
    assert report.filled_holes == [0] and report.outcomes[0].fill_done
    assert [c.state for c in world.cartridges] == ["inserted", "platform"]
    assert report.stop_kind is FailureKind.OPERATOR_STOP and report.outcomes[-1].hole_index is None
    np.testing.assert_allclose(robot.tool_pose(), HOME, atol=1e-9)


def test_step_mode_asks_before_each_motion_and_a_refusal_stops_the_run() -> None:
    world = make_world(1)
    asked: list[str] = []

    def ask(step: Step) -> bool:
        asked.append(step.name)
        return step.name != StepName.CLEARANCE_P3  # refuse carrying the cartridge to the face

    controller, robot, gripper = build(world, hooks=Hooks(gate=OperatorGate(step_mode=True, ask=ask)))
    report = controller.run()
    assert report.stop_kind is FailureKind.OPERATOR_STOP
    assert "refused the motion 'clearance_P3'" in report.stopped and "put back" in report.stopped
    refused = asked.index(StepName.CLEARANCE_P3)
    # Every motion was asked for, the put-back and the way home too; the refused one never ran.
    assert asked[0] == StepName.FACE_VIEW_P1 and StepName.LIFT in asked[:refused]
    assert StepName.OPEN_TO_PUT_BACK in asked[refused:] and asked[-1] == StepName.HOME
    assert gripper.actions.count("close") == 1 and world.cartridges[0].state == "platform"
    np.testing.assert_allclose(robot.tool_pose(), HOME, atol=1e-9)


def test_a_motion_refused_at_the_hole_ends_the_run_in_place() -> None:
    world = make_world(1)
    gate = OperatorGate(step_mode=True, ask=lambda step: step.name != StepName.INSERT)
    controller, robot, _ = build(world, hooks=Hooks(gate=gate))
    report = controller.run()
    assert report.stop_kind is FailureKind.OPERATOR_HALT and "'insert'" in report.stopped
    assert world.cartridges[0].state == "held"  # a person takes it from here: nothing moved after the refusal
    assert float(np.linalg.norm(robot.tool_pose()[:3, 3] - HOME[:3, 3])) > 0.1


def test_the_checks_run_before_the_operator_is_asked() -> None:
    asked: list[str] = []
    controller, robot, _ = build(make_world(1), hooks=Hooks(gate=OperatorGate(True, lambda s: asked.append(s.name))))
    outside = make_transform(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 2.0))  # far above the workspace
    step = controller.rig.runner.move_step("up_there", outside)
    with pytest.raises(SafetyViolation):
        controller.rig.runner.go([step], Hand.empty(), controller.initial_state().scene)
    assert asked == [] and robot.moves == []


def test_console_confirmations_let_each_motion_start_and_stop_refuses_the_one_waiting() -> None:
    gate = OperatorGate(step_mode=True, poll_s=0.01)
    step = Step(name="above_pick", action="open", width=0.05)
    thread, _ = _in_thread(lambda: gate.before_motion(step))
    _wait_until(lambda: gate.view().awaiting is not None)
    number = gate.view().awaiting
    assert not gate.confirm(number + 1)  # a confirmation of another motion lets nothing through
    time.sleep(0.05)
    assert thread.is_alive()
    assert gate.confirm(number)
    thread.join(2)
    assert not thread.is_alive()

    errors: list[StopRequested] = []

    def waiting() -> None:
        try:
            gate.before_motion(step)
        except StopRequested as exc:
            errors.append(exc)

    thread, _ = _in_thread(waiting)
    _wait_until(lambda: gate.view().awaiting is not None)
    gate.request_stop("stop")
    thread.join(2)
    assert errors and not errors[0].in_place and gate.view().stopping


def test_a_stop_asked_for_on_the_way_home_is_recorded_and_the_arm_still_goes_home() -> None:
    world = make_world(2)
    gate = OperatorGate()
    hooks = Hooks(gate=gate, on_outcome=lambda outcome: gate.request_stop("stop at the end"))
    controller, robot, _ = build(world, hooks=hooks, max_cycles=1)
    report = controller.run()
    assert report.filled_holes == [0] and len(report.outcomes) == 1
    assert report.stop_kind is FailureKind.OPERATOR_STOP and report.stopped == "stop at the end"
    np.testing.assert_allclose(robot.tool_pose(), HOME, atol=1e-9)
