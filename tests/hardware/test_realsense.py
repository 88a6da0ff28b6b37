"""RealSenseCamera: the missing-package error, the conversion helpers, and a whole capture through a fake
pyrealsense2 module (streams, alignment, depth scale, intrinsics from the colour profile, pose from the robot)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from graspfill.errors import HardwareError
from graspfill.frames import make_transform, rot_z
from graspfill.hardware.realsense import RealSenseCamera, color_to_rgb, depth_to_metres, intrinsics_from_profile

RS_INTR = SimpleNamespace(fx=615.2, fy=615.9, ppx=421.3, ppy=241.7, width=848, height=480, model=2, coeffs=[0.0] * 5)


def test_missing_pyrealsense2_is_one_line_with_the_install_hint() -> None:
    with pytest.raises(HardwareError) as info:
        RealSenseCamera()
    assert "pyrealsense2 is not installed" in str(info.value)
    assert "pip install 'graspfill[hardware]'" in str(info.value) and "\n" not in str(info.value)


def test_conversion_helpers() -> None:
    k = intrinsics_from_profile(RS_INTR)
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (615.2, 615.9, 421.3, 241.7, 848, 480)
    raw = np.array([[0, 1000, 4000], [250, 65535, 1]], dtype=np.uint16)
    depth = depth_to_metres(raw, 0.001, max_depth=3.0)
    assert depth.dtype == np.float32
    np.testing.assert_allclose(depth, [[0.0, 1.0, 0.0], [0.25, 0.0, 0.001]], rtol=1e-6)
    with pytest.raises(HardwareError, match="depth scale"):
        depth_to_metres(raw, 0.0)
    bgr = np.zeros((2, 2, 3), np.uint8)
    bgr[..., 0] = 255  # blue in BGR
    assert color_to_rgb(bgr, "bgr8")[0, 0].tolist() == [0, 0, 255]
    assert color_to_rgb(bgr, "rgb8")[0, 0].tolist() == [255, 0, 0]
    with pytest.raises(HardwareError, match="yuyv"):
        color_to_rgb(bgr, "yuyv")


class _Frame:
    def __init__(self, data: np.ndarray) -> None:
        self.data = data

    def get_data(self) -> np.ndarray:
        return self.data

    def __bool__(self) -> bool:
        return True


def fake_rs(log: list[tuple], fail_start: bool = False) -> SimpleNamespace:
    h, w = 480, 848
    raw_depth = np.full((h, w), 500, np.uint16)
    raw_depth[:10] = 0
    color = np.zeros((h, w, 3), np.uint8)
    color[..., 1] = 200

    class FrameSet:
        def get_timestamp(self) -> float:
            return 1234500.0

    class Aligned:
        def get_depth_frame(self) -> _Frame:
            return _Frame(raw_depth)

        def get_color_frame(self) -> _Frame:
            return _Frame(color)

    class Pipeline:
        def start(self, config: object) -> object:
            log.append(("start",))
            if fail_start:
                raise RuntimeError("No device connected")
            sensor = SimpleNamespace(get_depth_scale=lambda: 0.001)
            device = SimpleNamespace(first_depth_sensor=lambda: sensor)
            video = SimpleNamespace(get_intrinsics=lambda: RS_INTR)
            stream = SimpleNamespace(as_video_stream_profile=lambda: video)
            return SimpleNamespace(
                get_device=lambda: device, get_stream=lambda s: (log.append(("get_stream", s)), stream)[1]
            )

        def wait_for_frames(self, timeout_ms: int) -> FrameSet:
            log.append(("wait", timeout_ms))
            return FrameSet()

        def stop(self) -> None:
            log.append(("stop",))

    class Config:
        def enable_stream(self, *args: object) -> None:
            log.append(("enable_stream", *args))

        def enable_device(self, serial: str) -> None:
            log.append(("enable_device", serial))

    class Align:
        def __init__(self, to: str) -> None:
            log.append(("align", to))

        def process(self, frames: FrameSet) -> Aligned:
            return Aligned()

    return SimpleNamespace(
        pipeline=Pipeline,
        config=Config,
        align=Align,
        stream=SimpleNamespace(depth="depth", color="color"),
        format=SimpleNamespace(z16="z16", rgb8="rgb8"),
    )


def test_capture_through_a_fake_pyrealsense2() -> None:
    log: list[tuple] = []
    T = make_transform(rot_z(0.4), [0.2, -0.1, 0.5])
    robot = SimpleNamespace(tool_pose=lambda: T)
    cam = RealSenseCamera(robot, serial="123", warmup_frames=2, timeout=1.5, rs_module=fake_rs(log))
    assert ("enable_device", "123") in log
    assert ("enable_stream", "depth", 848, 480, "z16", 30) in log and ("enable_stream", "color", 848, 480, "rgb8", 30)
    assert ("align", "color") in log and ("get_stream", "color") in log  # depth aligned to colour intrinsics
    assert log.count(("wait", 1500)) == 2
    frame = cam.capture()
    assert frame.rgb.shape == (480, 848, 3) and frame.depth.dtype == np.float32
    assert frame.depth[0, 0] == 0.0 and frame.depth[100, 100] == pytest.approx(0.5)
    assert frame.intrinsics == cam.intrinsics and cam.intrinsics.fx == 615.2
    np.testing.assert_allclose(frame.T_base_tool, T)
    assert frame.timestamp == pytest.approx(1234.5)
    cam.close()
    assert log[-1] == ("stop",)


def test_no_camera_plugged_in_is_a_hardware_error() -> None:
    with pytest.raises(HardwareError, match=r"cannot start a RealSense camera at 848x480@30.*No device connected"):
        RealSenseCamera(rs_module=fake_rs([], fail_start=True))
