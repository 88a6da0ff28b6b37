"""Train a YOLO blast-hole detector from a model yaml (no pretrained weights), or fine-tune one of this project's
trained models (`init`), and export a model folder.

Layout of `out/`:
- `ultralytics/`: the ultralytics run (args.yaml, results.csv, weights/last.pt and best.pt);
- `model/weights.safetensors` + `model/model.json`: the best weights as data (no pickle) and what
  `YoloHoleDetector.from_path` needs, with the weights' SHA-256;
- `data.yaml`: the dataset description with an absolute root, as the run saw it;
- `train.log`: one line per epoch.
"""

from __future__ import annotations

import json
import logging
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from graspfill._runtime import configure, cpu_threads, portable_path
from graspfill.errors import DatasetError, ModelError
from graspfill.holes.detector import (
    MODEL_FILE,
    MODEL_FORMAT,
    PAPER_CONFIDENCE,
    PAPER_INCLINED_CONFIDENCE,
    PAPER_IOU,
    WEIGHTS_FILE,
    _one_line,
    load_yolo,
    resolve_model_path,
)
from graspfill.holes.weights import save_safe, sha256_file

log = logging.getLogger(__name__)

RUN_DIR = "ultralytics"
MODEL_DIR = "model"


@dataclass(frozen=True)
class TrainConfig:
    data: Path
    model: str = "yolov8n.yaml"
    epochs: int = 30
    imgsz: int = 320
    batch: int = 16
    seed: int = 0
    out: Path = Path("runs/holes")
    workers: int = 2
    patience: int = 100
    resume: bool = False
    device: str = "cpu"
    plots: bool = False
    init: Path | None = None
    """A trained hole model (folder or safetensors file) to start from instead of `model`'s random weights: a
    detector for a new scale of hole (the lab bench's) is fine-tuned from the shipped one."""


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        content = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise DatasetError(f"cannot read {path}: {_one_line(exc)}") from exc
    if not isinstance(content, dict):
        raise DatasetError(f"{path} must be a YAML mapping with train/val/names")
    return content


def resolve_dataset(data: Path) -> tuple[Path, dict[str, Any]]:
    """The dataset root and its data.yaml with `path` made absolute (ultralytics would resolve a relative
    `path` against its own datasets folder and then try to download the set)."""
    data = Path(data).expanduser()
    yaml_path = data / "data.yaml" if data.is_dir() else data
    if not yaml_path.is_file():
        raise DatasetError(f"no YOLO dataset at {data}: expected a folder with data.yaml or a data .yaml file")
    desc = _read_yaml(yaml_path)
    root = Path(desc.get("path") or yaml_path.parent)
    if not root.is_absolute():
        root = (yaml_path.parent / root).resolve()
    if not root.is_dir() and yaml_path.parent.joinpath("images").is_dir():
        root = yaml_path.parent.resolve()  # a set that was moved after generation
    for key in ("train", "val"):
        if key not in desc:
            raise DatasetError(f"{yaml_path} has no '{key}' entry")
        for entry in desc[key] if isinstance(desc[key], list) else [desc[key]]:
            if not (root / entry).exists():
                raise DatasetError(f"{yaml_path}: {key} path {root / entry} does not exist")
    if "names" not in desc:
        raise DatasetError(f"{yaml_path} has no 'names' (class names)")
    desc["path"] = str(root)
    return root, desc


def class_names(desc: dict[str, Any]) -> list[str]:
    names = desc["names"]
    return [str(names[k]) for k in sorted(names)] if isinstance(names, dict) else [str(n) for n in names]


def write_data_yaml(desc: dict[str, Any], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(desc, sort_keys=False), encoding="utf-8")
    return path


def _epoch_logger(log_path: Path, emit: Callable[[str], None]) -> Callable[[Any], None]:
    start = time.perf_counter()

    def on_fit_epoch_end(trainer: Any) -> None:
        metrics = trainer.metrics or {}
        if trainer.epoch >= trainer.epochs:  # ultralytics calls this once more after validating best.pt
            head = "final validation of best.pt"
        else:
            losses = trainer.label_loss_items(trainer.tloss, prefix="train") if trainer.tloss is not None else {}
            head = f"epoch {trainer.epoch + 1}/{trainer.epochs} " + " ".join(
                f"{k.split('/')[-1]}={float(v):.3f}" for k, v in losses.items()
            )
        line = (
            head
            + f" mAP50={float(metrics.get('metrics/mAP50(B)', 0.0)):.3f}"
            + f" mAP50-95={float(metrics.get('metrics/mAP50-95(B)', 0.0)):.3f}"
            + f" elapsed={time.perf_counter() - start:.0f}s"
        )
        with log_path.open("a", encoding="utf-8") as fh:
            fh.write(line + "\n")
        emit(line)

    return on_fit_epoch_end


