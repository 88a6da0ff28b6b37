"""URRobot against a recording fake of the ur_rtde interfaces: the exact command sequence, caps, safety refusals,
protective stops, the watchdog, and the one-line error when ur_rtde is missing."""

from __future__ import annotations

import time

import numpy as np
import pytest

from graspfill.config import MotionLimits
from graspfill.errors import HardwareError, InputError, SafetyViolation, UnreachableError
from graspfill.frames import make_transform, pose_to_transform, rot_x, rot_z, transform_to_pose
from graspfill.hardware.ur import FLANGE_TCP, URRobot


class FakeArm:
    """Shared state of the fake controller and a log of every call as (interface, method, args)."""

    def __init__(self) -> None:
        self.log: list[tuple[str, str, tuple]] = []
        self.tcp = [0.3, -0.1, 0.4, np.pi, 0.0, 0.0]
        self.q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
        self.safety_mode = 1
        self.robot_mode = 7
        self.protective = False
        self.safe_poses = True
        self.ik = True
        self.polls_per_move = 2
        self.stop_after_polls: int | None = None  # protective stop during the move, after this many polls
        self._progress: list[int] = []
        self._target: tuple[str, list[float]] | None = None

    def record(self, iface: str, name: str, args: tuple) -> None:
        self.log.append((iface, name, args))

    def calls(self, iface: str, skip: tuple[str, ...] = ()) -> list[str]:
        return [name for i, name, _ in self.log if i == iface and name not in skip]

    def args(self, name: str) -> list[tuple]:
        return [a for _, n, a in self.log if n == name]


class FakeControl:
    def __init__(self, arm: FakeArm) -> None:
        self.arm = arm

    def _r(self, name: str, *args: object) -> None:
        self.arm.record("control", name, args)

    def setTcp(self, tcp: list[float]) -> bool:
        self._r("setTcp", list(tcp))
        return True

    def setWatchdog(self, hz: float) -> bool:
        self._r("setWatchdog", hz)
        return True

    def kickWatchdog(self) -> bool:
        self._r("kickWatchdog")
        return True

    def isPoseWithinSafetyLimits(self, pose: list[float]) -> bool:
        self._r("isPoseWithinSafetyLimits", list(pose))
        return self.arm.safe_poses

    def isJointsWithinSafetyLimits(self, q: list[float]) -> bool:
        self._r("isJointsWithinSafetyLimits", list(q))
        return self.arm.safe_poses

    def getInverseKinematicsHasSolution(self, pose: list[float]) -> bool:
        self._r("getInverseKinematicsHasSolution", list(pose))
        return self.arm.ik

    def moveL(self, pose: list, speed: object = None, acc: float | None = None, asynchronous: bool = False) -> bool:
        if acc is None:  # ur_rtde's other overload: moveL(path, asynchronous), [x y z rx ry rz v a blend] each
            path, asynchronous = [list(p) for p in pose], bool(speed)
            self._r("moveL", path, asynchronous)
            pose = path[-1][:6]
        else:
            self._r("moveL", list(pose), speed, acc, asynchronous)
        self.arm._target = ("tcp", list(pose))
        self.arm._progress = list(range(self.arm.polls_per_move))
        return True

    def moveJ(self, q: list[float], speed: float, acc: float, asynchronous: bool) -> bool:
        self._r("moveJ", list(q), speed, acc, asynchronous)
        self.arm._target = ("q", list(q))
        self.arm._progress = list(range(self.arm.polls_per_move))
        return True

    def getAsyncOperationProgress(self) -> int:
        self._r("getAsyncOperationProgress")
        arm = self.arm
        if arm.stop_after_polls is not None:
            arm.stop_after_polls -= 1
            if arm.stop_after_polls < 0:
                arm.protective, arm.safety_mode = True, 3
        if arm._progress:
            return arm._progress.pop(0)
        if arm._target is not None:
            kind, value = arm._target
            setattr(arm, kind, value)
            arm._target = None
        return -1

    def stopL(self, acc: float) -> bool:
        self._r("stopL", acc)
        self.arm._target, self.arm._progress = None, []
        return True

    def stopJ(self, acc: float) -> bool:
        self._r("stopJ", acc)
        return True

    def stopScript(self) -> None:
        self._r("stopScript")

    def disconnect(self) -> None:
        self._r("disconnect")


