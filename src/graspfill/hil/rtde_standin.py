"""A stand-in for ur_rtde's `RTDEControlInterface` and `RTDEReceiveInterface` with the semantics the UR backend
relies on, so that `graspfill.hardware.ur.URRobot` runs against it unchanged.

- Asynchronous moves run in (wall-clock) time on a trapezoid, at the commanded speed times the pendant's speed
  slider (`slider`); `getAsyncOperationProgressEx()` returns the status word ur_rtde documents: a running bit
  and an operation id that changes with each new asynchronous operation. `asynchronous=False` blocks.
- Safety: a protective stop (`protective_stop_at`: at that fraction of the next move, or `trigger_*` at once)
  or an emergency stop halts the arm and ends the control script: control calls then raise RuntimeError, as
  ur_rtde's do, while the receive interface keeps reporting the modes. Nothing here unlocks a stop but
  `unlock()`, which stands for the person at the pendant.
- The watchdog: no kick for longer than 1 / the set frequency stops the arm and the script.
- Payload, TCP offset, speed slider, timestamp (advances every RTDE period while connected) and disconnects:
  `drop_connection()` freezes the receive state, as a real network drop does, and fails control calls.

The arm here has no kinematics: moveL moves the TCP pose (straight line, rotation interpolated), moveJ the
joints, each leaving the other as it was; reach and safety limits are a sphere of `reach` around the base. The
arm is a handful of `Controller` methods (`actual_tcp`, `start_linear`, `inverse_kinematics`, ...) so that a
controller with a real arm behind it (`sim_rtde.SimArmController`, the MuJoCo UR3) replaces just those.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from graspfill.frames import pose_to_transform, transform_to_pose
from graspfill.motion import trapezoid_duration

SCRIPT_GONE = "RTDE control script is not running!"


class MoveRefused(Exception):
    """The controller cannot plan a move (no IK along the path): moveL/moveJ return False, as ur_rtde's do."""


def trapezoid_fraction(length: float, speed: float, acceleration: float, t: float) -> float:
    """Fraction of `length` covered `t` seconds into a rest-to-rest trapezoidal profile."""
    total = trapezoid_duration(length, speed, acceleration)
    if length <= 0 or t >= total:
        return 1.0
    v_peak = min(speed, math.sqrt(length * acceleration))
    t_acc = v_peak / acceleration
    if t < t_acc:
        d = 0.5 * acceleration * t * t
    elif t < total - t_acc:
        d = 0.5 * v_peak * t_acc + v_peak * (t - t_acc)
    else:
        d = length - 0.5 * acceleration * (total - t) ** 2
    return float(min(max(d / length, 0.0), 1.0))


class AsyncStatus:
    """ur_rtde's AsyncOperationStatus: bit 15 running, bits 0-14 progress, 16-23 change count, 24-30 id."""

    def __init__(self, value: int) -> None:
        self._value = value

    def value(self) -> int:
        return self._value

    def isAsyncOperationRunning(self) -> bool:
        return bool(self._value & 0x8000)

    def operationId(self) -> int:
        return (self._value >> 24) & 0x7F

    def changeCount(self) -> int:
        return (self._value >> 16) & 0xFF

    def progress(self) -> int:
        return self._value & 0x7FFF if self.isAsyncOperationRunning() else -1


@dataclass
class Segment:
    kind: str  # "tcp" or "q"
    start: np.ndarray
    end: np.ndarray
    length: float
    speed: float
    acceleration: float

    @property
    def duration(self) -> float:
        return trapezoid_duration(self.length, self.speed, self.acceleration)


@dataclass
class Motion:
    segments: list[Segment]
    elapsed: float = 0.0
    """Seconds of arm time (wall time scaled by the slider)."""

    @property
    def duration(self) -> float:
        return sum(s.duration for s in self.segments)


