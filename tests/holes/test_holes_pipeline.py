"""Train -> eval -> detect through the CLI on a tiny drawn set, with sockets blocked; resume; loading errors."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from holes_synth import INTRINSICS
from typer.testing import CliRunner

from graspfill.cli.main import app, run
from graspfill.errors import ModelError
from graspfill.frames import Intrinsics
from graspfill.holes.detector import YoloHoleDetector
from graspfill.holes.train import TrainConfig, train
from graspfill.interfaces import RGBDFrame

EVAL_KEYS = {"map50", "map50_95", "precision", "recall", "fps", "n_images", "by_face_color", "by_tilt", "operating"}


def _cli(*args: str) -> dict:
    result = CliRunner().invoke(app, list(args))
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_train_eval_detect_offline(no_network: None, hole_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    trained = _cli(
        "holes", "train", "--data", str(hole_dataset), "--model", "yolov8n.yaml", "--epochs", "1", "--imgsz", "64",
        "--batch", "16", "--seed", "0", "--out", str(out), "--workers", "0", "--json",
    )  # fmt: skip
    model_dir = Path(trained["model_dir"])
    card = json.loads((model_dir / "model.json").read_text())
    assert (model_dir / "weights.safetensors").stat().st_size > 100_000
    assert not (model_dir / "weights.pt").exists()  # the pickled checkpoint stays in the ultralytics run
    assert card["weights_sha256"] == hashlib.sha256((model_dir / "weights.safetensors").read_bytes()).hexdigest()
    assert card["arch"] == "yolov8n.yaml" and card["imgsz"] == 64 and card["names"] == ["hole"]
    assert card["thresholds"] == {"conf": 0.6, "iou": 0.45, "inclined_conf": 0.7}
    assert 2_000_000 < card["parameters"] < 4_000_000  # YOLOv8n with one class
    assert (out / "ultralytics" / "weights" / "last.pt").is_file()
    assert "epoch 1/1" in (out / "train.log").read_text()

    report = _cli("holes", "eval", "--data", str(hole_dataset), "--weights", str(model_dir), "--json")
    assert report.keys() >= EVAL_KEYS
    assert report["n_images"] == 4 and report["fps"] > 0
    assert 0.0 <= report["map50"] <= 1.0 and report["map50_95"] <= report["map50"] + 1e-9
    val_meta = [json.loads(line) for line in (hole_dataset / "meta.jsonl").read_text().splitlines()]
    val_meta = [m for m in val_meta if m["split"] == "val"]
    assert set(report["by_face_color"]) == {m["face_color"] for m in val_meta}
    assert sum(row["n_images"] for row in report["by_tilt"].values()) == 4
    assert set(report["by_tilt"]) <= {"0-15", "15-30", "30-45"}
    assert {"map50", "operating"} <= report["by_tilt"]["0-15"].keys()

    image = hole_dataset / "images" / "val" / "img_003.png"
    overlay = tmp_path / "overlay.png"
    found = _cli("holes", "detect", "--weights", str(model_dir), "--image", str(image), "--out", str(overlay),
                 "--conf", "0.0", "--json")  # fmt: skip
    assert cv2.imread(str(overlay)).shape == (128, 128, 3)
    confidences = [d["confidence"] for d in found["detections"]]
    assert confidences == sorted(confidences, reverse=True)

    # The library path: an RGB-D frame in, HoleDetection list out, most confident first.
    detector = YoloHoleDetector.from_path(model_dir, conf=0.0)
    assert detector.options.imgsz == 64 and detector.options.iou == 0.45
    rgb = cv2.imread(str(image))[..., ::-1].copy()
    frame = RGBDFrame(rgb, np.full((128, 128), 0.3, np.float32), Intrinsics(**INTRINSICS), np.eye(4))
    holes = detector.detect_holes(frame)
    assert [h.confidence for h in holes] == pytest.approx(confidences)  # same model, same image as the CLI
    assert all(0 <= h.center[0] <= 128 for h in holes)


def test_fine_tune_starts_from_a_trained_model(no_network: None, hole_dataset: Path, tmp_path: Path) -> None:
    base = train(TrainConfig(data=hole_dataset, epochs=1, imgsz=64, batch=16, workers=0, out=tmp_path / "base"))
    lines: list[str] = []
    tuned = train(
        TrainConfig(data=hole_dataset, epochs=1, imgsz=64, batch=16, workers=0, out=tmp_path / "tuned",
                    init=Path(base["model_dir"])),
        emit=lines.append,
    )  # fmt: skip
    assert lines[0].startswith(f"fine-tuning {base['weights']}")
    card = json.loads((Path(tuned["model_dir"]) / "model.json").read_text())
    assert card["arch"] == "yolov8n.yaml"  # the started-from model's, not its weights file's name
    assert card["training"]["init"].endswith("base/model")
    args = yaml.safe_load((tmp_path / "tuned" / "ultralytics" / "args.yaml").read_text())
    assert args["pretrained"] is True  # else ultralytics trains the yaml's fresh weights
    with pytest.raises(ModelError, match="no hole model there"):
        train(TrainConfig(data=hole_dataset, epochs=1, imgsz=64, workers=0, out=tmp_path / "x", init=tmp_path))


class _StopAfterFirstEpoch(Exception):
    pass


def test_resume_continues_last_checkpoint(no_network: None, hole_dataset: Path, tmp_path: Path) -> None:
    config = TrainConfig(data=hole_dataset, epochs=2, imgsz=64, batch=16, workers=0, out=tmp_path / "run")

    def stop(line: str) -> None:
        if line.startswith("epoch 1/2"):  # logged after ultralytics saved last.pt for epoch 1
            raise _StopAfterFirstEpoch

    with pytest.raises(_StopAfterFirstEpoch):
        train(config, emit=stop)
    assert not (tmp_path / "run" / "model").exists()
    lines: list[str] = []
    result = train(TrainConfig(**{**config.__dict__, "resume": True}), emit=lines.append)
    assert lines[0].startswith("resuming") and "from epoch 2" in lines[0]
    assert any(line.startswith("epoch 2/2") for line in lines)
    assert not any(line.startswith("epoch 1/2") for line in lines)
    assert Path(result["weights"]).is_file()
    with pytest.raises(ModelError, match="already finished"):
        train(TrainConfig(**{**config.__dict__, "resume": True}))


def test_from_path_missing_file_is_one_line_model_error(tmp_path: Path) -> None:
    missing = tmp_path / "nope" / "weights.pt"
    with pytest.raises(ModelError, match="not found") as info:
        YoloHoleDetector.from_path(missing)
    assert str(missing) in str(info.value) and "\n" not in str(info.value)


def test_corrupt_weights_and_empty_folder_are_model_errors(tmp_path: Path) -> None:
    corrupt = tmp_path / "bad" / "weights.pt"
    corrupt.parent.mkdir()
    corrupt.write_bytes(b"this is not a torch checkpoint")
    with pytest.raises(ModelError, match="cannot load") as info:
        YoloHoleDetector.from_path(corrupt.parent, trust_pickled=True)
    assert str(corrupt) in str(info.value) and "\n" not in str(info.value)
    broken = tmp_path / "bad" / "weights.safetensors"
    broken.write_bytes(b"not safetensors either")
    with pytest.raises(ModelError, match="cannot read") as info:
        YoloHoleDetector.from_path(broken)
    assert str(broken) in str(info.value) and "\n" not in str(info.value)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ModelError, match=r"no weights\.safetensors"):
        YoloHoleDetector.from_path(tmp_path / "empty")


def test_cli_reports_missing_weights_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    image = tmp_path / "x.png"
    cv2.imwrite(str(image), np.zeros((64, 64, 3), np.uint8))
    monkeypatch.setattr(sys, "argv", ["graspfill", "holes", "detect", "--weights", str(tmp_path / "w.pt"),
                                      "--image", str(image)])  # fmt: skip
    with pytest.raises(SystemExit) as info:
        run()
    assert info.value.code == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ModelError") and str(tmp_path / "w.pt") in err and "\n" not in err
