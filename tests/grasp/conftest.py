"""Tiny grasp datasets written by the tests: a bar on a table, with known grasp rectangles across it."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from graspfill.grasp.rectangles import GraspRectangle


def bar_scene(
    rng: np.random.Generator, size: int, height: int | None = None
) -> tuple[np.ndarray, np.ndarray, list[GraspRectangle]]:
    """An RGB-D image of a bar (random pose) on a table, and grasp rectangles across the bar along its length."""
    h, w = height or size, size
    cx, cy = w / 2 + rng.uniform(-0.15, 0.15) * w, h / 2 + rng.uniform(-0.15, 0.15) * h
    axis = rng.uniform(-math.pi / 2, math.pi / 2)  # direction of the bar's length
    length, thickness = 0.55 * min(h, w), 0.12 * min(h, w)
    bar = GraspRectangle((cx, cy), axis, length, thickness)
    rgb = np.full((h, w, 3), 90, np.uint8)
    depth = np.full((h, w), 0.50, np.float32)
    poly = [np.round(bar.corners()).astype(np.int32)]
    cv2.fillPoly(rgb, poly, (200, 60, 40))
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, poly, 1)
    depth[mask.astype(bool)] = 0.47
    depth[0, :3] = 0.0  # a few invalid pixels, as real cameras give
    grasps = []
    for t in np.linspace(-0.3, 0.3, 5):
        gx, gy = cx + t * length * math.cos(axis), cy + t * length * math.sin(axis)
        grasps.append(GraspRectangle((gx, gy), axis + math.pi / 2, thickness * 2.0, thickness))
    return rgb, depth, grasps


def write_jacquard_sample(folder: Path, key: str, rgb: np.ndarray, depth: np.ndarray, rects: list[GraspRectangle]):
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f"{key}_RGB.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(folder / f"{key}_perfect_depth.tiff"), depth)
    noisy = depth + np.float32(0.002) * (depth > 0)
    cv2.imwrite(str(folder / f"{key}_stereo_depth.tiff"), noisy.astype(np.float32))
    cv2.imwrite(str(folder / f"{key}_mask.png"), ((depth < 0.49) & (depth > 0)).astype(np.uint8) * 255)
    lines = [
        f"{r.center[0]:.3f};{r.center[1]:.3f};{math.degrees(r.angle):.4f};{r.width:.3f};{r.height:.3f}" for r in rects
    ]
    (folder / f"{key}_grasps.txt").write_text("\n".join(lines) + "\n")


def write_cornell_sample(folder: Path, number: int, rgb: np.ndarray, depth: np.ndarray, rects: list[GraspRectangle]):
    folder.mkdir(parents=True, exist_ok=True)
    base = folder / f"pcd{number:04d}"
    cv2.imwrite(f"{base}r.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(f"{base}d.tiff", (depth * 1000.0).astype(np.float32))  # Cornell depth is in millimetres
    lines = [f"{x:.2f} {y:.2f}" for r in rects for x, y in r.corners()]
    Path(f"{base}cpos.txt").write_text("\n".join(lines) + "\n")


def make_jacquard_set(
    root: Path, n_objects: int = 4, images_per_object: int = 2, size: int = 80, nested: bool = True, seed: int = 0
) -> dict[str, list[GraspRectangle]]:
    """Write a Jacquard-format set under `root`; returns the rectangles per sample key."""
    rng = np.random.default_rng(seed)
    truth = {}
    for obj in range(n_objects):
        object_id = f"obj{obj:02d}"
        for n in range(images_per_object):
            key = f"{n}_{object_id}"
            rgb, depth, rects = bar_scene(rng, size)
            folder = root / object_id if nested else root
            write_jacquard_sample(folder, key, rgb, depth, rects)
            truth[f"{object_id}/{key}" if nested else key] = rects
    return truth


@pytest.fixture(autouse=True)
def one_torch_thread(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Tiny networks on a shared 2-core machine: more than one thread per process makes them 10-40x slower."""
    import torch

    monkeypatch.setenv("GRASPFILL_THREADS", "1")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def jacquard_set(tmp_path: Path) -> Callable[..., tuple[Path, dict[str, list[GraspRectangle]]]]:
    """Factory: write a Jacquard-format set; returns its root and the rectangles per sample key."""

    def make(n_objects: int = 4, images_per_object: int = 2, size: int = 80, nested: bool = True, seed: int = 0):
        root = tmp_path / f"jacquard_{seed}_{'nested' if nested else 'flat'}"
        return root, make_jacquard_set(root, n_objects, images_per_object, size, nested, seed)

    return make


@pytest.fixture
def cornell_set(tmp_path: Path) -> Callable[..., tuple[Path, dict[str, list[GraspRectangle]]]]:
    def make(n: int = 4, width: int = 96, height: int = 72, seed: int = 0):
        rng = np.random.default_rng(seed)
        root = tmp_path / "cornell"
        truth = {}
        for i in range(n):
            rgb, depth, rects = bar_scene(rng, width, height)
            write_cornell_sample(root / "01", 100 + i, rgb, depth, rects)
            truth[f"01/pcd{100 + i:04d}"] = rects
        return root, truth

    return make


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[str, Any]]:
    """(data root, run folder, summary) of a tiny training run shared by the eval, predict and detector tests."""
    import torch

    from graspfill.grasp.train import TrainConfig, train

    base = tmp_path_factory.mktemp("grasp_run")
    data = base / "data"
    make_jacquard_set(data, n_objects=4, images_per_object=2, size=80)
    cfg = TrainConfig(
        data=str(data),
        out=str(base / "run"),
        input_size=64,
        channels=8,
        epochs=2,
        batches_per_epoch=6,
        batch_size=4,
        val_fraction=0.25,
        augment=True,
    )
    before = torch.get_num_threads()
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("GRASPFILL_THREADS", "1")
        summary = train(cfg, progress=False)
    torch.set_num_threads(before)
    return data, base / "run", summary
