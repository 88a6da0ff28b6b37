"""The optional abilities of a robot and a gripper, resolved once when the controller is built.

The `Robot` and `Gripper` protocols are what every backend must offer. Beyond them a backend may offer
kinematics, IK branches, a collision check of its own links, blended straight paths and an opening that runs
while the arm moves. The controller uses each where it is there and does without where it is not; the
probing happens here, once, and everything else calls typed attributes that are None when absent.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from graspfill.control.routing import joint_solver
from graspfill.control.safety import held_base_radius
from graspfill.frames import Matrix4
from graspfill.interfaces import Gripper, Robot

Joints = NDArray[np.float64]


class CollisionCheck(Protocol):
    def __call__(self, q: Joints, **kwargs: Any) -> bool: ...


class LinearPath(Protocol):
    def __call__(self, targets: list[Matrix4], speeds: list[float], acceleration: float) -> None: ...


@dataclass(frozen=True)
class RobotAbilities:
    """What the robot offers beyond the `Robot` protocol (None or a neutral value where it offers nothing)."""

    inverse_kinematics: Callable[[Matrix4, Joints], Joints | None] | None
    """IK seeded at a configuration, following the seed (used to follow a straight move sample by sample)."""
    joint_ik: Callable[[Matrix4, Joints], Joints | None] | None
    """IK for a joint move's target, in the seed's arm configuration (`routing.joint_solver`)."""
    forward_kinematics: Callable[[Joints], Matrix4] | None
    ik_branches: Callable[[Matrix4, Joints], Sequence[Joints]] | None
    collision_free: CollisionCheck | None
    collision_keywords: frozenset[str] | None
    """The keywords `collision_free` takes (None: any)."""
    move_linear_path: LinearPath | None
    rotation_radius: float
    """How the robot paces a turning straight move (see `limit_rotation_rate`); 0 where it does not say."""
    joint_range: NDArray[np.float64] | None
    """(6, 2) joint limits where the robot publishes them."""
    max_joint_speed: NDArray[np.float64] | float | None
    held_base_radius: float
    """How far a held cartridge's ends keep from the base axis in the pose checks (`safety.held_base_radius`)."""
    set_payload: Callable[[float], object] | None = None
    """Tell the controller what the hand holds (kg; 0 empty): ur_rtde's payload, whose stop thresholds and
    dynamics depend on it (`URRobot.set_payload_for`)."""
    _stop_reason: Callable[[], object] | None = None
    _joint_positions: Callable[[], Joints] | None = None

    @classmethod
    def of(cls, robot: Robot) -> RobotAbilities:
        check = getattr(robot, "collision_free", None)
        return cls(
            inverse_kinematics=getattr(robot, "inverse_kinematics", None),
            joint_ik=joint_solver(robot),
            forward_kinematics=getattr(robot, "forward_kinematics", None),
            ik_branches=getattr(robot, "ik_branches", None),
            collision_free=check,
            collision_keywords=None if check is None else _keywords(check),
            move_linear_path=_callable(robot, "move_linear_path"),
            rotation_radius=float(getattr(robot, "rotation_radius", 0.0)),
            joint_range=_array(getattr(getattr(robot, "arm", None), "joint_range", None)),
            max_joint_speed=getattr(robot, "max_joint_speed", None),
            held_base_radius=held_base_radius(robot),
            set_payload=_callable(robot, "set_payload_for"),
            _stop_reason=_read_when_asked(robot, "protective_stop_reason"),
            _joint_positions=getattr(robot, "joint_positions", None),
        )

    def stop_reason(self) -> str | None:
        """What the robot says stopped it, where it says (the simulated arm and ur_rtde's safety status do)."""
        reason = self._stop_reason() if self._stop_reason is not None else None
        return str(reason) if reason else None

    def joints(self) -> Joints | None:
        """The arm's configuration now; None for a robot that cannot report it (the follow checks are skipped)."""
        if self._joint_positions is None:
            return None
        try:
            return np.asarray(self._joint_positions(), dtype=float)
        except Exception:  # a robot that cannot report its joints: the kinematic follow check is skipped
            return None

    def check_collisions(self, q: Joints, **kwargs: Any) -> bool:
        """`collision_free` with the keywords it takes (a robot that checks the arm alone ignores the rest)."""
        if self.collision_free is None:
            return True
        if self.collision_keywords is not None:
            kwargs = {k: v for k, v in kwargs.items() if k in self.collision_keywords}
        return bool(self.collision_free(q, **kwargs))


@dataclass(frozen=True)
class GripperAbilities:
    start_open: Callable[..., None] | None
    wait: Callable[[], float] | None

    @classmethod
    def of(cls, gripper: Gripper) -> GripperAbilities:
        start, wait = _callable(gripper, "start_open"), _callable(gripper, "wait")
        if start is None or wait is None:
            return cls(None, None)
        return cls(start, wait)

    @property
    def overlaps(self) -> bool:
        """Whether the gripper can open while the arm moves."""
        return self.start_open is not None


def _callable(obj: object, name: str) -> Any:
    value = getattr(obj, name, None)
    return value if callable(value) else None


def _read_when_asked(obj: object, name: str) -> Callable[[], object] | None:
    """A reader of an attribute that is read each time it is asked: a property (the simulated arm's and the UR
    driver's `protective_stop_reason`) read once here would keep the None of before the stop."""
    if not hasattr(type(obj), name) and name not in getattr(obj, "__dict__", {}):
        return None

    def read() -> object:
        value = getattr(obj, name, None)
        return value() if callable(value) else value

    return read


def _array(value: object) -> NDArray[np.float64] | None:
    return None if value is None else np.asarray(value, dtype=float)


def _keywords(fn: Callable[..., Any]) -> frozenset[str] | None:
    try:
        parameters = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return frozenset(p.name for p in parameters if p.kind is not inspect.Parameter.VAR_POSITIONAL)
