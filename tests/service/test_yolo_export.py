"""`graspfill export` of a YOLO hole detector through ultralytics' exporter, offline: the ONNX graph computes what
the torch model computes, and the hole detector runs the .onnx with ONNX Runtime."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspfill.errors import InputError


def test_yolo_export_matches_torch_and_runs_offline(tmp_path: Path, no_network: None) -> None:
    from graspfill._runtime import configure_ultralytics

    configure_ultralytics()
    import onnxruntime as ort
    import torch
    import ultralytics

    from graspfill.holes.detector import DetectorOptions, YoloHoleDetector, load_yolo
    from graspfill.holes.weights import save_safe
    from graspfill.service.export import export_model, model_kind

    torch.manual_seed(0)
    yolo = ultralytics.YOLO("yolov8n.yaml", task="detect")  # untrained, built from the architecture file
    weights = tmp_path / "tiny.safetensors"
    save_safe(yolo.model, weights, "yolov8n.yaml", [str(yolo.names[k]) for k in sorted(yolo.names)])
    assert model_kind(weights) == "holes"

    out = tmp_path / "edge" / "holes.onnx"
    summary = export_model(weights, "onnx", out, imgsz=64)
    assert summary["kind"] == "holes" and out.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "edge",
        "tiny.safetensors",
    ]  # nothing written beside the weights

    x = np.random.default_rng(0).random((1, 3, 64, 64), dtype=np.float32)
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    got = session.run(None, {session.get_inputs()[0].name: x})[0]
    net = load_yolo(weights).model.eval()
    with torch.inference_mode():
        expected = net(torch.from_numpy(x))[0].numpy()
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-3)

    detector = YoloHoleDetector(load_yolo(out), DetectorOptions(imgsz=64, conf=0.01))
    holes = detector.detect(np.full((48, 64, 3), 120, np.uint8))
    assert all(0.01 <= h.confidence <= 1.0 for h in holes)
    with pytest.raises(InputError, match="'onnx'"):
        export_model(weights, "engine")
