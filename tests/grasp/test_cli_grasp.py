import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from graspfill.cli import grasp as grasp_cli
from graspfill.cli.main import app
from graspfill.grasp.checkpoint import read_checkpoint

runner = CliRunner()


def invoke(*args: str) -> str:
    result = runner.invoke(app, ["grasp", *args], catch_exceptions=False, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    return result.stdout


def test_every_option_of_every_command_has_help() -> None:
    group = typer.main.get_group(grasp_cli.app)
    assert set(group.commands) >= {"info", "train", "eval", "predict", "export"}
    for name, command in group.commands.items():
        assert command.help, name
        for param in command.params:
            assert getattr(param, "help", None), f"grasp {name} {param.name} has no help"
    text = invoke("train", "--help")
    assert "--batches-per-epoch" in text and "--resume" in text and "torchrun" in text


def test_info_reports_parameters_size_and_macs() -> None:
    out = json.loads(invoke("info", "--arch", "simam-grcnn", "--channels", "8", "--input-size", "64", "--json"))
    assert out["parameters"] > 0 and out["size_kb"] == out["parameters"] * 4 / 1024 and out["macs"] > 0
    plain = json.loads(invoke("info", "--arch", "grcnn", "--channels", "8", "--input-size", "64", "--json"))
    assert plain["parameters"] == out["parameters"]  # SimAM is parameter-free


def test_eval_prints_the_metrics_json(tiny_run) -> None:
    data, run, _ = tiny_run
    out = json.loads(invoke("eval", "--data", str(data), "--weights", str(run), "--format", "jacquard", "--json"))
    for key in ("iou_accuracy", "accuracy", "precision", "recall", "f1", "ms_per_image", "n_images", "split"):
        assert key in out
    assert out["split"] == "val" and out["n_images"] == 2  # the run's 25% of 8 images
    # eval rebuilds the run's split and reproduces the validation numbers training logged for best.pt.
    logged = read_checkpoint(run / "best.pt")["metrics"]
    assert out["iou_accuracy"] == pytest.approx(logged["iou_accuracy"])
    assert out["f1"] == pytest.approx(logged["f1"]) and out["loss"] == pytest.approx(logged["val_loss"], rel=1e-5)
    every = json.loads(
        invoke("eval", "--data", str(data), "--weights", str(run / "last.pt"), "--split", "all", "--json")
    )
    assert every["n_images"] == 8
    assert 0.0 <= every["accuracy"] <= 1.0


def test_predict_lists_grasps_and_draws_an_overlay(tiny_run, tmp_path: Path) -> None:
    data, run, _ = tiny_run
    rgb = next(data.rglob("*_RGB.png"))
    depth = rgb.with_name(rgb.name.replace("_RGB.png", "_perfect_depth.tiff"))
    overlay = tmp_path / "overlay.png"
    out = json.loads(
        invoke(
            "predict",
            "--rgb",
            str(rgb),
            "--depth",
            str(depth),
            "--weights",
            str(run),
            "--out",
            str(overlay),
            "--threshold",
            "0.0",
            "--json",
        )
    )
    assert out["grasps"] and out["grasps"][0]["rank"] == 1
    image = cv2.imread(str(overlay))
    assert image.shape == (80, 80, 3)
    assert not np.array_equal(image, cv2.imread(str(rgb)))  # something was drawn


def test_bad_data_is_a_one_line_error(tiny_run, tmp_path: Path) -> None:
    _, run, _ = tiny_run
    command = [sys.executable, "-m", "graspfill.cli.main", "grasp", "eval", "--data", str(tmp_path / "nowhere")]
    result = subprocess.run([*command, "--weights", str(run)], capture_output=True, text=True)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert "DatasetError" in result.stderr and "nowhere" in result.stderr


def test_export_writes_a_model_folder_the_detector_loads(tiny_run, tmp_path: Path) -> None:
    from graspfill.grasp.detector import GrcnnGraspDetector

    _, run, _ = tiny_run
    invoke("export", "--weights", str(run / "best.pt"), "--out", str(tmp_path / "model"))
    assert (tmp_path / "model" / "weights.pt").is_file()
    meta = json.loads((tmp_path / "model" / "model.json").read_text())
    assert meta["exported_from"] == str(run / "best.pt")
    GrcnnGraspDetector.from_path(tmp_path / "model")
