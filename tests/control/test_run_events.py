"""What the controller tells `Hooks.on_event`, and the run log a `runlog.Recorder` makes of it, on the fake cell."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fakes import (
    CELL,
    GEOMETRY,
    T_TOOL_CAMERA,
    FakeCamera,
    FakeGraspDetector,
    FakeGripper,
    FakeHoleDetector,
    FakeRobot,
    face_localiser,
    make_world,
)
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from test_controller import build

from graspfill.control.controller import TaskController
from graspfill.control.records import EVENTS, Hooks
from graspfill.control.settings import ControllerConfig
from graspfill.runlog.recorder import Recorder
from graspfill.runlog.summary import summarize
from graspfill.runlog.writer import RunLog


def test_events_follow_the_phases_and_the_motions() -> None:
    seen: list[tuple[str, dict[str, Any]]] = []
    controller, robot, _ = build(make_world(n=1), hooks=Hooks(on_event=lambda kind, data: seen.append((kind, data))))
    report = controller.run()
    assert report.filled_holes == [0]
    kinds = [k for k, _ in seen]
    assert set(kinds) <= set(EVENTS) and {"holes_placed", "grasps_placed", "pick_chosen"} <= set(kinds)
    phases = [(k, d["phase"], d["cycle"]) for k, d in seen if k.startswith("phase_")]
    started = [(p, c) for k, p, c in phases if k == "phase_started"]
    assert started == [
        ("face", None), ("reach", None), ("survey", 0), ("pick", 0), ("transfer", 0), ("fill", 0), ("home", None)
    ]  # fmt: skip
    assert [(p, c) for k, p, c in phases if k == "phase_ended"] == started  # each ended, none with an error
    assert all(d["error"] is None for k, d in seen if k == "phase_ended")
    # every motion that started ended, and the last move ended where the robot now is
    assert kinds.count("motion_started") >= kinds.count("motion_ended") > 10
    last_move = next(d["step"] for k, d in reversed(seen) if k == "motion_ended" and d["step"].action == "move")
    np.testing.assert_allclose(last_move.target[:3, 3], robot.tool_pose()[:3, 3], atol=1e-6)
    pick = next(d for k, d in seen if k == "pick_chosen")
    assert pick["cycle"] == 0 and pick["hole_index"] == 0
    np.testing.assert_allclose(pick["grasp"].position, report.outcomes[0].grasp["position"])


def test_a_failed_phase_ends_with_its_error() -> None:
    seen: list[tuple[str, dict[str, Any]]] = []
    world = make_world(n=1)
    controller, _, _ = build(world, fail_closes=100, max_grasp_attempts=2,
                             hooks=Hooks(on_event=lambda kind, data: seen.append((kind, data))))  # fmt: skip
    report = controller.run(max_cycles=1)
    assert report.outcomes[0].failure is not None and report.outcomes[0].failure.value == "grasp_failed"
    started = [d["phase"] for k, d in seen if k == "phase_started" and d["cycle"] == 0]
    assert started == ["survey", "pick", "put_back", "survey", "pick", "put_back"]


def _decoded(path: Path, topic: str) -> list[tuple[int, Any]]:
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=[topic], log_time_order=False)]


def test_a_recorder_logs_a_failed_run_on_the_robots_clock(tmp_path: Path) -> None:
    """The fake robot's clock stamps every message; the failure kind is an error line; a thumbnail per cycle."""
    world = make_world(n=1)
    robot = FakeRobot()
    gripper = FakeGripper(world, robot, fail_closes=100)
    log = RunLog(tmp_path / "run.mcap")
    recorder = Recorder(log, robot, gripper, T_TOOL_CAMERA, GEOMETRY.T_tool_tcp, thumbnails=tmp_path / "thumbnails")
    config = ControllerConfig(geometry=GEOMETRY, cartridge_sizes=((0.032, 0.12),), max_grasp_attempts=2,
                              trusted_in_hand_min_points=200)  # fmt: skip
    controller = TaskController(
        robot, gripper, recorder.camera(FakeCamera(world, robot)), FakeGraspDetector(world), FakeHoleDetector(world),
        face_localiser, T_TOOL_CAMERA, CELL, config, recorder.hooks(),
    )  # fmt: skip
    report = controller.run(max_cycles=1)
    recorder.sample()
    recorder.run_ended(report)
    log.close()

    info = summarize(tmp_path / "run.mcap")
    counts = {c["topic"]: c["messages"] for c in info["channels"]}
    assert counts["/events"] > 20 and counts["/wrist/image"] >= 2 and counts["/wrist/annotations"] >= 2
    assert counts["/wrist/depth"] == counts["/wrist/image"] == counts["/wrist/calibration"]
    assert counts["/joint_states"] == counts["/safety"] == counts["/gripper"] == 1
    assert info["end_s"] == pytest.approx(robot.elapsed(), abs=1e-9) and info["start_s"] == 0.0
    events = _decoded(tmp_path / "run.mcap", "/events")
    assert [t for t, _ in events] == sorted(t for t, _ in events)
    failed = [d for _, d in events if d.level == 4]  # Error
    assert len(failed) == 1 and "cycle 0 failed: grasp_failed" in failed[0].message
    assert (
        recorder.thumbnails == {0: "thumbnails/cycle_00.jpg"} and (tmp_path / "thumbnails" / "cycle_00.jpg").is_file()
    )
    # the frame tree names the chosen grasp of the cycle where the controller placed it
    tf = [tr for _, d in _decoded(tmp_path / "run.mcap", "/tf") for tr in d.transforms]
    grasp = [tr for tr in tf if tr.child_frame_id == "grasp_0"][-1]
    position = report.outcomes[0].grasp["position"]
    assert np.allclose([grasp.translation.x, grasp.translation.y, grasp.translation.z], position, atol=1e-9)
    assert {"flange", "camera", "tcp", "hole_0", "target", "seen_grasp_0"} <= {tr.child_frame_id for tr in tf}
