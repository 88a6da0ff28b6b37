"""Every number option is checked (NaN and infinity too, which click's ranges let through) and bad input files
are one-line errors: the CLI exits non-zero without a traceback and says which option or file was wrong."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from graspfill.cli.main import app
from graspfill.errors import InputError

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (
            ["grasp", "predict", "--rgb", "a.png", "--depth", "d.tiff", "--weights", "m", "--max-grasps", "-3"],
            "--max-grasps",
        ),
        (
            ["grasp", "predict", "--rgb", "a.png", "--depth", "d.tiff", "--weights", "m", "--threshold", "nan"],
            "--threshold",
        ),
        (
            ["grasp", "predict", "--rgb", "a.png", "--depth", "d.tiff", "--weights", "m", "--threshold", "1.5"],
            "--threshold",
        ),
        (["grasp", "train", "--data", "d", "--out", "o", "--lr", "inf"], "--lr"),
        (["grasp", "train", "--data", "d", "--out", "o", "--lr", "0"], "--lr"),
        (["grasp", "train", "--data", "d", "--out", "o", "--dropout", "-0.1"], "--dropout"),
        (["grasp", "train", "--data", "d", "--out", "o", "--epochs", "0"], "--epochs"),
        (["grasp", "eval", "--weights", "m", "--data", "d", "--val-fraction", "nan"], "--val-fraction"),
        (["holes", "detect", "--weights", "m", "--image", "i.png", "--conf", "nan"], "--conf"),
        (["holes", "detect", "--weights", "m", "--image", "i.png", "--iou", "inf"], "--iou"),
        (["holes", "eval", "--weights", "m", "--data", "d", "--imgsz", "-320"], "--imgsz"),
        (["data", "holes", "--scenario", "s.yaml", "--out", "o", "--augment-prob", "nan"], "--augment-prob"),
        (["data", "grasp", "--scenario", "s.yaml", "--out", "o", "--count", "-5"], "--count"),
        (["campaign", "--trials", "0"], "--trials"),
        (["run", "--max-cycles", "-1"], "--max-cycles"),
        (["calibrate", "--poses", "1"], "--poses"),
        (["serve", "--grasp-model", "m", "--workers", "0"], "--workers"),
        (["sim", "view", "--scenario", "s.yaml", "--width", "0"], "--width"),
    ],
)
def test_a_bad_number_is_refused_naming_the_option(args: list[str], option: str) -> None:
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output  # click's usage error: nothing ran
    assert option in result.output and "Traceback" not in result.output


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("[500, 500, 32, 32, 64, 64]", "JSON object"),
        ('{"fx": 500, "fy": 500, "cx": 32}', "JSON object"),
        ('{"fx": NaN, "fy": 500, "cx": 32, "cy": 32, "width": 64, "height": 64}', "finite"),
        ('{"fx": "500", "fy": 500, "cx": 32, "cy": 32, "width": 64, "height": 64}', "JSON object"),
        ('{"fx": 500, "fy": 500, "cx": 320, "cy": 32, "width": 64, "height": 64}', "outside the image"),
        ('{"fx": -5, "fy": 500, "cx": 32, "cy": 32, "width": 64, "height": 64}', "positive"),
        ("not json", "cannot read"),
    ],
)
def test_bad_intrinsics_files_are_one_line_input_errors(tmp_path: Path, content: str, needle: str) -> None:
    image, depth, intrinsics = tmp_path / "face.png", tmp_path / "depth.tiff", tmp_path / "k.json"
    cv2.imwrite(str(image), np.full((64, 64, 3), 128, np.uint8))
    cv2.imwrite(str(depth), np.full((64, 64), 0.3, np.float32))
    intrinsics.write_text(content)
    args = ["holes", "detect", "--weights", str(MODELS / "holes-yolov8n"), "--image", str(image)]
    result = CliRunner().invoke(app, [*args, "--depth", str(depth), "--intrinsics", str(intrinsics)])
    assert isinstance(result.exception, InputError), result.exception
    assert needle in str(result.exception) and "\n" not in str(result.exception)