@dataclass
class Controller:
    """The state both interfaces share: one UR controller. Every call is logged in `calls`."""

    tcp: list[float] = field(default_factory=lambda: [0.25, -0.10, 0.30, math.pi, 0.0, 0.0])
    q: list[float] = field(default_factory=lambda: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    reach: float = 0.5
    period: float = 0.002
    clock: Callable[[], float] = time.monotonic
    slider: float = 1.0
    """The pendant's speed slider (getTargetSpeedFraction)."""
    speed_scaling: float = 1.0
    safety_mode: int = 1
    robot_mode: int = 7
    protective_stop_at: float | None = None
    """A protective stop when the next move has covered this fraction of its duration."""
    stall: bool = False
    """Moves start but never progress (a stuck arm)."""
    calls: list[tuple[str, str, tuple]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.lock = threading.RLock()
        self.t0 = self._t = self.clock()
        self.connected = True
        self.script_running = True
        self.payload_mass, self.payload_cog = 0.0, [0.0, 0.0, 0.0]
        self.tcp_offset = [0.0] * 6
        self.watchdog_hz = 0.0
        self.last_kick = self._t
        self.op_id, self.change_count, self.running = 0, 0, False
        self.motion: Motion | None = None
        self.frozen_stamp: float | None = None
        self.stop_reason: str | None = None

    # ----- time -----
    def advance(self) -> None:
        now = self.clock()  # when the call came: waiting for the lock is no lateness of the caller's
        with self.lock:
            dt, self._t = max(now - self._t, 0.0), max(now, self._t)
            if self.watchdog_hz > 0 and self.script_running and now - self.last_kick > 1.0 / self.watchdog_hz:
                self._halt("watchdog")
                self.script_running = False
            started = self.clock()
            self.run_for(dt)
            # A real controller steps in real time; this one's own stepping (physics, on a loaded machine slower
            # than the wall clock) holds up the client's next kick and is no lateness of the client's.
            self.last_kick += self.clock() - started

    def run_for(self, dt: float) -> None:
        """Let `dt` seconds of wall time pass for the arm (under the lock)."""
        if self.motion is None or not self.running or self.stall:
            return
        m = self.motion
        m.elapsed += dt * self.slider * self.speed_scaling
        if self.protective_stop_at is not None and m.elapsed >= self.protective_stop_at * m.duration:
            self._place(m)
            self.protective_stop_at = None
            self.trigger_protective_stop()
            return
        self._place(m)
        if m.elapsed >= m.duration:
            self._finish()

    def _place(self, m: Motion) -> None:
        t = m.elapsed
        for seg in m.segments:
            u = trapezoid_fraction(seg.length, seg.speed, seg.acceleration, t)
            self._set(seg, u)
            t -= seg.duration
            if t < 0:
                return

    def _set(self, seg: Segment, u: float) -> None:
        if seg.kind == "q":
            self.q = list(seg.start + u * (seg.end - seg.start))
            return
        T0, T1 = pose_to_transform(seg.start), pose_to_transform(seg.end)
        R = _slerp(T0[:3, :3], T1[:3, :3], u)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, T0[:3, 3] + u * (T1[:3, 3] - T0[:3, 3])
        self.tcp = [float(x) for x in transform_to_pose(T)]

    def _finish(self) -> None:
        self.running, self.motion = False, None
        self.change_count += 1

    def _halt(self, reason: str) -> None:
        if self.running:
            self._finish()
        self.stop_reason = reason

    # ----- events (the world, the pendant, the network) -----
    def trigger_protective_stop(self) -> None:
        with self.lock:
            self._halt("protective stop")
            self.safety_mode, self.script_running = 3, False

    def trigger_emergency_stop(self) -> None:
        with self.lock:
            self._halt("emergency stop")
            self.safety_mode, self.script_running = 7, False

    def unlock(self) -> None:
        """What a person does at the pendant after finding the cause (and restarting the program)."""
        with self.lock:
            self.safety_mode, self.script_running, self.stop_reason = 1, True, None

    def drop_connection(self) -> None:
        with self.lock:
            self.frozen_stamp = self.timestamp()
            self.connected = False

    def timestamp(self) -> float:
        if self.frozen_stamp is not None:
            return self.frozen_stamp
        return math.floor((self.clock() - self.t0) / self.period) * self.period

    def status_word(self) -> int:
        word = (self.op_id & 0x7F) << 24 | (self.change_count & 0xFF) << 16
        if self.running and self.motion is not None:
            frac = min(self.motion.elapsed / max(self.motion.duration, 1e-9), 1.0)
            word |= 0x8000 | int(frac * 1000)
        return word

    def start(self, segments: list[Segment]) -> None:
        self.begin(Motion(segments))

    def begin(self, motion: Motion) -> None:
        """A new asynchronous operation: a new operation id, running until `motion` has covered its duration."""
        self.op_id = (self.op_id + 1) & 0x7F
        self.change_count += 1
        self.motion, self.running = motion, True
        self._t = self.clock()

    # ----- the arm (what a subclass with kinematics replaces) -----
    def actual_tcp(self) -> list[float]:
        return list(self.tcp)

    def actual_q(self) -> list[float]:
        return list(self.q)

    def start_linear(self, targets: list[tuple[list[float], float, float]]) -> None:
        """Start straight TCP moves through `targets` ((pose, speed, acceleration) each)."""
        segments, start = [], np.asarray(self.tcp, dtype=float)
        for target, v, a in targets:
            end = np.asarray(target, dtype=float)
            T0, T1 = pose_to_transform(start), pose_to_transform(end)
            angle = float(np.arccos(np.clip((np.trace(T0[:3, :3].T @ T1[:3, :3]) - 1) / 2, -1.0, 1.0)))
            length = max(float(np.linalg.norm(end[:3] - start[:3])), 0.1 * angle)
            segments.append(Segment("tcp", start, end, length, v, a))
            start = end
        self.start(segments)

    def start_joints(self, q: list[float], speed: float, acceleration: float) -> None:
        start, end = np.asarray(self.q, dtype=float), np.asarray(q, dtype=float)
        length = float(np.max(np.abs(end - start)))
        self.start([Segment("q", start, end, length, float(speed), float(acceleration))])

    def within_reach(self, pose: Sequence[float]) -> bool:
        return float(np.linalg.norm(np.asarray(pose[:3], dtype=float))) <= self.reach

    def joints_within_limits(self, q: Sequence[float]) -> bool:
        return bool(np.all(np.abs(np.asarray(q)) <= 2 * math.pi))

    def has_ik_solution(self, pose: Sequence[float], qnear: Sequence[float] | None) -> bool:
        return self.within_reach(pose)

    def inverse_kinematics(self, pose: Sequence[float], qnear: Sequence[float] | None) -> list[float] | None:
        """Joint angles for a TCP pose, nearest `qnear`. This arm has no kinematics: within reach, it answers
        the seed (or the joints where it stands), which any path check follows without a jump."""
        if not self.within_reach(pose):
            return None
        return [float(x) for x in (qnear if qnear else self.q)]

    def forward_kinematics(self, q: Sequence[float], tcp_offset: Sequence[float] | None) -> list[float] | None:
        return None


def _slerp(R0: np.ndarray, R1: np.ndarray, u: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation, Slerp

    return Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R0, R1])))(u).as_matrix()


