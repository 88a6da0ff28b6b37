"""Evaluation: the rectangle metric (IoU accuracy) and the pixel-wise accuracy, precision, recall and F1.

Per image, the network sees what the live detector would: `preprocess.prepare_views` (the whole centred square
resized to the input size, or the tiles of a scale-aware model), never a crop chosen from the labels. With tiles,
every tile runs and their grasps are merged in image pixels (`postprocess.grasps_in_image`) before the rectangle
metric; the pixel metrics and the loss are those of every tile. `iou_accuracy` is the fraction of images whose
top-ranked grasp (top-k with `top_k`) matches a ground-truth rectangle (IoU > 0.25 and angle difference < 30°).
The pixel metrics count, over every pixel of every image at network resolution, the smoothed quality map
thresholded at `pixel_threshold` against the ground-truth grasp mask (the quality target: the central third of
every rectangle); see `rectangles.PixelConfusion`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from graspfill import _runtime

_runtime.configure()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from graspfill.errors import DatasetError  # noqa: E402
from graspfill.grasp.checkpoint import load_model  # noqa: E402
from graspfill.grasp.datasets import (  # noqa: E402
    DatasetFormat,
    DepthKind,
    GraspMapDataset,
    open_dataset,
    split_indices,
)
from graspfill.grasp.postprocess import (  # noqa: E402
    PostprocessSettings,
    decode_maps,
    grasp_rectangle,
    grasps_from_maps,
    grasps_in_image,
)
from graspfill.grasp.preprocess import target_maps  # noqa: E402
from graspfill.grasp.rectangles import PixelConfusion, grasp_success  # noqa: E402


def evaluate_model(
    model: torch.nn.Module,
    dataset: GraspMapDataset,
    *,
    batch_size: int = 8,
    top_k: int = 1,
    pixel_threshold: float = 0.5,
    settings: PostprocessSettings | None = None,
    device: str | torch.device = "cpu",
    per_image: bool = False,
) -> dict[str, Any]:
    """Metrics of `model` on an un-augmented dataset (raises if it augments). `per_image`: also `successes`, the
    rectangle metric's outcome (0 or 1) of each image in dataset order, for paired comparisons of models."""
    if dataset.augmentation is not None:
        raise DatasetError("evaluation data must not be augmented: build a separate dataset without augmentation")
    settings = settings or PostprocessSettings()
    model.eval()
    confusion = PixelConfusion()
    outcomes: list[int] = []
    loss_sum, seconds = 0.0, 0.0
    with torch.inference_mode():
        for start in range(0, len(dataset), batch_size):
            images = [dataset.views(i) for i in range(start, min(start + batch_size, len(dataset)))]
            items = [item for views, _ in images for item in views]
            x = torch.from_numpy(np.stack([item[0] for item in items])).to(device)
            t0 = time.perf_counter()
            out = model(x).float().cpu().numpy()
            ranked, first = [], 0
            for views, _ in images:
                tile_maps = out[first : first + len(views)]
                if len(views) == 1:  # in input pixels, as always for a model that is not scale-aware
                    ranked.append(grasps_from_maps(tile_maps[0], settings))
                else:
                    ranked.append(grasps_in_image(list(tile_maps), [v for _, _, v in views], settings))
                first += len(views)
            seconds += time.perf_counter() - t0
            first = 0
            for (views, truth_image), grasps in zip(images, ranked, strict=True):
                truth = views[0][1] if len(views) == 1 else truth_image
                outcomes.append(int(grasp_success([grasp_rectangle(g) for g in grasps], truth, top_k=top_k)))
                image_loss = 0.0
                for maps, (_, tile_truth, _) in zip(out[first : first + len(views)], views, strict=True):
                    targets = target_maps(tile_truth, dataset.input_size)
                    image_loss += float(
                        torch.nn.functional.smooth_l1_loss(
                            torch.from_numpy(maps), torch.from_numpy(targets), reduction="none"
                        )
                        .mean(dim=(1, 2))
                        .sum()
                    )
                    confusion.add(decode_maps(maps, settings).quality, targets[0] > 0.5, pixel_threshold)
                loss_sum += image_loss / len(views)
                first += len(views)
    n = len(dataset)
    return {
        "iou_accuracy": sum(outcomes) / n if n else 0.0,
        **confusion.as_dict(),
        "loss": loss_sum / n if n else 0.0,
        "ms_per_image": 1000.0 * seconds / n if n else 0.0,
        "n_images": n,
        **({"successes": outcomes} if per_image else {}),
    }


def _run_settings(weights: Path) -> dict[str, Any]:
    """The split settings a training run recorded (used as defaults so eval sees the run's validation images)."""
    folder = weights if weights.is_dir() else weights.parent
    config = folder / "config.json"
    if config.is_file():
        try:
            return json.loads(config.read_text(encoding="utf-8")).get("train", {})
        except json.JSONDecodeError:
            return {}
    return {}


def evaluate(
    weights: Path | str,
    data: Path | str,
    format: DatasetFormat | None = None,
    *,
    depth: DepthKind | None = None,
    split: str = "val",
    split_mode: str | None = None,
    val_fraction: float | None = None,
    seed: int | None = None,
    batch_size: int = 8,
    top_k: int = 1,
    device: str = "cpu",
    per_image: bool = False,
) -> dict[str, Any]:
    """Load a model, build the requested split of a dataset and evaluate. Unset settings (format, depth, split)
    come from the run's config.json when `weights` is a run folder or a checkpoint inside one. `per_image`: as
    `evaluate_model`'s."""
    weights = Path(weights)
    model, config = load_model(weights)
    run = _run_settings(weights)
    format = format or run.get("format", "jacquard")
    depth = depth or run.get("depth", "perfect")
    split_mode = split_mode or run.get("split", "image")
    val_fraction = val_fraction if val_fraction is not None else run.get("val_fraction", 0.1)
    seed = seed if seed is not None else run.get("seed", 123)
    reader = open_dataset(data, format, depth=depth)  # type: ignore[arg-type]
    if split == "all":
        indices = list(range(len(reader)))
    elif split in ("train", "val"):
        train_idx, val_idx = split_indices(reader.records, split_mode, val_fraction, seed)  # type: ignore[arg-type]
        indices = val_idx if split == "val" else train_idx
    else:
        raise DatasetError(f"split must be 'train', 'val' or 'all', got {split!r}")
    dataset = GraspMapDataset(
        reader,
        indices,
        config.input_size,
        config.in_channels,
        augmentation=None,
        px_per_diameter=config.px_per_diameter,
    )
    model.to(device)
    metrics = evaluate_model(model, dataset, batch_size=batch_size, top_k=top_k, device=device, per_image=per_image)
    return {
        **metrics,
        "split": split,
        "split_mode": split_mode,
        "format": format,
        "depth": depth,
        "arch": config.arch,
        "input_size": config.input_size,
        **({"px_per_diameter": config.px_per_diameter} if config.px_per_diameter is not None else {}),
        "weights": str(weights),
    }
