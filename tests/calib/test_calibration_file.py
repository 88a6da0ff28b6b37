"""The calibration file: the project's fields and easy_handeye's (frames, translation, quaternion) agree, files
written before the ROS keys still load, and `graspfill calibrate` writes one that `run`'s loader reads."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from graspfill.config import CalibrationResult, load_model, save_model
from graspfill.errors import ConfigError
from graspfill.frames import make_transform

GRASPFILL = [sys.executable, "-m", "graspfill.cli.main"]
# A camera 6.5 cm off the flange axis, turned 95 deg about tool z and tilted 11 deg (qw near 0.7, not 1).
T_MOUNT = make_transform(Rotation.from_euler("zx", [95.0, -11.0], degrees=True).as_matrix(), (0.004, -0.065, 0.035))


def _assert_ros_fields_match(data: dict, T: np.ndarray) -> None:
    assert data["eye_on_hand"] is True
    assert data["robot_effector_frame"] == "tool0"
    assert data["tracking_base_frame"] == "camera_color_optical_frame"
    t = data["transformation"]
    np.testing.assert_allclose([t["x"], t["y"], t["z"]], T[:3, 3], atol=1e-12)
    q = np.array([t["qx"], t["qy"], t["qz"], t["qw"]])
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), T[:3, :3], atol=1e-12)


def _about_axis(angle_deg: float) -> np.ndarray:
    rotation = Rotation.from_rotvec(np.deg2rad(angle_deg) * np.array([0.6, -0.8, 0.0]))
    return make_transform(rotation.as_matrix(), (0.004, -0.065, 0.035))


# Near and at 180 deg the quaternion comes from the small-trace branch, where a sign slip would flip an axis.
@pytest.mark.parametrize("T", [T_MOUNT, _about_axis(179.9), _about_axis(180.0)], ids=["mount", "179.9", "180"])
def test_written_file_round_trips_with_consistent_ros_fields(tmp_path: Path, T: np.ndarray) -> None:
    result = CalibrationResult(T_tool_camera=T.tolist(), method="park", n_views=12, residual_translation_mm=0.3)
    path = save_model(result, tmp_path / "calib.yaml")
    _assert_ros_fields_match(yaml.safe_load(path.read_text()), T)
    loaded = load_model(path, CalibrationResult)
    np.testing.assert_allclose(loaded.matrix(), T, atol=1e-12)
    assert loaded.n_views == 12 and loaded.residual_translation_mm == pytest.approx(0.3)


def test_file_without_ros_keys_still_loads(tmp_path: Path) -> None:
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump({"T_tool_camera": T_MOUNT.tolist(), "method": "park", "n_views": 10}))
    loaded = load_model(path, CalibrationResult)
    _assert_ros_fields_match(loaded.model_dump(mode="json"), T_MOUNT)


def test_transformation_disagreeing_with_the_matrix_is_refused(tmp_path: Path) -> None:
    data = CalibrationResult(T_tool_camera=T_MOUNT.tolist(), method="park", n_views=10).model_dump(mode="json")
    data["transformation"]["x"] += 0.002  # 2 mm
    path = tmp_path / "edited.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"disagrees with T_tool_camera by 2\.000 mm"):
        load_model(path, CalibrationResult)


def test_eye_to_hand_file_is_refused(tmp_path: Path) -> None:
    data = CalibrationResult(T_tool_camera=T_MOUNT.tolist(), method="park", n_views=10).model_dump(mode="json")
    data["eye_on_hand"] = False
    path = tmp_path / "eye_to_hand.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="eye_on_hand"):
        load_model(path, CalibrationResult)


def test_calibrate_on_hardware_needs_execute(tmp_path: Path) -> None:
    out = subprocess.run(
        [*GRASPFILL, "calibrate", "--robot", "ur", "--robot-host", "127.0.0.1", "--camera", "realsense",
         "--out", str(tmp_path / "calib.yaml")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "ConfigError" in out.stderr and "--execute" in out.stderr
    assert not (tmp_path / "calib.yaml").exists()


def test_calibrate_through_the_hardware_backends_writes_what_run_reads(tmp_path: Path) -> None:
    path = tmp_path / "calib.yaml"
    out = subprocess.run(
        [*GRASPFILL, "calibrate", "--backend", "hil", "--poses", "8", "--out", str(path), "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    loaded = load_model(path, CalibrationResult)  # what `run --calib` and `run --robot ur --calib` call
    assert loaded.method == "park" and loaded.n_views >= 5
    assert loaded.residual_translation_mm is not None and loaded.residual_translation_mm < 1.0
    _assert_ros_fields_match(yaml.safe_load(path.read_text()), loaded.matrix())
    record = yaml.safe_load(out.stdout)  # JSON is YAML
    assert record["backend"] == "hil"
    assert record["methods"]["park"]["translation_error_mm"] < 2.0
