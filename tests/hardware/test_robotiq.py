"""The Robotiq client against a socket server on 127.0.0.1 that speaks the URCap protocol and simulates the
fingers (motion over time, an object that blocks them, faults, a dropped connection)."""

from __future__ import annotations

import socket
import socketserver
import threading
import time
from collections.abc import Iterator

import pytest

from graspfill.errors import HardwareError
from graspfill.hardware.robotiq import (
    OBJ_AT_POSITION,
    OBJ_DETECTED_CLOSING,
    STROKE,
    RobotiqGripper,
    force_to_register,
    speed_to_register,
)


class FakeGripper:
    """Register-level model of a 2F-85: position moves toward PRE at a speed set by SPE; an object at
    `object_position` stops a closing motion there (OBJ 2)."""

    REGISTERS_PER_S = 3000.0  # fast, so tests stay short

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.act = 0
        self.sta = 0
        self.activated_at = 0.0
        self.pos = 0.0
        self.pre = 0
        self.spe = self.frc = 0
        self.obj = OBJ_AT_POSITION
        self.flt = 0
        self.moving_since: float | None = None
        self.object_position: int | None = None
        self.fault_on_next_move: int | None = None
        self.drop_after: int | None = None  # close the connection instead of answering the Nth next command
        self.commands: list[str] = []
        self.connections = 0

    def _update(self) -> None:
        now = time.monotonic()
        if self.sta == 1 and now - self.activated_at > 0.05:
            self.sta = 3
        if self.moving_since is None:
            return
        step = self.REGISTERS_PER_S * (0.2 + self.spe / 255) * (now - self.moving_since)
        self.moving_since = now
        direction = 1 if self.pre > self.pos else -1
        new = self.pos + direction * step
        blocked = self.object_position is not None and self.pos <= self.object_position <= self.pre
        if direction > 0 and blocked and new >= self.object_position:  # type: ignore[operator]
            self.pos, self.obj, self.moving_since = float(self.object_position), OBJ_DETECTED_CLOSING, None
            return
        if (new - self.pre) * direction >= 0:
            self.pos, self.obj, self.moving_since = float(self.pre), OBJ_AT_POSITION, None
        else:
            self.pos = new

    def handle(self, line: str) -> str:
        with self.lock:
            self._update()
            words = line.split()
            if words[:1] == ["GET"] and len(words) == 2:
                reg = words[1]
                value = {
                    "POS": round(self.pos),
                    "PRE": self.pre,
                    "OBJ": self.obj,
                    "STA": self.sta,
                    "ACT": self.act,
                }.get(reg)
                if reg == "FLT":
                    return f"FLT {self.flt:02X}"
                return f"{reg} {value}" if value is not None else "?"
            if words[:1] == ["SET"] and len(words) >= 3 and len(words) % 2 == 1:
                pairs = dict(zip(words[1::2], (int(v) for v in words[2::2]), strict=True))
                if "ACT" in pairs:
                    if pairs["ACT"] == 1 and self.act == 0:  # rising edge: (re)activate, clears faults
                        self.sta, self.activated_at, self.flt = 1, time.monotonic(), 0
                    elif pairs["ACT"] == 0:
                        self.sta = 0
                    self.act = pairs["ACT"]
                if "POS" in pairs:
                    self.pre = pairs["POS"]
                self.spe = pairs.get("SPE", self.spe)
                self.frc = pairs.get("FOR", self.frc)
                if pairs.get("GTO") == 1:
                    if self.sta != 3:
                        self.flt = 0x07
                    elif self.fault_on_next_move is not None:
                        self.flt, self.fault_on_next_move = self.fault_on_next_move, None
                    else:
                        self.obj, self.moving_since = 0, time.monotonic()
                return "ack"
            return "?"


@pytest.fixture
def fake() -> Iterator[tuple[FakeGripper, int]]:
    model = FakeGripper()

    class Handler(socketserver.StreamRequestHandler):
        def handle(self) -> None:
            model.connections += 1
            for raw in self.rfile:
                line = raw.decode().strip()
                model.commands.append(line)
                if model.drop_after is not None:
                    model.drop_after -= 1
                    if model.drop_after <= 0:
                        model.drop_after = None
                        self.request.shutdown(socket.SHUT_RDWR)
                        return
                self.wfile.write((model.handle(line) + "\n").encode())

    server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield model, server.server_address[1]
    server.shutdown()
    server.server_close()


