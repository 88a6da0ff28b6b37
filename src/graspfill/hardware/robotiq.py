"""Robotiq 2F-85 `Gripper` over the URCap socket protocol (TCP port 63352 on the UR controller).

The URCap speaks plain text, one command per line: `SET ACT 1`, `SET POS 128 SPE 255 FOR 100 GTO 1` -> `ack`;
`GET POS` -> `POS 128`, `GET OBJ` -> `OBJ 2`, `GET STA` -> `STA 3`, `GET FLT` -> `FLT 00`. Registers are 0-255:
position 0 is fully open (85 mm) and 255 fully closed; speed spans 20-150 mm/s and force 20-235 N.
No package is needed: this is a socket client, so it works wherever the controller is reachable.
"""

from __future__ import annotations

import logging
import socket
import threading
import time

from graspfill.errors import HardwareError
from graspfill.interfaces import GripperState

log = logging.getLogger(__name__)

URCAP_PORT = 63352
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
    0x05: "action delayed: activation must complete first",
    0x06: "action delayed: the activation bit must be set",
    0x07: "the activation bit must be set before an action",
    0x08: "maximum operating temperature exceeded",
    0x09: "no communication for at least 1 s",
    0x0A: "under minimum operating voltage",
    0x0B: "automatic release in progress",
    0x0C: "internal fault: contact Robotiq support",
    0x0D: "activation fault: check that nothing blocks the fingers",
    0x0E: "overcurrent triggered",
    0x0F: "automatic release completed",
}


def _to_register(value: float, lo: float, hi: float) -> int:
    return round((min(max(value, lo), hi) - lo) / (hi - lo) * 255)


def speed_to_register(speed: float) -> int:
    """Finger speed in m/s (clamped to 20-150 mm/s) to the SPE register."""
    return _to_register(speed, *SPEED_RANGE)


def force_to_register(force: float) -> int:
    """Grip force in N (clamped to 20-235 N) to the FOR register."""
    return _to_register(force, *FORCE_RANGE)


def describe_fault(code: int) -> str:
    return FAULTS.get(code, f"fault 0x{code:02X} (see the 2F-85 manual, gFLT register)")


