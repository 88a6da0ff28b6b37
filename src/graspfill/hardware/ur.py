"""Universal Robots arm (UR3 in the paper) as a `graspfill.interfaces.Robot`, over ur_rtde.

- Poses are the flange (`tool0`): the constructor sets the controller's TCP offset to zero, so
  `getActualTCPPose()` is `T_base_tool` and the camera calibration (`T_tool_camera`) stays meaningful.
- Every move is checked first: speed and acceleration are clamped to `MotionLimits`, and a target the controller
  reports outside its safety limits (or without an inverse-kinematics solution) is refused before any motion.
- Moves run asynchronously so that this process keeps watching while the arm moves: it kicks the RTDE watchdog
  (the control script stops the arm if this process hangs), and polls the safety mode; a protective stop, an
  emergency stop or a fault stops the arm and raises HardwareError, which ends the charging cycle.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from graspfill.config import MotionLimits
from graspfill.errors import HardwareError, InputError, SafetyViolation, UnreachableError
from graspfill.frames import Matrix4, check_transform, pose_to_transform, transform_to_pose
from graspfill.hardware._extra import require

log = logging.getLogger(__name__)

InterfaceFactory = Callable[[str], Any]
"""Builds an ur_rtde interface for a host (tests pass recording fakes)."""

SAFETY_MODES = {
    1: "NORMAL",
    2: "REDUCED",
    3: "PROTECTIVE_STOP",
    4: "RECOVERY",
    5: "SAFEGUARD_STOP",
    6: "SYSTEM_EMERGENCY_STOP",
    7: "ROBOT_EMERGENCY_STOP",
    8: "VIOLATION",
    9: "FAULT",
    10: "VALIDATE_JOINT_ID",
    11: "UNDEFINED_SAFETY_MODE",
    12: "AUTOMATIC_MODE_SAFEGUARD_STOP",
    13: "SYSTEM_THREE_POSITION_ENABLING_STOP",
}
SAFE_MODES = {1, 2}
ROBOT_MODE_RUNNING = 7
ROBOT_MODES = {
    -1: "NO_CONTROLLER",
    0: "DISCONNECTED",
    1: "CONFIRM_SAFETY",
    2: "BOOTING",
    3: "POWER_OFF",
    4: "POWER_ON",
    5: "IDLE",
    6: "BACKDRIVE",
    7: "RUNNING",
    8: "UPDATING_FIRMWARE",
}
FLANGE_TCP = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]


def _connect(module: str, cls: str, what: str) -> InterfaceFactory:
    def factory(host: str) -> Any:
        mod = require(module, "ur_rtde")
        try:
            return getattr(mod, cls)(host)
        except RuntimeError as exc:  # ur_rtde raises RuntimeError when the controller does not answer
            raise HardwareError(
                f"UR controller at {host} is unreachable for the {what} interface ({exc}); check the IP, the "
                "network cable and that the robot is in remote control mode"
            ) from None

    return factory


default_control_factory = _connect("rtde_control", "RTDEControlInterface", "RTDE control")
default_receive_factory = _connect("rtde_receive", "RTDEReceiveInterface", "RTDE receive")


class URRobot:
    """A UR arm over ur_rtde. Implements `graspfill.interfaces.Robot` (poses are `T_base_tool` of the flange).

    Arguments:
    - `host`: controller IP address.
    - `limits`: speed and acceleration caps (moves asking for more are clamped, with a warning).
    - `control_factory` / `receive_factory`: build the ur_rtde interfaces from the host (defaults: the real
      `RTDEControlInterface` / `RTDEReceiveInterface`; a missing ur_rtde is a HardwareError with the install hint).
    - `watchdog_hz`: minimum rate at which this process must kick the RTDE watchdog (0 disables it). If this
      process hangs or the network drops for longer, the control script stops the arm.
    - `keep_alive`: kick the watchdog from a background thread between moves too (perception between moves takes
      longer than one watchdog period); moves always kick it from their polling loop.
    - `poll_interval`: seconds between safety polls while a move runs.
    - `move_timeout`: extra seconds beyond the nominal duration of a move before it counts as stuck.
    - `dry_run`: check every move (limits, safety, IK) but send nothing; used until `--execute` is given.
    """

    def __init__(
        self,
        host: str,
        limits: MotionLimits | None = None,
        *,
        control_factory: InterfaceFactory | None = None,
        receive_factory: InterfaceFactory | None = None,
        watchdog_hz: float = 10.0,
        poll_interval: float = 0.01,
        move_timeout: float = 5.0,
        dry_run: bool = False,
        keep_alive: bool = True,
    ) -> None:
        self.host = host
        self.limits = limits or MotionLimits()
        self.poll_interval = poll_interval
        self.move_timeout = move_timeout
        self.dry_run = dry_run
        self.watchdog_hz = watchdog_hz
        self._receive = (receive_factory or default_receive_factory)(host)
        self._control = (control_factory or default_control_factory)(host)
        self._created = time.monotonic()
        self._last_motion = "linear"
        self.dry_run_moves: list[tuple[str, NDArray[np.float64]]] = []
        self._lock = threading.RLock()  # the ur_rtde interfaces are not documented as thread-safe
        self._closed = threading.Event()
        self.check_safety()
        self._ctl("setTcp", FLANGE_TCP)  # poses mean T_base_tool of the flange, not of a tool tip
        self._kicker: threading.Thread | None = None
        if watchdog_hz > 0:
            self._ctl("setWatchdog", watchdog_hz)
            if keep_alive:
                self._kicker = threading.Thread(target=self._keep_alive, name="ur-watchdog", daemon=True)
                self._kicker.start()

    def _ctl(self, name: str, *args: Any) -> Any:
        with self._lock:
            return getattr(self._control, name)(*args)

    def _rcv(self, name: str, *args: Any) -> Any:
        with self._lock:
            return getattr(self._receive, name)(*args)

    def _keep_alive(self) -> None:
        while not self._closed.wait(0.5 / self.watchdog_hz):
            try:
                self._ctl("kickWatchdog")
            except Exception:  # a lost connection shows up in the next command, with a clear error
                log.exception("watchdog kick failed")
                return

    # ----- state -----
    def tool_pose(self) -> Matrix4:
        return pose_to_transform(self._rcv("getActualTCPPose"))

    def joint_positions(self) -> NDArray[np.float64]:
        return np.asarray(self._rcv("getActualQ"), dtype=float)

    def is_protective_stopped(self) -> bool:
        return bool(self._rcv("isProtectiveStopped"))

    @property
    def protective_stop_reason(self) -> str | None:
        """The controller's safety mode while stopped (ur_rtde's getSafetyMode: 3 protective, 7 emergency...)."""
        if not self.is_protective_stopped():
            return None
        return f"UR safety mode {self._rcv('getSafetyMode')}"

    def reset_protective_stop(self) -> None:
        """Refused on purpose: a real protective stop has a cause a person must see before the arm moves again."""
        raise HardwareError(
            f"UR at {self.host}: unlock the protective stop on the teach pendant after finding its cause; "
            "graspfill does not unlock it remotely"
        )

    def elapsed(self) -> float:
        return time.monotonic() - self._created

    def check_safety(self) -> None:
        """Raise HardwareError unless the arm is running in a normal or reduced safety mode."""
        if self._rcv("isProtectiveStopped"):
            raise HardwareError(
                f"UR at {self.host} is protective-stopped: find the cause, then unlock it on the teach pendant"
            )
        if hasattr(self._receive, "isEmergencyStopped") and self._rcv("isEmergencyStopped"):
            raise HardwareError(f"UR at {self.host} is emergency-stopped: release the e-stop and restart the arm")
        mode = int(self._rcv("getSafetyMode"))
        if mode not in SAFE_MODES:
            raise HardwareError(
                f"UR at {self.host} is in safety mode {SAFETY_MODES.get(mode, mode)}: clear it on the teach pendant"
            )
        robot_mode = int(self._rcv("getRobotMode"))
        if robot_mode != ROBOT_MODE_RUNNING:
            raise HardwareError(
                f"UR at {self.host} is not running (robot mode {ROBOT_MODES.get(robot_mode, robot_mode)}): "
                "power it on and release the brakes"
            )

    # ----- checks -----
    def is_reachable(self, T_base_tool: Matrix4) -> bool:
        pose = list(transform_to_pose(check_transform(T_base_tool, "T_base_tool")))
        if not self._ctl("isPoseWithinSafetyLimits", pose):
            return False
        return self._has_ik(pose)

    def _has_ik(self, pose: list[float]) -> bool:
        """The controller's IK check where this ur_rtde version has it (>= 1.5), else trust the safety check."""
        if not hasattr(self._control, "getInverseKinematicsHasSolution"):
            return True
        return bool(self._ctl("getInverseKinematicsHasSolution", pose))

    def _cap(self, value: float, cap: float, what: str) -> float:
        if not np.isfinite(value) or value <= 0:
            raise SafetyViolation(f"{what} must be a positive number, got {value}")
        if value > cap:
            log.warning("%s %.3g clamped to the limit %.3g", what, value, cap)
            return cap
        return float(value)

    # ----- motion -----
    def move_linear(self, T_base_tool: Matrix4, speed: float, acceleration: float) -> None:
        """Straight-line move of the flange to `T_base_tool`; refuses (before any motion) a pose outside the
        controller's safety limits or without an IK solution."""
        T = check_transform(T_base_tool, "T_base_tool")
        v = self._cap(speed, self.limits.max_tcp_speed, "TCP speed (m/s)")
        a = self._cap(acceleration, self.limits.max_tcp_acceleration, "TCP acceleration (m/s^2)")
        self.check_safety()
        pose = self._checked_pose(T)
        if self.dry_run:
            self.dry_run_moves.append(("linear", np.asarray(pose)))
            return
        distance = float(np.linalg.norm(T[:3, 3] - self.tool_pose()[:3, 3]))
        self._last_motion = "linear"
        if not self._ctl("moveL", pose, v, a, True):
            raise HardwareError(f"UR at {self.host} rejected moveL to {np.round(pose, 4).tolist()}")
        self._follow(distance / v + 2 * v / a, "moveL")

    def _checked_pose(self, T: Matrix4) -> list[float]:
        """The controller's pose vector for `T` once it says the pose is within its safety limits and reachable."""
        pose = [float(x) for x in transform_to_pose(T)]
        if not self._ctl("isPoseWithinSafetyLimits", pose):
            raise SafetyViolation(
                f"UR at {self.host} reports pose {np.round(pose, 4).tolist()} outside its safety limits; not moving"
            )
        if not self._has_ik(pose):
            raise UnreachableError(f"no inverse-kinematics solution for pose {np.round(pose, 4).tolist()}")
        return pose

    def move_linear_path(self, targets: list[Matrix4], speeds: list[float], acceleration: float) -> None:
        """Straight moves to each target in turn, each at most at its own speed, without stopping between them:
        one moveL path whose inner waypoints blend (the controller keeps the speed through them; the planner
        sends only targets along one line, where a blend leaves the path as it is). Every pose is checked
        before anything moves."""
        if not targets or len(targets) != len(speeds):
            raise InputError(f"a path needs one speed per target, got {len(targets)} targets, {len(speeds)} speeds")
        Ts = [check_transform(T, "T_base_tool") for T in targets]
        vs = [self._cap(v, self.limits.max_tcp_speed, "TCP speed (m/s)") for v in speeds]
        a = self._cap(acceleration, self.limits.max_tcp_acceleration, "TCP acceleration (m/s^2)")
        self.check_safety()
        poses = [self._checked_pose(T) for T in Ts]
        if self.dry_run:
            self.dry_run_moves += [("linear", np.asarray(pose)) for pose in poses]
            return
        points = [self.tool_pose()[:3, 3], *(T[:3, 3] for T in Ts)]
        lengths = [float(np.linalg.norm(b - a_)) for a_, b in itertools.pairwise(points)]
        # A blend must stay within half of each neighbouring segment (UR refuses overlapping blends).
        blends = [min(0.005, 0.4 * min(lengths[k], lengths[k + 1])) for k in range(len(Ts) - 1)] + [0.0]
        path = [[*pose, v, a, r] for pose, v, r in zip(poses, vs, blends, strict=True)]
        self._last_motion = "linear"
        if not self._ctl("moveL", path, True):
            raise HardwareError(f"UR at {self.host} rejected a moveL path of {len(path)} waypoints")
        self._follow(sum(d / v for d, v in zip(lengths, vs, strict=True)) + 2 * max(vs) / a, "moveL path")

    def move_joints(self, q: ArrayLike, speed: float, acceleration: float) -> None:
        """Joint-space move; speed (rad/s) and acceleration (rad/s^2) of the leading joint."""
        target = np.asarray(q, dtype=float).reshape(-1)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            raise SafetyViolation(f"a UR joint target needs 6 finite angles, got {target.tolist()}")
        v = self._cap(speed, self.limits.max_joint_speed, "joint speed (rad/s)")
        a = self._cap(acceleration, self.limits.max_joint_acceleration, "joint acceleration (rad/s^2)")
        joints = [float(x) for x in target]
        self.check_safety()
        if not self._ctl("isJointsWithinSafetyLimits", joints):
            raise SafetyViolation(
                f"UR at {self.host} reports joints {np.round(joints, 4).tolist()} outside its safety limits"
            )
        if self.dry_run:
            self.dry_run_moves.append(("joints", target))
            return
        travel = float(np.max(np.abs(target - self.joint_positions())))
        self._last_motion = "joints"
        if not self._ctl("moveJ", joints, v, a, True):
            raise HardwareError(f"UR at {self.host} rejected moveJ to {np.round(joints, 4).tolist()}")
        self._follow(travel / v + 2 * v / a, "moveJ")

    def _follow(self, nominal_s: float, what: str) -> None:
        """Wait for an asynchronous move while kicking the watchdog and watching the safety state."""
        deadline = time.monotonic() + nominal_s + self.move_timeout
        while True:
            if self.watchdog_hz > 0:
                self._ctl("kickWatchdog")
            try:
                self.check_safety()
            except HardwareError:
                self._stop_quietly()
                raise
            if self._ctl("getAsyncOperationProgress") < 0:  # -1: no async operation running any more
                return
            if time.monotonic() > deadline:
                self.stop()
                raise HardwareError(f"{what} on UR at {self.host} did not finish within {nominal_s:.1f} s + margin")
            time.sleep(self.poll_interval)

    def _stop_quietly(self) -> None:
        try:
            self.stop()
        except Exception:  # the controller may already have stopped the arm; the safety error matters more
            log.exception("stop after a safety event failed")

    def stop(self) -> None:
        """Decelerate the arm to rest (at the acceleration cap of the last kind of motion)."""
        if self._last_motion == "joints":
            self._ctl("stopJ", self.limits.max_joint_acceleration)
        else:
            self._ctl("stopL", self.limits.max_tcp_acceleration * 2)

    def close(self) -> None:
        """Stop the control script and drop both RTDE connections."""
        self._closed.set()
        if self._kicker is not None:
            self._kicker.join(timeout=2.0)
        self._ctl("stopScript")
        self._ctl("disconnect")
        self._rcv("disconnect")

    def __enter__(self) -> URRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