def gripper(port: int, **kwargs: object) -> RobotiqGripper:
    return RobotiqGripper("127.0.0.1", port, timeout=1.0, poll_interval=0.005, **kwargs)  # type: ignore[arg-type]


def test_register_mappings() -> None:
    assert speed_to_register(0.020) == 0 and speed_to_register(0.150) == 255 and speed_to_register(1.0) == 255
    assert force_to_register(20.0) == 0 and force_to_register(235.0) == 255
    assert force_to_register(127.5) == 128  # half way
    g = RobotiqGripper.__new__(RobotiqGripper)
    g.open_position, g.closed_position = 3, 228
    assert g.width_to_position(STROKE) == 3 and g.width_to_position(0.0) == 228
    assert g.position_to_width(g.width_to_position(0.040)) == pytest.approx(0.040, abs=STROKE / 225)


def test_activation_then_open_and_close(fake: tuple[FakeGripper, int], no_network: None) -> None:
    model, port = fake
    g = gripper(port)
    assert model.sta == 3 and "SET ACT 1" in model.commands
    assert g.open() == pytest.approx(STROKE)
    width = g.open(0.040, speed=0.150)
    assert width == pytest.approx(0.040, abs=STROKE / 255)
    assert f"SET POS {g.width_to_position(0.040)} SPE 255 FOR {force_to_register(60.0)} GTO 1" in model.commands
    assert g.close() == pytest.approx(0.0)
    state = g.state()
    assert not state.object_detected and not state.moving
    g.disconnect()
    # A second client does not re-activate an active gripper
    before = model.commands.count("SET ACT 1")
    gripper(port).disconnect()
    assert model.commands.count("SET ACT 1") == before


def test_an_opening_started_returns_at_once_and_wait_finishes_it(fake: tuple[FakeGripper, int]) -> None:
    model, port = fake
    g = gripper(port)
    assert g.close() == pytest.approx(0.0)
    model.REGISTERS_PER_S = 300.0  # about 0.7 s for the whole stroke: slow enough to see it still moving
    g.start_open(0.050)
    state = g.state()
    assert state.moving and state.width < 0.045  # commanded, not there yet
    assert g.wait() == pytest.approx(0.050, abs=STROKE / 255)
    assert not g.state().moving
    assert g.wait() == pytest.approx(0.050, abs=STROKE / 255)  # nothing pending: where the fingers are
    g.disconnect()


def test_close_on_an_object_reports_detection_and_the_width(fake: tuple[FakeGripper, int]) -> None:
    model, port = fake
    g = gripper(port)
    g.open()
    model.object_position = 128  # a cartridge about 42 mm wide between the fingers
    width = g.close(force=100.0, speed=0.05)
    assert width == pytest.approx(g.position_to_width(128))
    assert 0.040 < width < 0.045
    assert g.state().object_detected
    assert model.frc == force_to_register(100.0) and model.spe == speed_to_register(0.05)


def test_a_fault_during_a_move_stops_then_is_cleared(fake: tuple[FakeGripper, int]) -> None:
    model, port = fake
    g = gripper(port)
    model.fault_on_next_move = 0x0E
    with pytest.raises(HardwareError, match="overcurrent"):
        g.close()
    assert g.fault() == 0x0E
    # The next command clears it with an ACT 0 -> ACT 1 edge and then moves
    n = len(model.commands)
    assert g.open() == pytest.approx(STROKE)
    later = model.commands[n:]
    assert (
        later.index("SET ACT 0")
        < later.index("SET ACT 1")
        < next(i for i, c in enumerate(later) if c.startswith("SET POS"))
    )
    assert model.flt == 0


def test_dropped_connection_reconnects_and_resends(fake: tuple[FakeGripper, int]) -> None:
    model, port = fake
    g = gripper(port)
    assert model.connections == 1
    model.drop_after = 1  # the next command gets no answer: the socket closes under the client
    assert g.open(0.060) == pytest.approx(0.060, abs=STROKE / 255)
    assert model.connections == 2


def test_unreachable_and_silent_grippers_are_hardware_errors() -> None:
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(HardwareError, match=f"127.0.0.1:{port} is unreachable"):
        gripper(port)
    with socket.socket() as silent:  # accepts but never answers
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        with pytest.raises(HardwareError, match="did not answer 'GET FLT'"):
            RobotiqGripper("127.0.0.1", silent.getsockname()[1], timeout=0.2)
