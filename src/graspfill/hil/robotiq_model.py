"""A register-level Robotiq 2F-85, as its URCap socket shows it: what the fingers do over time.

Values and timings follow the gripper: POS runs between the registers where activation found the finger ends
(`open_stop`, `closed_stop`), at the speed the SPE register asks (20-150 mm/s over the 85 mm stroke); a request
beyond an end stops at it and reports OBJ 3; an object between the fingers stops a closing motion there (OBJ 2).
A new request shows in PRE and OBJ only after `latency_s` (the gripper's own cycle): until then they describe
the previous move. A rising edge of ACT activates (STA 1 for `activation_s`, the fingers opening, then STA 3)
and clears faults; a GTO before activation is fault 7 (5 while activating).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from graspfill.hardware.robotiq import SPEED_RANGE, STA_ACTIVATING, STA_ACTIVE, STA_RESET, STROKE
from graspfill.hardware.urcap import REGISTER_MAX

OBJ_MOVING, OBJ_CONTACT_CLOSING, OBJ_AT_POSITION = 0, 2, 3


class Robotiq2F85Model:
    """The fingers and registers. `get` and `set` are what the URCap server calls; thread-safe."""

    def __init__(
        self,
        *,
        open_stop: int = 3,
        closed_stop: int = 228,
        activation_s: float = 1.5,
        latency_s: float = 0.01,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.open_stop, self.closed_stop = open_stop, closed_stop
        self.activation_s, self.latency_s = activation_s, latency_s
        self.clock = clock
        self.lock = threading.Lock()
        self.regs = {name: 0 for name in REGISTER_MAX}
        self.regs["OBJ"] = OBJ_AT_POSITION
        self.pos = float(open_stop)
        self.object_width: float | None = None
        """An object between the fingers this wide (metres) stops a closing motion."""
        self.fault_on_next_move: int | None = None
        self._activated_at: float | None = None
        self._request: tuple[float, int] | None = None  # (when it takes effect, target)
        self._moving_since: float | None = None
        self._t = clock()

    # ----- what the socket sees -----
    def get(self, name: str) -> int:
        with self.lock:
            self._advance()
            return round(self.pos) if name == "POS" else self.regs[name]

    def set(self, values: dict[str, int]) -> None:
        with self.lock:
            self._advance()
            now = self.clock()
            if "ACT" in values:
                if values["ACT"] == 1 and self.regs["ACT"] == 0:  # rising edge: activate, clear faults
                    self.regs["STA"], self.regs["FLT"], self._activated_at = STA_ACTIVATING, 0, now
                    self._moving_since, self._request = None, None
                elif values["ACT"] == 0:
                    self.regs["STA"], self.regs["FLT"], self._activated_at = STA_RESET, 0, None
            for name, value in values.items():
                if name != "POS":  # the request shows in PRE once the gripper takes it
                    self.regs[name] = value
            if values.get("GTO") == 1 and "POS" in values:
                if self.regs["STA"] != STA_ACTIVE:
                    self.regs["FLT"] = 5 if self.regs["STA"] == STA_ACTIVATING else 7
                elif self.fault_on_next_move is not None:
                    self.regs["FLT"], self.fault_on_next_move = self.fault_on_next_move, None
                elif self.regs["FLT"] == 0:
                    self._request = (now + self.latency_s, values["POS"])

    # ----- time -----
    def registers_per_second(self) -> float:
        lo, hi = SPEED_RANGE
        speed = lo + (hi - lo) * self.regs["SPE"] / 255
        return speed / STROKE * (self.closed_stop - self.open_stop)

    def _object_stop(self) -> float | None:
        if self.object_width is None:
            return None
        frac = min(max(self.object_width, 0.0), STROKE) / STROKE
        return self.closed_stop - frac * (self.closed_stop - self.open_stop)

    def _advance(self) -> None:
        now = self.clock()
        if self._activated_at is not None and now - self._activated_at >= self.activation_s:
            self.regs["STA"], self._activated_at = STA_ACTIVE, None
            self.pos, self.regs["OBJ"] = float(self.open_stop), OBJ_AT_POSITION  # activation ends open
            self.object_width = None  # whatever was held has fallen
        if self._request is not None and now >= self._request[0]:
            start, target = self._request
            self._request = None
            self.regs["PRE"], self.regs["OBJ"] = target, OBJ_MOVING
            self._t = start if self._moving_since is None else max(self._t, start)
            self._moving_since = start
        if self._moving_since is None:
            return
        goal = float(min(max(self.regs["PRE"], self.open_stop), self.closed_stop))
        step = self.registers_per_second() * (now - self._t)
        self._t = now
        direction = 1.0 if goal > self.pos else -1.0
        new = self.pos + direction * step
        stop = self._object_stop()
        if direction > 0 and stop is not None and self.pos <= stop <= goal and new >= stop:
            self.pos, self.regs["OBJ"], self._moving_since = stop, OBJ_CONTACT_CLOSING, None
        elif (new - goal) * direction >= 0:
            self.pos, self.regs["OBJ"], self._moving_since = goal, OBJ_AT_POSITION, None
        else:
            self.pos = new
