"""The Robotiq client against the byte-faithful URCap server on 127.0.0.1 (no line end after a reply, decimal
values, replies split inside the number, a server that never answers, a dropped connection) and the 2F-85
register model behind it (finger stops, speeds, PRE lag, activation, faults)."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest

from graspfill.errors import HardwareError
from graspfill.hardware import urcap
from graspfill.hardware.robotiq import STROKE, Registers, RobotiqGripper, force_to_register, speed_to_register
from graspfill.hil.robotiq_model import Robotiq2F85Model
from graspfill.hil.urcap_server import UrcapServer

FAST = 10.0  # the model's clock runs this much faster than the wall clock, so that strokes take tens of ms


def fast_model(**kwargs: object) -> Robotiq2F85Model:
    return Robotiq2F85Model(clock=lambda: FAST * time.monotonic(), **kwargs)  # type: ignore[arg-type]


@pytest.fixture
def server() -> Iterator[UrcapServer]:
    with UrcapServer(fast_model()) as srv:
        yield srv


def gripper(port: int, **kwargs: object) -> RobotiqGripper:
    return RobotiqGripper("127.0.0.1", port, timeout=1.0, poll_interval=0.005, **kwargs)  # type: ignore[arg-type]


def test_reply_framing_is_complete_by_content() -> None:
    R = urcap.Reply
    assert urcap.expected_reply("GET POS") == "POS" and urcap.expected_reply("SET POS 3 GTO 1") == "ack"
    assert urcap.expected_reply("GET NOPE") is None and urcap.expected_reply("SET POS") is None
    assert urcap.classify("ack", b"ack") is R.COMPLETE and urcap.classify("ack", b"ac") is R.PARTIAL
    assert urcap.classify("POS", b"POS") is R.PARTIAL and urcap.classify("POS", b"POS ") is R.PARTIAL
    assert urcap.classify("POS", b"POS 12") is R.MAYBE  # may still become POS 123
    assert urcap.classify("POS", b"POS 26") is R.COMPLETE  # 26x would exceed 255
    assert urcap.classify("POS", b"POS 228") is R.COMPLETE and urcap.classify("OBJ", b"OBJ 0") is R.COMPLETE
    assert urcap.classify("FLT", b"FLT 1") is R.MAYBE and urcap.classify("FLT", b"FLT 14") is R.COMPLETE
    assert urcap.classify("FLT", b"FLT 7") is R.COMPLETE and urcap.classify("POS", b"POS 12\n") is R.COMPLETE
    assert urcap.classify("POS", b"OBJ 3") is R.WRONG and urcap.classify("ack", b"?") is R.WRONG
    assert urcap.parse_value("FLT", b"FLT 14") == 14  # decimal: the manual's 0x0E


def test_the_server_sends_no_line_end() -> None:
    with UrcapServer(fast_model()) as srv, socket.create_connection(("127.0.0.1", srv.port), timeout=1.0) as s:
        s.sendall(b"GET STA\n")
        assert s.recv(1024) == b"STA 0"
        s.sendall(b"SET ACT 1\n")
        assert s.recv(1024) == b"ack"


def test_register_mappings() -> None:
    assert speed_to_register(0.020) == 0 and speed_to_register(0.150) == 255 and speed_to_register(1.0) == 255
    assert force_to_register(20.0) == 0 and force_to_register(235.0) == 255
    assert force_to_register(127.5) == 128  # half way
    g = RobotiqGripper.__new__(RobotiqGripper)
    g.open_position, g.closed_position = 3, 228
    assert g.width_to_position(STROKE) == 3 and g.width_to_position(0.0) == 228
    assert g.position_to_width(g.width_to_position(0.040)) == pytest.approx(0.040, abs=STROKE / 225)


def test_activation_then_open_and_close(server: UrcapServer, no_network: None) -> None:
    g = gripper(server.port, open_position=3, closed_position=228)
    assert server.fingers.get("STA") == 3 and "SET ACT 1" in server.commands
    assert g.open() == pytest.approx(STROKE)
    width = g.open(0.040, speed=0.150)
    assert width == pytest.approx(0.040, abs=STROKE / 225)
    assert f"SET POS {g.width_to_position(0.040)} SPE 255 FOR {force_to_register(60.0)} GTO 1" in server.commands
    assert g.close() == pytest.approx(0.0)
    state = g.state()
    assert not state.object_detected and not state.moving
    g.disconnect()
    before = server.commands.count("SET ACT 1")
    gripper(server.port).disconnect()  # a second client does not re-activate an active gripper
    assert server.commands.count("SET ACT 1") == before


def test_replies_split_inside_the_number_are_read_whole() -> None:
    model = fast_model()
    with UrcapServer(model, split_gap_s=0.004) as srv:
        g = gripper(srv.port, open_position=3, closed_position=228)
        assert g.close() == pytest.approx(0.0)
        assert g.position() == 228  # "POS 22" + "8": not read as 22
        assert g.fault() == 0 and g.open() == pytest.approx(STROKE)
        assert g.position() == 3
        model.regs["FLT"] = 14
        assert g.fault() == 14  # "FLT 1" + "4"


def test_calibration_reads_the_finger_stops_and_fixes_the_width_check(server: UrcapServer) -> None:
    model: Robotiq2F85Model = server.fingers  # type: ignore[assignment]
    uncalibrated = gripper(server.port)
    registers = uncalibrated.calibrate(speed=0.15)
    assert registers == Registers(3, 228)
    assert (uncalibrated.open_position, uncalibrated.closed_position) == (3, 228)
    assert server.commands[-1].startswith("GET") and uncalibrated.position() == 3  # left open
    model.object_width = 0.040
    calibrated = gripper(server.port, open_position=3, closed_position=228)
    assert calibrated.close() == pytest.approx(0.040, abs=0.0005)
    naive = gripper(server.port)  # 0/255: the same fingers read millimetres off
    assert abs(naive.position_to_width(naive.position()) - 0.040) > 0.003


def test_a_fault_with_a_cartridge_in_the_hand_is_not_cleared_by_reactivation(server: UrcapServer) -> None:
    model: Robotiq2F85Model = server.fingers  # type: ignore[assignment]
    g = gripper(server.port, open_position=3, closed_position=228)
    g.open()
    model.object_width = 0.040
    g.close()
    assert g.state().object_detected
    model.regs["FLT"] = 14  # overcurrent while holding
    n = len(server.commands)
    with pytest.raises(HardwareError, match=r"cartridge possibly in the fingers.*not re-activating"):
        g.open()
    assert not any(c.startswith(("SET ACT", "SET POS")) for c in server.commands[n:])
    assert model.object_width == 0.040  # still held


def test_a_fault_with_empty_fingers_is_cleared_then_the_move_runs(server: UrcapServer) -> None:
    model: Robotiq2F85Model = server.fingers  # type: ignore[assignment]
    g = gripper(server.port, open_position=3, closed_position=228)
    g.close()  # on nothing: fully closed
    model.fault_on_next_move = 14
    with pytest.raises(HardwareError, match="overcurrent"):
        g.open(0.080)  # a fault while opening: nothing can be held
    assert g.fault() == 14
    n = len(server.commands)
    assert g.open(0.060) == pytest.approx(0.060, abs=STROKE / 225)
    later = server.commands[n:]
    first_move = next(i for i, c in enumerate(later) if c.startswith("SET POS"))
    assert later.index("SET ACT 0") < later.index("SET ACT 1") < first_move
    assert model.get("FLT") == 0


def test_dropped_connection_reconnects_and_resends(server: UrcapServer) -> None:
    g = gripper(server.port)
    assert server.connections == 1
    server.drop_next = 1  # the next command gets no answer: the socket closes under the client
    assert g.open(0.060) == pytest.approx(0.060, abs=STROKE / 255)
    assert server.connections == 2


def test_unreachable_and_silent_grippers_are_hardware_errors() -> None:
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(HardwareError, match=f"127.0.0.1:{port} is unreachable"):
        gripper(port)
    with UrcapServer(fast_model(), silent=True) as srv:
        t0 = time.monotonic()
        with pytest.raises(HardwareError, match=r"did not answer 'GET FLT' within 0.2 s") as info:
            RobotiqGripper("127.0.0.1", srv.port, timeout=0.2)
        assert 0.15 < time.monotonic() - t0 < 1.0 and "\n" not in str(info.value)
        assert srv.commands == ["GET FLT"]


def test_a_full_stroke_takes_the_real_time() -> None:
    model = Robotiq2F85Model(activation_s=0.05)
    with UrcapServer(model) as srv:
        g = gripper(srv.port, open_position=3, closed_position=228)
        g.close(speed=0.150)
        t0 = time.monotonic()
        g.open(speed=0.150)
        assert 0.85 * STROKE / 0.150 < time.monotonic() - t0 < STROKE / 0.150 + 0.5  # 85 mm at 150 mm/s
