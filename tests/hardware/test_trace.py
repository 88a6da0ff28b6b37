"""The state trace: the arm from its own RTDE receive interface and the gripper over its socket, at a fixed rate,
through a protective stop and a network drop."""

from __future__ import annotations

import json
import time
from pathlib import Path

from graspfill.hardware.robotiq import RobotiqGripper
from graspfill.hardware.trace import StateTrace
from graspfill.hil.robotiq_model import Robotiq2F85Model
from graspfill.hil.rtde_standin import RtdeReceiveStandIn, stand_in
from graspfill.hil.urcap_server import UrcapServer


def test_the_trace_samples_arm_and_gripper_at_its_rate_through_a_stop(tmp_path: Path) -> None:
    controller, _control, _receive = stand_in()
    path = tmp_path / "trace.jsonl"
    with UrcapServer(Robotiq2F85Model(activation_s=0.05)) as server:
        gripper = RobotiqGripper("127.0.0.1", server.port, timeout=1.0, poll_interval=0.005)
        try:
            with StateTrace(RtdeReceiveStandIn(controller), gripper, path, hz=50.0) as trace:
                time.sleep(0.3)
                controller.trigger_protective_stop()
                time.sleep(0.2)
            lines = [json.loads(line) for line in path.read_text().splitlines()]
        finally:
            gripper.disconnect()
    assert trace.samples == len(lines) and 15 <= len(lines) <= 30  # 0.5 s at 50 Hz, on a loaded machine too
    modes = [line["safety_mode"] for line in lines]
    assert modes[0] == "NORMAL" and modes[-1] == "PROTECTIVE_STOP"
    first = lines[0]
    assert len(first["q"]) == 6 and len(first["tcp"]) == 6 and first["robot_mode"] == "RUNNING"
    assert first["gripper"]["width"] > 0.08  # activation leaves the fingers open
    stamps = [line["controller_t"] for line in lines]
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    assert trace.summary()["file"] == "trace.jsonl"


def test_a_failed_read_is_a_line_with_its_error_and_the_trace_goes_on(tmp_path: Path) -> None:
    class Broken:
        def __getattr__(self, name: str) -> object:
            raise RuntimeError("RTDE receive: connection lost")

    with StateTrace(Broken(), None, tmp_path / "t.jsonl", hz=100.0) as trace:
        time.sleep(0.1)
    lines = [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()]
    assert len(lines) >= 3 and all("connection lost" in line["arm_error"] for line in lines)
    assert trace.errors == len(lines)
