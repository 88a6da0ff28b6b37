"""Saving and loading grasp networks: state_dicts plus JSON, never pickled modules.

Three things load with `load_model(path)`:
- a training run folder (`best.pt`, else `last.pt`, with `config.json`);
- a checkpoint `.pt` written by training (it embeds the model settings as plain data);
- a shipped model folder `models/<name>/` with `weights.pt` (a bare state_dict) and `model.json`
  (`arch`, `in_channels`, `channels`, `input_size`, optionally `dropout`, `attention`, `activation`,
  `px_per_diameter` (scale-aware input; absent: the centred square) and `normalisation`, which must equal
  `graspfill.grasp.preprocess.normalisation_constants()`).
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

from graspfill import _runtime

_runtime.configure()

import torch  # noqa: E402

from graspfill.errors import ModelError  # noqa: E402
from graspfill.grasp.model import PRESETS, GraspNet, ModelConfig  # noqa: E402
from graspfill.grasp.preprocess import SCALE_RULE, normalisation_constants  # noqa: E402

CHECKPOINT_FORMAT = "graspfill-grasp-checkpoint/1"


def save_checkpoint(path: Path, model: torch.nn.Module, config: ModelConfig, **extra: Any) -> None:
    """Write a checkpoint: the state_dict, the model settings and any plain-data extras (optimizer state...)."""
    module = model.module if hasattr(model, "module") else model
    payload = {
        "format": CHECKPOINT_FORMAT,
        "model_config": config.to_dict(),
        "normalisation": normalisation_constants(),
        "state_dict": module.state_dict(),
        **extra,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)  # atomic, so an interrupted run never leaves a truncated checkpoint


def read_checkpoint(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ModelError(f"{path}: checkpoint file is missing")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        # torch's message advises weights_only=False, i.e. running the file's code: keep only its reason.
        lines = [line for line in str(exc).splitlines() if line.strip()]
        reason = next((line for line in lines[1:] if not line.startswith(("Check the", "Please file"))), "")
        if "GLOBAL" in reason:
            raise ModelError(
                f"{path}: not a graspfill checkpoint (it holds pickled objects other than tensors, which are never "
                f"loaded: {reason.strip()})"
            ) from None
        raise ModelError(f"{path}: not a readable checkpoint (UnpicklingError: {reason.strip()})") from None
    except Exception as exc:  # torch raises many types for corrupt files
        lines = str(exc).strip().splitlines()
        raise ModelError(
            f"{path}: not a readable checkpoint ({type(exc).__name__}: {lines[0] if lines else ''})"
        ) from None
    if not isinstance(payload, dict):
        raise ModelError(f"{path}: not a graspfill checkpoint")
    return payload


def _check_normalisation(found: Any, source: Path) -> None:
    expected = normalisation_constants()
    if found is not None and found != expected:
        raise ModelError(f"{source}: normalisation {found} does not match this code's {expected}")


def _model_from(config: ModelConfig, state_dict: Any, source: Path) -> GraspNet:
    model = GraspNet(config)
    try:
        model.load_state_dict(state_dict)
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(f"{source}: weights do not match architecture {config.arch!r} ({first})") from exc
    return model.eval()


def _config_from_model_json(data: dict[str, Any], source: Path) -> ModelConfig:
    arch = data.get("arch")
    if arch not in PRESETS:
        raise ModelError(f"{source}: 'arch' must be one of {', '.join(PRESETS)}, got {arch!r}")
    for key in ("in_channels", "channels", "input_size"):
        if key not in data:
            raise ModelError(f"{source}: missing '{key}'")
    keys = ("in_channels", "channels", "input_size", "dropout", "attention", "activation", "px_per_diameter")
    try:
        return ModelConfig.preset(arch, **{k: data[k] for k in keys if k in data})
    except TypeError as exc:
        raise ModelError(f"{source}: {exc}") from exc


def load_model(path: Path | str) -> tuple[GraspNet, ModelConfig]:
    """A network in eval mode and its settings, from a run folder, a checkpoint or a shipped model folder."""
    path = Path(path)
    if path.is_dir():
        if (path / "weights.pt").exists() or (path / "model.json").exists():
            return _load_shipped(path)
        for name in ("best.pt", "last.pt"):
            if (path / name).is_file():
                return load_model(path / name)
        raise ModelError(f"{path}: no best.pt, last.pt or weights.pt + model.json in this folder")
    if not path.exists():
        raise ModelError(f"{path}: model file is missing")
    if path.name == "weights.pt" and (path.parent / "model.json").exists():
        return _load_shipped(path.parent)
    payload = read_checkpoint(path)
    if payload.get("format") != CHECKPOINT_FORMAT or "model_config" not in payload:
        raise ModelError(f"{path}: not a graspfill grasp checkpoint (a bare state_dict needs a model.json beside it)")
    _check_normalisation(payload.get("normalisation"), path)
    config = ModelConfig.from_dict(payload["model_config"], source=str(path))
    return _model_from(config, payload["state_dict"], path), config


def _load_shipped(folder: Path) -> tuple[GraspNet, ModelConfig]:
    meta_path, weights_path = folder / "model.json", folder / "weights.pt"
    if not meta_path.is_file():
        raise ModelError(f"{meta_path}: model.json is missing")
    if not weights_path.is_file():
        raise ModelError(f"{weights_path}: weights file is missing")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(f"{meta_path}: not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise ModelError(f"{meta_path}: expected a JSON object")
    _check_normalisation(meta.get("normalisation"), meta_path)
    config = _config_from_model_json(meta, meta_path)
    state = read_checkpoint(weights_path)
    if "state_dict" in state and "format" in state:
        state = state["state_dict"]
    return _model_from(config, state, weights_path), config


def export_model(source: Path | str, folder: Path | str, **card: Any) -> Path:
    """Write a shipped model folder (`weights.pt` state_dict + `model.json`) from any loadable model."""
    model, config = load_model(source)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), folder / "weights.pt")
    scale = {"scale_rule": SCALE_RULE} if config.px_per_diameter is not None else {}
    meta = {**config.to_dict(), "normalisation": normalisation_constants(), **scale, **card}
    (folder / "model.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return folder
