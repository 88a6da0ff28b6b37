"""Reading a UR controller's state through ur_rtde: modes, stops, freshness, the pendant's speed slider, and the
progress of an asynchronous move. Each stop is its own exception (`graspfill.errors`), so a run records which.
"""

from __future__ import annotations

import time
from typing import Any

from graspfill.errors import ConnectionLost, EmergencyStop, HardwareError, ProtectiveStop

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
PROTECTIVE_MODES = {3}
EMERGENCY_MODES = {6, 7}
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


def raise_if_stopped(receive: Any, host: str) -> None:
    """ProtectiveStop, EmergencyStop or HardwareError unless the arm runs in a normal or reduced safety mode."""
    mode = int(receive.getSafetyMode())
    if receive.isProtectiveStopped() or mode in PROTECTIVE_MODES:
        raise ProtectiveStop(f"UR at {host} is protective-stopped: find the cause, then unlock it on the teach pendant")
    if receive.isEmergencyStopped() or mode in EMERGENCY_MODES:
        raise EmergencyStop(
            f"UR at {host} is emergency-stopped ({SAFETY_MODES.get(mode, mode)}): release the e-stop, find the "
            "cause, and restart the arm from the teach pendant"
        )
    if mode not in SAFE_MODES:
        raise HardwareError(
            f"UR at {host} is in safety mode {SAFETY_MODES.get(mode, mode)}: clear it on the teach pendant"
        )
    robot_mode = int(receive.getRobotMode())
    if robot_mode != ROBOT_MODE_RUNNING:
        raise HardwareError(
            f"UR at {host} is not running (robot mode {ROBOT_MODES.get(robot_mode, robot_mode)}): "
            "power it on and release the brakes"
        )


class Freshness:
    """The controller's state is live: both interfaces connected and `getTimestamp()` advancing.

    The receive interface keeps the last values it got; after a network drop they stay frozen and look valid.
    A timestamp that does not advance within `stale_after` seconds (many RTDE periods: 2 ms on e-Series, 8 ms on
    CB3) is a lost connection."""

    def __init__(self, host: str, stale_after: float = 0.1, poll: float = 0.001) -> None:
        self.host, self.stale_after, self.poll = host, stale_after, poll
        self.last: float | None = None

    def check(self, control: Any, receive: Any) -> None:
        for name, iface in (("control", control), ("receive", receive)):
            if not iface.isConnected():
                raise ConnectionLost(
                    f"UR at {self.host}: the RTDE {name} interface is disconnected; the controller's watchdog "
                    "stops the arm: check the network, then restart the run"
                )
        deadline = time.monotonic() + self.stale_after
        while True:
            stamp = float(receive.getTimestamp())
            if self.last is None or stamp > self.last:
                self.last = stamp
                return
            if time.monotonic() > deadline:
                raise ConnectionLost(
                    f"UR at {self.host}: controller state is stale (timestamp stuck at {stamp:.3f} s for "
                    f"{self.stale_after:g} s); check the network, then restart the run"
                )
            time.sleep(self.poll)


def speed_fraction(receive: Any) -> float:
    """How fast the arm runs relative to what it was commanded: the pendant's speed slider times the
    controller's own speed scaling (`getSpeedScalingCombined` where ur_rtde has it)."""
    if hasattr(receive, "getSpeedScalingCombined"):
        return float(receive.getSpeedScalingCombined())
    return float(receive.getTargetSpeedFraction()) * float(receive.getSpeedScaling())


class AsyncMove:
    """The end of one asynchronous move, read as ur_rtde documents `getAsyncOperationProgressEx()`: its status
    word has a running bit and an operation id that changes each time a new asynchronous operation starts. The
    move sent after `before` is over when the id differs from `before`'s and the running bit is clear, which
    holds even for a move too short to be seen running."""

    def __init__(self, control: Any) -> None:
        self.before = int(control.getAsyncOperationProgressEx().operationId())

    def finished(self, control: Any) -> bool:
        status = control.getAsyncOperationProgressEx()
        return int(status.operationId()) != self.before and not status.isAsyncOperationRunning()
