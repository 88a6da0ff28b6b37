import math

import numpy as np
import pytest
import torch

from graspfill.errors import InputError, ModelError
from graspfill.frames import Intrinsics
from graspfill.grasp.checkpoint import export_model
from graspfill.grasp.detector import GrcnnGraspDetector
from graspfill.grasp.model import ModelConfig
from graspfill.grasp.postprocess import angle_maps
from graspfill.grasp.preprocess import encode_width
from graspfill.interfaces import GraspDetector, RGBDFrame


def frame(width: int = 640, height: int = 480) -> RGBDFrame:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    depth = np.full((height, width), 0.4, np.float32)
    depth[200:280, 250:400] = 0.37
    return RGBDFrame(rgb, depth, Intrinsics.from_fovy(math.radians(58), width, height), np.eye(4))


class PlantedMaps(torch.nn.Module):
    """Returns fixed maps whatever the input: isolates the detector's geometry from what a network learned."""

    def __init__(self, maps: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("maps", torch.from_numpy(maps)[None])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        assert x.shape[1:] == (4, 64, 64)  # the whole frame's centred square, resized
        return self.maps.expand(x.shape[0], -1, -1, -1)


def test_grasps_map_back_to_full_frame_pixels() -> None:
    maps = np.zeros((4, 64, 64), np.float32)
    yy, xx = np.mgrid[:64, :64]
    maps[0] = np.exp(-((xx - 32) ** 2 + (yy - 16) ** 2) / 18.0)
    maps[1], maps[2] = angle_maps(math.radians(30))
    maps[3] = encode_width(12.0, 64)
    config = ModelConfig.preset("grcnn", channels=8, input_size=64)
    detector = GrcnnGraspDetector(PlantedMaps(maps), config)  # type: ignore[arg-type]
    as_protocol: GraspDetector = detector  # what the controller and the service hold
    assert callable(as_protocol.detect_grasps)
    (grasp,) = detector.detect_grasps(frame())
    # 640x480 -> centred 480x480 square (x offset 80) -> 64 px: one input pixel is 7.5 frame pixels.
    assert (grasp.x, grasp.y) == pytest.approx((32 * 7.5 + 80, 16 * 7.5))
    assert grasp.width == pytest.approx(12.0 * 7.5, rel=1e-4)
    assert grasp.angle == pytest.approx(math.radians(30), abs=1e-4)


def test_from_path_accepts_run_checkpoint_and_shipped_folder(tiny_run, tmp_path) -> None:
    _, run, _ = tiny_run
    shipped = export_model(run, tmp_path / "models" / "tiny")
    results = []
    for source in (run, run / "best.pt", shipped):
        detector = GrcnnGraspDetector.from_path(source)
        grasps = detector.detect_grasps(frame())
        assert all(-math.pi / 2 < g.angle <= math.pi / 2 for g in grasps)
        assert [g.quality for g in grasps] == sorted((g.quality for g in grasps), reverse=True)
        assert all(0 <= g.x < 640 and 0 <= g.y < 480 for g in grasps)
        results.append([(g.x, g.y, g.angle, g.width) for g in grasps])
    assert results[0] == results[1] == results[2]


def test_from_path_errors_name_the_path(tmp_path) -> None:
    with pytest.raises(ModelError, match=str(tmp_path / "nope")):
        GrcnnGraspDetector.from_path(tmp_path / "nope")


class _Payload:
    def __init__(self, marker) -> None:
        self.marker = marker

    def __reduce__(self):
        import os
        import shlex

        return (os.system, (f"touch {shlex.quote(str(self.marker))}",))


def test_corrupt_or_pickled_checkpoints_are_one_line_without_torch_s_advice(tmp_path) -> None:
    corrupt = tmp_path / "corrupt" / "best.pt"
    corrupt.parent.mkdir()
    corrupt.write_bytes(b"PK\x03\x04 this is no checkpoint")
    pickled = tmp_path / "pickled" / "best.pt"
    pickled.parent.mkdir()
    torch.save({"state_dict": _Payload(tmp_path / "ran")}, pickled)
    for path, words in ((corrupt, "not a readable checkpoint"), (pickled, "pickled objects")):
        with pytest.raises(ModelError, match=words) as info:
            GrcnnGraspDetector.from_path(path.parent)
        message = str(info.value)
        assert str(path) in message and "\n" not in message and "weights_only" not in message
    assert not (tmp_path / "ran").exists()


def test_bad_frames_are_input_errors(tiny_run) -> None:
    _, run, _ = tiny_run
    detector = GrcnnGraspDetector.from_path(run)
    with pytest.raises(InputError, match="does not match"):
        detector.detect(np.zeros((48, 64, 3), np.uint8), np.ones((40, 64), np.float32))
