"""The hardware backends on the simulated cell, one at a time: URRobot moving the MuJoCo arm through the RTDE
stand-in, RobotiqGripper closing the simulated fingers over a loopback socket, RealSenseCamera reading simulator
frames through pyrealsense2's software device."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from graspfill.config import load_scenario
from graspfill.errors import ProtectiveStop
from graspfill.hardware.limits import SpeedProfile, profile_limits

pytest.importorskip("pyrealsense2", reason="pyrealsense2 does not load here (needs libusb-1.0: scripts/setup.sh)")

from graspfill.hil.cell import HilCell, hil_cell

FIELD = Path(__file__).resolve().parents[2] / "scenarios" / "field.yaml"


@pytest.fixture(scope="module")
def hil() -> Iterator[HilCell]:
    scenario = load_scenario(FIELD)
    cell = hil_cell(scenario, 0, profile_limits(scenario.cell.limits, SpeedProfile.SCENARIO), time_scale=2.0)
    try:
        yield cell
    finally:
        cell.close()


def test_a_moveL_through_URRobot_moves_the_simulated_flange_there(hil: HilCell) -> None:
    robot, sim = hil.robot, hil.arm.robot
    T = robot.tool_pose()
    assert np.allclose(T, sim.tool_pose(), atol=1e-6)  # TCP offset set and taken off again
    target = T.copy()
    target[:3, 3] += [0.0, 0.03, -0.04]
    robot.move_linear(target, 0.3, 1.5)
    assert np.abs(sim.tool_pose()[:3, 3] - target[:3, 3]).max() < 1e-3
    assert np.abs(robot.tool_pose()[:3, 3] - target[:3, 3]).max() < 1e-3
    assert hil.motion_calls()[-1] == "moveL"
    # ur_rtde's kinematics, answered by the simulated arm: IK of the TCP pose, FK back to the flange
    q = robot.inverse_kinematics(target, robot.joint_positions())
    assert q is not None and np.abs(q - robot.joint_positions()).max() < 1e-3
    assert np.allclose(robot.forward_kinematics(q), target, atol=1e-4)
    branches = robot.ik_branches(target)
    assert len(branches) >= 2 and np.abs(branches[0] - q).max() < 1e-3


def test_a_moveJ_runs_asynchronously_at_the_slider(hil: HilCell) -> None:
    robot = hil.robot
    q0 = robot.joint_positions()
    q1 = q0 + np.array([0.15, 0.0, 0.0, 0.0, 0.0, 0.1])
    hil.arm.slider = 0.5
    try:
        robot.move_joints(q1, 1.0, 2.0)
    finally:
        hil.arm.slider = 1.0
    assert np.abs(robot.joint_positions() - q1).max() < 2e-3
    robot.move_joints(q0, 1.0, 2.0)


def test_URRobot_plans_against_the_cell_model_which_sees_the_face_and_the_floor(hil: HilCell) -> None:
    from graspfill.control.abilities import RobotAbilities

    robot = hil.robot
    abilities = RobotAbilities.of(robot)  # what the controller finds on the robot
    assert abilities.collision_free is not None and abilities.held_base_radius == 0.0
    q = robot.joint_positions()
    assert abilities.check_collisions(q)  # at home, clear
    T = robot.tool_pose()
    down = T.copy()
    down[2, 3] = -0.05  # the fingers through the floor
    q_down = robot.inverse_kinematics(down, q)
    assert q_down is not None and not abilities.check_collisions(q_down)
    assert not robot.joint_path_clear(q, q_down) and robot.joint_path_clear(q, q)
    # It is a model: checking moves nothing, in the world or in the backend.
    assert np.allclose(robot.joint_positions(), q, atol=1e-3)  # (the arm settles by 1e-4 after a move)
    assert not np.shares_memory(hil.cell.data.qpos, robot.collision_free.__self__.cell.data.qpos)


def test_a_collision_of_the_simulated_arm_is_the_URs_protective_stop(hil: HilCell) -> None:
    robot = hil.robot
    T = robot.tool_pose()
    down = T.copy()
    down[2, 3] = -0.05  # through the floor: the simulated arm's contact force stops it
    with pytest.raises(ProtectiveStop):
        robot.move_linear(down, 0.2, 1.0)
    assert hil.arm.safety_mode == 3 and hil.arm.stepper.stop_reason is not None
    with pytest.raises(ProtectiveStop):
        robot.move_linear(T, 0.2, 1.0)  # not unlocked remotely
    hil.arm.unlock()  # the person at the pendant
    robot.check_ready()
    robot.move_linear(T, 0.2, 1.0)
    assert np.abs(robot.tool_pose()[:3, 3] - T[:3, 3]).max() < 1e-3


def test_the_robotiq_client_closes_and_opens_the_simulated_fingers(hil: HilCell) -> None:
    gripper, stepper = hil.gripper, hil.arm.stepper
    assert gripper.is_active()
    width = gripper.close(force=60.0, speed=0.1)
    assert width < 0.002 and not gripper.state().object_detected  # closed on nothing
    assert stepper.closing() > 0.083
    assert gripper.open() > 0.083
    assert stepper.closing() < 0.002
    assert any("POS" in s for s in hil.fingers.sets)


def test_realsense_frames_come_from_the_simulated_wrist_camera(hil: HilCell) -> None:
    from graspfill.sim.camera import SimCamera

    frame = hil.camera.capture()
    with SimCamera(hil.cell) as direct:
        truth = direct.capture()
        k = direct.intrinsics
    assert (frame.intrinsics.fx, frame.intrinsics.cx, frame.intrinsics.width) == pytest.approx((k.fx, k.cx, k.width))
    valid = (frame.depth > 0) & (truth.depth > 0)
    assert valid.mean() > 0.5
    # z16 in the library's 1 mm depth units: within half a unit of the render plus the noise model
    assert np.median(np.abs(frame.depth[valid] - truth.depth[valid])) < 0.003
    assert np.allclose(frame.T_base_tool, hil.robot.tool_pose(), atol=1e-6)
