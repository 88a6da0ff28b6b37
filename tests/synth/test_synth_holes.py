"""The YOLO hole set: layout, labels from the rim circles, metadata, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from graspfill.config import load_scenario
from graspfill.frames import Intrinsics
from graspfill.synth.holes import generate

ROOT = Path(__file__).resolve().parents[2]
LAB = load_scenario(ROOT / "scenarios" / "lab.yaml")
SMALL = LAB.model_copy(update={"camera": LAB.camera.model_copy(update={"width": 160, "height": 120})})


@pytest.fixture(scope="module")
def hole_set(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("holes")
    return out, generate(SMALL, out, count=10, seed=4, augment_prob=0.5, show_progress=False)


def test_layout_and_data_yaml(hole_set: tuple[Path, dict]) -> None:
    out, summary = hole_set
    data = yaml.safe_load((out / "data.yaml").read_text())
    assert data == {"train": "images/train", "val": "images/val", "nc": 1, "names": ["hole"]}
    assert summary["train"] == 8 and summary["val"] == 2 and summary["images_per_second"] > 0
    for split in ("train", "val"):
        images = sorted((out / "images" / split).glob("*.png"))
        assert len(images) == summary[split]
        for image in images:
            assert (out / "labels" / split / f"{image.stem}.txt").is_file()
            depth = cv2.imread(str(out / "depth" / split / f"{image.stem}.tiff"), cv2.IMREAD_UNCHANGED)
            assert depth.dtype == np.float32 and depth.shape == cv2.imread(str(image)).shape[:2]
    assert summary["boxes"] > 10


def test_labels_box_the_true_rims(hole_set: tuple[Path, dict]) -> None:
    out, _ = hole_set
    records = [json.loads(line) for line in (out / "meta.jsonl").read_text().splitlines()]
    assert len(records) == 10
    plain = 0
    for r in records:
        assert {"face_color", "tilt_deg", "lux", "distance", "intrinsics", "holes"} <= set(r)
        assert 0.0 <= r["tilt_deg"] <= 45.0 and 0.2 <= r["distance"] <= 0.45
        lines = (out / r["image"].replace("images/", "labels/").replace(".png", ".txt")).read_text().splitlines()
        boxes = [h["box"] for h in r["holes"] if h["box"] is not None]
        assert len(lines) == len(boxes) == r["labels"]
        for line in lines:
            cls, *vals = line.split()
            assert cls == "0" and all(0.0 <= float(v) <= 1.0 for v in vals)
        if r["augment"] and "affine" in r["augment"]:
            continue
        plain += 1
        intr = Intrinsics(**r["intrinsics"])
        for h in r["holes"]:
            if h["box"] is None:
                continue
            u, v = intr.project(np.array(h["center_cam"]))
            x1, y1, x2, y2 = h["box"]
            if not (0 <= u < intr.width and 0 <= v < intr.height):
                continue  # a hole cut by the image border: its box is clipped
            assert x1 - 1 <= u <= x2 + 1 and y1 - 1 <= v <= y2 + 1
            # The box is about the projected diameter (a circle seen at up to 45 degrees).
            size = h["diameter"] * intr.fx / h["center_cam"][2]
            assert max(x2 - x1, y2 - y1) <= 1.6 * size
            if min(x1, y1) > 0.5 and x2 < intr.width - 1 and y2 < intr.height - 1:
                assert max(x2 - x1, y2 - y1) >= 0.7 * size
            assert np.dot(h["axis_cam"], [0, 0, 1]) > 0.6  # looking into the hole, at most ~45 degrees off
    assert plain >= 2


def test_same_seed_same_images(tmp_path: Path, hole_set: tuple[Path, dict]) -> None:
    out, _ = hole_set
    again = tmp_path / "again"
    generate(SMALL, again, count=10, seed=4, augment_prob=0.5, show_progress=False)
    for path in sorted(out.rglob("*.png")) + sorted(out.rglob("*.txt")) + [out / "meta.jsonl"]:
        assert (again / path.relative_to(out)).read_bytes() == path.read_bytes(), path


def test_colours_vary_or_stay(tmp_path: Path) -> None:
    varied = generate(SMALL, tmp_path / "v", count=30, seed=1, augment_prob=0.0, show_progress=False)
    fixed = generate(SMALL, tmp_path / "f", count=10, seed=1, vary_color=False, augment_prob=0.0, show_progress=False)
    colours = {json.loads(line)["face_color"] for line in (tmp_path / "v" / "meta.jsonl").read_text().splitlines()}
    assert len(colours) >= 2 and varied["augmented"] == 0
    colours = {json.loads(line)["face_color"] for line in (tmp_path / "f" / "meta.jsonl").read_text().splitlines()}
    assert colours == {LAB.face.color} and fixed["images"] == 10
