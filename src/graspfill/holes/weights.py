"""Hole-detector weights as data: safetensors files that load without unpickling, and their SHA-256.

An ultralytics `.pt` is a pickle: loading it can run any code it holds. The project's hole models are stored
instead as `weights.safetensors` (tensors plus string metadata: the architecture yaml's name and the class
names); the network is built from ultralytics' own yaml and the tensors copied in. A `.pt` is read only when the
caller says it trusts the file (`trusted=True`, the CLI's `--trust-pickled-weights`), and even then through
ultralytics' restricted loader (`ULTRALYTICS_SAFE_LOAD`, set by `graspfill._runtime.configure`) when it is on.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

from graspfill._runtime import configure
from graspfill.errors import ModelError

SAFE_FORMAT = "graspfill-holes-safetensors/1"
SAFE_SUFFIX = ".safetensors"
PICKLE_RISK = (
    "a .pt file is a Python pickle and loading it runs any code it holds; pass --trust-pickled-weights only for a "
    "file from a source you trust, or convert it once with `graspfill holes convert`"
)
_ARCH_NAME = re.compile(r"^[A-Za-z0-9_.-]+\.ya?ml$")


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".strip().rstrip(":")


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_sha256(path: Path, expected: str | None, where: Path) -> None:
    """Refuse weights whose bytes are not the ones `where` (a model.json) recorded."""
    if not isinstance(expected, str) or not re.fullmatch(r"[0-9a-f]{64}", expected):
        raise ModelError(f"{where} records no weights_sha256 for {path.name}: the model folder cannot be verified")
    got = sha256_file(path)
    if got != expected:
        raise ModelError(f"{path} has SHA-256 {got[:12]}…, {where} records {expected[:12]}…: the weights were changed")


def _ultralytics() -> Any:
    configure()
    import ultralytics

    from graspfill._runtime import configure_ultralytics

    configure_ultralytics()
    return ultralytics


def _check_arch(arch: Any, source: Path) -> str:
    """Only the name of one of ultralytics' own model yamls: a yaml is built with `eval` of its activation, so a
    path to another file would be code."""
    if not isinstance(arch, str) or not _ARCH_NAME.match(arch):
        raise ModelError(f"{source}: arch must be the name of an ultralytics model yaml such as yolov8n.yaml")
    return arch


def save_safe(net: Any, path: Path, arch: str, names: list[str]) -> Path:
    """Write a detection network's tensors and what rebuilds it (arch, class names) as safetensors."""
    import torch
    from safetensors.torch import save_file

    state = {}
    for key, value in net.state_dict().items():
        value = value.detach().contiguous().cpu()
        # ultralytics stores its checkpoints in float16; keep that size where it loses nothing.
        if value.is_floating_point() and torch.equal(value.half().to(value.dtype), value):
            value = value.half()
        state[key] = value
    meta = {"format": SAFE_FORMAT, "arch": _check_arch(arch, path), "names": json.dumps(list(names))}
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file(state, str(path), metadata=meta)
    return path


def _read_safe(path: Path) -> tuple[dict[str, Any], str, list[str]]:
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    try:
        with safe_open(str(path), framework="pt") as fh:
            meta = fh.metadata() or {}
        state = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelError(f"cannot read hole detector weights {path}: {_one_line(exc)}") from None
    if meta.get("format") != SAFE_FORMAT:
        raise ModelError(f"{path} is not a graspfill hole model (metadata format {meta.get('format')!r})")
    try:
        names = json.loads(meta.get("names", ""))
    except json.JSONDecodeError:
        names = None
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ModelError(f"{path}: metadata 'names' must be a JSON list of class names")
    return state, _check_arch(meta.get("arch"), path), names


