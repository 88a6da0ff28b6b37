"""Conversions to Foxglove messages, and the run log's refusals, without a run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from graspfill.errors import ConfigError
from graspfill.frames import make_transform, rotation_about
from graspfill.runlog import convert
from graspfill.runlog.writer import Live, RunLog


def test_poses_are_right_handed_frames_with_z_where_they_say() -> None:
    hole = convert.hole_pose([0.3, 0.1, 0.2], [1.0, 0.0, -0.2])
    assert np.allclose(hole[:3, 2], np.array([1.0, 0.0, -0.2]) / np.linalg.norm([1.0, 0.0, -0.2]))
    vertical = convert.hole_pose([0.0, 0.0, 0.0], [0.0, 0.0, -1.0])
    grasp = convert.grasp_pose([0.2, -0.4, 0.03], 1.2)
    for T in (hole, vertical, grasp):
        R = T[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(grasp[:3, 0], [np.cos(1.2), np.sin(1.2), 0.0]) and np.allclose(grasp[:3, 2], [0, 0, -1])


def _read_one(path: Path) -> tuple[int, object]:
    with path.open("rb") as f:
        ((_, _, message, decoded),) = make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
    return message.log_time, decoded


def test_a_transform_round_trips_through_its_quaternion(tmp_path: Path) -> None:
    T = make_transform(rotation_about([0.3, -0.5, 0.8], 2.1), [0.1, -0.2, 0.3])
    log = RunLog(tmp_path / "run.mcap")
    log.transforms([("base", "flange", T)], 12.5)
    log.close()
    log_time, message = _read_one(tmp_path / "run.mcap")
    (tr,) = message.transforms
    q = [tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w]
    assert np.allclose(Rotation.from_quat(q).as_matrix(), T[:3, :3])
    assert np.allclose([tr.translation.x, tr.translation.y, tr.translation.z], T[:3, 3])
    assert (tr.parent_frame_id, tr.child_frame_id) == ("base", "flange")
    assert log_time == 12_500_000_000 and (tr.timestamp.seconds, tr.timestamp.nanos) == (12, 500_000_000)


def test_depth_is_kept_in_millimetres_with_zero_for_no_reading(tmp_path: Path) -> None:
    depth = np.array([[0.0, 0.3004], [1.2346, 70.0]], dtype=np.float32)
    log = RunLog(tmp_path / "run.mcap")
    log.depth(depth, 1.0)
    log.close()
    _, image = _read_one(tmp_path / "run.mcap")
    mm = np.frombuffer(image.data, dtype="<u2").reshape(image.height, image.width)
    assert image.encoding == "16UC1" and mm.tolist() == [[0, 300], [1235, 65535]]  # beyond 65.5 m: clipped


def test_the_live_view_serves_loopback_only_and_a_log_needs_a_sink() -> None:
    with pytest.raises(ConfigError, match="loopback only"):
        Live(port=8765, host="0.0.0.0")
    with pytest.raises(ConfigError, match="0-65535"):
        Live(port=70000)
    with pytest.raises(ConfigError, match="a file, a live view or both"):
        RunLog(None)


def test_a_taken_live_port_is_a_one_line_error(tmp_path: Path) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        with pytest.raises(ConfigError, match=r"cannot listen on 127\.0\.0\.1:\d+ .*--live-port"):
            RunLog(tmp_path / "run.mcap", Live(port=taken.getsockname()[1]))
