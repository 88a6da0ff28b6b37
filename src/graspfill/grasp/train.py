"""Training the GR-ConvNet family: Smooth L1 summed over the four maps, per-epoch validation, resumable runs, DDP.

A run folder holds `config.json` (model and training settings), `log.csv` (one row per epoch), `last.pt` (model,
optimizer and scheduler state: what `--resume` continues from) and `best.pt` (highest validation IoU accuracy).
Checkpoints hold state_dicts and plain data only and load with `torch.load(..., weights_only=True)`.

Under `torchrun --nproc-per-node N` (WORLD_SIZE > 1) the same code trains with DistributedDataParallel (gloo on
CPU, NCCL on GPUs): every rank draws its own share of each epoch's batches, gradients are averaged, and rank 0
validates, logs and writes checkpoints.
"""

from __future__ import annotations

import csv
import json
import os
import random
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from graspfill import _runtime

_runtime.configure()

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.distributed as dist  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from torch.utils.data import DataLoader, DistributedSampler  # noqa: E402

from graspfill.errors import ConfigError, DatasetError, ModelError  # noqa: E402
from graspfill.grasp.checkpoint import read_checkpoint, save_checkpoint  # noqa: E402
from graspfill.grasp.datasets import Augmentation, GraspMapDataset, open_dataset, split_indices  # noqa: E402
from graspfill.grasp.evaluate import evaluate_model  # noqa: E402
from graspfill.grasp.model import GraspNet, ModelConfig  # noqa: E402
from graspfill.grasp.preprocess import normalisation_constants  # noqa: E402

LOG_FIELDS = ("epoch", "train_loss", "val_loss", "iou_accuracy", "f1", "lr", "seconds")


@dataclass(frozen=True)
class TrainConfig:
    data: str
    out: str
    format: str = "jacquard"
    depth: str = "perfect"
    arch: str = "simam-grcnn"
    in_channels: int = 4
    channels: int = 32
    dropout: float = 0.1
    input_size: int = 224
    epochs: int = 30
    batches_per_epoch: int = 1000
    batch_size: int = 8
    optimizer: str = "adam"
    lr: float = 1e-3
    weight_decay: float = 0.0
    lr_schedule: str = "cosine"
    """`cosine` (to 1% of lr at the last epoch), `step` (x lr_gamma every lr_step epochs) or `none`."""
    lr_step: int = 10
    lr_gamma: float = 0.5
    seed: int = 123
    split: str = "image"
    val_fraction: float = 0.1
    augment: bool = True
    val_images: int = 0
    """Validate each epoch on the first N validation images only (0 = all; `grasp eval` always uses all)."""
    workers: int = 0
    device: str = "auto"
    px_per_diameter: float | None = None
    """Scale-aware input: a cartridge's diameter spans this many input pixels (`preprocess`, "The scale rule");
    None: the centred square. Recorded in the checkpoints and model.json, so eval and the detector use it too."""

    def model_config(self) -> ModelConfig:
        return ModelConfig.preset(
            self.arch,
            in_channels=self.in_channels,
            channels=self.channels,
            dropout=self.dropout,
            input_size=self.input_size,
            px_per_diameter=self.px_per_diameter,
        )