class _Interface:
    which = ""

    def __init__(self, controller: Controller) -> None:
        self.c = controller

    def _log(self, name: str, *args: object) -> None:
        self.c.calls.append((self.which, name, args))


class RtdeControlStandIn(_Interface):
    """`rtde_control.RTDEControlInterface`, the calls URRobot makes."""

    which = "control"

    def _live(self, name: str, *args: object) -> Controller:
        self._log(name, *args)
        c = self.c
        c.advance()
        if not c.connected:
            raise RuntimeError(f"{name}: RTDE connection lost")
        if not c.script_running:
            raise RuntimeError(SCRIPT_GONE)
        return c

    def isConnected(self) -> bool:
        self._log("isConnected")
        return self.c.connected

    def isProgramRunning(self) -> bool:
        return self.c.connected and self.c.script_running

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        c = self._live("setWatchdog", min_frequency)
        c.watchdog_hz, c.last_kick = float(min_frequency), c.clock()
        return True

    def kickWatchdog(self) -> bool:
        c = self._live("kickWatchdog")
        c.last_kick = c.clock()
        return True

    def setTcp(self, tcp_offset: list[float]) -> bool:
        self._live("setTcp", list(tcp_offset)).tcp_offset = [float(x) for x in tcp_offset]
        return True

    def getTCPOffset(self) -> list[float]:
        return list(self._live("getTCPOffset").tcp_offset)

    def setPayload(self, mass: float, cog: list[float]) -> bool:
        c = self._live("setPayload", mass, list(cog))
        c.payload_mass, c.payload_cog = float(mass), [float(x) for x in cog]
        return True

    def isPoseWithinSafetyLimits(self, pose: list[float]) -> bool:
        return self._live("isPoseWithinSafetyLimits", list(pose)).within_reach(pose)

    def isJointsWithinSafetyLimits(self, q: list[float]) -> bool:
        return self._live("isJointsWithinSafetyLimits", list(q)).joints_within_limits(q)

    def getInverseKinematicsHasSolution(
        self, pose: list[float], qnear: list[float] | None = None, max_position_error: float = 1e-10,
        max_orientation_error: float = 1e-10,
    ) -> bool:  # fmt: skip
        return self._live("getInverseKinematicsHasSolution", list(pose)).has_ik_solution(pose, qnear or None)

    def getInverseKinematics(
        self, pose: list[float], qnear: list[float] | None = None, max_position_error: float = 1e-10,
        max_orientation_error: float = 1e-10,
    ) -> list[float]:  # fmt: skip
        """Joint angles for a TCP pose (the active TCP offset), nearest `qnear` (default: the actual joints). As
        URScript's get_inverse_kin, no solution is a script error: ask getInverseKinematicsHasSolution first."""
        c = self._live("getInverseKinematics", list(pose), list(qnear or []))
        q = c.inverse_kinematics(pose, qnear or None)
        if q is None:
            raise RuntimeError(f"getInverseKinematics: no solution for {list(pose)}")
        return q

    def getForwardKinematics(self, q: list[float] | None = None, tcp_offset: list[float] | None = None) -> list[float]:
        """The TCP pose at joints `q` (default: the actual joints) with `tcp_offset` (default: the active one)."""
        c = self._live("getForwardKinematics", list(q or []), list(tcp_offset or []))
        pose = c.forward_kinematics(q or c.actual_q(), tcp_offset or None)
        if pose is None:
            raise RuntimeError("getForwardKinematics: this controller has no kinematics")
        return pose

    def moveL(
        self, pose: list, speed: object = 0.25, acceleration: float | None = 1.2, asynchronous: bool = False
    ) -> bool:
        if pose and isinstance(pose[0], Sequence):  # moveL(path, asynchronous): [x y z rx ry rz v a blend] each
            path = [list(map(float, p)) for p in pose]
            asynchronous = bool(speed)
            c = self._live("moveL", path, asynchronous)
            targets = [(p[:6], p[6], p[7]) for p in path]
        else:
            c = self._live("moveL", list(pose), speed, acceleration, asynchronous)
            targets = [(list(map(float, pose)), float(speed), float(acceleration))]  # type: ignore[arg-type]
        if c.running:
            return False  # one asynchronous operation at a time
        return self._run(c, lambda: c.start_linear(targets), asynchronous)

    def moveJ(self, q: list[float], speed: float = 1.05, acceleration: float = 1.4, asynchronous: bool = False) -> bool:
        c = self._live("moveJ", list(q), speed, acceleration, asynchronous)
        if c.running:
            return False
        return self._run(
            c, lambda: c.start_joints(list(map(float, q)), float(speed), float(acceleration)), asynchronous
        )

    def _run(self, c: Controller, begin: Callable[[], None], asynchronous: bool) -> bool:
        with c.lock:
            try:
                begin()
            except MoveRefused:
                return False
        if asynchronous:
            return True
        while c.running:
            time.sleep(0.002)
            c.advance()
        return c.stop_reason is None

    def _stop(self, name: str, a: float) -> None:
        c = self._live(name, a)
        with c.lock:
            if c.running:
                c._finish()

    def stopL(self, a: float = 10.0, asynchronous: bool = False) -> None:
        self._stop("stopL", a)

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        self._stop("stopJ", a)

    def getAsyncOperationProgressEx(self) -> AsyncStatus:
        return AsyncStatus(self._live("getAsyncOperationProgressEx").status_word())

    def getAsyncOperationProgress(self) -> int:
        return AsyncStatus(self._live("getAsyncOperationProgress").status_word()).progress()

    def triggerProtectiveStop(self) -> bool:
        self._live("triggerProtectiveStop")
        self.c.trigger_protective_stop()
        return True

    def stopScript(self) -> None:
        self._log("stopScript")
        self.c.script_running = False

    def disconnect(self) -> None:
        self._log("disconnect")


