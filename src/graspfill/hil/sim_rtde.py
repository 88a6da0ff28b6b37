"""An RTDE controller whose arm is the MuJoCo UR3 of a simulated cell: `rtde_standin`'s semantics (asynchronous
moves and their status word, speed slider, stops that end the control script, watchdog, payload, TCP offset,
timestamp, disconnects) with the simulated arm executing the moves and answering the kinematics.

- The world runs on the wall clock (times `time_scale`): each interface call first lets the physics catch up
  in 10 ms control ticks (at most `max_catch_up` seconds at once; a longer pause is time nobody looked), so
  the fingers (`sim_fingers`) and a released cartridge move on while the arm stands, as in a real cell.
- moveL plans a straight line of the TCP (the active `setTcp` offset) on the simulated arm, moveJ a joint move;
  a move the arm cannot follow (no IK along the path) is refused: moveL/moveJ return False, as ur_rtde's do.
  The planned trajectory is then played at the arm's speed fraction (slider times speed scaling).
- A protective stop of the simulated arm (contact force, joint deviation, joint limit) is ur_rtde's safety
  mode PROTECTIVE_STOP and ends the control script; only `unlock()` (the person at the pendant) clears it.
- Kinematics as the UR controller offers them: `getInverseKinematics` (nearest `qnear`),
  `getInverseKinematicsHasSolution`, `getForwardKinematics`; `isPoseWithinSafetyLimits` holds where the
  pose has an IK solution within the joint limits (the cell has no safety planes).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspfill.errors import UnreachableError
from graspfill.frames import Matrix4, invert, pose_to_transform, transform_to_pose
from graspfill.hil.rtde_standin import Controller, MoveRefused
from graspfill.sim.robot import SimRobot
from graspfill.sim.trajectory import CONTROL_DT, JointTrajectory, interp_rotation, rot_error

TURN_STEP = math.radians(5.0)
"""A turning moveL is planned through TCP points this far apart in angle, so the TCP (not the flange) runs
straight, as a UR's does."""
IN_POSITION = 2e-4
"""rad: a finished trajectory is over once every joint is this close to its target (or 0.3 s have passed)."""


@dataclass
class PlayedMotion:
    """A planned joint trajectory being played: `elapsed` is arm time (world time times the speed fraction)."""

    times: NDArray[np.float64]
    q: NDArray[np.float64]
    elapsed: float = 0.0

    @classmethod
    def of(cls, q0: NDArray[np.float64], traj: JointTrajectory) -> PlayedMotion:
        return cls(np.concatenate([[0.0], traj.times]), np.vstack([q0, traj.q]))

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def reference(self, t: float) -> NDArray[np.float64]:
        return np.array([np.interp(t, self.times, self.q[:, j]) for j in range(6)])


class CommandLog(list):  # type: ignore[type-arg]
    """`Controller.calls` without the reads and kicks a run makes at 100 Hz: what was commanded stays."""

    POLLS = frozenset(
        {"getActualTCPPose", "getActualQ", "getTimestamp", "isConnected", "kickWatchdog", "getSafetyMode",
         "getRobotMode", "isProtectiveStopped", "isEmergencyStopped", "getAsyncOperationProgressEx",
         "getSpeedScalingCombined", "getTargetSpeedFraction", "getSpeedScaling", "getPayload", "getPayloadCog"}
    )  # fmt: skip

    def append(self, call: tuple[str, str, tuple[object, ...]]) -> None:
        if call[1] not in self.POLLS:
            super().append(call)