def grasp_loss(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Paper eq. 3-5: Smooth L1 of each map (mean over its pixels and the batch), summed over the four maps."""
    return F.smooth_l1_loss(prediction, target, reduction="none").mean(dim=(0, 2, 3)).sum()


def _distributed() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 0, 1
    if not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend=backend)
    return dist.get_rank(), int(os.environ.get("LOCAL_RANK", "0")), dist.get_world_size()


def _device(name: str, local_rank: int) -> torch.device:
    if name == "auto":
        return torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r} requested but CUDA is not available")
    if name == "cuda":
        return torch.device(f"cuda:{local_rank}")
    return torch.device(name)


def _optimizer(cfg: TrainConfig, params: Any) -> torch.optim.Optimizer:
    if cfg.optimizer == "adam":
        return torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(params, lr=cfg.lr, momentum=0.9, weight_decay=cfg.weight_decay)
    raise ConfigError(f"optimizer must be 'adam' or 'sgd', got {cfg.optimizer!r}")


def _scheduler(cfg: TrainConfig, optimizer: torch.optim.Optimizer) -> torch.optim.lr_scheduler.LRScheduler:
    if cfg.lr_schedule == "cosine":
        return torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=max(1, cfg.epochs), eta_min=cfg.lr * 0.01)
    if cfg.lr_schedule == "step":
        return torch.optim.lr_scheduler.StepLR(optimizer, step_size=max(1, cfg.lr_step), gamma=cfg.lr_gamma)
    if cfg.lr_schedule == "none":
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    raise ConfigError(f"lr schedule must be 'cosine', 'step' or 'none', got {cfg.lr_schedule!r}")


def _cycle(loader: DataLoader, sampler: DistributedSampler, count: int, start_pass: int) -> Iterator[Any]:
    """`count` batches, reshuffling (a new sampler epoch) each time the data runs out."""
    produced, passes = 0, start_pass
    while produced < count:
        sampler.set_epoch(passes)
        passes += 1
        for batch in loader:
            yield batch
            produced += 1
            if produced >= count:
                return


def train(cfg: TrainConfig, *, resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) a run in `cfg.out`; returns a summary with the per-epoch log."""
    rank, local_rank, world = _distributed()
    try:
        return _train(cfg, rank, local_rank, world, resume=resume, progress=progress)
    finally:
        if world > 1 and dist.is_initialized():
            dist.destroy_process_group()


def _train(cfg: TrainConfig, rank: int, local_rank: int, world: int, *, resume: bool, progress: bool) -> dict[str, Any]:
    _runtime.configure_torch()
    out = Path(cfg.out)
    device = _device(cfg.device, local_rank)
    model_cfg = cfg.model_config()
    if cfg.epochs < 1 or cfg.batches_per_epoch < 1 or cfg.batch_size < 1:
        raise ConfigError("epochs, batches per epoch and batch size must be at least 1")
    last_path, best_path = out / "last.pt", out / "best.pt"
    if last_path.exists() and not resume:
        raise ConfigError(f"{out} already holds a run: pass --resume to continue it or choose another --out")
    if resume and not last_path.exists():
        raise ConfigError(f"{last_path}: nothing to resume (no last.pt in the run folder)")

    torch.manual_seed(cfg.seed + rank)
    np.random.seed(cfg.seed + rank)
    random.seed(cfg.seed + rank)

    reader = open_dataset(cfg.data, cfg.format, depth=cfg.depth)  # type: ignore[arg-type]
    train_idx, val_idx = split_indices(reader.records, cfg.split, cfg.val_fraction, cfg.seed)  # type: ignore[arg-type]
    augmentation = Augmentation() if cfg.augment else None
    scale = model_cfg.px_per_diameter
    train_set = GraspMapDataset(
        reader, train_idx, cfg.input_size, cfg.in_channels, augmentation=augmentation, px_per_diameter=scale
    )
    epoch_val_idx = val_idx[: cfg.val_images] if cfg.val_images > 0 else val_idx
    val_set = GraspMapDataset(
        reader, epoch_val_idx, cfg.input_size, cfg.in_channels, augmentation=None, px_per_diameter=scale
    )
    if len(train_set) == 0:
        raise DatasetError(f"{cfg.data}: the training split is empty")
    sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=cfg.seed)
    loader = DataLoader(train_set, batch_size=cfg.batch_size, sampler=sampler, num_workers=cfg.workers)
    # Each rank draws its share of an epoch, so N processes see batches_per_epoch batches in all.
    local_batches = max(1, -(-cfg.batches_per_epoch // world))
    batches_per_pass = max(1, -(-len(sampler) // cfg.batch_size))

    model: torch.nn.Module = GraspNet(model_cfg).to(device).to(memory_format=torch.channels_last)
    optimizer = _optimizer(cfg, model.parameters())
    scheduler = _scheduler(cfg, optimizer)
    start_epoch, best_iou, passes = 1, -1.0, 0
    if resume:
        payload = read_checkpoint(last_path)
        if payload.get("model_config") != model_cfg.to_dict():
            raise ModelError(f"{last_path}: the run was trained with {payload.get('model_config')}, not {model_cfg}")
        model.load_state_dict(payload["state_dict"])
        optimizer.load_state_dict(payload["optimizer"])
        scheduler.load_state_dict(payload["scheduler"])
        start_epoch, best_iou, passes = payload["epoch"] + 1, payload["best_iou"], payload.get("passes", 0)
        if "rng" in payload and world == 1:  # same augmentation and dropout draws as an uninterrupted run
            torch.set_rng_state(payload["rng"])
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )

    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        meta = {"model": model_cfg.to_dict(), "train": asdict(cfg), "normalisation": normalisation_constants()}
        meta["world_size"] = world
        (out / "config.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")

    history: list[dict[str, float]] = []
    if resume and (out / "log.csv").exists():
        with (out / "log.csv").open(newline="") as handle:
            history = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]
    show = progress and rank == 0
    for epoch in range(start_epoch, cfg.epochs + 1):
        t0 = time.perf_counter()
        net.train()
        losses: list[float] = []
        bar = _progress(local_batches, f"epoch {epoch}/{cfg.epochs}", show)
        for x, y, _ in _cycle(loader, sampler, local_batches, passes):
            x = x.to(device, non_blocking=True).contiguous(memory_format=torch.channels_last)
            loss = grasp_loss(net(x), y.to(device, non_blocking=True))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            losses.append(float(loss.detach()))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{losses[-1]:.4f}")
        if bar is not None:
            bar.close()
        passes += -(-local_batches // batches_per_pass)  # sampler epochs _cycle used: resume continues after them
        lr = optimizer.param_groups[0]["lr"]
        scheduler.step()
        train_loss = _mean_across_ranks(float(np.mean(losses)), world, device)
        if rank == 0:
            metrics = evaluate_model(model, val_set, batch_size=cfg.batch_size, device=device)
            row = {
                "epoch": epoch,
                "train_loss": train_loss,
                "val_loss": metrics["loss"],
                "iou_accuracy": metrics["iou_accuracy"],
                "f1": metrics["f1"],
                "lr": lr,
                "seconds": time.perf_counter() - t0,
            }
            history.append(row)
            _append_log(out / "log.csv", row)
            improved = metrics["iou_accuracy"] > best_iou
            best_iou = max(best_iou, metrics["iou_accuracy"])
            state = {"epoch": epoch, "best_iou": best_iou, "passes": passes, "metrics": _plain(row)}
            save_checkpoint(
                last_path,
                model,
                model_cfg,
                optimizer=optimizer.state_dict(),
                scheduler=scheduler.state_dict(),
                rng=torch.get_rng_state(),
                **state,
            )
            if improved:
                save_checkpoint(best_path, model, model_cfg, **state)
            if progress:
                print(
                    f"epoch {epoch}: train loss {train_loss:.4f}, val loss {metrics['loss']:.4f}, "
                    f"IoU accuracy {metrics['iou_accuracy']:.3f}, lr {lr:.2e}",
                    file=sys.stderr,
                )
        if world > 1:
            dist.barrier()
    return {
        "out": str(out),
        "epochs": cfg.epochs,
        "best_iou_accuracy": best_iou,
        "last": str(last_path),
        "best": str(best_path),
        "world_size": world,
        "n_train": len(train_set),
        "n_val": len(val_set),
        "history": history,
    }


def _progress(total: int, description: str, show: bool) -> Any:
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=description, file=sys.stderr, leave=False, dynamic_ncols=True)


def _mean_across_ranks(value: float, world: int, device: torch.device) -> float:
    if world <= 1:
        return value
    tensor = torch.tensor([value], dtype=torch.float64, device=device)
    dist.all_reduce(tensor)
    return float(tensor.item()) / world


def _plain(row: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in row.items()}


def _append_log(path: Path, row: dict[str, Any]) -> None:
    new = not path.exists()
    with path.open("a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=LOG_FIELDS)
        if new:
            writer.writeheader()
        writer.writerow({k: row[k] for k in LOG_FIELDS})
