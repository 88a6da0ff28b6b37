"""RealSenseCamera through the real pyrealsense2: frames enter the library's software device (z16 depth with its
depth units, rgb8 colour with its intrinsics), pass its syncer and alignment, and come out as the project's
RGBDFrame; a recording of them plays back through a real pipeline; a missing colour stream is refused."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from graspfill.errors import HardwareError
from graspfill.frames import Intrinsics, make_transform, rot_z
from graspfill.hardware.realsense import RealSenseCamera, color_to_rgb, depth_to_metres, intrinsics_from_profile

rs = pytest.importorskip(
    "pyrealsense2", reason="pyrealsense2 does not load here: it needs the system libusb-1.0-0 (scripts/setup.sh)"
)
from graspfill.hardware.rs_software import SoftwareD435, record  # noqa: E402

K = Intrinsics(fx=70.0, fy=71.0, cx=39.5, cy=29.5, width=80, height=60)


def render() -> tuple[np.ndarray, np.ndarray]:
    rgb = np.zeros((K.height, K.width, 3), np.uint8)
    rgb[..., 1] = 200
    rgb[5, 7] = [10, 20, 30]
    depth = np.full((K.height, K.width), 0.31234, np.float32)
    depth[:4] = 0.0  # no return
    depth[40, 50] = 4.0  # beyond max_depth
    return rgb, depth


class _Arm:
    def __init__(self) -> None:
        self.T = make_transform(rot_z(0.4), [0.2, -0.1, 0.5])

    def tool_pose(self) -> np.ndarray:
        return self.T


def camera(source: object = None, **kwargs: object) -> RealSenseCamera:
    kwargs.setdefault("warmup_frames", 2)
    return RealSenseCamera(_Arm(), width=K.width, height=K.height, source=source, **kwargs)  # type: ignore[arg-type]


def test_conversion_helpers() -> None:
    ri = rs.intrinsics()
    ri.fx, ri.fy, ri.ppx, ri.ppy, ri.width, ri.height = 615.2, 615.9, 421.3, 241.7, 848, 480
    k = intrinsics_from_profile(ri)
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == pytest.approx((615.2, 615.9, 421.3, 241.7, 848, 480))
    raw = np.array([[0, 1000, 4000], [250, 65535, 1]], dtype=np.uint16)
    depth = depth_to_metres(raw, 0.001, max_depth=3.0)
    np.testing.assert_allclose(depth, [[0.0, 1.0, 0.0], [0.25, 0.0, 0.001]], rtol=1e-6)
    with pytest.raises(HardwareError, match="depth scale"):
        depth_to_metres(raw, 0.0)
    bgr = np.zeros((2, 2, 3), np.uint8)
    bgr[..., 0] = 255
    assert color_to_rgb(bgr, "bgr8")[0, 0].tolist() == [0, 0, 255]
    with pytest.raises(HardwareError, match="yuyv"):
        color_to_rgb(bgr, "yuyv")


def test_capture_runs_the_real_library_on_simulator_frames() -> None:
    cam = camera(SoftwareD435(render, K, depth_units=0.0001))
    assert cam.streams == {"depth", "color"}  # both streams run, or the camera refuses to start
    assert cam.depth_scale == pytest.approx(0.0001)  # read from the depth sensor's option
    assert cam.intrinsics == pytest.approx(K)  # read back from the colour stream's profile
    frame = cam.capture()
    assert frame.rgb.shape == (60, 80, 3) and frame.rgb[5, 7].tolist() == [10, 20, 30]
    assert frame.depth.dtype == np.float32 and frame.depth[30, 30] == pytest.approx(0.3123, abs=1e-6)  # z16 counts
    assert frame.depth[0, 0] == 0.0 and frame.depth[40, 50] == 0.0  # invalid stays invalid; too far is dropped
    np.testing.assert_allclose(frame.T_base_tool, _Arm().T)
    assert frame.timestamp > 0
    cam.close()


def test_a_recording_plays_back_through_a_real_pipeline(tmp_path: Path) -> None:
    # Playback switches to "every frame, no real time" only once started: record enough that a loaded machine
    # still finds frames left in the file.
    path = record(tmp_path / "cell.db3", render, K, frames=60)
    cam = camera(playback=path, warmup_frames=1)
    assert cam.streams == {"depth", "color"} and cam.depth_scale == pytest.approx(0.001)
    frame = cam.capture()
    assert frame.depth[30, 30] == pytest.approx(0.312) and frame.rgb[5, 7].tolist() == [10, 20, 30]
    cam.close()


def test_a_missing_colour_stream_is_refused(tmp_path: Path) -> None:
    with pytest.raises(HardwareError, match=r"has no color stream \(it gave \['depth'\]\)"):
        camera(SoftwareD435(render, K, color=False))
    depth_only = record(tmp_path / "depth.db3", render, K, frames=2, color=False)
    with pytest.raises(HardwareError, match="cannot start RealSense recording"):
        camera(playback=depth_only)


def test_no_camera_plugged_in_is_a_hardware_error() -> None:
    with pytest.raises(HardwareError, match=r"cannot start a RealSense camera at 848x480@30 \(No device connected"):
        RealSenseCamera()


def test_missing_pyrealsense2_is_one_line_with_the_install_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # as if it were not installed
    with pytest.raises(HardwareError) as info:
        RealSenseCamera()
    assert "pyrealsense2 is not installed" in str(info.value)
    assert "pip install 'graspfill[hardware]'" in str(info.value) and "\n" not in str(info.value)
