"""Matching, tilt bins and dataset reading of the hole evaluation (no network model needed)."""

from __future__ import annotations

from pathlib import Path

import pytest
from holes_synth import make_hole_dataset

from graspfill.errors import DatasetError
from graspfill.holes.evaluate import (
    image_to_label_path,
    list_images,
    match_detections,
    read_labels,
    read_meta,
    tilt_bin,
)
from graspfill.holes.train import resolve_dataset
from graspfill.interfaces import HoleDetection


@pytest.mark.parametrize(
    ("tilt", "label"), [(0, "0-15"), (15, "0-15"), (15.1, "15-30"), (30, "15-30"), (44.9, "30-45"), (45, "30-45"),
                        (50, ">45"), (-20, "15-30")],
)  # fmt: skip
def test_tilt_bins_are_closed_above(tilt: float, label: str) -> None:
    assert tilt_bin(tilt) == label


def test_greedy_matching_most_confident_first() -> None:
    truth = [(0.0, 0.0, 10.0, 10.0), (20.0, 20.0, 30.0, 30.0)]
    detections = [
        HoleDetection((0.5, 0.5, 10.5, 10.5), 0.7),  # overlaps hole 0 (IoU ~0.9)
        HoleDetection((1.0, 1.0, 11.0, 11.0), 0.9),  # also hole 0, more confident: it takes the match
        HoleDetection((40.0, 40.0, 50.0, 50.0), 0.8),  # nothing there
    ]
    tp_conf, fp, fn = match_detections(detections, truth, iou_threshold=0.45)
    assert tp_conf == [0.9] and fp == 2 and fn == 1


def test_label_paths_and_meta(tmp_path: Path) -> None:
    root = make_hole_dataset(tmp_path / "set", n_images=8)
    assert image_to_label_path(root / "images" / "val" / "a.png") == root / "labels" / "val" / "a.txt"
    _, desc = resolve_dataset(root)
    assert len(list_images(root, desc["val"])) == 2 and len(list_images(root, [desc["train"], desc["val"]])) == 8
    meta = read_meta(root)
    assert len(meta) == 8 and all(m["face_color"] for m in meta.values())
    (root / "meta.jsonl").write_text('{"image": "images/val/img_003.png"}\nnot json\n')
    with pytest.raises(DatasetError, match=r"meta\.jsonl:2"):
        read_meta(root)


def test_dataset_without_yaml_or_split_is_a_dataset_error(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no YOLO dataset"):
        resolve_dataset(tmp_path)
    (tmp_path / "data.yaml").write_text("train: images/train\nval: images/val\nnames: [hole]\n")
    with pytest.raises(DatasetError, match="does not exist"):
        resolve_dataset(tmp_path)


@pytest.mark.parametrize(
    "line", ["0 0.5 0.5 -0.1 0.2", "0 0.5 0.5 0.1 0", "0 0.5 0.5 nan 0.2", "0 inf 0.5 0.1 0.2", "0 0.5 0.5 1.5 0.2"]
)
def test_a_label_with_a_bad_box_names_the_file_and_line(tmp_path: Path, line: str) -> None:
    path = tmp_path / "img.txt"
    path.write_text(f"0 0.5 0.5 0.1 0.2\n{line}\n")
    with pytest.raises(DatasetError, match="finite numbers and a width and height") as info:
        read_labels(path, 128, 128)
    assert f"{path}:2:" in str(info.value)
