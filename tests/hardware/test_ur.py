"""URRobot against the RTDE stand-in (ur_rtde's semantics: asynchronous moves and their documented progress
word, speed slider, protective and emergency stops, watchdog, payload, TCP offset, timestamp, disconnects), and
against the real ur_rtde library where no controller answers."""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import pytest

from graspfill.config import MotionLimits
from graspfill.errors import (
    ConnectionLost,
    EmergencyStop,
    HardwareError,
    InputError,
    ProtectiveStop,
    SafetyViolation,
)
from graspfill.frames import make_transform, pose_to_transform, rot_x, rot_z, transform_to_pose
from graspfill.hardware.limits import SpeedProfile, profile_limits
from graspfill.hardware.tool import ROBOTIQ_2F85
from graspfill.hardware.ur import URRobot
from graspfill.hil.rtde_standin import Controller, stand_in

TIP = ROBOTIQ_2F85.T_flange_tcp


def make_robot(c: Controller | None = None, **kwargs: object) -> tuple[Controller, URRobot]:
    c, control, receive = stand_in(c)
    kwargs.setdefault("keep_alive", False)
    robot = URRobot(
        "192.168.1.10",
        control_factory=lambda host: control,
        receive_factory=lambda host: receive,
        poll_interval=0.002,
        **kwargs,  # type: ignore[arg-type]
    )
    return c, robot


def names(c: Controller, which: str = "control") -> list[str]:
    return [n for i, n, _ in c.calls if i == which]


def nearby(robot: URRobot, dz: float = -0.005) -> np.ndarray:
    T = robot.tool_pose()
    T[2, 3] += dz
    return T


def test_connect_sets_the_fingertip_tcp_the_empty_payload_and_the_watchdog() -> None:
    c, _ = make_robot(watchdog_hz=25.0)
    assert c.tcp_offset == [0.0, 0.0, 0.163, 0.0, 0.0, 0.0]
    assert c.payload_mass == pytest.approx(ROBOTIQ_2F85.mass_kg) and c.payload_cog == list(ROBOTIQ_2F85.cog)
    assert c.watchdog_hz == 25.0
    assert names(c).index("setTcp") < names(c).index("setPayload") < names(c).index("setWatchdog")


def test_poses_are_the_flange_while_the_controller_sees_the_fingertips() -> None:
    c, robot = make_robot()
    T_flange = make_transform(rot_x(np.pi) @ rot_z(0.3), [0.25, 0.05, 0.30])
    c.tcp = list(transform_to_pose(T_flange @ TIP))
    np.testing.assert_allclose(robot.tool_pose(), T_flange, atol=1e-9)
    target = T_flange.copy()
    target[:3, 3] += [0.004, 0.0, -0.003]
    robot.move_linear(target, 0.25, 1.2)
    (checked,) = [a[0] for i, n, a in c.calls if n == "isPoseWithinSafetyLimits"]
    np.testing.assert_allclose(pose_to_transform(checked), target @ TIP, atol=1e-9)  # the fingertips, checked
    np.testing.assert_allclose(robot.tool_pose(), target, atol=1e-6)


def test_move_linear_clamps_checks_and_ends_by_the_documented_progress_word() -> None:
    c, robot = make_robot(limits=MotionLimits(max_tcp_speed=0.05, max_tcp_acceleration=1.2))
    c.calls.clear()
    robot.move_linear(nearby(robot), speed=1.0, acceleration=0.5)
    ((pose, speed, acc, asynchronous),) = [a for _, n, a in c.calls if n == "moveL"]
    assert (speed, acc, asynchronous) == (0.05, 0.5, True)
    calls = names(c)
    assert calls.index("isConnected") < calls.index("isPoseWithinSafetyLimits") < calls.index("moveL")
    assert "getAsyncOperationProgressEx" in calls and "getAsyncOperationProgress" not in calls
    assert "getTimestamp" in names(c, "receive") and not c.running
    np.testing.assert_allclose(c.tcp, pose, atol=1e-9)


