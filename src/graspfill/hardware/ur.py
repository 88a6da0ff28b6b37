"""Universal Robots arm (UR3 in the paper) as a `graspfill.interfaces.Robot`, over ur_rtde.

- Poses in and out are the flange (`T_base_tool`, as everywhere in graspfill). The controller's TCP is set to
  the fingertip centre (`hardware/tool.py`) so that its own checks see the point that meets the world; this
  class converts between the two (`T_base_tcp = T_base_tool @ T_flange_tcp`). The payload is set for the empty
  gripper on connect; `set_payload_for(kg)` changes it at a grasp and a release.
- Every move is checked first: speed and acceleration are clamped to `limits` (a conservative profile by
  default, `hardware/limits.py`); the connection and the freshness of the controller's state are checked; a
  target outside the controller's safety limits or without an inverse-kinematics solution is refused.
- Moves run asynchronously so that this process keeps watching: it kicks the RTDE watchdog, reads the safety
  state and the move's progress. Its timeout runs on the arm's clock: scaled by the pendant's speed slider, so
  a move at 10 % is given ten times as long. A protective stop, an emergency stop and a lost connection each
  stop the cycle with their own exception; none is ever unlocked remotely.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from graspfill import ur3
from graspfill.config import MotionLimits
from graspfill.errors import ConnectionLost, HardwareError, InputError, SafetyViolation, UnreachableError
from graspfill.frames import Matrix4, check_transform, invert, pose_to_transform, transform_to_pose
from graspfill.hardware import ur_path, ur_state
from graspfill.hardware._extra import require
from graspfill.hardware.tool import ROBOTIQ_2F85, Payload, Tool
from graspfill.motion import trapezoid_duration

if TYPE_CHECKING:
    from graspfill.interfaces import CollisionModel

log = logging.getLogger(__name__)

InterfaceFactory = Callable[[str], Any]
"""Builds an ur_rtde interface for a host (tests pass the RTDE stand-in)."""

SAFETY_MODES = ur_state.SAFETY_MODES


@dataclass(frozen=True)
class ArmLimits:
    """What the task controller reads of an arm by attribute (`robot.arm.joint_range`, control.abilities): the
    joint ranges it keeps clear of, as the arm's safety configuration has them."""

    joint_range: NDArray[np.float64]


SAME_CONFIGURATION = 0.1
"""rad: the controller's IK seeded at a nominal solution and this close to it is the same configuration."""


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


STILL_RAD = 1e-4
STILL_FOR_S = 0.5
"""A move past its time budget is stuck once neither a joint (rad) nor the TCP (m, rad) has moved `STILL_RAD`
for this long (arm time)..."""
SLOWED_CAP = 4.0
"""...and in any case at this many times its budget."""


