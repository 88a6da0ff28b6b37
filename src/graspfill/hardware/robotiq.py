"""Robotiq 2F-85 `Gripper` over the URCap socket (TCP port 63352 on the UR controller); framing in `urcap.py`.

Registers are 0-255. Position 0 asks for fully open and 255 for fully closed, but the fingers stop where the
gripper's activation found its ends (typically a few counts in from each end): `calibrate()` measures those two
registers once per gripper (`graspfill gripper calibrate`), and widths map linearly between them over the 85 mm
stroke; with the uncalibrated 0/255 the width check that verifies every grasp is off by millimetres.
Speed spans 20-150 mm/s and force 20-235 N. No package is needed: this is a plain socket client.

A fault is cleared by re-activating (ACT 0 then 1), and activating a 2F-85 moves its fingers open: a cartridge
in the hand would fall. So the client never re-activates while something may be held; it raises instead.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass

from graspfill.errors import HardwareError
from graspfill.hardware import urcap
from graspfill.interfaces import GripperState

log = logging.getLogger(__name__)

URCAP_PORT = urcap.PORT
STROKE = 0.085
"""2F-85 opening between the fingertips when fully open, metres."""
SPEED_RANGE = (0.020, 0.150)
"""m/s at register 0 and 255."""
FORCE_RANGE = (20.0, 235.0)
"""N at register 0 and 255."""

# gOBJ: what the fingers are doing
OBJ_MOVING = 0
OBJ_DETECTED_OPENING = 1
OBJ_DETECTED_CLOSING = 2
OBJ_AT_POSITION = 3
# gSTA: activation state
STA_RESET, STA_ACTIVATING, STA_ACTIVE = 0, 1, 3

FAULTS = {
    5: "action delayed: activation must complete first",
    6: "action delayed: the activation bit must be set",
    7: "the activation bit must be set before an action",
    8: "maximum operating temperature exceeded",
    9: "no communication for at least 1 s",
    10: "under minimum operating voltage",
    11: "automatic release in progress",
    12: "internal fault: contact Robotiq support",
    13: "activation fault: check that nothing blocks the fingers",
    14: "overcurrent triggered",
    15: "automatic release completed",
}
"""gFLT codes (the URCap sends them in decimal: `FLT 14` is the manual's 0x0E)."""

HOLD_MARGIN = 4
"""Registers: fingers further than this from both calibrated ends may be holding something."""


def _to_register(value: float, lo: float, hi: float) -> int:
    return round((min(max(value, lo), hi) - lo) / (hi - lo) * 255)


def speed_to_register(speed: float) -> int:
    """Finger speed in m/s (clamped to 20-150 mm/s) to the SPE register."""
    return _to_register(speed, *SPEED_RANGE)


def force_to_register(force: float) -> int:
    """Grip force in N (clamped to 20-235 N) to the FOR register."""
    return _to_register(force, *FORCE_RANGE)


def describe_fault(code: int) -> str:
    return FAULTS.get(code, f"fault {code} (see the 2F-85 manual, gFLT register)")


@dataclass(frozen=True)
class Registers:
    """Where this gripper's fingers stop: POS when fully open and when closed on nothing."""

    open_position: int
    closed_position: int


class RobotiqGripper:
    """A 2F-85 behind its URCap socket. Implements `graspfill.interfaces.Gripper`.

    - `open_position` / `closed_position`: the registers at which this gripper is fully open / closed, from
      `calibrate()`; widths map linearly between them over the 85 mm stroke.
    - `timeout`: seconds for a whole reply; `split_grace`: how long to wait for a digit that may still follow
      (a reply split over two TCP segments).
    - `activate`: activate on connect when not active (refused while something may be held).
    """

    def __init__(
        self,
        host: str,
        port: int = URCAP_PORT,
        *,
        timeout: float = 2.0,
        split_grace: float = 0.015,
        move_timeout: float = 6.0,
        activation_timeout: float = 10.0,
        poll_interval: float = 0.02,
        reconnect_attempts: int = 2,
        default_speed: float = 0.100,
        default_force: float = 60.0,
        open_position: int = 0,
        closed_position: int = 255,
        activate: bool = True,
    ) -> None:
        if not 0 <= open_position < closed_position <= 255:
            raise HardwareError(
                f"Robotiq calibration must satisfy 0 <= open_position < closed_position <= 255, "
                f"got {open_position} and {closed_position}"
            )
        self.host, self.port = host, port
        self.timeout, self.split_grace = timeout, split_grace
        self.move_timeout, self.activation_timeout = move_timeout, activation_timeout
        self.poll_interval = poll_interval
        self.reconnect_attempts = reconnect_attempts
        self.default_speed, self.default_force = default_speed, default_force
        self.open_position, self.closed_position = open_position, closed_position
        self.max_width = STROKE
        self._sock: socket.socket | None = None
        self._pending: int | None = None
        """The target of a move sent by `start_open` and not yet waited for."""
        self._holding = False
        """The last move stopped on contact, or faulted while closing: something may be between the fingers."""
        self._reached: int | None = None
        """Where the last finished move stopped (None: unknown)."""
        self._closing = True
        """The move in progress closes the fingers (unknown counts as closing)."""
        self._lock = threading.Lock()
        self._connect()
        if activate:
            self.activate()

    # ----- connection -----
    @property
    def _where(self) -> str:
        return f"Robotiq gripper at {self.host}:{self.port}"

    def _connect(self) -> None:
        self._sock_close()
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        except OSError as exc:
            raise HardwareError(
                f"{self._where} is unreachable ({exc}); check the cable, the IP and that the Robotiq URCap is "
                "installed and running on the controller"
            ) from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def _drain(self, sock: socket.socket) -> None:
        """Drop bytes nobody asked for (a late reply) so they are not taken for the next one."""
        sock.setblocking(False)
        try:
            while stale := sock.recv(1024):
                log.warning("%s: dropped unexpected bytes %r", self._where, stale)
        except (BlockingIOError, InterruptedError):
            pass
        finally:
            sock.setblocking(True)

    def _exchange(self, command: str, expected: str) -> bytes:
        """Send one command line and read its reply until it is complete by content (there is no line end)."""
        sock = self._sock
        assert sock is not None
        self._drain(sock)
        sock.sendall(command.encode("ascii") + b"\n")
        data = b""
        deadline = time.monotonic() + self.timeout
        while True:
            state = urcap.classify(expected, data)
            if state is urcap.Reply.COMPLETE:
                return data
            if state is urcap.Reply.WRONG:
                raise HardwareError(f"{self._where}: unexpected reply {data!r} to {command!r}")
            left = deadline - time.monotonic()
            wait = min(self.split_grace, left) if state is urcap.Reply.MAYBE else left
            if wait <= 0:
                if state is urcap.Reply.MAYBE:
                    return data
                raise TimeoutError
            sock.settimeout(wait)
            try:
                chunk = sock.recv(1024)
            except TimeoutError:
                if state is urcap.Reply.MAYBE:
                    return data  # no further digit: the reply was whole
                raise
            if not chunk:
                raise ConnectionResetError("connection closed by the gripper")
            data += chunk

    def command(self, command: str) -> bytes:
        """Send a command and return its raw reply, reconnecting after a dropped connection (every command is
        idempotent, so resending is safe). No reply within `timeout`, or a connection that stays down, is a
        HardwareError."""
        expected = urcap.expected_reply(command)
        if expected is None:
            raise HardwareError(f"{command!r} is not a URCap command (SET REG value ... or GET REG)")
        with self._lock:
            for attempt in range(self.reconnect_attempts + 1):
                try:
                    if self._sock is None:
                        self._connect()
                    return self._exchange(command, expected)
                except TimeoutError:
                    self._sock_close()  # a late reply must not be read as the next one
                    raise HardwareError(f"{self._where} did not answer {command!r} within {self.timeout:g} s") from None
                except OSError as exc:  # reset, broken pipe, closed: reconnect and resend
                    log.warning("%s: %s during %r, reconnecting (attempt %d)", self._where, exc, command, attempt + 1)
                    self._sock_close()
            raise HardwareError(f"{self._where}: connection lost and {self.reconnect_attempts} reconnections failed")

    def _set(self, **registers: int) -> None:
        self.command("SET " + " ".join(f"{name.upper()} {int(value)}" for name, value in registers.items()))

    def _get(self, register: str) -> int:
        return urcap.parse_value(register, self.command(f"GET {register}"))

    # ----- registers -----
    def position(self) -> int:
        return self._get("POS")

    def object_status(self) -> int:
        return self._get("OBJ")

    def status(self) -> int:
        return self._get("STA")

    def fault(self) -> int:
        return self._get("FLT")

    def width_to_position(self, width: float) -> int:
        """Opening in metres (clamped to the stroke) to the POS register."""
        frac = min(max(width, 0.0), STROKE) / STROKE
        return round(self.closed_position - frac * (self.closed_position - self.open_position))

    def position_to_width(self, position: int) -> float:
        frac = (self.closed_position - position) / (self.closed_position - self.open_position)
        return float(min(max(frac, 0.0), 1.0) * STROKE)

    # ----- activation and faults -----
    def is_active(self) -> bool:
        return self.status() == STA_ACTIVE

    def may_hold(self) -> bool:
        """Whether something may be between the fingers: the last close stopped on an object, the gripper says
        so (OBJ 1 or 2), or the fingers rest away from both calibrated ends."""
        if self._holding or self.object_status() in (OBJ_DETECTED_OPENING, OBJ_DETECTED_CLOSING):
            return True
        pos = self.position()
        return self.open_position + HOLD_MARGIN < pos < self.closed_position - HOLD_MARGIN

    def _refuse_if_holding(self, why: str) -> None:
        if self.may_hold():
            raise HardwareError(
                f"{self._where}: {why} with a cartridge possibly in the fingers (POS {self.position()}); not "
                "re-activating, which would open them: take the cartridge out by hand, then restart the cycle"
            )

    def activate(self) -> None:
        """Activate unless already active; clear a fault. Activating moves the fingers, so it is refused while
        something may be held."""
        code = self.fault()
        if code != 0:
            self.clear_fault(code)
            return
        if self.is_active():
            return
        self._refuse_if_holding("the gripper is not active")
        self._set(act=1)
        self._wait_active()

    def clear_fault(self, code: int | None = None) -> None:
        """Clear a fault the way the manual prescribes, a rising edge of the activation bit (ACT 0 then ACT 1);
        refused while something may be held."""
        code = self.fault() if code is None else code
        self._refuse_if_holding(f"fault {describe_fault(code)}")
        self._set(act=0)
        self._set(act=1)
        self._wait_active()
        remaining = self.fault()
        if remaining != 0:
            raise HardwareError(f"{self._where}: fault {describe_fault(remaining)} persists after a reset")
        if code:
            log.info("%s: cleared fault %d (%s)", self._where, code, describe_fault(code))

    def _wait_active(self) -> None:
        deadline = time.monotonic() + self.activation_timeout
        while time.monotonic() < deadline:
            if self.status() == STA_ACTIVE:
                return
            code = self.fault()
            if code not in (0, 5, 6):  # "action delayed" is normal while activating
                raise HardwareError(f"{self._where}: activation failed: {describe_fault(code)}")
            time.sleep(self.poll_interval)
        raise HardwareError(f"{self._where} did not finish activating within {self.activation_timeout:g} s")

    # ----- motion -----
    def move(self, position: int, speed: float | None = None, force: float | None = None) -> tuple[int, int]:
        """Go to a POS register value and wait until the fingers stop; returns (position reached, OBJ status)."""
        return self._await(self._command(position, speed, force))

    def _command(self, position: int, speed: float | None, force: float | None) -> int:
        """Send a move (activating or clearing a fault first where nothing may be held); returns the target."""
        target = min(max(int(position), 0), 255)
        self.activate()
        spe = speed_to_register(self.default_speed if speed is None else speed)
        frc = force_to_register(self.default_force if force is None else force)
        self._closing = self._reached is None or target > self._reached
        self._set(pos=target, spe=spe, **{"for": frc}, gto=1)
        self._pending = target
        return target

    def _await(self, target: int) -> tuple[int, int]:
        self._pending = None
        deadline = time.monotonic() + self.move_timeout
        while time.monotonic() < deadline:
            code = self.fault()
            if code != 0:
                self._holding = self._holding or self._closing
                raise HardwareError(f"{self._where} faulted during a move: {describe_fault(code)}")
            # Until PRE echoes the new target, OBJ still describes the previous move.
            if self._get("PRE") == target:
                obj = self.object_status()
                if obj != OBJ_MOVING:
                    # Stopped on contact: something may be held. At the requested position: nothing is.
                    self._holding = obj != OBJ_AT_POSITION
                    self._reached = self.position()
                    return self._reached, obj
            time.sleep(self.poll_interval)
        raise HardwareError(f"{self._where}: the fingers did not stop within {self.move_timeout:g} s")

    def open(self, width: float | None = None, speed: float | None = None) -> float:
        """Open to `width` metres (fully when None); returns the width reached."""
        self.start_open(width, speed)
        return self.wait()

    def start_open(self, width: float | None = None, speed: float | None = None) -> None:
        """Command the opening and return at once (the fingers move while the arm does); `wait` finishes it."""
        self._command(0 if width is None else self.width_to_position(width), speed, None)

    def wait(self) -> float:
        """Until the fingers stop at the last command sent by `start_open`; returns the width reached."""
        if self._pending is None:
            return self.position_to_width(self.position())
        reached, _ = self._await(self._pending)
        return self.position_to_width(reached)

    def close(self, force: float | None = None, speed: float | None = None) -> float:
        """Close until blocked by an object or fully closed; returns the width reached."""
        reached, _ = self.move(255, speed=speed, force=force)
        return self.position_to_width(reached)

    def last_width(self) -> float:
        """The opening where the last move ended, without a round trip to the gripper (read once if none has)."""
        if self._reached is None:
            self._reached = self.position()
        return self.position_to_width(self._reached)

    def state(self) -> GripperState:
        obj = self.object_status()
        return GripperState(
            width=self.position_to_width(self.position()),
            object_detected=obj in (OBJ_DETECTED_OPENING, OBJ_DETECTED_CLOSING),
            moving=obj == OBJ_MOVING,
        )

    # ----- calibration -----
    def calibrate(self, speed: float = 0.05) -> Registers:
        """Measure where the fingers stop: open fully, close on nothing, read POS at each end. The fingers must
        be empty (anything caught while closing is an error)."""
        reached_open, obj_open = self.move(0, speed=speed, force=FORCE_RANGE[0])
        reached_closed, obj_closed = self.move(255, speed=speed, force=FORCE_RANGE[0])
        if obj_open != OBJ_AT_POSITION or obj_closed != OBJ_AT_POSITION:
            raise HardwareError(
                f"{self._where}: calibration stopped on something (OBJ {obj_open} open, {obj_closed} closed): "
                "empty the fingers and run it again"
            )
        self.move(0, speed=speed, force=FORCE_RANGE[0])
        if not 0 <= reached_open < reached_closed <= 255:
            raise HardwareError(f"{self._where}: calibration read open {reached_open}, closed {reached_closed}")
        self.open_position, self.closed_position = reached_open, reached_closed
        return Registers(reached_open, reached_closed)

    def __enter__(self) -> RobotiqGripper:
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def disconnect(self) -> None:
        """Close the socket (the gripper keeps its state)."""
        with self._lock:
            self._sock_close()

    def _sock_close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