def _quiet_ultralytics(verbose: bool) -> None:
    from ultralytics.utils import LOGGER

    LOGGER.setLevel(logging.INFO if verbose else logging.WARNING)


def train(config: TrainConfig, emit: Callable[[str], None] | None = None, verbose: bool = False) -> dict[str, Any]:
    """Train (or resume) and export the model folder; returns what was written and the final metrics."""
    emit = emit or log.info
    configure()
    import torch
    import ultralytics

    from graspfill._runtime import configure_ultralytics

    configure_ultralytics()
    _quiet_ultralytics(verbose)
    _require_safe_load()

    out = Path(config.out).expanduser().resolve()
    run_dir = out / RUN_DIR
    last = run_dir / "weights" / "last.pt"
    root, desc = resolve_dataset(config.data)
    start = _init_weights(Path(config.init)) if config.init is not None and not config.resume else None
    data_yaml = write_data_yaml(desc, out / "data.yaml")
    if config.resume:
        if not last.is_file():
            raise ModelError(f"nothing to resume: {last} does not exist (train without --resume first)")
        epoch = int(_safe_checkpoint(last).get("epoch", -1))
        if epoch < 0:
            raise ModelError(f"the run in {run_dir} already finished; nothing to resume")
        model = ultralytics.YOLO(str(last))  # ultralytics' restricted loader: see _require_safe_load
        emit(f"resuming {last} from epoch {epoch + 2}")
    else:
        if last.exists():
            raise ModelError(f"{run_dir} already holds a run: pass --resume to continue it or choose another --out")
        if start is not None:
            model = load_yolo(start)
            what = f"fine-tuning {start}"
        else:
            if not str(config.model).endswith((".yaml", ".yml")):
                raise ModelError(f"--model must be an ultralytics model yaml such as yolov8n.yaml, got {config.model}")
            try:
                model = ultralytics.YOLO(config.model)
            except Exception as exc:
                raise ModelError(f"cannot build model {config.model}: {_one_line(exc)}") from exc
            what = f"training {config.model} from scratch"
        if model.task != "detect":
            raise ModelError(f"{config.init or config.model} is a '{model.task}' model; the hole detector is 'detect'")
        emit(f"{what} on {root} ({config.epochs} epochs, {config.imgsz} px)")

    out.mkdir(parents=True, exist_ok=True)
    model.add_callback("on_fit_epoch_end", _epoch_logger(out / "train.log", emit))
    started = time.perf_counter()
    args: dict[str, Any] = {
        "data": str(data_yaml),
        "epochs": config.epochs,
        "imgsz": config.imgsz,
        "batch": config.batch,
        "seed": config.seed,
        "workers": config.workers,
        "patience": config.patience,
        "device": config.device,
        "project": str(out),
        "name": RUN_DIR,
        "exist_ok": True,
        # ultralytics rebuilds the model from its yaml unless it has weights to start from (`load_yolo`'s ckpt).
        "pretrained": start is not None,
        "plots": config.plots,
        "verbose": verbose,
        "amp": False,
    }
    try:
        if config.resume:
            model.train(resume=str(last), data=str(data_yaml), workers=config.workers, device=config.device)
        else:
            model.train(**args)
    except (DatasetError, ModelError):
        raise
    except (FileNotFoundError, RuntimeError, AssertionError, ValueError) as exc:
        raise ModelError(f"training failed: {_one_line(exc)}") from exc
    train_s = time.perf_counter() - started

    trainer = model.trainer
    best = Path(trainer.best) if Path(trainer.best).is_file() else Path(trainer.last)
    metrics = {k: float(v) for k, v in (trainer.metrics or {}).items()}
    parameters = int(sum(p.numel() for p in model.model.parameters())) if hasattr(model, "model") else None
    info = export_model_folder(
        best,
        out / MODEL_DIR,
        arch=_arch_of(config, start, trainer, run_dir),
        imgsz=int(trainer.args.imgsz),
        names=class_names(desc),
        parameters=parameters,
        training={
            "data": portable_path(root, Path.cwd()),  # as the user named it, not this machine's absolute path
            "init": None if config.init is None else portable_path(Path(config.init).resolve(), Path.cwd()),
            "epochs": int(trainer.args.epochs),
            "batch": int(trainer.args.batch),
            "seed": int(trainer.args.seed),
            "train_seconds_this_call": round(train_s, 1),
            "threads": cpu_threads(),
            "machine": f"{platform.machine()} {platform.processor() or platform.node()}".strip(),
            "ultralytics": ultralytics.__version__,
            "torch": torch.__version__,
        },
        metrics={
            "map50": metrics.get("metrics/mAP50(B)"),
            "map50_95": metrics.get("metrics/mAP50-95(B)"),
            "precision": metrics.get("metrics/precision(B)"),
            "recall": metrics.get("metrics/recall(B)"),
        },
    )
    emit(f"exported {info['weights']} (best of {trainer.args.epochs} epochs, {train_s:.0f} s)")
    return {"out": str(out), "run_dir": str(run_dir), **info, "train_seconds": train_s}