class URRobot:
    """A UR arm over ur_rtde. Implements `graspfill.interfaces.Robot` (poses are `T_base_tool` of the flange).

    Arguments:
    - `host`: controller IP address.
    - `limits`: speed and acceleration caps (moves asking for more are clamped); build them with
      `hardware.limits.profile_limits` (10 % of the scenario's for commissioning).
    - `tool`: the gripper on the flange (payload, centre of gravity, fingertip TCP).
    - `control_factory` / `receive_factory`: build the ur_rtde interfaces from the host.
    - `watchdog_hz`: minimum rate at which this process must kick the RTDE watchdog (0 disables it).
    - `keep_alive`: kick the watchdog from a background thread between moves too.
    - `poll_interval`: seconds between safety polls while a move runs.
    - `move_timeout`: seconds of arm time beyond 1.2 x the nominal duration before a move counts as stuck, once
      its joints have stood still for `STILL_FOR_S` (a move the controller slows still moves) or at the latest
      at `SLOWED_CAP` times that budget. Arm time is the controller's clock times the speed fraction.
    - `min_speed_fraction`: below this slider setting the arm's clock is taken to run at it (a slider at 0 %
      is a pause; the move then times out after nominal / this).
    - `stale_after`: seconds the controller's timestamp may stand still before the state counts as stale.
    - `dry_run`: check every move (limits, connection, safety, IK) but send nothing; moves go to `dry_run_moves`.
    - `joint_range`: (6, 2) rad, the joint ranges of the arm's safety configuration (default: the UR3's), for
      the IK branches and the controller's joint-limit margins.
    - `check_paths`: follow each straight move with the controller's IK first and refuse one that passes a
      singularity (`ur_path`), as the simulated arm does.
    - `collision_model`: a model of the arm and the cell (`graspfill.sim.planning.CellModel`) that the
      controller plans against; the UR controller itself knows its safety planes, not the face or the platform.
    """

    def __init__(
        self,
        host: str,
        limits: MotionLimits | None = None,
        *,
        tool: Tool = ROBOTIQ_2F85,
        control_factory: InterfaceFactory | None = None,
        receive_factory: InterfaceFactory | None = None,
        watchdog_hz: float = 10.0,
        poll_interval: float = 0.01,
        move_timeout: float = 2.0,
        min_speed_fraction: float = 0.05,
        stale_after: float = 0.1,
        dry_run: bool = False,
        keep_alive: bool = True,
        check_paths: bool = True,
        joint_range: ArrayLike = ur3.UR3_JOINT_RANGE,
        collision_model: CollisionModel | None = None,
    ) -> None:
        self.host = host
        self.limits = limits or MotionLimits()
        self.tool = tool
        self.poll_interval = poll_interval
        self.move_timeout = move_timeout
        self.min_speed_fraction = min_speed_fraction
        self.dry_run = dry_run
        self.check_paths = check_paths
        self.arm = ArmLimits(np.asarray(joint_range, dtype=float).reshape(6, 2))
        self.watchdog_hz = watchdog_hz
        self._receive = (receive_factory or default_receive_factory)(host)
        self._control = (control_factory or default_control_factory)(host)
        self._fresh = ur_state.Freshness(host, stale_after)
        self._T_tcp_flange = invert(tool.T_flange_tcp)
        self._created = time.monotonic()
        self._last_motion = "linear"
        self._clamped: set[str] = set()
        self.dry_run_moves: list[tuple[str, NDArray[np.float64]]] = []
        self.payload: Payload | None = None
        """The payload last sent to the controller."""
        self._lock = threading.RLock()  # the ur_rtde interfaces are not documented as thread-safe
        self._closed = threading.Event()
        if collision_model is not None:
            # The controller plans against it (`RobotAbilities.of` finds `collision_free`); without one it plans
            # with the controller-side checks alone.
            self.collision_free = collision_model.collision_free
            self.joint_path_clear = collision_model.joint_path_clear
        self.check_ready()
        self._ctl("setTcp", tool.tcp_pose)
        self.set_payload_for(0.0)
        self._kicker: threading.Thread | None = None
        if watchdog_hz > 0:
            self._ctl("setWatchdog", watchdog_hz)
            if keep_alive:
                self._kicker = threading.Thread(target=self._keep_alive, name="ur-watchdog", daemon=True)
                self._kicker.start()

    def _call(self, iface: Any, which: str, name: str, *args: Any) -> Any:
        with self._lock:
            try:
                return getattr(iface, name)(*args)
            except RuntimeError as exc:  # ur_rtde: the script or the socket is gone
                raise ConnectionLost(f"UR at {self.host}: RTDE {which} call {name} failed ({exc})") from None

    def _ctl(self, name: str, *args: Any) -> Any:
        return self._call(self._control, "control", name, *args)

    def _rcv(self, name: str, *args: Any) -> Any:
        return self._call(self._receive, "receive", name, *args)

    def _keep_alive(self) -> None:
        while not self._closed.wait(0.5 / self.watchdog_hz):
            try:
                self._ctl("kickWatchdog")
            except Exception:  # a lost connection shows up in the next command, with a clear error
                log.exception("watchdog kick failed")
                return

    # ----- state -----
    def tool_pose(self) -> Matrix4:
        """`T_base_tool` of the flange, from the controller's TCP pose."""
        return pose_to_transform(self._rcv("getActualTCPPose")) @ self._T_tcp_flange

    def joint_positions(self) -> NDArray[np.float64]:
        return np.asarray(self._rcv("getActualQ"), dtype=float)

    def is_protective_stopped(self) -> bool:
        return bool(self._rcv("isProtectiveStopped"))

    @property
    def protective_stop_reason(self) -> str | None:
        """The controller's safety mode while stopped."""
        if not self.is_protective_stopped():
            return None
        mode = int(self._rcv("getSafetyMode"))
        return f"UR safety mode {SAFETY_MODES.get(mode, mode)}"

    def safety_mode(self) -> str:
        """The controller's safety mode by name (NORMAL, REDUCED, PROTECTIVE_STOP, ...), as the run log records it."""
        mode = int(self._rcv("getSafetyMode"))
        return str(SAFETY_MODES.get(mode, mode))

    def reset_protective_stop(self) -> None:
        """Refused on purpose: a real protective stop has a cause a person must see before the arm moves again."""
        raise HardwareError(
            f"UR at {self.host}: unlock the protective stop on the teach pendant after finding its cause; "
            "graspfill does not unlock it remotely"
        )

    def elapsed(self) -> float:
        return time.monotonic() - self._created

    def check_safety(self) -> None:
        """ProtectiveStop, EmergencyStop or HardwareError unless the arm runs in a normal or reduced mode."""
        with self._lock:
            try:
                ur_state.raise_if_stopped(self._receive, self.host)
            except RuntimeError as exc:
                raise ConnectionLost(f"UR at {self.host}: reading the safety state failed ({exc})") from None

    def check_ready(self) -> None:
        """Before a motion: connected, the controller's state fresh, and the arm in a safe running mode."""
        with self._lock:
            try:
                self._fresh.check(self._control, self._receive)
            except RuntimeError as exc:
                raise ConnectionLost(f"UR at {self.host}: reading the connection state failed ({exc})") from None
        self.check_safety()

    def speed_fraction(self) -> float:
        """The pendant's speed slider times the controller's speed scaling (1.0: as commanded)."""
        with self._lock:
            try:
                return ur_state.speed_fraction(self._receive)
            except RuntimeError as exc:
                raise ConnectionLost(f"UR at {self.host}: reading the speed slider failed ({exc})") from None

    # ----- payload -----
    def set_payload_for(self, held_mass_kg: float, held_cog: tuple[float, float, float] | None = None) -> Payload:
        """Set the controller's payload to the gripper plus `held_mass_kg` in the fingers (0 after a release),
        centred at `held_cog` in the flange frame (default: the fingertip centre). Read back to confirm."""
        payload = self.tool.payload(held_mass_kg, held_cog)
        if not self._ctl("setPayload", payload.mass_kg, list(payload.cog)):
            raise HardwareError(f"UR at {self.host} refused payload {payload.mass_kg:.3f} kg at {payload.cog}")
        self.payload = payload
        if hasattr(self._receive, "getPayload"):
            deadline = time.monotonic() + 0.5
            while abs(float(self._rcv("getPayload")) - payload.mass_kg) > 1e-3:
                if time.monotonic() > deadline:
                    raise HardwareError(
                        f"UR at {self.host} reports payload {self._rcv('getPayload')} kg after setting "
                        f"{payload.mass_kg:.3f} kg"
                    )
                time.sleep(0.005)
        return payload

    # ----- checks -----
    def _tcp_target(self, T_base_tool: Matrix4) -> list[float]:
        return [float(x) for x in transform_to_pose(T_base_tool @ self.tool.T_flange_tcp)]

    def is_reachable(self, T_base_tool: Matrix4) -> bool:
        pose = self._tcp_target(check_transform(T_base_tool, "T_base_tool"))
        if not self._ctl("isPoseWithinSafetyLimits", pose):
            return False
        return self._has_ik(pose)

    def _has_ik(self, pose: list[float]) -> bool:
        """The controller's IK check (of the TCP pose) where this ur_rtde version has it, else trust the safety
        check."""
        if not hasattr(self._control, "getInverseKinematicsHasSolution"):
            return True
        return bool(self._ctl("getInverseKinematicsHasSolution", pose))

    # ----- kinematics: the controller's own, over RTDE -----
    def inverse_kinematics(self, T_base_tool: Matrix4, q_seed: ArrayLike | None = None) -> NDArray[np.float64] | None:
        """Joint angles that put the flange at `T_base_tool`, the solution nearest `q_seed` (default: the actual
        joints), from the controller's IK of the TCP pose (`getInverseKinematics`); None when it has none (asked
        first with `getInverseKinematicsHasSolution`: URScript's IK is a script error without a solution)."""
        if not hasattr(self._control, "getInverseKinematics"):
            return None
        pose = self._tcp_target(check_transform(T_base_tool, "T_base_tool"))
        seed = [float(x) for x in (self.joint_positions() if q_seed is None else np.asarray(q_seed, dtype=float))]
        if not self._ctl("getInverseKinematicsHasSolution", pose, seed):
            return None
        return np.asarray(self._ctl("getInverseKinematics", pose, seed), dtype=float)

    def ik_branches(self, T_base_tool: Matrix4, q_seed: ArrayLike | None = None) -> list[NDArray[np.float64]]:
        """Every IK configuration (shoulder, elbow, wrist sides) of the flange pose within the joint ranges, those
        in `q_seed`'s configuration first, nearest first. The UR3's nominal chain (`graspfill.ur3`) names the
        configurations; the controller's own IK (its calibrated kinematics) seeded at each gives the angles, and a
        configuration the controller does not confirm is left out. The controller plans joint moves with these, so
        that a joint move keeps the arm's configuration (ur_rtde's IK alone returns the solution nearest its seed,
        which may be another configuration)."""
        T = check_transform(T_base_tool, "T_base_tool")
        seed = self.joint_positions() if q_seed is None else np.asarray(q_seed, dtype=float)
        lo, hi = self.arm.joint_range[:, 0], self.arm.joint_range[:, 1]
        confirmed = []
        for q in ur3.ranked_branches(T, seed, lo, hi):
            q_ctl = self.inverse_kinematics(T, q)
            if q_ctl is not None and float(np.abs(q_ctl - q).max()) < SAME_CONFIGURATION:
                confirmed.append(q_ctl)
        return confirmed

    def forward_kinematics(self, q: ArrayLike) -> Matrix4:
        """`T_base_tool` of the flange at joint angles `q`, from the controller's forward kinematics."""
        joints = [float(x) for x in np.asarray(q, dtype=float).reshape(-1)]
        return pose_to_transform(self._ctl("getForwardKinematics", joints, self.tool.tcp_pose)) @ self._T_tcp_flange

    def _check_lines(self, targets: list[Matrix4]) -> None:
        """UnreachableError, before any motion, when a straight TCP line from here through `targets` passes a
        singularity (`ur_path`)."""
        if not self.check_paths or not hasattr(self._control, "getInverseKinematics"):
            return
        T_from, q = self.tool_pose(), self.joint_positions()
        for T_to in targets:
            broken, q = ur_path.follow(self.inverse_kinematics, q, T_from, T_to, self.tool.T_flange_tcp)
            if broken is not None:
                p = broken[:3, 3]
                raise UnreachableError(
                    f"the straight move to {np.round(T_to[:3, 3], 3).tolist()} m passes a singularity near flange "
                    f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m: the arm would change configuration; not moving"
                )
            T_from = T_to

    def _cap(self, value: float, cap: float, what: str) -> float:
        if not np.isfinite(value) or value <= 0:
            raise SafetyViolation(f"{what} must be a positive number, got {value}")
        if value > cap:
            if what not in self._clamped:  # once per quantity: under a commissioning profile every move is
                self._clamped.add(what)
                log.warning("%s %.3g clamped to the limit %.3g (and so on for later moves)", what, value, cap)
            return cap
        return float(value)

    def _checked_pose(self, T: Matrix4) -> list[float]:
        """The controller's TCP pose for flange pose `T` once it is within the safety limits and reachable."""
        pose = self._tcp_target(T)
        if not self._ctl("isPoseWithinSafetyLimits", pose):
            raise SafetyViolation(
                f"UR at {self.host} reports TCP pose {np.round(pose, 4).tolist()} outside its safety limits; not moving"
            )
        if not self._has_ik(pose):
            raise UnreachableError(f"no inverse-kinematics solution for TCP pose {np.round(pose, 4).tolist()}")
        return pose

    # ----- motion -----
    def move_linear(self, T_base_tool: Matrix4, speed: float, acceleration: float) -> None:
        """Straight-line move to flange pose `T_base_tool` (the TCP follows a straight line; so does the flange
        when the orientation does not change); refuses a pose outside the controller's safety limits or without
        an IK solution before any motion."""
        T = check_transform(T_base_tool, "T_base_tool")
        v = self._cap(speed, self.limits.max_tcp_speed, "TCP speed (m/s)")
        a = self._cap(acceleration, self.limits.max_tcp_acceleration, "TCP acceleration (m/s^2)")
        self.check_ready()
        pose = self._checked_pose(T)
        self._check_lines([T])
        if self.dry_run:
            self.dry_run_moves.append(("linear", np.asarray(pose)))
            return
        distance = float(np.linalg.norm(T[:3, 3] - self.tool_pose()[:3, 3]))
        self._last_motion = "linear"
        move = ur_state.AsyncMove(self._control)
        if not self._ctl("moveL", pose, v, a, True):
            raise HardwareError(f"UR at {self.host} rejected moveL to {np.round(pose, 4).tolist()}")
        self._follow(move, trapezoid_duration(distance, v, a), "moveL")

    def move_linear_path(self, targets: list[Matrix4], speeds: list[float], acceleration: float) -> None:
        """Straight moves to each target in turn, each at most at its own speed, without stopping between them:
        one moveL path whose inner waypoints blend. Every pose is checked before anything moves."""
        if not targets or len(targets) != len(speeds):
            raise InputError(f"a path needs one speed per target, got {len(targets)} targets, {len(speeds)} speeds")
        Ts = [check_transform(T, "T_base_tool") for T in targets]
        vs = [self._cap(v, self.limits.max_tcp_speed, "TCP speed (m/s)") for v in speeds]
        a = self._cap(acceleration, self.limits.max_tcp_acceleration, "TCP acceleration (m/s^2)")
        self.check_ready()
        poses = [self._checked_pose(T) for T in Ts]
        self._check_lines(Ts)
        if self.dry_run:
            self.dry_run_moves += [("linear", np.asarray(pose)) for pose in poses]
            return
        points = [self.tool_pose()[:3, 3], *(T[:3, 3] for T in Ts)]
        lengths = [float(np.linalg.norm(b - a_)) for a_, b in itertools.pairwise(points)]
        # A blend must stay within half of each neighbouring segment (UR refuses overlapping blends).
        blends = [min(0.005, 0.4 * min(lengths[k], lengths[k + 1])) for k in range(len(Ts) - 1)] + [0.0]
        path = [[*pose, v, a, r] for pose, v, r in zip(poses, vs, blends, strict=True)]
        self._last_motion = "linear"
        move = ur_state.AsyncMove(self._control)
        if not self._ctl("moveL", path, True):
            raise HardwareError(f"UR at {self.host} rejected a moveL path of {len(path)} waypoints")
        nominal = sum(trapezoid_duration(d, v, a) for d, v in zip(lengths, vs, strict=True))
        self._follow(move, nominal, "moveL path")

    def move_joints(self, q: ArrayLike, speed: float, acceleration: float) -> None:
        """Joint-space move; speed (rad/s) and acceleration (rad/s^2) of the leading joint."""
        target = np.asarray(q, dtype=float).reshape(-1)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            raise SafetyViolation(f"a UR joint target needs 6 finite angles, got {target.tolist()}")
        v = self._cap(speed, self.limits.max_joint_speed, "joint speed (rad/s)")
        a = self._cap(acceleration, self.limits.max_joint_acceleration, "joint acceleration (rad/s^2)")
        joints = [float(x) for x in target]
        self.check_ready()
        if not self._ctl("isJointsWithinSafetyLimits", joints):
            raise SafetyViolation(
                f"UR at {self.host} reports joints {np.round(joints, 4).tolist()} outside its safety limits"
            )
        if self.dry_run:
            self.dry_run_moves.append(("joints", target))
            return
        travel = float(np.max(np.abs(target - self.joint_positions())))
        self._last_motion = "joints"
        move = ur_state.AsyncMove(self._control)
        if not self._ctl("moveJ", joints, v, a, True):
            raise HardwareError(f"UR at {self.host} rejected moveJ to {np.round(joints, 4).tolist()}")
        self._follow(move, trapezoid_duration(travel, v, a), "moveJ")

    def _follow(self, move: ur_state.AsyncMove, nominal_s: float, what: str) -> None:
        """Wait for an asynchronous move while kicking the watchdog and watching connection and safety. The
        move's clock runs at the arm's speed fraction (the pendant's slider), so a slowed move is not cut off."""
        budget = 1.2 * nominal_s + self.move_timeout
        # Arm time on the controller's clock: a stall of this process is not the arm's time.
        arm_time, last = 0.0, self._stamp()
        # Past the budget a move still counts while the arm moves: the controller slows a straight move where
        # its joints would exceed their limits (near a singularity, a turn about the tool), up to a cap.
        q_seen, moved_at = self._where_now(), 0.0
        while True:
            try:
                if self.watchdog_hz > 0:
                    self._ctl("kickWatchdog")
                self.check_ready()
                if move.finished(self._control):
                    return
            except ConnectionLost:
                self._stop_quietly()
                self._reclassify_stop()
                raise
            except HardwareError:
                self._stop_quietly()
                raise
            except RuntimeError as exc:
                self._stop_quietly()
                self._reclassify_stop()
                raise ConnectionLost(f"UR at {self.host}: lost the controller during {what} ({exc})") from None
            now = self._stamp()
            arm_time += max(now - last, 0.0) * max(self.speed_fraction(), self.min_speed_fraction)
            last = now
            if arm_time > budget:
                q = self._where_now()
                if np.abs(q - q_seen).max() > STILL_RAD:
                    q_seen, moved_at = q, arm_time
            if arm_time > budget and (arm_time - moved_at > STILL_FOR_S or arm_time > SLOWED_CAP * budget):
                self.stop()
                raise HardwareError(
                    f"{what} on UR at {self.host} did not finish within {budget:.1f} s of arm time "
                    f"(nominal {nominal_s:.1f} s, speed slider at {self.speed_fraction():.0%})"
                )
            time.sleep(self.poll_interval)

    def _where_now(self) -> NDArray[np.float64]:
        """The joints and the TCP pose together (either moving means the arm moves)."""
        return np.concatenate([self._rcv("getActualQ"), self._rcv("getActualTCPPose")]).astype(float)

    def _stamp(self) -> float:
        """The controller's timestamp (s since it started; it runs in real time on a UR)."""
        return float(self._rcv("getTimestamp"))

    def _reclassify_stop(self) -> None:
        """A control call fails once the safety system has stopped the script: say it was the stop, if so."""
        try:
            self.check_safety()
        except ConnectionLost:
            return
        # check_safety raises ProtectiveStop / EmergencyStop / HardwareError for a stopped arm

    def _stop_quietly(self) -> None:
        try:
            self.stop()
        except Exception:  # the controller may already have stopped the arm; the first error matters more
            log.debug("stop after a safety event failed", exc_info=True)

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
        calls = ((self._control, "stopScript"), (self._control, "disconnect"), (self._receive, "disconnect"))
        for iface, name in calls:
            try:
                with self._lock:
                    getattr(iface, name)()
            except RuntimeError:  # already gone
                log.debug("%s on close failed", name, exc_info=True)

    def __enter__(self) -> URRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