class FakeReceive:
    def __init__(self, arm: FakeArm) -> None:
        self.arm = arm

    def getActualTCPPose(self) -> list[float]:
        self.arm.record("receive", "getActualTCPPose", ())
        return list(self.arm.tcp)

    def getActualQ(self) -> list[float]:
        self.arm.record("receive", "getActualQ", ())
        return list(self.arm.q)

    def isProtectiveStopped(self) -> bool:
        self.arm.record("receive", "isProtectiveStopped", ())
        return self.arm.protective

    def isEmergencyStopped(self) -> bool:
        self.arm.record("receive", "isEmergencyStopped", ())
        return False

    def getSafetyMode(self) -> int:
        self.arm.record("receive", "getSafetyMode", ())
        return self.arm.safety_mode

    def getRobotMode(self) -> int:
        self.arm.record("receive", "getRobotMode", ())
        return self.arm.robot_mode

    def disconnect(self) -> None:
        self.arm.record("receive", "disconnect", ())


def make_robot(arm: FakeArm, **kwargs: object) -> URRobot:
    hosts: list[str] = []

    def control(host: str) -> FakeControl:
        hosts.append(host)
        return FakeControl(arm)

    robot = URRobot(
        "192.168.1.10",
        control_factory=control,
        receive_factory=lambda host: FakeReceive(arm),
        poll_interval=0.0,
        keep_alive=False,
        **kwargs,  # type: ignore[arg-type]
    )
    assert hosts == ["192.168.1.10"]
    return robot


KICK_AND_POLL = ["kickWatchdog", "getAsyncOperationProgress"]


def test_connects_on_the_flange_with_the_watchdog() -> None:
    arm = FakeArm()
    make_robot(arm, watchdog_hz=25.0)
    assert arm.calls("control") == ["setTcp", "setWatchdog"]
    assert arm.args("setTcp") == [(FLANGE_TCP,)] and arm.args("setWatchdog") == [(25.0,)]


