"""benchmarks/hole_localization.py on a tiny hand-made holes dataset (meta.jsonl + depth TIFFs)."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest
from benchmark_module import load_benchmark
from holes_synth import render_face_with_hole, tilted_normal

from graspfill.frames import Intrinsics

INTR = Intrinsics.from_fovy(np.radians(42.5), 320, 240)


def _load_benchmark() -> ModuleType:
    return load_benchmark("hole_localization")


def _make_dataset(root: Path) -> Path:
    rng = np.random.default_rng(1)
    records = []
    for i, tilt in enumerate([0.0, 15.0, 30.0, 45.0, 0.0, 15.0, 30.0, 45.0, 22.0]):
        center = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), 0.30])
        normal = tilted_normal(tilt, rng.uniform(0, 360))
        depth, _ = render_face_with_hole(INTR, center, normal, diameter=0.014)
        rgb = np.full((INTR.height, INTR.width, 3), 150, np.uint8)
        rgb[depth > 0.35] = 10  # the bore is dark
        stem = f"face_{i:02d}"
        for sub in ("images/val", "depth/val"):
            (root / sub).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / "images" / "val" / f"{stem}.png"), rgb[..., ::-1])
        cv2.imwrite(str(root / "depth" / "val" / f"{stem}.tiff"), depth)
        records.append(
            {
                "image": f"images/val/{stem}.png",
                "split": "val",
                "face_color": "silver-gray",
                "tilt_deg": tilt,
                "lux": 300.0,
                "distance_m": 0.3,
                "intrinsics": INTR.to_dict(),
                "holes": [{"center_cam": center.tolist(), "axis_cam": normal.tolist(), "diameter_m": 0.014}],
            }
        )
    (root / "meta.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    return root


def test_benchmark_on_exact_depth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dataset = _make_dataset(tmp_path / "holes")
    bench = _load_benchmark()
    assert bench.main([str(dataset), "--noise", "none", "--box-jitter-px", "0"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n_images"] == 8  # the 22 deg face is more than 2.5 deg from every listed tilt
    assert result["truth_axis_points_into_face"] == 1.0
    for tilt in ("0", "15", "30", "45"):
        plane, paper = result["methods"]["plane"][tilt], result["methods"]["paper"][tilt]
        assert plane["point_error_mm"]["n"] == 2
        assert plane["point_error_mm"]["p95"] < 1.0
        assert plane["axis_error_deg"]["p95"] < 1.0
        assert paper["axis_error_deg"]["median"] == pytest.approx(float(tilt), abs=0.5)


def test_benchmark_with_d435i_noise_and_bins(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dataset = _make_dataset(tmp_path / "holes")
    bench = _load_benchmark()
    assert bench.main([str(dataset), "--bins", "--noise", "d435i"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n_images"] == 9
    assert set(result["methods"]["plane"]) == {"0-15", "15-30", "30-45", "all"}
    assert result["methods"]["plane"]["all"]["point_error_mm"]["median"] < 3.0


def test_benchmark_without_metadata_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _load_benchmark().main([str(tmp_path)]) == 1
    assert capsys.readouterr().err.startswith("error: DatasetError")