class RobotiqGripper:
    """A 2F-85 behind its URCap socket. Implements `graspfill.interfaces.Gripper`.

    `open_position` / `closed_position` are the registers at which this gripper is fully open / closed (after an
    auto-calibration they are usually not 0 and 255); widths map linearly between them over the 85 mm stroke.
    """

    def __init__(
        self,
        host: str,
        port: int = URCAP_PORT,
        *,
        timeout: float = 2.0,
        move_timeout: float = 5.0,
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
        self.timeout, self.move_timeout, self.activation_timeout = timeout, move_timeout, activation_timeout
        self.poll_interval = poll_interval
        self.reconnect_attempts = reconnect_attempts
        self.default_speed, self.default_force = default_speed, default_force
        self.open_position, self.closed_position = open_position, closed_position
        self.max_width = STROKE
        self._sock: socket.socket | None = None
        self._buffer = b""
        self._pending: int | None = None
        """The target of a move sent by `start_open` and not yet waited for."""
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
        self._sock.settimeout(self.timeout)
        self._buffer = b""

    def _exchange(self, command: str) -> str:
        """Send one line and read one reply line."""
        assert self._sock is not None
        self._sock.sendall(command.encode("ascii") + b"\n")
        while b"\n" not in self._buffer:
            chunk = self._sock.recv(1024)
            if not chunk:
                raise ConnectionResetError("connection closed by the gripper")
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return line.decode("ascii", errors="replace").strip()

    def command(self, command: str) -> str:
        """Send a command and return its reply, reconnecting after a dropped connection (commands are idempotent,
        so resending is safe). A timeout or a connection that stays down is a HardwareError."""
        with self._lock:
            for attempt in range(self.reconnect_attempts + 1):
                try:
                    if self._sock is None:
                        self._connect()
                    return self._exchange(command)
                except TimeoutError:
                    self._sock_close()
                    raise HardwareError(f"{self._where} did not answer {command!r} within {self.timeout:g} s") from None
                except OSError as exc:  # reset, broken pipe, closed: reconnect and resend
                    log.warning("%s: %s during %r, reconnecting (attempt %d)", self._where, exc, command, attempt + 1)
                    self._sock_close()
            raise HardwareError(f"{self._where}: connection lost and {self.reconnect_attempts} reconnections failed")

    def _set(self, **registers: int) -> None:
        text = "SET " + " ".join(f"{name.upper()} {int(value)}" for name, value in registers.items())
        reply = self.command(text)
        if reply != "ack":
            raise HardwareError(f"{self._where} refused {text!r}: replied {reply!r}")

    def _get(self, register: str) -> int:
        reply = self.command(f"GET {register}")
        parts = reply.split()
        if len(parts) != 2 or parts[0] != register:
            raise HardwareError(f"{self._where}: unexpected reply {reply!r} to 'GET {register}'")
        try:
            return int(parts[1], 16) if register == "FLT" else int(parts[1])
        except ValueError:
            raise HardwareError(f"{self._where}: unexpected reply {reply!r} to 'GET {register}'") from None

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

    def activate(self) -> None:
        """Activate (the fingers open and close once to find their stroke) unless already active; clear faults."""
        if self.fault() != 0:
            self.clear_fault()
            return
        if self.is_active():
            return
        self._set(act=1)
        self._wait_active()

    def clear_fault(self) -> None:
        """Clear a fault the way the manual prescribes: a rising edge of the activation bit (ACT 0 then ACT 1)."""
        code = self.fault()
        self._set(act=0)
        self._set(act=1)
        self._wait_active()
        remaining = self.fault()
        if remaining != 0:
            raise HardwareError(f"{self._where}: fault {describe_fault(remaining)} persists after a reset")
        if code:
            log.info("%s: cleared fault 0x%02X (%s)", self._where, code, describe_fault(code))

    def _wait_active(self) -> None:
        deadline = time.monotonic() + self.activation_timeout
        while time.monotonic() < deadline:
            if self.status() == STA_ACTIVE:
                return
            code = self.fault()
            if code not in (0, 0x05, 0x06):  # "delayed" codes are normal while activating
                raise HardwareError(f"{self._where}: activation failed: {describe_fault(code)}")
            time.sleep(self.poll_interval)
        raise HardwareError(f"{self._where} did not finish activating within {self.activation_timeout:g} s")

    # ----- motion -----
    def move(self, position: int, speed: float | None = None, force: float | None = None) -> tuple[int, int]:
        """Go to a POS register value and wait until the fingers stop; returns (position reached, OBJ status)."""
        return self._await(self._command(position, speed, force))

    def _command(self, position: int, speed: float | None, force: float | None) -> int:
        """Send a move (activating or clearing a fault first); returns the target register value."""
        target = min(max(int(position), 0), 255)
        if self.fault() != 0:
            self.clear_fault()
        elif not self.is_active():
            self.activate()
        spe = speed_to_register(self.default_speed if speed is None else speed)
        frc = force_to_register(self.default_force if force is None else force)
        self._set(pos=target, spe=spe, **{"for": frc}, gto=1)
        self._pending = target
        return target

    def _await(self, target: int) -> tuple[int, int]:
        self._pending = None
        deadline = time.monotonic() + self.move_timeout
        while time.monotonic() < deadline:
            code = self.fault()
            if code != 0:
                raise HardwareError(f"{self._where} faulted during a move: {describe_fault(code)}")
            # Until PRE echoes the new target, OBJ still describes the previous move.
            if self._get("PRE") == target:
                obj = self.object_status()
                if obj != OBJ_MOVING:
                    return self.position(), obj
            time.sleep(self.poll_interval)
        raise HardwareError(f"{self._where}: the fingers did not stop within {self.move_timeout:g} s")

    def open(self, width: float | None = None, speed: float | None = None) -> float:
        """Open to `width` metres (fully when None); returns the width reached."""
        self.start_open(width, speed)
        return self.wait()

    def start_open(self, width: float | None = None, speed: float | None = None) -> None:
        """Command the opening and return at once (the fingers move while the arm does); `wait` finishes it."""
        self._command(self.open_position if width is None else self.width_to_position(width), speed, None)

    def wait(self) -> float:
        """Until the fingers stop at the last command sent by `start_open`; returns the width reached."""
        if self._pending is None:
            return self.position_to_width(self.position())
        reached, _ = self._await(self._pending)
        return self.position_to_width(reached)

    def close(self, force: float | None = None, speed: float | None = None) -> float:
        """Close until blocked by an object or fully closed; returns the width reached."""
        reached, _ = self.move(self.closed_position, speed=speed, force=force)
        return self.position_to_width(reached)

    def state(self) -> GripperState:
        obj = self.object_status()
        return GripperState(
            width=self.position_to_width(self.position()),
            object_detected=obj in (OBJ_DETECTED_OPENING, OBJ_DETECTED_CLOSING),
            moving=obj == OBJ_MOVING,
        )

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