class SimArmController(Controller):
    """One UR controller with the simulated arm of `robot` behind it. `on_tick` callbacks run after every
    control tick (the gripper's registers follow the fingers there)."""

    def __init__(
        self,
        robot: SimRobot,
        *,
        time_scale: float = 1.0,
        max_catch_up: float = 0.25,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.robot, self.stepper = robot, robot.stepper
        self.time_scale, self.max_catch_up = time_scale, max_catch_up
        self.on_tick: list[Callable[[], None]] = []
        self._owed = 0.0
        self._since_end = 0.0
        super().__init__(clock=clock)
        self.calls = CommandLog()

    # ----- time -----
    def timestamp(self) -> float:
        """The controller's clock is the world's: on a loaded machine the physics runs slower than the wall clock
        (at most `max_catch_up` of owed time per call), and a real controller's clock is the one its motion runs on."""
        if self.frozen_stamp is not None:
            return self.frozen_stamp
        return math.floor(self.stepper.time / self.period) * self.period

    def run_for(self, dt: float) -> None:
        self._owed = min(self._owed + dt * self.time_scale, self.max_catch_up)
        while self._owed >= CONTROL_DT:
            self._owed -= CONTROL_DT
            self._tick()

    def _tick(self) -> None:
        m = self.motion
        playing = isinstance(m, PlayedMotion) and self.running and not self.stall
        if playing:
            assert isinstance(m, PlayedMotion)
            m.elapsed += CONTROL_DT * self.slider * self.speed_scaling
            q_prev = self.stepper.q_ref
            q_ref = m.reference(m.elapsed)
            ok = self.stepper.tick(q_ref, (q_ref - q_prev) / CONTROL_DT)
        else:
            ok = self.stepper.tick()
        if not ok and self.safety_mode == 1:
            self.trigger_protective_stop()  # the simulated arm stopped itself: the UR's protective stop
        elif playing:
            assert isinstance(m, PlayedMotion)
            if self.protective_stop_at is not None and m.elapsed >= self.protective_stop_at * m.duration:
                self.protective_stop_at = None
                self.stepper.protective_stop("protective stop triggered by the test")
                self.trigger_protective_stop()
            elif m.elapsed >= m.duration:
                self._since_end += CONTROL_DT
                settled = np.abs(self.stepper.q() - m.q[-1]).max() < IN_POSITION
                if settled or self._since_end >= 0.3:
                    self._finish()
        for callback in self.on_tick:
            callback()

    def _finish(self) -> None:
        m = self.motion
        if isinstance(m, PlayedMotion) and m.elapsed < m.duration:  # stopped short (stopL, a stop): hold here
            self.stepper.q_ref, self.stepper.v_ref = self.stepper.q(), np.zeros(6)
        self._since_end = 0.0
        super()._finish()

    def unlock(self) -> None:
        with self.lock:
            self.stepper.stop_reason = None
            self.stepper.q_ref = self.stepper.q()
            super().unlock()

    # ----- the arm -----
    def _T_flange_tcp(self, tcp_offset: Sequence[float] | None = None) -> Matrix4:
        return pose_to_transform(self.tcp_offset if tcp_offset is None else list(tcp_offset))

    def _flange(self, pose: Sequence[float]) -> Matrix4:
        return pose_to_transform(list(pose)) @ invert(self._T_flange_tcp())

    def actual_q(self) -> list[float]:
        return [float(x) for x in self.stepper.q()]

    def actual_tcp(self) -> list[float]:
        return [float(x) for x in transform_to_pose(self.robot.tool_pose() @ self._T_flange_tcp())]

    def start_linear(self, targets: list[tuple[list[float], float, float]]) -> None:
        flange, speeds = [], []
        T_tcp = self.robot.tool_pose() @ self._T_flange_tcp()
        for pose, v, _a in targets:
            T1 = pose_to_transform(list(pose))
            for T in _tcp_line(T_tcp, T1):
                flange.append(T @ invert(self._T_flange_tcp()))
                speeds.append(v)
            T_tcp = T1
        acceleration = min(a for _p, _v, a in targets)
        q0 = self.stepper.q_ref.copy()
        try:
            if len(flange) == 1:  # as the simulated cell plans a single straight move
                traj = self.robot.plan_linear(flange[0], speeds[0], acceleration)
            else:
                traj = self.robot.plan_linear_path(flange, speeds, acceleration)
        except UnreachableError as exc:
            raise MoveRefused(str(exc)) from None
        self.begin(PlayedMotion.of(q0, traj))  # type: ignore[arg-type]

    def start_joints(self, q: list[float], speed: float, acceleration: float) -> None:
        q0 = self.stepper.q_ref.copy()
        try:
            traj = self.robot.plan_joints(np.asarray(q, dtype=float), speed, acceleration)
        except UnreachableError as exc:
            raise MoveRefused(str(exc)) from None
        self.begin(PlayedMotion.of(q0, traj))  # type: ignore[arg-type]

    def within_reach(self, pose: Sequence[float]) -> bool:
        return self.has_ik_solution(pose, None)

    def joints_within_limits(self, q: Sequence[float]) -> bool:
        lo, hi = self.robot.arm.joint_range[:, 0], self.robot.arm.joint_range[:, 1]
        joints = np.asarray(q, dtype=float)
        return bool(joints.shape == (6,) and np.all((joints >= lo) & (joints <= hi)))

    def has_ik_solution(self, pose: Sequence[float], qnear: Sequence[float] | None) -> bool:
        return self.inverse_kinematics(pose, qnear) is not None

    def inverse_kinematics(self, pose: Sequence[float], qnear: Sequence[float] | None) -> list[float] | None:
        with self.lock:
            seed = self.stepper.q() if not qnear else np.asarray(qnear, dtype=float)
            q = self.robot.inverse_kinematics(self._flange(pose), seed)
        return None if q is None else [float(x) for x in q]

    def forward_kinematics(self, q: Sequence[float], tcp_offset: Sequence[float] | None) -> list[float] | None:
        with self.lock:
            T = self.robot.forward_kinematics(np.asarray(q, dtype=float)) @ self._T_flange_tcp(tcp_offset)
        return [float(x) for x in transform_to_pose(T)]


def _tcp_line(T0: Matrix4, T1: Matrix4) -> list[Matrix4]:
    """Points of the straight TCP move from T0 to T1, close enough in angle that straight flange moves between
    them keep the TCP on the line; T1 alone when the orientation does not change."""
    angle = float(np.linalg.norm(rot_error(T1[:3, :3], T0[:3, :3])))
    n = max(1, math.ceil(angle / TURN_STEP))
    points = []
    for k in range(1, n + 1):
        u = k / n
        T = np.eye(4)
        T[:3, :3] = interp_rotation(T0[:3, :3], T1[:3, :3], u)
        T[:3, 3] = T0[:3, 3] + u * (T1[:3, 3] - T0[:3, 3])
        points.append(T)
    return points
