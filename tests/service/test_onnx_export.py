"""ONNX export of a tiny real grasp network: ONNX Runtime and torch agree within 1e-4, the ONNX detector gives
the torch detector's grasps, and the service serves the ONNX model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from fake_models import make_frame

from graspfill.errors import InputError, ModelError
from graspfill.service.client import RemoteGraspDetector
from graspfill.service.export import OnnxGraspDetector, export_model, model_kind
from graspfill.service.server import InferenceServer


@pytest.fixture(scope="module")
def onnx_file(tiny_model: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("onnx") / "grasp.onnx"
    summary = export_model(tiny_model, "onnx", out)
    assert summary["kind"] == "grasp" and summary["input_shape"] == ["batch", 4, 32, 32]
    return out


def test_onnx_and_torch_outputs_agree(tiny_model: Path, onnx_file: Path) -> None:
    from graspfill.grasp.checkpoint import load_model

    model, _ = load_model(tiny_model)
    onnx_detector = OnnxGraspDetector(onnx_file)
    x = np.random.default_rng(1).standard_normal((3, 4, 32, 32)).astype(np.float32)  # batch is dynamic
    with torch.inference_mode():
        expected = model(torch.from_numpy(x)).numpy()
    got = onnx_detector.session.run(None, {"input": x})[0]
    assert got.shape == (3, 4, 32, 32)
    assert np.abs(got - expected).max() < 1e-4
    assert np.abs(expected).max() > 1e-2  # the comparison is not between two near-zero tensors


def test_onnx_detector_matches_the_torch_detector_and_serves(tiny_model: Path, onnx_file: Path) -> None:
    from graspfill.grasp.detector import GrcnnGraspDetector
    from graspfill.grasp.postprocess import PostprocessSettings

    settings = PostprocessSettings(quality_threshold=0.0)  # an untrained net has low quality everywhere
    torch_detector = GrcnnGraspDetector.from_path(tiny_model, settings=settings)
    onnx_detector = OnnxGraspDetector(onnx_file, settings=settings)
    frame = make_frame(seed=2, width=64, height=48)
    expected = torch_detector.detect_grasps(frame)
    got = onnx_detector.detect_grasps(frame)
    assert len(got) == len(expected) > 0
    for a, b in zip(got, expected, strict=True):
        assert (a.x, a.y) == (b.x, b.y)
        assert a.quality == pytest.approx(b.quality, abs=1e-4) and a.width == pytest.approx(b.width, abs=1e-3)
    with InferenceServer(onnx_detector, port=0) as server:  # real networks behind the service
        assert RemoteGraspDetector(server.address).detect_grasps(frame) == got
    with InferenceServer(torch_detector, port=0) as server:
        assert RemoteGraspDetector(server.address).detect_grasps(frame) == expected


def test_export_errors(tiny_model: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="'onnx'"):
        export_model(tiny_model, "tflite")
    with pytest.raises(ModelError, match="not found"):
        export_model(tmp_path / "nope", "onnx")
    assert model_kind(tiny_model) == "grasp"
    bare = tmp_path / "plain.onnx"
    bare.write_bytes(b"not onnx")
    with pytest.raises(ModelError, match="cannot load"):
        OnnxGraspDetector(bare)


def test_a_scale_aware_onnx_detector_tiles_as_the_torch_one(tiny_model: Path, tmp_path: Path) -> None:
    """The ONNX detector calls the same `preprocess.prepare_views`: same tiles, same merged grasps."""
    import json
    import shutil

    from graspfill.grasp.detector import GrcnnGraspDetector
    from graspfill.grasp.postprocess import PostprocessSettings

    folder = tmp_path / "scale-aware"
    shutil.copytree(tiny_model, folder)
    meta = json.loads((folder / "model.json").read_text())
    (folder / "model.json").write_text(json.dumps({**meta, "px_per_diameter": 2.0}))
    export_model(folder, "onnx", tmp_path / "grasp.onnx")
    settings = PostprocessSettings(quality_threshold=0.0)
    with pytest.raises(InputError, match="cartridge diameters"):
        OnnxGraspDetector(tmp_path / "grasp.onnx", settings=settings)
    kinds = (0.010,)
    torch_detector = GrcnnGraspDetector.from_path(folder, settings=settings, cartridge_diameters_m=kinds)
    onnx_detector = OnnxGraspDetector(tmp_path / "grasp.onnx", settings=settings, cartridge_diameters_m=kinds)
    frame = make_frame(seed=2, width=64, height=48)
    _, views = onnx_detector.predict_all(frame.rgb, frame.depth, frame.intrinsics)
    assert len(views) == 4 and views == torch_detector.predict_all(frame.rgb, frame.depth, frame.intrinsics)[1]
    expected, got = torch_detector.detect_grasps(frame), onnx_detector.detect_grasps(frame)
    assert len(got) == len(expected) > 0
    for a, b in zip(got, expected, strict=True):
        assert (a.x, a.y) == pytest.approx((b.x, b.y), abs=1e-6) and a.quality == pytest.approx(b.quality, abs=1e-4)