def test_tool_pose_converts_ur_axis_angle_to_T_base_tool() -> None:
    arm = FakeArm()
    robot = make_robot(arm)
    arm.tcp = [0.1, 0.2, 0.3, 0.0, 0.0, np.pi / 2]
    T = robot.tool_pose()
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3])
    arm.tcp = [0.0, 0.0, 0.5, np.pi, 0.0, 0.0]  # flange pointing down
    np.testing.assert_allclose(robot.tool_pose()[:3, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(robot.joint_positions(), arm.q)


def test_move_linear_sends_the_clamped_command_and_follows_it() -> None:
    arm = FakeArm()
    robot = make_robot(arm, limits=MotionLimits(max_tcp_speed=0.25, max_tcp_acceleration=1.2))
    target = make_transform(rot_x(np.pi) @ rot_z(0.3), [0.25, 0.05, 0.3])
    arm.log.clear()
    robot.move_linear(target, speed=1.0, acceleration=0.5)
    assert arm.calls("control") == [
        "isPoseWithinSafetyLimits",
        "getInverseKinematicsHasSolution",
        "moveL",
        *KICK_AND_POLL * 3,  # running, running, done
    ]
    ((pose, speed, acc, asynchronous),) = arm.args("moveL")
    np.testing.assert_allclose(pose, transform_to_pose(target), atol=1e-12)
    assert (speed, acc, asynchronous) == (0.25, 0.5, True)  # speed clamped to the cap, acceleration kept
    np.testing.assert_allclose(pose_to_transform(arm.tcp), target, atol=1e-12)
    # the safety state is read before the move and on every poll
    assert arm.calls("receive").count("getSafetyMode") == 1 + 3


def test_a_straight_path_is_one_moveL_with_blends_inside_and_a_stop_at_the_end() -> None:
    arm = FakeArm()
    robot = make_robot(arm, limits=MotionLimits(max_tcp_speed=0.25, max_tcp_acceleration=1.2))
    start = robot.tool_pose()
    mid, end = start.copy(), start.copy()
    mid[2, 3] -= 0.10
    end[2, 3] -= 0.13
    arm.log.clear()
    robot.move_linear_path([mid, end], [0.5, 0.05], 1.0)
    calls = arm.calls("control")
    assert calls.count("isPoseWithinSafetyLimits") == 2 and calls.count("moveL") == 1  # both checked, one command
    assert calls.index("moveL") > max(i for i, c in enumerate(calls) if c == "isPoseWithinSafetyLimits")
    ((path, asynchronous),) = arm.args("moveL")
    assert asynchronous and len(path) == 2
    np.testing.assert_allclose(path[0][:6], transform_to_pose(mid), atol=1e-12)
    assert path[0][6:] == [0.25, 1.0, pytest.approx(0.005)]  # speed clamped; a blend through the inner point
    assert path[1][6:] == [0.05, 1.0, 0.0]  # and none at the end, where the arm stops
    np.testing.assert_allclose(pose_to_transform(arm.tcp), end, atol=1e-12)
    with pytest.raises(InputError, match="one speed per target"):
        robot.move_linear_path([mid, end], [0.1], 1.0)
    arm.safe_poses = False
    arm.log.clear()
    with pytest.raises(SafetyViolation):
        robot.move_linear_path([mid, end], [0.1, 0.1], 1.0)
    assert "moveL" not in arm.calls("control")


def test_pose_outside_safety_limits_or_ik_is_refused_before_motion() -> None:
    arm = FakeArm()
    robot = make_robot(arm)
    target = make_transform(rot_x(np.pi), [0.9, 0.0, 0.3])
    arm.safe_poses = False
    with pytest.raises(SafetyViolation, match="outside its safety limits"):
        robot.move_linear(target, 0.1, 0.5)
    assert not robot.is_reachable(target)
    arm.safe_poses, arm.ik = True, False
    with pytest.raises(UnreachableError, match="inverse-kinematics"):
        robot.move_linear(target, 0.1, 0.5)
    with pytest.raises(SafetyViolation, match="outside its safety limits"):
        arm.safe_poses = False
        robot.move_joints(np.zeros(6), 1.0, 1.0)
    with pytest.raises(SafetyViolation, match="positive"):
        robot.move_linear(target, 0.0, 0.5)
    assert "moveL" not in arm.calls("control") and "moveJ" not in arm.calls("control")


def test_protective_stop_during_a_move_stops_the_arm_and_the_cycle() -> None:
    arm = FakeArm()
    robot = make_robot(arm)
    arm.polls_per_move = 10
    arm.stop_after_polls = 1
    with pytest.raises(HardwareError, match="protective-stopped"):
        robot.move_linear(make_transform(rot_x(np.pi), [0.2, 0.0, 0.3]), 0.1, 0.5)
    assert arm.calls("control")[-1] == "stopL"
    assert robot.is_protective_stopped()
    n = len(arm.log)
    with pytest.raises(HardwareError, match="protective-stopped"):  # nothing moves until it is cleared
        robot.move_joints(np.zeros(6), 1.0, 1.0)
    assert "moveJ" not in [name for _, name, _ in arm.log[n:]]


@pytest.mark.parametrize(
    ("safety_mode", "robot_mode", "words"),
    [(7, 7, "ROBOT_EMERGENCY_STOP"), (5, 7, "SAFEGUARD_STOP"), (1, 3, "POWER_OFF")],
)
def test_bad_safety_or_robot_mode_is_refused(safety_mode: int, robot_mode: int, words: str) -> None:
    arm = FakeArm()
    robot = make_robot(arm)
    arm.safety_mode, arm.robot_mode = safety_mode, robot_mode
    with pytest.raises(HardwareError, match=words):
        robot.move_joints(np.zeros(6), 1.0, 1.0)


def test_move_joints_caps_and_dry_run() -> None:
    arm = FakeArm()
    robot = make_robot(arm, limits=MotionLimits(max_joint_speed=1.0, max_joint_acceleration=2.0))
    q = [0.1, -1.4, 1.4, -1.5, -1.57, 0.2]
    robot.move_joints(q, speed=3.0, acceleration=9.0)
    ((sent, speed, acc, _),) = arm.args("moveJ")
    assert sent == q and (speed, acc) == (1.0, 2.0)
    robot.stop()
    assert arm.args("stopJ") == [(2.0,)]

    dry = make_robot(FakeArm(), dry_run=True)
    dry.move_linear(make_transform(rot_x(np.pi), [0.2, 0.0, 0.3]), 0.1, 0.5)
    dry.move_joints(q, 1.0, 1.0)
    assert [kind for kind, _ in dry.dry_run_moves] == ["linear", "joints"]
    assert all(name not in ("moveL", "moveJ") for _, name, _ in dry._control.arm.log)


def test_watchdog_is_kept_alive_between_moves_and_close_stops_the_script() -> None:
    arm = FakeArm()
    robot = URRobot(
        "ur", control_factory=lambda h: FakeControl(arm), receive_factory=lambda h: FakeReceive(arm), watchdog_hz=50.0
    )
    time.sleep(0.1)
    robot.close()
    kicks = arm.calls("control").count("kickWatchdog")
    assert kicks >= 4  # 100 Hz kicking for 0.1 s
    assert arm.calls("control")[-2:] == ["stopScript", "disconnect"]
    time.sleep(0.05)
    assert arm.calls("control").count("kickWatchdog") == kicks  # the kicker stopped with close()


def test_missing_ur_rtde_is_one_line_with_the_install_hint() -> None:
    with pytest.raises(HardwareError) as info:
        URRobot("192.168.1.10")
    message = str(info.value)
    assert "ur_rtde is not installed" in message and "pip install 'graspfill[hardware]'" in message
    assert "\n" not in message


def test_protective_stop_is_never_unlocked_remotely() -> None:
    from graspfill.errors import HardwareError
    from graspfill.hardware.ur import URRobot

    robot = URRobot.__new__(URRobot)
    robot.host = "192.0.2.1"
    with pytest.raises(HardwareError, match="teach pendant"):
        robot.reset_protective_stop()