def test_a_straight_path_is_one_moveL_with_blends_inside_and_a_stop_at_the_end() -> None:
    c, robot = make_robot(limits=MotionLimits(max_tcp_speed=0.25, max_tcp_acceleration=1.2))
    mid, end = nearby(robot, -0.004), nearby(robot, -0.006)
    c.calls.clear()
    robot.move_linear_path([mid, end], [0.5, 0.05], 1.0)
    ((path, asynchronous),) = [a for _, n, a in c.calls if n == "moveL"]
    assert asynchronous and len(path) == 2 and names(c).count("isPoseWithinSafetyLimits") == 2
    assert path[0][6:] == [0.25, 1.0, pytest.approx(0.0008)]  # clamped; blend within 0.4 of the 2 mm segment
    assert path[1][6:] == [0.05, 1.0, 0.0]
    np.testing.assert_allclose(robot.tool_pose(), end, atol=1e-6)
    with pytest.raises(InputError, match="one speed per target"):
        robot.move_linear_path([mid, end], [0.1], 1.0)


def test_a_pose_outside_the_controllers_limits_is_refused_before_motion() -> None:
    c, robot = make_robot()
    far = make_transform(rot_x(np.pi), [0.9, 0.0, 0.3])
    with pytest.raises(SafetyViolation, match="outside its safety limits"):
        robot.move_linear(far, 0.1, 0.5)
    assert not robot.is_reachable(far)
    with pytest.raises(SafetyViolation, match="positive"):
        robot.move_linear(far, 0.0, 0.5)
    assert "moveL" not in names(c) and "moveJ" not in names(c)


def test_payload_is_set_for_a_held_cartridge_and_back_at_release() -> None:
    c, robot = make_robot()
    held = robot.set_payload_for(0.200)
    assert c.payload_mass == pytest.approx(ROBOTIQ_2F85.mass_kg + 0.200) == held.mass_kg
    expected_z = (ROBOTIQ_2F85.mass_kg * ROBOTIQ_2F85.cog[2] + 0.200 * 0.163) / (ROBOTIQ_2F85.mass_kg + 0.2)
    assert c.payload_cog == pytest.approx([0.0, 0.0, expected_z])  # the cartridge pulls the centre out
    robot.set_payload_for(0.0)
    assert c.payload_mass == pytest.approx(ROBOTIQ_2F85.mass_kg) and robot.payload is not None
    n = len(c.calls)
    with pytest.raises(SafetyViolation, match=r"exceeds the arm's 3\.0 kg"):
        robot.set_payload_for(2.5)
    assert "setPayload" not in [name for _, name, _ in c.calls[n:]]


def test_a_protective_stop_mid_move_is_its_own_outcome_and_is_never_unlocked_here() -> None:
    c, robot = make_robot()
    start, target = robot.tool_pose(), nearby(robot, -0.02)
    c.protective_stop_at = 0.5
    with pytest.raises(ProtectiveStop, match="teach pendant") as info:
        robot.move_linear(target, 0.1, 0.5)
    assert info.value.outcome == "protective_stop"
    z = robot.tool_pose()[2, 3]
    assert target[2, 3] + 0.002 < z < start[2, 3] - 0.002  # stopped part way
    n = len(c.calls)
    with pytest.raises(ProtectiveStop):  # nothing moves until a person unlocks it
        robot.move_joints(np.zeros(6), 1.0, 1.0)
    assert "moveJ" not in [name for _, name, _ in c.calls[n:]]
    with pytest.raises(HardwareError, match="does not unlock it remotely"):
        robot.reset_protective_stop()
    assert c.safety_mode == 3
    c.unlock()  # the person at the pendant
    robot.move_linear(target, 0.1, 0.5)
    np.testing.assert_allclose(robot.tool_pose(), target, atol=1e-6)


def test_an_emergency_stop_mid_move_is_its_own_outcome() -> None:
    c, robot = make_robot()
    threading.Timer(0.05, c.trigger_emergency_stop).start()
    with pytest.raises(EmergencyStop, match="emergency-stopped") as info:
        robot.move_linear(nearby(robot, -0.03), 0.05, 0.5)
    assert info.value.outcome == "emergency_stop"


def test_a_lost_connection_mid_move_and_stale_state_are_their_own_outcome() -> None:
    c, robot = make_robot()
    threading.Timer(0.05, c.drop_connection).start()
    with pytest.raises(ConnectionLost) as info:
        robot.move_linear(nearby(robot, -0.03), 0.05, 0.5)
    assert info.value.outcome == "connection_lost"

    c, robot = make_robot()
    c.frozen_stamp = c.timestamp()  # connected, but the state no longer updates
    n = len(c.calls)
    with pytest.raises(ConnectionLost, match="stale"):
        robot.move_linear(nearby(robot), 0.05, 0.5)
    assert "moveL" not in [name for _, name, _ in c.calls[n:]]


