"""A straight move through a singularity is refused before it is sent: the controller's IK along the TCP line
has to follow without a configuration jump."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from graspfill.errors import UnreachableError
from graspfill.hardware.ur import URRobot
from graspfill.hil.rtde_standin import Controller, stand_in


class FlipsPastX(Controller):
    """A controller whose IK flips the wrist (a jump of pi) for TCP poses beyond x = 0.27 m."""

    def inverse_kinematics(self, pose: Sequence[float], qnear: Sequence[float] | None) -> list[float] | None:
        q = np.asarray(qnear if qnear else self.q, dtype=float).copy()
        if pose[0] > 0.27:
            q[4] = 1.0
        else:
            q[4] = -1.57
        return [float(x) for x in q]


def robot_on(c: Controller) -> URRobot:
    c, control, receive = stand_in(c)
    return URRobot(
        "192.168.1.10", control_factory=lambda h: control, receive_factory=lambda h: receive, keep_alive=False
    )


def test_a_straight_move_through_a_configuration_change_is_refused_before_motion() -> None:
    c = FlipsPastX()
    robot = robot_on(c)
    T = robot.tool_pose()
    far = T.copy()
    far[0, 3] += 0.05  # the TCP crosses x = 0.27 on the way
    with pytest.raises(UnreachableError, match="singularity"):
        robot.move_linear(far, 0.1, 0.5)
    with pytest.raises(UnreachableError):
        robot.move_linear_path([T, far], [0.1, 0.1], 0.5)
    assert not [n for which, n, _ in c.calls if which == "control" and n == "moveL"]
    near = T.copy()
    near[0, 3] += 0.01  # stays short of it
    robot.move_linear(near, 0.1, 0.5)
    assert [n for which, n, _ in c.calls if which == "control" and n == "moveL"] == ["moveL"]
    robot.close()


def test_without_path_checks_the_move_is_sent() -> None:
    c = FlipsPastX()
    _, control, receive = stand_in(c)
    robot = URRobot(
        "192.168.1.10",
        control_factory=lambda h: control,
        receive_factory=lambda h: receive,
        keep_alive=False,
        check_paths=False,
    )
    far = robot.tool_pose()
    far[0, 3] += 0.05
    robot.move_linear(far, 0.1, 0.5)
    assert "moveL" in [n for _, n, _ in c.calls]
    robot.close()
