"""Hole models are data: a pickled payload never runs (detect, model folder, export, serve, training resume and
fine-tune), a changed weights file is refused by its checksum, and the shipped models load and detect as the
pickled checkpoints they came from."""

from __future__ import annotations

import json
import os
import shlex
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from typer.testing import CliRunner

from graspfill.cli.main import app
from graspfill.errors import ModelError
from graspfill.holes.detector import YoloHoleDetector, convert_to_model_folder
from graspfill.holes.train import TrainConfig, train
from graspfill.holes.weights import load_safe

MODELS = Path(__file__).resolve().parents[2] / "models"


class _Payload:
    """Unpickling this runs a shell command that creates `marker`: what an attacker's .pt does."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, (f"touch {shlex.quote(str(self.marker))}",))


def write_payload(path: Path, marker: Path) -> Path:
    """An ultralytics-shaped checkpoint whose model is the payload."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": _Payload(marker), "epoch": 0, "train_args": {}}, path)
    return path


@pytest.fixture
def marker(tmp_path: Path) -> Path:
    return tmp_path / "payload-ran"


def test_the_payload_is_real(tmp_path: Path, marker: Path) -> None:
    """The control: unpickled as ultralytics would without safe loading, the file does run its command."""
    weights = write_payload(tmp_path / "evil.pt", marker)
    torch.load(weights, weights_only=False)
    assert marker.exists()


def _invoke(*args: str) -> BaseException | None:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code != 0, result.output
    return result.exception


@pytest.mark.parametrize("trust", [False, True])
def test_a_pickled_hole_model_never_runs_its_payload(tmp_path: Path, marker: Path, trust: bool) -> None:
    evil = write_payload(tmp_path / "evil.pt", marker)
    folder = tmp_path / "folder"  # a model folder of the pickled kind
    write_payload(folder / "weights.pt", marker)
    card = {"format": "graspfill-holes-yolo/1", "arch": "yolov8n.yaml", "imgsz": 64, "names": ["hole"]}
    (folder / "model.json").write_text(json.dumps(card))
    image = tmp_path / "face.png"
    cv2.imwrite(str(image), np.full((64, 64, 3), 128, np.uint8))
    flag = ["--trust-pickled-weights"] if trust else []
    runs = [
        ("holes", "detect", "--weights", str(evil), "--image", str(image), *flag),
        ("holes", "detect", "--weights", str(folder), "--image", str(image), *flag),
        ("holes", "eval", "--data", str(tmp_path), "--weights", str(folder), *flag),
        ("export", "--model", str(evil), "--out", str(tmp_path / "x.onnx"), *flag),
        ("export", "--model", str(folder), "--out", str(tmp_path / "y.onnx"), *flag),
        ("serve", "--port", "0", "--hole-model", str(evil), *flag),
        ("serve", "--port", "0", "--hole-model", str(folder), *flag),
    ]
    for args in runs:
        exc = _invoke(*args)
        assert isinstance(exc, ModelError), (args, exc)
        # Without the flag the file is not opened; with it ultralytics' weights_only loader refuses the pickle.
        assert ("--trust-pickled-weights" in str(exc)) != trust, (args, exc)
        assert not marker.exists(), args
    assert not (tmp_path / "x.onnx").exists() and not (tmp_path / "y.onnx").exists()


def test_training_resume_and_fine_tune_never_run_a_payload(hole_dataset: Path, tmp_path: Path, marker: Path) -> None:
    out = tmp_path / "run"
    write_payload(out / "ultralytics" / "weights" / "last.pt", marker)
    with pytest.raises(ModelError, match="safely"):
        train(TrainConfig(data=hole_dataset, epochs=1, imgsz=64, workers=0, out=out, resume=True))
    assert not marker.exists()
    init = tmp_path / "init"
    write_payload(init / "weights.pt", marker)
    with pytest.raises(ModelError, match="no hole model there"):
        train(TrainConfig(data=hole_dataset, epochs=1, imgsz=64, workers=0, out=tmp_path / "tuned", init=init))
    assert not marker.exists()


def test_a_changed_weights_file_is_refused_by_its_checksum(tmp_path: Path) -> None:
    folder = tmp_path / "holes"
    shutil.copytree(MODELS / "holes-yolov8n", folder)
    weights = folder / "weights.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0x01  # one bit of one weight
    weights.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="SHA-256") as info:
        YoloHoleDetector.from_path(folder)
    assert "\n" not in str(info.value)
    card = json.loads((folder / "model.json").read_text())
    del card["weights_sha256"]
    (folder / "model.json").write_text(json.dumps(card))
    with pytest.raises(ModelError, match="records no weights_sha256"):
        YoloHoleDetector.from_path(folder)


def _face_image(size: int = 320) -> np.ndarray:
    """Grey rock with five dark bores and light rims, as the field camera sees holes."""
    rng = np.random.default_rng(3)
    image = np.clip(rng.normal(150, 12, (size, size, 3)), 0, 255).astype(np.uint8)
    for i in range(5):
        centre = (50 + 55 * i, 140 + 25 * (i % 2))
        cv2.circle(image, centre, 17, (205, 205, 205), -1, cv2.LINE_AA)
        cv2.circle(image, centre, 14, (20, 18, 15), -1, cv2.LINE_AA)
    return image


def test_the_shipped_model_detects_as_its_pickled_checkpoint(tmp_path: Path) -> None:
    """A trusted ultralytics checkpoint of the shipped tensors and the shipped safe folder give the same boxes;
    converting the checkpoint again reproduces the shipped tensors exactly."""
    name = "holes-yolov8n"
    shipped = YoloHoleDetector.from_path(MODELS / name, conf=0.05)
    net = load_safe(MODELS / name / "weights.safetensors").model
    pickled = tmp_path / "ckpt" / "weights.pt"
    pickled.parent.mkdir()
    torch.save({"model": net.half(), "train_args": {"imgsz": shipped.options.imgsz}}, pickled)
    trusted = YoloHoleDetector.from_path(pickled, conf=0.05, imgsz=shipped.options.imgsz, trust_pickled=True)
    image = _face_image()
    boxes = [np.array([[*d.box, d.confidence] for d in det.detect(image)]) for det in (shipped, trusted)]
    assert len(boxes[0]) >= 1  # the comparison sees real detections
    np.testing.assert_array_equal(boxes[0], boxes[1])

    convert_to_model_folder(pickled, tmp_path / "converted", imgsz=shipped.options.imgsz, trust_pickled=True)
    again = load_file(tmp_path / "converted" / "weights.safetensors")
    original = load_file(MODELS / name / "weights.safetensors")
    assert again.keys() == original.keys() and all(torch.equal(again[k], original[k]) for k in original)
    with pytest.raises(ModelError, match="--trust-pickled-weights"):
        convert_to_model_folder(pickled, tmp_path / "again")


def test_the_lab_model_loads_without_unpickling() -> None:
    detector = YoloHoleDetector.from_path(MODELS / "holes-yolov8n-lab")
    assert detector.options.imgsz == 480 and detector.options.conf == 0.4  # from its model.json
    assert (
        detector.describe()["sha256"]
        == json.loads((MODELS / "holes-yolov8n-lab" / "model.json").read_text())["weights_sha256"]
    )
