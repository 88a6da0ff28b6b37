"""The Jacquard grasp set: files, ground truth on the cartridges, theta convention, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from graspfill.config import load_scenario
from graspfill.errors import ConfigError
from graspfill.synth.grasps import generate

ROOT = Path(__file__).resolve().parents[2]
FIELD = load_scenario(ROOT / "scenarios" / "field.yaml")


@pytest.fixture(scope="module")
def grasp_set(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("grasps")
    return out, generate(FIELD, out, count=6, seed=3, size=128, show_progress=False)


def _rectangles(path: Path) -> np.ndarray:
    return np.array([[float(v) for v in line.split(";")] for line in path.read_text().splitlines()])


def test_files_and_summary(grasp_set: tuple[Path, dict]) -> None:
    out, summary = grasp_set
    assert summary["images"] == 6 and summary["images_per_second"] > 0
    ids = sorted(p.name[: -len("_grasps.txt")] for p in out.glob("*_grasps.txt"))
    assert len(ids) == 6
    for key in ids:
        rgb = cv2.imread(str(out / f"{key}_RGB.png"))
        perfect = cv2.imread(str(out / f"{key}_perfect_depth.tiff"), cv2.IMREAD_UNCHANGED)
        stereo = cv2.imread(str(out / f"{key}_stereo_depth.tiff"), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (128, 128, 3)
        assert perfect.dtype == np.float32 and stereo.dtype == np.float32
        assert 0.2 < np.median(perfect[perfect > 0]) < 0.4  # ~0.3 m above the platform
        assert (stereo == 0).any() and not np.array_equal(perfect, stereo)
    assert summary["grasps"] > 0


def test_grasp_centres_lie_on_their_cartridge_and_open_across_it(grasp_set: tuple[Path, dict]) -> None:
    out, _ = grasp_set
    checked = 0
    for path in out.glob("*_grasps.txt"):
        if not path.read_text().strip():
            continue
        mask = cv2.imread(str(path).replace("_grasps.txt", "_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
        for x, y, theta, opening, jaw in _rectangles(path):
            assert -90.0 < theta <= 90.0
            assert mask[round(y), round(x)]
            t = math.radians(theta)
            along = np.array([math.cos(t), math.sin(t)])
            across = np.array([-math.sin(t), math.cos(t)])
            # The fingers (at the ends of the opening) are off the cartridge; along the axis it continues.
            for side in (-1, 1):
                fx, fy = np.array([x, y]) + side * along * opening * 0.5
                if 0 <= fx < 128 and 0 <= fy < 128:
                    assert not mask[int(fy), int(fx)]
            px, py = np.array([x, y]) + across * jaw * 0.25
            assert mask[round(py), round(px)]
            checked += 1
    assert checked > 20


def test_the_project_reader_reads_the_set(grasp_set: tuple[Path, dict]) -> None:
    datasets = pytest.importorskip("graspfill.grasp.datasets")
    out, _ = grasp_set
    path = next(p for p in sorted(out.glob("*_grasps.txt")) if p.read_text().strip())
    rects = datasets.read_jacquard_grasps(path)
    raw = _rectangles(path)
    assert len(rects) == len(raw)
    assert rects[0].angle == pytest.approx(math.radians(raw[0, 2]))


def test_same_seed_same_files_with_any_number_of_workers(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    generate(FIELD, a, count=12, seed=9, size=48, workers=1, show_progress=False)
    generate(FIELD, b, count=12, seed=9, size=48, workers=2, show_progress=False)
    names = sorted(p.name for p in a.iterdir() if p.name != "dataset.json")
    assert names == sorted(p.name for p in b.iterdir() if p.name != "dataset.json")
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_bad_arguments_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--count"):
        generate(FIELD, tmp_path, count=0)
    with pytest.raises(ConfigError, match="--size"):
        generate(FIELD, tmp_path, count=1, size=8)
