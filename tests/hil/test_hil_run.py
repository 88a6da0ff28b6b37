"""The whole job through the hardware backends on the simulated cell (`run --backend hil`), scored by the judge."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from graspfill.runlog.summary import summarize

pytest.importorskip("pyrealsense2", reason="pyrealsense2 does not load here (needs libusb-1.0: scripts/setup.sh)")

FIELD = Path(__file__).resolve().parents[2] / "scenarios" / "field.yaml"


@pytest.mark.slow
def test_a_short_run_through_the_hardware_backends_charges_a_hole(tmp_path: Path) -> None:
    from graspfill.runner import run_job

    out = tmp_path / "run"
    record = run_job(FIELD, 0, out, max_cycles=1, calib_views=12, backend="hil", hil_time_scale=2.0)
    assert record["backend"] == "hil"
    assert record["cartridges"], record["summary"]
    assert any(c["fill_ok"] for c in record["cartridges"]), record["cartridges"]
    assert record["calibration"]["translation_error_mm"] < 2.0  # calibrated through URRobot and the RealSense
    assert record["hil"]["motion_commands"] > 10 and record["hil"]["gripper_sets"] > 2
    assert json.loads((out / "run.json").read_text())["backend"] == "hil"
    assert list((out / "detections").glob("holes_*.png"))
    # the state trace, read from another RTDE receive interface while the job ran: the arm moved, the gripper closed
    lines = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
    assert record["trace"]["samples"] == len(lines) > 50
    assert {line["safety_mode"] for line in lines if "safety_mode" in line} >= {"NORMAL"}
    q = [line["q"] for line in lines if "q" in line]
    assert max(abs(a - b) for a, b in zip(q[0], max(q, key=lambda x: abs(x[0] - q[0][0])), strict=True)) > 0.3
    assert min(line["gripper"]["width"] for line in lines if "gripper" in line) < 0.05
    # the run log, fed by the same recorder as in the simulated cell, its state sampled from a thread
    log = summarize(out / "run.mcap")
    counts = {c["topic"]: c["messages"] for c in log["channels"]}
    assert counts["/joint_states"] > 50 and counts["/wrist/image"] >= 3 and counts["/wrist/annotations"] >= 2
    assert counts["/safety"] == counts["/joint_states"] and counts["/events"] > 20
    assert "/overview/image" not in counts  # the overview camera is the simulated cell's, not the hardware's


def test_a_hardware_run_leaves_run_json_and_a_state_trace(tmp_path: Path) -> None:
    """`hw_runner.run_here`, as `run --robot ur --execute` calls it, on the HIL cell; no cycle (max_cycles 0),
    so only the record is checked."""
    from graspfill.config import CalibrationResult, load_scenario
    from graspfill.hw_runner import run_here
    from graspfill.wiring import DEFAULT_GRASP_MODEL, DEFAULT_HOLE_MODEL, hil_devices, perception

    scenario = load_scenario(FIELD)
    senses = perception(DEFAULT_GRASP_MODEL, DEFAULT_HOLE_MODEL)
    devices = hil_devices(scenario, 0)
    try:
        nominal = devices.stand_ins.cell.arm.T_tool_camera_nominal.tolist()
        mount = CalibrationResult(T_tool_camera=nominal, method="nominal", n_views=0)
        record = run_here(devices, senses, mount, scenario, tmp_path, max_cycles=0, about={"robot_host": "hil"})
    finally:
        devices.close()
        senses.close()
    written = json.loads((tmp_path / "run.json").read_text())
    assert written["backend"] == "hil" and written["robot_host"] == "hil" and "report" in written
    assert record["trace"]["file"] == "trace.jsonl" and record["trace"]["samples"] >= 1
    first = json.loads((tmp_path / "trace.jsonl").read_text().splitlines()[0])
    assert len(first["q"]) == 6 and first["safety_mode"] == "NORMAL" and "gripper" in first
    assert written["log"]["file"] == "run.mcap"
    messages = [e.message for e in _events(tmp_path / "run.mcap")]
    assert messages[0] == "face started" and messages[-1].startswith("run ended: 0 of")


def _events(path: Path) -> list:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [d for _, _, _, d in reader.iter_decoded_messages(topics=["/events"], log_time_order=False)]
