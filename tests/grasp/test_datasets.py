import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from graspfill.errors import DatasetError
from graspfill.grasp.datasets import (
    Augmentation,
    CornellReader,
    GraspMapDataset,
    JacquardReader,
    open_dataset,
    read_cornell_grasps,
    read_jacquard_grasps,
    split_indices,
)
from graspfill.grasp.rectangles import GraspRectangle


def assert_same_rectangles(found: list[GraspRectangle], expected: list[GraspRectangle]) -> None:
    assert len(found) == len(expected)
    for f, e in zip(found, expected, strict=True):
        assert f.center == pytest.approx(e.center, abs=0.01)
        assert f.angle_difference(e) < 1e-3
        assert (f.width, f.height) == pytest.approx((e.width, e.height), abs=0.01)


@pytest.mark.parametrize("nested", [True, False])
def test_jacquard_reader_returns_the_written_rectangles(jacquard_set, nested: bool) -> None:
    root, truth = jacquard_set(n_objects=3, images_per_object=2, nested=nested)
    reader = JacquardReader(root)
    assert sorted(r.key for r in reader.records) == sorted(truth)
    for i, record in enumerate(reader.records):
        sample = reader.load(i)
        assert_same_rectangles(sample.rectangles, truth[record.key])
        assert sample.rgb.shape == (80, 80, 3) and sample.depth.dtype == np.float32
        assert record.object_id == record.key.rsplit("/", 1)[-1].split("_", 1)[1]
    assert {r.object_id for r in reader.records} == {"obj00", "obj01", "obj02"}


def test_jacquard_depth_option_picks_the_file(jacquard_set) -> None:
    root, _ = jacquard_set(n_objects=2, images_per_object=1)
    perfect = JacquardReader(root, depth="perfect").load(0).depth
    stereo = JacquardReader(root, depth="stereo").load(0).depth
    assert stereo.max() == pytest.approx(perfect.max() + 0.002)


def test_jacquard_theta_turns_from_x_towards_image_down(tmp_path: Path) -> None:
    path = tmp_path / "0_a_grasps.txt"
    path.write_text("40;50;30;20;10\n40;50;-120;20;10\n")
    first, second = read_jacquard_grasps(path)
    opening = first.corners()[1] - first.corners()[0]
    assert opening[0] > 0 and opening[1] > 0  # +30 deg points right and DOWN in the image
    assert first.angle == pytest.approx(math.radians(30))
    assert second.angle == pytest.approx(math.radians(60))  # -120 deg is the same grasp as +60 deg
    assert (first.width, first.height) == (20, 10)


def test_cornell_reader_returns_rectangles_and_metres(cornell_set) -> None:
    root, truth = cornell_set(n=3)
    reader = CornellReader(root)
    assert [r.key for r in reader.records] == sorted(truth)
    sample = reader.load(0)
    assert_same_rectangles(sample.rectangles, truth[reader.records[0].key])
    assert sample.rgb.shape == (72, 96, 3)
    assert 0.4 < float(np.median(sample.depth[sample.depth > 0])) < 0.6  # millimetres converted


def test_cornell_point_cloud_depth_and_nan_rectangles(tmp_path: Path) -> None:
    folder = tmp_path / "cornell"
    folder.mkdir()
    cv2.imwrite(str(folder / "pcd0001r.png"), np.zeros((4, 5, 3), np.uint8))
    header = "# .PCD v.7\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\nPOINTS 2\nDATA ascii\n"
    (folder / "pcd0001.txt").write_text(header + "1.0 2.0 512.0 0 7\n1.0 2.0 498.0 0 19\n")
    (folder / "pcd0001cpos.txt").write_text("1 1\n3 1\n3 2\n1 2\nNaN 1\n3 1\n3 2\n1 2\n")
    sample = CornellReader(tmp_path).load(0)
    assert sample.depth[1, 2] == pytest.approx(0.512) and sample.depth[3, 4] == pytest.approx(0.498)
    assert np.count_nonzero(sample.depth) == 2
    (rect,) = sample.rectangles
    assert rect.center == pytest.approx((2.0, 1.5)) and rect.width == pytest.approx(2.0) and rect.angle == 0.0


def test_cornell_object_ids_from_z_table(cornell_set) -> None:
    root, _ = cornell_set(n=4)
    (root / "z.txt").write_text("100 7 mug\n101 7 mug\n102 9 pen\n103 9 pen\n")
    reader = CornellReader(root)
    assert [r.object_id for r in reader.records] == ["7", "7", "9", "9"]