def load_safe(path: Path) -> Any:
    """An ultralytics YOLO detection model built from its yaml with the tensors of a safetensors file."""
    import tempfile

    import yaml

    state, arch, names = _read_safe(path)
    ultralytics = _ultralytics()
    from ultralytics.nn.tasks import yaml_model_load

    try:
        # ultralytics' own yaml with this model's class count, under the same name (the scale letter is read from
        # it): the network is built once, at its real size.
        cfg = {k: v for k, v in yaml_model_load(arch).items() if k not in ("scale", "yaml_file")}
        with tempfile.TemporaryDirectory(prefix="graspfill-yolo-") as tmp:
            spec = Path(tmp) / arch
            spec.write_text(yaml.safe_dump({**cfg, "nc": len(names)}), encoding="utf-8")
            yolo = ultralytics.YOLO(str(spec), task="detect")
        yolo.model.load_state_dict(state, strict=True)
    except (FileNotFoundError, RuntimeError, KeyError, ValueError, TypeError) as exc:
        raise ModelError(f"{path} does not fit {arch} with {len(names)} classes: {_one_line(exc)}") from None
    net = yolo.model
    net.names = dict(enumerate(names))
    net.yaml["yaml_file"] = arch
    yolo.cfg = yolo.model_name = yolo.overrides["model"] = net.args["model"] = arch  # not the deleted temp file
    net.pt_path = str(path)  # ultralytics' exporter names its output after this (else after the yaml, in the cwd)
    yolo.model = net.float().eval()
    yolo.ckpt = {"model": yolo.model}  # what ultralytics' train() fine-tunes from (else it rebuilds the yaml)
    return yolo


def load_pickled(path: Path) -> Any:
    """An ultralytics `.pt` through ultralytics itself. Call only for a file the user said they trust."""
    ultralytics = _ultralytics()
    try:
        return ultralytics.YOLO(str(path))
    except Exception as exc:  # torch/pickle/ultralytics raise many types for a bad or refused file
        raise ModelError(f"cannot load YOLO weights {path}: {_one_line(exc)}") from None


def store_safe(yolo: Any, out: Path, arch: str | None = None) -> dict[str, Any]:
    """Store a loaded ultralytics detection model's tensors as safetensors at `out` (before any predict: ultralytics
    fuses the layers in place then); returns arch, names, sha256 and size."""
    if getattr(yolo, "task", None) != "detect":
        raise ModelError(f"a YOLO '{getattr(yolo, 'task', None)}' model: the hole detector needs a detection model")
    net = yolo.model
    arch = arch or Path(str(getattr(net, "yaml", {}).get("yaml_file", "yolov8n.yaml"))).name
    names_map = net.names
    names = [str(names_map[k]) for k in sorted(names_map)] if isinstance(names_map, dict) else list(names_map)
    save_safe(net, out, arch, names)
    return {"arch": arch, "names": names, "sha256": sha256_file(out), "bytes": out.stat().st_size}


def detection_difference(a: Any, b: Any, imgsz: int, seed: int = 0) -> float:
    """Largest difference (pixels or confidence) between two YOLO models' detections on a drawn test image (dark
    discs on noise, conf >= 0.01); inf when they find a different number of boxes."""
    import numpy as np

    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (imgsz, imgsz, 3), dtype=np.uint8)
    yy, xx = np.mgrid[:imgsz, :imgsz]
    for _ in range(6):
        (cx, cy), r = rng.uniform(0.15, 0.85, 2) * imgsz, imgsz * rng.uniform(0.03, 0.08)
        image[(xx - cx) ** 2 + (yy - cy) ** 2 < r**2] = rng.integers(0, 60)
    found = []
    for model in (a, b):
        boxes = model.predict(image, conf=0.01, imgsz=imgsz, verbose=False)[0].boxes
        found.append(np.column_stack([boxes.xyxy.cpu().numpy(), boxes.conf.cpu().numpy()]))
    if found[0].shape != found[1].shape:
        return float("inf")
    return float(np.abs(found[0] - found[1]).max()) if found[0].size else 0.0
