"""SimRobot and SimGripper in the real cell: checks before motion, speed limits, protective stop, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conformance import assert_gripper_behaves, assert_robot_behaves

from graspfill.config import load_scenario
from graspfill.control.abilities import RobotAbilities
from graspfill.errors import HardwareError, InputError, UnreachableError
from graspfill.frames import make_transform
from graspfill.sim.robot import make_sim_robot
from graspfill.sim.scene import build_cell
from graspfill.sim.trajectory import CONTROL_DT

ROOT = Path(__file__).resolve().parents[2]


def _cell_robot(seed: int = 7) -> tuple[object, object, object]:
    cell = build_cell(load_scenario(ROOT / "scenarios" / "lab.yaml"), seed=seed)
    robot, gripper = make_sim_robot(cell.model, cell.data, cell.arm)
    robot.set_joint_positions(cell.arm.home_q)
    return cell, robot, gripper


def _record(robot: object) -> list[np.ndarray]:
    """Joint positions and velocities after every control tick, from the physics."""
    st = robot.stepper  # type: ignore[attr-defined]
    rows: list[np.ndarray] = []
    tick = st.tick

    def recording(*args: object, **kw: object) -> bool:
        ok = tick(*args, **kw)
        rows.append(np.concatenate([st.data.qpos[st.qadr], st.data.qvel[st.dadr]]))
        return ok

    st.tick = recording
    return rows


def test_implements_the_protocols_and_starts_at_home() -> None:
    cell, robot, gripper = _cell_robot()
    assert_robot_behaves(robot)
    assert_gripper_behaves(gripper)
    assert np.allclose(robot.joint_positions(), cell.arm.home_q)
    assert robot.elapsed() == 0.0
    T = robot.tool_pose()
    assert T[2, 2] == pytest.approx(-1.0)  # tool straight down at home


def test_unreachable_target_raises_before_any_motion() -> None:
    _, robot, _ = _cell_robot()
    q0, t0, T0 = robot.joint_positions(), robot.elapsed(), robot.tool_pose()
    far = T0.copy()
    far[:3, 3] = [0.9, 0.0, 0.3]  # twice the UR3's reach
    assert not robot.is_reachable(far)
    with pytest.raises(UnreachableError, match="no IK solution"):
        robot.move_linear(far, 0.25, 1.2)
    # the end is reachable but the straight line passes the base axis, where the wrist cannot go
    through_base = T0.copy()
    through_base[:3, 3] = [-T0[0, 3], -T0[1, 3], T0[2, 3]]
    assert robot.is_reachable(through_base)
    with pytest.raises(UnreachableError):
        robot.move_linear(through_base, 0.25, 1.2)
    bad_q = robot.joint_positions()
    bad_q[2] = np.deg2rad(179.0)
    with pytest.raises(UnreachableError, match="elbow"):
        robot.move_joints(bad_q, 1.0, 2.0)
    with pytest.raises(InputError):
        robot.move_linear(T0, 0.0, 1.2)
    assert np.array_equal(robot.joint_positions(), q0)
    assert robot.elapsed() == t0


def test_linear_move_is_straight_and_keeps_the_speed_limits() -> None:
    _, robot, _ = _cell_robot()
    rows = _record(robot)
    T0 = robot.tool_pose()
    T1 = T0 @ make_transform(translation=[0.0, 0.12, 0.08])  # in the tool frame: sideways and down
    speed, accel = 0.2, 1.0
    traj = robot.plan_linear(T1, speed, accel)
    robot.move_linear(T1, speed, accel)
    assert np.allclose(robot.tool_pose()[:3, 3], T1[:3, 3], atol=5e-4)
    # planned Cartesian speed and acceleration within the caps, path on the straight line
    flange = np.array([robot.forward_kinematics(q)[:3, 3] for q in traj.q])
    v = np.linalg.norm(np.diff(flange, axis=0), axis=1) / CONTROL_DT
    assert v.max() <= speed * 1.01 and np.abs(np.diff(v)).max() / CONTROL_DT <= accel * 1.05
    d = T1[:3, 3] - T0[:3, 3]
    off_line = np.linalg.norm(np.cross(flange - T0[:3, 3], d / np.linalg.norm(d)), axis=1)
    assert off_line.max() < 1e-6
    # the physics: joints under the UR3 limits, 10% allowance for servo transients
    qd = np.abs(np.array(rows)[:, 6:])
    assert (qd <= robot.max_joint_speed * 1.1).all()


def test_a_straight_path_of_segments_changes_speed_without_stopping_between_them() -> None:
    _, robot, _ = _cell_robot()
    T0 = robot.tool_pose()
    down = T0[:3, 1].copy()  # sideways along the tool's y (straight down meets the lab platform)
    T_mid, T_end = T0.copy(), T0.copy()
    T_mid[:3, 3] += 0.12 * down
    T_end[:3, 3] += 0.15 * down  # the last 3 cm slowly, as in the pick's approach
    traj = robot.plan_linear_path([T_mid, T_end], [0.4, 0.05], 1.2)
    flange = np.array([robot.forward_kinematics(q)[:3, 3] for q in traj.q])
    along = (flange - T0[:3, 3]) @ down
    v = np.diff(np.concatenate([[0.0], along])) / CONTROL_DT
    assert np.all(np.diff(along) >= -1e-9) and along[-1] == pytest.approx(0.15, abs=1e-6)
    assert np.linalg.norm(np.cross(flange - T0[:3, 3], down), axis=1).max() < 1e-6  # on the line
    assert v[along <= 0.12].max() <= 0.4 * 1.01 and v[along > 0.121].max() <= 0.05 * 1.01
    at_mid = int(np.argmin(np.abs(along - 0.12)))
    assert v[at_mid] == pytest.approx(0.05, rel=0.1)  # through the boundary at the slow speed, not at rest
    separate = robot.plan_linear(T_mid, 0.4, 1.2).duration + 0.03 / 0.05 + 0.05 / 1.2
    assert traj.duration < separate - 0.04  # the brake to rest and the start again at the boundary saved
    robot.move_linear_path([T_mid, T_end], [0.4, 0.05], 1.2)
    assert np.allclose(robot.tool_pose()[:3, 3], T_end[:3, 3], atol=5e-4)
    with pytest.raises(InputError, match="one speed per target"):
        robot.move_linear_path([T_mid, T_end], [0.4], 1.2)


def test_fast_request_is_slowed_to_the_joint_speed_limits() -> None:
    _, robot, _ = _cell_robot()
    # a long move near the base makes the shoulder pan turn fast; ask for the UR3's full 1 m/s
    T0 = robot.tool_pose()
    T1 = T0.copy()
    T1[:3, 3] = [0.12, -0.30, 0.25]
    traj = robot.plan_linear(T1, 1.0, 20.0)
    qd = np.abs(traj.velocities())
    assert (qd <= robot.max_joint_speed).all()
    assert (qd / robot.max_joint_speed).max() > 0.9  # it was the joint limit, not the Cartesian cap, that bound
    rows = _record(robot)
    robot.execute(traj)
    assert (np.abs(np.array(rows)[:, 6:]) <= robot.max_joint_speed * 1.1).all()
    assert robot.elapsed() == pytest.approx(traj.duration, abs=0.35)  # plus settling


def test_protective_stop_on_pressing_into_the_platform() -> None:
    cell, robot, gripper = _cell_robot()
    abilities = RobotAbilities.of(robot)  # as the controller meets the robot, before anything happened
    gripper.close()
    T = robot.tool_pose()
    x, y = cell.scenario.cell.platform_center[:2]
    above = make_transform(T[:3, :3], [x - 0.2, y + 0.15, 0.25])  # a corner of the mat clear of cartridges and face
    robot.move_joints(robot.inverse_kinematics(above), 1.0, 3.0)
    into = above.copy()
    into[2, 3] = cell.arm.gripper.tip_z - 0.02  # fingertips 2 cm below the platform top
    robot.move_linear(into, 0.05, 1.0)
    assert robot.is_protective_stopped()
    assert "platform" in (robot.protective_stop_reason or "")
    # What the controller reports with the stop: the reason read when asked, not when it first met the robot.
    assert abilities.stop_reason() == robot.protective_stop_reason
    assert robot.tool_pose()[2, 3] > into[2, 3] + 0.015  # it halted at the surface
    with pytest.raises(HardwareError, match="protective stop"):
        robot.move_linear(above, 0.05, 1.0)
    robot.reset_protective_stop()
    robot.move_linear(above, 0.05, 1.0)
    assert not robot.is_protective_stopped()
    assert np.allclose(robot.tool_pose()[:3, 3], above[:3, 3], atol=5e-4)


def test_gripper_reports_widths_and_shares_the_clock() -> None:
    _, robot, gripper = _cell_robot()
    q = robot.joint_positions()
    t0 = robot.elapsed()
    assert gripper.open(0.040) == pytest.approx(0.040, abs=5e-4)
    closed = gripper.close(force=50.0)
    assert closed < 1e-3 and not gripper.state().object_detected
    assert gripper.open() == pytest.approx(gripper.max_width, abs=5e-4)
    # 85 mm at the 2F-85's top speed of 150 mm/s takes more than half a second of robot time
    assert robot.elapsed() - t0 > 2 * 0.085 / 0.150
    assert np.abs(robot.joint_positions() - q).max() < 1e-3  # the arm held still meanwhile
    with pytest.raises(InputError):
        gripper.open(0.2)


def test_same_seed_same_trajectory() -> None:
    def run(seed: int) -> np.ndarray:
        _, robot, gripper = _cell_robot(seed)
        rows = _record(robot)
        gripper.open(0.03)
        T = robot.tool_pose()
        robot.move_linear(T @ make_transform(translation=[0.05, -0.04, 0.03]), 0.2, 1.2)
        robot.move_joints(robot.joint_positions() + 0.1, 1.0, 3.0)
        return np.array(rows)

    a, b = run(7), run(7)
    assert a.shape == b.shape and np.array_equal(a, b)


def test_a_held_cylinder_is_checked_against_the_arm_and_the_model_is_left_as_it_was() -> None:
    cell, robot, _ = _cell_robot()
    q = robot.joint_positions()
    model = cell.model
    probe = model.geom("held_probe").id
    before = (model.geom_size[probe].copy(), model.geom_contype[probe], model.body_contype[model.geom_bodyid[probe]])
    T_tool = robot.forward_kinematics(q)
    # Along the TCP's y axis through the TCP, as a cartridge is held: clear of the arm.
    T_tcp = cell.arm.T_tool_tcp
    held = make_transform(T_tcp[:3, :3] @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]), T_tcp[:3, 3])
    assert robot.collision_free(q, held_cylinder=(0.016, 0.10, held))
    # The same cylinder placed through the upper arm (ur3_link2) is a strike.
    link2 = cell.data.xpos[model.body("ur3_link2").id]
    through = np.linalg.inv(T_tool) @ make_transform(np.eye(3), link2)
    assert not robot.collision_free(q, held_cylinder=(0.02, 0.10, through))
    after = (model.geom_size[probe], model.geom_contype[probe], model.body_contype[model.geom_bodyid[probe]])
    np.testing.assert_array_equal(before[0], after[0])
    assert before[1:] == after[1:] == (0, 0)
    with pytest.raises(InputError, match="positive radius"):
        robot.collision_free(q, held_cylinder=(0.0, 0.10, held))


def test_seen_obstacles_and_the_platform_box_are_checked_against_the_arm() -> None:
    cell, robot, _ = _cell_robot()
    q = robot.joint_positions()
    link3 = cell.data.xpos[cell.model.body("ur3_link3").id]
    on_link3 = make_transform(np.eye(3), link3)
    assert robot.collision_free(q, obstacles=[(0.016, 0.1, make_transform(np.eye(3), (0.0, -0.3, 0.016)))])
    assert not robot.collision_free(q, obstacles=[(0.02, 0.1, on_link3)])
    assert not robot.collision_free(q, upper_arm_keep_out=(np.array([0.05, 0.05, 0.05]), on_link3))
    assert robot.collision_free(
        q, upper_arm_keep_out=(np.array([0.05, 0.05, 0.02]), make_transform(None, (0, -0.3, 0.02)))
    )
    with pytest.raises(InputError, match="at most"):
        robot.collision_free(q, obstacles=[(0.01, 0.01, on_link3)] * 9)
    # A thin rod through the left fingertip: ignored (the fingers may touch what they grasp) unless asked.
    tip = cell.data.geom_xpos[cell.model.geom("gripper_left_tip").id]
    at_tip = [(0.004, 0.02, make_transform(np.eye(3), tip))]
    assert robot.collision_free(q, obstacles=at_tip)
    assert not robot.collision_free(q, obstacles=at_tip, obstacles_vs_fingers=True)


def test_remembered_ik_and_collision_answers_are_the_ones_computed_afresh() -> None:
    """The memos of `FlangeIK` and `collision_free` give what a fresh arm computes, to the bit: a solve's polish
    depends (in its last bits) on the fingers' opening in the planning data, which is part of its key; a
    remembered collision answer leaves that data as computing it would have."""
    _, robot, _ = _cell_robot()
    _, fresh, _ = _cell_robot()
    rng = np.random.default_rng(3)
    q0 = robot.joint_positions()
    poses = [robot.forward_kinematics(q0 + rng.normal(0.0, 0.3, 6)) for _ in range(30)]
    for width in (None, 0.0, 0.04, 0.085, 0.04, None):
        for T in poses:
            for r in (robot, fresh):
                r.collision_free(q0, gripper_width=width)
            for max_jump in (None, 0.25):
                a, b = robot._ik.solve(T, q0, max_jump), fresh._ik.solve(T, q0, max_jump)
                fresh._ik._solved.clear()
                assert (a is None and b is None) or a.tobytes() == b.tobytes()
            a_br, b_br = robot.ik_branches(T, q0), fresh.ik_branches(T, q0)
            fresh._ik._ranked.clear()
            assert [x.tobytes() for x in a_br] == [x.tobytes() for x in b_br]
            q = robot.inverse_kinematics(T, q0)
            if q is not None:
                for kw in ({}, {"gripper_width": 0.02}, {"obstacles": [(0.02, 0.1, T)], "obstacles_vs_fingers": True}):
                    assert robot.collision_free(q, **kw) == fresh.collision_free(q, **kw)
                    fresh._clear.clear()
                    np.testing.assert_array_equal(robot._ik.data.qpos, fresh._ik.data.qpos)
    assert robot._ik._solved and robot._clear  # (they were used)
