"""The cycle profile's lower bound (benchmarks/cycle_profile.py `lower_bound_s`): the least time at the arm's
and the gripper's published limits, never more than what the limits allow."""

from __future__ import annotations

import numpy as np
import pytest
from benchmark_module import load_benchmark

from graspfill.config import MotionLimits
from graspfill.control.types import Step
from graspfill.frames import make_transform
from graspfill.motion import trapezoid_duration


def _bound():
    return load_benchmark("cycle_profile").lower_bound_s


def test_the_bound_is_the_slowest_of_the_tool_and_the_joints_at_their_limits() -> None:
    bound = _bound()
    limits = MotionLimits(max_tcp_acceleration=3.5, max_joint_acceleration=12.0)
    T0 = make_transform(translation=(0.2, -0.2, 0.3))
    move = Step("over", "move", make_transform(translation=(0.2, 0.3, 0.3)), speed=0.5, acceleration=1.0)
    q0 = np.zeros(6)
    # 0.5 m of tool travel at 1 m/s and 3.5 m/s^2, the base turning 0.3 rad: the tool's travel bounds it.
    tool = trapezoid_duration(0.5, 1.0, 3.5)
    assert bound([move], T0, q0, np.array([0.3, 0, 0, 0, 0, 0]), 0.0, 0.0, limits) == pytest.approx(tool)
    # The base turning 3 rad at pi rad/s: the joint's travel bounds it.
    joint = trapezoid_duration(3.0, np.pi, 12.0)
    assert joint > tool
    assert bound([move], T0, q0, np.array([3.0, 0, 0, 0, 0, 0]), 0.0, 0.0, limits) == pytest.approx(joint)
    # Two moves run as one: the tool's travel is both legs.
    back = Step("back", "move", T0, speed=0.5, acceleration=1.0)
    assert bound([move, back], T0, q0, q0, 0.0, 0.0, limits) == pytest.approx(2 * tool)
    # A gripper action: its width change at 150 mm/s.
    close = Step("close", "close", width=0.032)
    assert bound([close], T0, q0, q0, 0.085, 0.032, limits) == pytest.approx(0.053 / 0.15)