class RtdeReceiveStandIn(_Interface):
    """`rtde_receive.RTDEReceiveInterface`: after a dropped connection it returns the last values it had."""

    which = "receive"

    def _read(self, name: str) -> Controller:
        self._log(name)
        if self.c.connected:
            self.c.advance()
        return self.c

    def isConnected(self) -> bool:
        self._log("isConnected")
        return self.c.connected

    def getActualTCPPose(self) -> list[float]:
        return self._read("getActualTCPPose").actual_tcp()

    def getActualQ(self) -> list[float]:
        return self._read("getActualQ").actual_q()

    def getTimestamp(self) -> float:
        return self._read("getTimestamp").timestamp()

    def isProtectiveStopped(self) -> bool:
        return self._read("isProtectiveStopped").safety_mode == 3

    def isEmergencyStopped(self) -> bool:
        return self._read("isEmergencyStopped").safety_mode in (6, 7)

    def getSafetyMode(self) -> int:
        return self._read("getSafetyMode").safety_mode

    def getRobotMode(self) -> int:
        return self._read("getRobotMode").robot_mode

    def getTargetSpeedFraction(self) -> float:
        return self._read("getTargetSpeedFraction").slider

    def getSpeedScaling(self) -> float:
        return self._read("getSpeedScaling").speed_scaling

    def getSpeedScalingCombined(self) -> float:
        c = self._read("getSpeedScalingCombined")
        return c.slider * c.speed_scaling

    def getPayload(self) -> float:
        return self._read("getPayload").payload_mass

    def getPayloadCog(self) -> list[float]:
        return list(self._read("getPayloadCog").payload_cog)

    def disconnect(self) -> None:
        self._log("disconnect")


def stand_in(controller: Controller | None = None) -> tuple[Controller, RtdeControlStandIn, RtdeReceiveStandIn]:
    """A controller and its two interfaces."""
    c = controller or Controller()
    return c, RtdeControlStandIn(c), RtdeReceiveStandIn(c)