def _require_safe_load() -> None:
    """Training reads ultralytics checkpoints (`--resume`'s last.pt, the best.pt it exports): only with ultralytics'
    weights_only loader, which `graspfill._runtime.configure` turns on before ultralytics is imported."""
    from ultralytics.utils import SAFE_LOAD

    if not SAFE_LOAD:
        raise ModelError(
            "ultralytics was imported without ULTRALYTICS_SAFE_LOAD=1, so it would unpickle checkpoints with code: "
            "call graspfill._runtime.configure() before importing ultralytics"
        )


def _safe_checkpoint(path: Path) -> dict[str, Any]:
    """An ultralytics checkpoint read with torch's weights_only loader and ultralytics' model-class allow-list."""
    from ultralytics.nn.tasks import torch_safe_load

    try:
        ckpt, _ = torch_safe_load(str(path), safe_only=True)
    except Exception as exc:  # pickle/torch raise many types for a refused or broken file
        raise ModelError(f"cannot read checkpoint {path} safely: {_one_line(exc)}") from None
    if not isinstance(ckpt, dict):
        raise ModelError(f"{path} is not an ultralytics training checkpoint")
    return ckpt


def _init_weights(path: Path) -> Path:
    """The weights of a model folder (or the safetensors file itself) to fine-tune from, checksum checked."""
    if not path.exists():
        raise ModelError(f"--init {path}: no hole model there (expected a model folder with {WEIGHTS_FILE})")
    try:
        weights, _ = resolve_model_path(path)
    except ModelError as exc:
        raise ModelError(f"--init {path}: no hole model there ({exc})") from None
    return weights


def _arch_of(config: TrainConfig, start: Path | None, trainer: Any, run_dir: Path) -> str:
    """The architecture's yaml name: the run's, or for a fine-tune the started-from model card's."""
    if config.resume:
        return _arch_from_run(run_dir, config.model)
    if start is not None:
        card = start.parent / MODEL_FILE
        if card.is_file():
            return str(json.loads(card.read_text(encoding="utf-8")).get("arch", config.model))
        return config.model
    return str(trainer.args.model)


def _arch_from_run(run_dir: Path, default: str) -> str:
    args_yaml = run_dir / "args.yaml"
    if args_yaml.is_file():
        with args_yaml.open(encoding="utf-8") as fh:
            return str((yaml.safe_load(fh) or {}).get("model", default))
    return default


def export_model_folder(
    weights: Path,
    folder: Path,
    *,
    arch: str,
    imgsz: int,
    names: list[str],
    parameters: int | None = None,
    training: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Store the training checkpoint `weights` (this run's own best.pt) as `folder/weights.safetensors` and write
    `folder/model.json` with its SHA-256 (read by `YoloHoleDetector.from_path`)."""
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / WEIGHTS_FILE
    ckpt = _safe_checkpoint(weights)
    net = ckpt.get("ema") or ckpt.get("model")
    if net is None:
        raise ModelError(f"{weights} holds no model")
    if not Path(arch).name.endswith((".yaml", ".yml")):  # a resumed run's args name last.pt, not the yaml
        arch = str(getattr(net, "yaml", {}).get("yaml_file", arch))
    save_safe(net, target, Path(arch).name, names)
    card = {
        "format": MODEL_FORMAT,
        "arch": Path(arch).name,
        "imgsz": imgsz,
        "names": names,
        "parameters": parameters,
        "thresholds": {"conf": PAPER_CONFIDENCE, "iou": PAPER_IOU, "inclined_conf": PAPER_INCLINED_CONFIDENCE},
        "weights_file": target.name,
        "weights_sha256": sha256_file(target),
        "weights_bytes": target.stat().st_size,
        "training": training or {},
        "metrics": metrics or {},
    }
    (folder / MODEL_FILE).write_text(json.dumps(card, indent=2) + "\n", encoding="utf-8")
    return {"model_dir": str(folder), "weights": str(target), "card": card}
