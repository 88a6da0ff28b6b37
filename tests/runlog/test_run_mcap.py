"""The run log of a short simulated run, read back with the mcap reader: every channel there, stamps that increase
on the robot's clock, the frame tree at the grasp as run.json has it, and the same channels served live."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from graspfill.cli.main import app
from graspfill.errors import InputError
from graspfill.runlog.summary import summarize
from graspfill.runlog.writer import TOPICS

pytestmark = pytest.mark.slow


def _messages(path: Path, topics: list[str] | None = None) -> list[tuple[str, int, Any]]:
    """(topic, log time, decoded message) in file order; JSON channels decoded as dicts."""
    out = []
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
            out.append((channel.topic, message.log_time, message))
    return out


def _decoded(path: Path, topic: str) -> list[tuple[int, Any]]:
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=[topic], log_time_order=False)]


def _matrix(tr: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w]).as_matrix()
    T[:3, 3] = [tr.translation.x, tr.translation.y, tr.translation.z]
    return T


class Tree:
    """The frame tree as a viewer replays it: each child's latest pose at or before a time."""

    def __init__(self, path: Path) -> None:
        self.poses = [(t, tr.parent_frame_id, tr.child_frame_id, _matrix(tr))
                      for t, d in _decoded(path, "/tf") for tr in d.transforms]  # fmt: skip

    def at(self, child: str, t: int) -> np.ndarray:
        parent, T = next((p, T) for tt, p, c, T in reversed(self.poses) if c == child and tt <= t)
        return T if parent == "base" else self.at(parent, t) @ T


def test_every_channel_is_there_with_stamps_that_increase(short_field_run: dict) -> None:
    path = short_field_run["out"] / "run.mcap"
    record = short_field_run["record"]
    assert record["log"] == {"file": "run.mcap", "live_port": record["log"]["live_port"]}
    info = summarize(path)
    channels = {c["topic"]: c for c in info["channels"]}
    assert {t: c["schema"] for t, c in channels.items()} == TOPICS
    assert all(c["messages"] > 0 for c in channels.values()), channels
    # Wrist frames: only those the controller captured (P1, P2 and in-hand looks), each with depth and calibration.
    assert 3 <= channels["/wrist/image"]["messages"] == channels["/wrist/depth"]["messages"] <= 20
    # State at 10 Hz and the overview at 1 Hz of simulated time, over the controller's part of the run.
    robot_s = record["summary"]["robot_s"]
    assert info["duration_s"] == pytest.approx(robot_s, abs=0.2)
    assert channels["/joint_states"]["messages"] == pytest.approx(10 * robot_s, abs=3)
    assert channels["/overview/image"]["messages"] == pytest.approx(robot_s, abs=2)
    assert info["bytes"] < 5e6
    last: dict[str, int] = {}
    for topic, t, message in _messages(path):
        assert t >= last.get(topic, 0), f"{topic}: {t} after {last[topic]}"
        last[topic] = t
        if topic in ("/gripper", "/safety"):
            json.loads(message.data)
    safety = {json.loads(m.data)["mode"] for _, _, m in _messages(path, ["/safety"])}
    assert safety == {"NORMAL"}
    widths = [json.loads(m.data)["width_m"] for _, _, m in _messages(path, ["/gripper"])]
    assert min(widths) < 0.035 < max(widths)  # closed on a 32 mm cartridge, open wider between


def test_the_frame_tree_at_the_grasp_agrees_with_run_json(short_field_run: dict) -> None:
    """At the close on the cartridge, the logged grasp frame is run.json's grasp, and the TCP (base, flange,
    tcp) holds it across the jaws and at its axis, within 1 mm."""
    path = short_field_run["out"] / "run.mcap"
    tree = Tree(path)
    events = _decoded(path, "/events")
    cartridges = short_field_run["record"]["cartridges"]
    assert cartridges
    for c in cartridges:
        picking = next(t for t, e in events if e.message == f"cycle {c['index']}: pick started")
        close = next(t for t, e in events if t >= picking and "close_on_cartridge: gripper close" in e.message)
        G = tree.at(f"grasp_{c['index']}", close)
        grasp = c["grasp"]
        np.testing.assert_allclose(G[:3, 3], grasp["position"], atol=1e-3)
        assert np.arctan2(G[1, 0], G[0, 0]) == pytest.approx(grasp["yaw"], abs=1e-6)
        tcp = np.linalg.inv(G) @ tree.at("tcp", close)
        assert abs(tcp[0, 3]) < 1e-3  # across the jaws: on the grasp's centre line
        assert tcp[2, 3] == pytest.approx(grasp["opening"] / 2, abs=1e-3)  # at the cartridge's axis
        assert Rotation.from_matrix(tcp[:3, :3]).magnitude() < np.radians(1.0)
        hole = np.asarray(c["hole_estimate"]["point"])
        holes = [tree.at(f"hole_{i}", close)[:3, 3] for i in range(short_field_run["record"]["holes_detected"])]
        assert min(np.linalg.norm(h - hole) for h in holes) < 1e-3


def test_the_cycle_events_say_each_phase_and_the_failure_kind(short_field_run: dict) -> None:
    messages = [e.message for _, e in _decoded(short_field_run["out"] / "run.mcap", "/events")]
    for phase in ("face", "survey", "pick", "transfer", "fill", "home"):
        assert any(f"{phase} started" in m for m in messages) and any(f"{phase} ended" in m for m in messages)
    assert any(m.startswith("cycle 0: pushed to depth") for m in messages)
    assert messages[-1].startswith("run ended: 1 of")
    thumbnail = short_field_run["record"]["cartridges"][0]["thumbnail"]
    assert (short_field_run["out"] / thumbnail).read_bytes()[:2] == b"\xff\xd8"  # a JPEG


def test_the_live_view_advertised_every_channel(short_field_run: dict) -> None:
    assert short_field_run["advertised"] == TOPICS


def test_log_summary_prints_channels_counts_and_duration(short_field_run: dict) -> None:
    path = short_field_run["out"] / "run.mcap"
    result = CliRunner().invoke(app, ["log", "summary", str(path), "--json"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.output)
    assert printed["channels"] == summarize(path)["channels"] and printed["duration_s"] > 10
    assert printed["metadata"]["run"] == {"scenario": "field", "seed": "1", "backend": "sim"}
    text = CliRunner().invoke(app, ["log", "summary", str(path)])
    assert "/joint_states" in text.output and "foxglove.FrameTransforms" in text.output


def test_log_summary_refuses_what_is_not_a_run_log(tmp_path: Path) -> None:
    bad = tmp_path / "run.mcap"
    bad.write_bytes(b"not an mcap file")
    with pytest.raises(InputError, match="not a readable MCAP file"):
        summarize(bad)
    with pytest.raises(InputError, match="no run log"):
        summarize(tmp_path / "missing.mcap")