def test_at_a_ten_percent_slider_every_move_finishes_and_a_stuck_move_still_times_out() -> None:
    c, robot = make_robot(move_timeout=0.05)
    c.slider = 0.1
    t0 = time.monotonic()
    robot.move_linear(nearby(robot, -0.005), 0.25, 1.2)  # nominal 0.13 s, budget 0.2 s of arm time
    robot.move_joints(np.asarray(c.q) + 0.01, 1.0, 2.0)  # nominal 0.14 s
    assert time.monotonic() - t0 > 2.0  # took ten times as long, and was not cut off
    assert not c.running
    c.slider, c.stall = 1.0, True
    with pytest.raises(HardwareError, match="did not finish"):
        robot.move_linear(nearby(robot), 0.25, 1.2)
    assert "stopL" in names(c)


def test_a_move_slowed_past_its_budget_finishes_while_the_arm_still_moves(monkeypatch: pytest.MonkeyPatch) -> None:
    c, robot = make_robot(move_timeout=0.05)
    c.speed_scaling = 0.25  # the controller slows the path (its joints' limits) and, here, does not say so
    monkeypatch.setattr(robot._receive, "getSpeedScalingCombined", lambda: 1.0)
    target = nearby(robot, -0.03)
    robot.move_linear(target, 0.25, 1.2)  # nominal 0.21 s, budget 0.3 s of arm time; the arm takes ~0.8 s
    assert not c.running
    assert np.abs(robot.tool_pose()[:3, 3] - target[:3, 3]).max() < 1e-4


def test_commissioning_profile_is_a_tenth_of_the_scenario() -> None:
    scenario = MotionLimits(max_tcp_speed=0.8, max_tcp_acceleration=3.5, max_joint_acceleration=12.0)
    slow = profile_limits(scenario)
    assert slow.max_tcp_speed == pytest.approx(0.08) and slow.max_tcp_acceleration == pytest.approx(0.35)
    assert slow.max_joint_speed == pytest.approx(0.314) and slow.approach_speed == pytest.approx(0.005)
    assert profile_limits(scenario, SpeedProfile.SCENARIO) == scenario
    c, robot = make_robot(limits=slow)
    robot.move_linear(nearby(robot), 0.8, 3.5)
    ((_, speed, acc, _),) = [a for _, n, a in c.calls if n == "moveL"]
    assert (speed, acc) == (pytest.approx(0.08), pytest.approx(0.35))


def test_dry_run_checks_everything_and_sends_no_motion() -> None:
    c, robot = make_robot(dry_run=True)
    robot.move_linear(nearby(robot), 0.1, 0.5)
    robot.move_joints(np.zeros(6), 1.0, 1.0)
    assert [kind for kind, _ in robot.dry_run_moves] == ["linear", "joints"]
    assert not {"moveL", "moveJ"} & set(names(c)) and "isPoseWithinSafetyLimits" in names(c)


def test_the_watchdog_is_kept_alive_between_moves_and_its_absence_stops_the_script() -> None:
    c, robot = make_robot(watchdog_hz=5.0, keep_alive=True)
    time.sleep(0.5)
    robot.move_linear(nearby(robot), 0.1, 0.5)  # the script is still running
    robot.close()
    assert names(c).count("kickWatchdog") >= 4 and names(c)[-2:] == ["stopScript", "disconnect"]
    c, robot = make_robot(watchdog_hz=50.0, keep_alive=False)
    time.sleep(0.06)  # no kick for three periods
    with pytest.raises(ConnectionLost, match="control script is not running"):
        robot.move_linear(nearby(robot), 0.1, 0.5)


def test_the_real_ur_rtde_reports_an_unreachable_controller_in_one_line() -> None:
    pytest.importorskip("rtde_receive", reason="ur_rtde does not load here (scripts/setup.sh installs it)")
    with pytest.raises(HardwareError, match=r"UR controller at 127\.0\.0\.1 is unreachable") as info:
        URRobot("127.0.0.1")  # nothing listens on the RTDE port here
    assert "\n" not in str(info.value)


def test_missing_ur_rtde_is_one_line_with_the_install_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "rtde_receive", None)  # as if it were not installed
    with pytest.raises(HardwareError) as info:
        URRobot("192.168.1.10")
    message = str(info.value)
    assert "ur_rtde is not installed" in message and "pip install 'graspfill[hardware]'" in message
    assert "\n" not in message
