"""The project's exception families.

Every error a user can cause or fix is one of these. Messages say what was wrong and what to do; the CLI prints
them as one line and exits non-zero. Import nothing else of the project here.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any


class GraspfillError(Exception):
    """Base of every error the project raises on purpose."""

    exit_code: int = 1


class ConfigError(GraspfillError):
    """A configuration or scenario file is missing, unreadable or has a bad value."""

    exit_code = 2


class DatasetError(GraspfillError):
    """A dataset file is missing, unreadable, empty or malformed."""


class ModelError(GraspfillError):
    """A model file is missing or does not match the architecture it is loaded into."""


class InputError(GraspfillError):
    """An image, depth map or frame handed to a function has the wrong shape, dtype or content."""


class LocalizationError(GraspfillError):
    """Too little valid depth to place a detection in 3-D."""


class CalibrationError(GraspfillError):
    """Hand-eye calibration cannot be solved from the views it was given."""


class Cause(StrEnum):
    """What a safety check refused a motion for (`SafetyViolation.cause`): what the reach survey tells a person
    to change. Decisions never read a refusal's text; they may read this."""

    WORKSPACE = "workspace"
    """The flange or the TCP would leave the workspace box."""
    KEEP_OUT = "keep_out"
    """The flange or the TCP would enter a keep-out zone (the platform's table, the robot's mount, the cell's)."""
    FACE = "face"
    """The hand would come within the face's margin."""
    HELD_AT_FACE = "held_at_face"
    """A held cartridge's end would come within the face's margin outside the insertion."""
    HELD_NEAR_BASE = "held_near_base"
    """A held cartridge's end would pass too near the robot's base axis."""
    SPEED = "speed"
    """A speed, acceleration or turning rate over the cell's caps."""
    REACH = "reach"
    """A pose the robot cannot reach."""
    FOLLOW = "follow"
    """A straight move the arm cannot follow on one branch (a singularity on the way) or a joint near its limit."""
    COLLISION = "collision"
    """The arm (or what it holds) would strike the cell."""
    DETOUR = "detour"
    """Reached only through a detour round the base with a cartridge held (not allowed)."""
    INPUT = "input"
    """A pose or setting that is no pose (not finite, not rigid, a width outside the stroke)."""


TELLING: tuple[Cause, ...] = (
    Cause.REACH,
    Cause.WORKSPACE,
    Cause.KEEP_OUT,
    Cause.HELD_NEAR_BASE,
    Cause.FOLLOW,
    Cause.COLLISION,
    Cause.FACE,
    Cause.HELD_AT_FACE,
    Cause.DETOUR,
    Cause.SPEED,
    Cause.INPUT,
)
"""Of several refusals of the same plan's candidates, the one to report first: what the cell's geometry rules
out (out of reach, out of the box) before what a particular path met (a collision, a speed cap)."""


def more_telling(kept: SafetyViolation | None, new: SafetyViolation) -> SafetyViolation:
    """The refusal to report of `kept` (the one so far) and `new`: the earlier by `TELLING`, `kept` on a tie."""
    if kept is None:
        return new

    def rank(exc: SafetyViolation) -> int:
        return TELLING.index(exc.cause) if exc.cause in TELLING else len(TELLING)

    return new if rank(new) < rank(kept) else kept


class SafetyViolation(GraspfillError):
    """A planned motion leaves the workspace, enters a keep-out zone, exceeds a cap or is unreachable.

    `cause` says what kind of check refused it (None where not told), `step` the step's name and `point` where
    (base frame, metres), where known."""

    def __init__(
        self, message: str = "", *, cause: Cause | None = None, step: str | None = None, point: Any = None
    ) -> None:
        super().__init__(message)
        self.cause = cause
        self.step = step
        self.point = None if point is None else tuple(float(v) for v in point)


class UnreachableError(SafetyViolation):
    """The arm cannot reach a target pose (no inverse-kinematics solution within limits)."""


class HardwareError(GraspfillError):
    """A device is absent, its driver is not installed, or it reported a fault."""

    outcome: str = "hardware_error"
    """What a run records for this failure; the subclasses below are the arm's stops, each its own outcome."""


class ProtectiveStop(HardwareError):
    """The arm's safety system stopped it (collision, force or limit): a person finds the cause and unlocks it
    on the teach pendant; nothing unlocks it remotely."""

    outcome = "protective_stop"


class EmergencyStop(HardwareError):
    """An emergency stop was pressed or the safety system stopped the robot as one."""

    outcome = "emergency_stop"


class ConnectionLost(HardwareError):
    """The link to the controller dropped or its state stopped updating (stale); the controller's watchdog
    stops the arm."""

    outcome = "connection_lost"


class ServiceError(GraspfillError):
    """The inference service refused a request or the connection to it failed."""


class SimulationError(GraspfillError):
    """The simulated cell could not be built or stepped."""