def test_bad_files_raise_dataset_errors_naming_them(jacquard_set, tmp_path: Path) -> None:
    root, _ = jacquard_set(n_objects=2, images_per_object=1, nested=False)
    reader = JacquardReader(root)
    record = reader.records[0]
    record.depth_path.write_bytes(b"")
    with pytest.raises(DatasetError, match=r"perfect_depth\.tiff: depth file is empty"):
        reader.load(0)
    cv2.imwrite(str(record.depth_path), np.ones((10, 12), np.float32))
    with pytest.raises(DatasetError, match=r"depth has shape \(10, 12\) but the RGB image is \(80, 80\)"):
        reader.load(0)
    record.rgb_path.unlink()
    with pytest.raises(DatasetError, match=r"RGB\.png: image file is missing"):
        reader.load(0)
    bad = tmp_path / "bad_grasps.txt"
    bad.write_text("1;2;3;4\n")
    with pytest.raises(DatasetError, match=r"bad_grasps\.txt:1: expected"):
        read_jacquard_grasps(bad)
    cpos = tmp_path / "pcd0001cpos.txt"
    cpos.write_text("1 1\n2 2\n3 3\n")
    with pytest.raises(DatasetError, match=r"pcd0001cpos\.txt: 3 corner lines"):
        read_cornell_grasps(cpos)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DatasetError, match="no jacquard samples"):
        JacquardReader(empty)
    with pytest.raises(DatasetError, match="does not exist"):
        open_dataset(tmp_path / "missing", "cornell")


def test_empty_grasp_files_are_skipped_or_refused(jacquard_set) -> None:
    root, _ = jacquard_set(n_objects=3, images_per_object=1, nested=False)
    empty = sorted(root.glob("*_grasps.txt"))[0]
    empty.write_text("")
    reader = JacquardReader(root)
    assert len(reader) == 2 and reader.skipped == 1
    strict = JacquardReader(root, skip_empty=False)
    with pytest.raises(DatasetError, match=rf"{empty.name}: grasp file has no rectangle"):
        strict.load(0)


def test_image_and_object_splits(jacquard_set) -> None:
    root, _ = jacquard_set(n_objects=5, images_per_object=4)
    records = JacquardReader(root).records
    train, val = split_indices(records, "image", 0.25, seed=1)
    assert len(val) == 5 and sorted(train + val) == list(range(20))
    assert split_indices(records, "image", 0.25, seed=1) == (train, val)  # seeded: eval sees the same split
    train, val = split_indices(records, "object", 0.25, seed=1)
    train_objects = {records[i].object_id for i in train}
    val_objects = {records[i].object_id for i in val}
    assert not train_objects & val_objects and val and train
    assert len(val) % 4 == 0


def test_augmentation_is_training_only_and_targets_follow_it(jacquard_set) -> None:
    root, _ = jacquard_set(n_objects=2, images_per_object=1, nested=False)
    reader = JacquardReader(root)
    plain = GraspMapDataset(reader, [0], input_size=64)
    augmented = GraspMapDataset(reader, [0], input_size=64, augmentation=Augmentation())
    x1, y1, _ = plain[0]
    x2, _, _ = plain[0]
    assert np.array_equal(x1.numpy(), x2.numpy())  # no randomness without augmentation
    xa, ya, _ = augmented[0]
    xb, _, _ = augmented[0]
    assert not np.array_equal(xa.numpy(), xb.numpy())
    assert xa.shape == (4, 64, 64) and ya.shape == (4, 64, 64)
    # Evaluation's view() gives the same input as training's un-augmented item, and the targets sit on the
    # (rescaled) ground-truth centres.
    x, rects, view = plain.view(0)
    assert np.array_equal(x, x1.numpy())
    assert view.scale == pytest.approx(0.8)
    for r in rects:
        assert y1[0, round(r.center[1]), round(r.center[0])] == 1.0
    assert ya[0].sum() > 0


def test_evaluation_refuses_an_augmenting_dataset(jacquard_set) -> None:
    from graspfill.grasp.evaluate import evaluate_model
    from graspfill.grasp.model import build_model

    root, _ = jacquard_set(n_objects=2, images_per_object=1)
    augmented = GraspMapDataset(JacquardReader(root), [0, 1], input_size=32, augmentation=Augmentation())
    with pytest.raises(DatasetError, match="must not be augmented"):
        evaluate_model(build_model("grcnn", channels=4), augmented)


@pytest.mark.parametrize(
    ("line", "needle"),
    [
        ("10;10;0;-20;5", "opening"),
        ("10;10;0;20;0", "jaw size"),
        ("10;10;0;1e9;5", "opening"),
        ("10;10;0;inf;5", "finite"),
        ("nan;10;0;20;5", "finite"),
        ("10;10;inf;20;5", "finite"),
    ],
)
def test_jacquard_rectangles_with_bad_sizes_name_the_file_and_line(tmp_path: Path, line: str, needle: str) -> None:
    path = tmp_path / "0_a_grasps.txt"
    path.write_text(f"5;5;0;10;4\n\n{line}\n")
    with pytest.raises(DatasetError, match=needle) as info:
        read_jacquard_grasps(path)
    assert f"{path}:3:" in str(info.value)


@pytest.mark.parametrize(
    ("corners", "needle"),
    [
        ("1 1\n1 1\n3 2\n1 2\n", "opening"),  # corners 0 and 1 coincide: no opening
        ("1 1\n3 1\n3 1\n1 2\n", "jaw size"),
        ("1 1\ninf 1\n3 2\n1 2\n", "infinite"),
    ],
)
def test_cornell_rectangles_with_bad_sizes_name_the_file_and_line(tmp_path: Path, corners: str, needle: str) -> None:
    path = tmp_path / "pcd0001cpos.txt"
    path.write_text("1 1\n3 1\n3 2\n1 2\n" + corners)
    with pytest.raises(DatasetError, match=needle) as info:
        read_cornell_grasps(path)
    assert f"{path}:5:" in str(info.value)
