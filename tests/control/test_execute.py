"""The step runner: ways found at run time for a transit the robot refuses, arrival checks, pacing."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import FakeRobot, make_world
from test_controller import ArmWithKinematics, build

from graspfill.control.execute import Blocked, ProtectiveStop
from graspfill.control.safety import interpolate_poses
from graspfill.control.state import Hand
from graspfill.control.types import Step
from graspfill.errors import UnreachableError
from graspfill.frames import make_transform

DOWN = np.diag([1.0, -1.0, -1.0])


class ColumnRobot(FakeRobot):
    """Refuses, before moving, a straight path through the column over its base (as a UR does); no kinematics."""

    def move_linear(self, T_base_tool, speed, acceleration) -> None:
        if any(float(np.hypot(*T[:2, 3])) < 0.08 for T in interpolate_poses(self.pose, np.asarray(T_base_tool), 50)):
            raise UnreachableError("the straight path crosses the base column")
        super().move_linear(T_base_tool, speed, acceleration)


def _transit(controller, T):
    return controller.rig.runner.move_step("over_there", T)


def test_a_transit_the_robot_refuses_goes_round_the_base_by_checked_via_moves() -> None:
    robot = ColumnRobot()
    robot.pose = make_transform(DOWN, (-0.20, 0.02, 0.35))
    controller, _, _ = build(make_world(1), robot=robot)
    target = make_transform(DOWN, (0.20, -0.02, 0.35))
    controller.rig.runner.run([_transit(controller, target)], Hand.empty(), controller.initial_state().scene)
    np.testing.assert_allclose(robot.tool_pose(), target, atol=1e-9)
    assert len(robot.moves) >= 2  # via the side of the base, never through the column
    for (_, a, *_), (_, b, *_) in zip(robot.moves, robot.moves[1:], strict=False):
        assert all(float(np.hypot(*T[:2, 3])) >= 0.08 for T in interpolate_poses(a, b, 50))


def test_a_transit_with_no_way_round_is_refused_by_the_robot_and_raises() -> None:
    robot = ColumnRobot()
    robot.pose = make_transform(DOWN, (-0.20, 0.0, 0.35))
    controller, _, _ = build(make_world(1), robot=robot)
    step = Step(
        name="straight", action="move", T_base_tool=make_transform(DOWN, (0.2, 0.0, 0.35)), speed=0.2, acceleration=1.0
    )  # fmt: skip  (not a transit: its way may not change)
    with pytest.raises(UnreachableError):
        controller.rig.runner.run([step], Hand.empty(), controller.initial_state().scene)
    assert robot.moves == []


def test_a_joint_move_planned_at_run_time_takes_a_checked_joint_path_and_rechecks_what_follows() -> None:
    robot = ArmWithKinematics()
    robot.pose = make_transform(DOWN, (-0.15, 0.05, 0.35))
    controller, _, _ = build(make_world(1), robot=robot)
    target = make_transform(DOWN, (0.20, 0.0, 0.35))
    after = make_transform(DOWN, (0.20, 0.0, 0.30))
    steps = [Step(name="across", action="move", T_base_tool=target, speed=0.5, acceleration=1.0, transit=True,
                  joint_move=True),
             Step(name="down", action="move", T_base_tool=after, speed=0.1, acceleration=1.0)]  # fmt: skip
    controller.rig.runner.run(steps, Hand.empty(), controller.initial_state().scene)
    assert robot.joint_moves >= 1
    np.testing.assert_allclose(robot.tool_pose(), after, atol=1e-9)


def test_a_move_stopped_short_of_a_checked_target_is_blocked() -> None:
    controller, robot, _ = build(make_world(1), robot=FakeRobot(blocked_at_face=1))
    T = robot.tool_pose()
    T[0, 3] = 0.35  # the TCP within 0.1 m of the face
    step = Step(name="insert", action="move", T_base_tool=T, speed=0.05, acceleration=0.5)
    with pytest.raises(Blocked, match=r"step 'insert' stopped 10\.0 mm short"):
        controller.rig.runner.run([step], Hand.empty(), controller.initial_state().scene, check_reached=("insert",))


def test_a_protective_stop_raises_at_the_step_it_happened_in() -> None:
    controller, robot, _ = build(make_world(1), robot=FakeRobot(stop_after_moves=1))
    T = robot.tool_pose()
    T[2, 3] -= 0.05
    steps = [Step(name=n, action="move", T_base_tool=T, speed=0.1, acceleration=0.5) for n in ("first", "second")]
    with pytest.raises(ProtectiveStop, match="step 'first'"):
        controller.rig.runner.run(steps, Hand.empty(), controller.initial_state().scene)
    assert len(robot.moves) == 1


def test_a_held_cartridge_slows_straight_and_joint_moves() -> None:
    controller, _, _ = build(make_world(1))
    pacing = controller.rig.runner.pacing
    fast = Step(name="a", action="move", T_base_tool=np.eye(4), speed=1.0, acceleration=3.5)
    assert pacing.linear_rates(fast, holding=False) == (1.0, 3.5)
    cfg = controller.config
    assert pacing.linear_rates(fast, holding=True) == (cfg.held_tcp_speed, cfg.held_tcp_acceleration)
    assert pacing.joint_rates(holding=True)[0] < pacing.joint_rates(holding=False)[0]
