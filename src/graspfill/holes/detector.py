"""The YOLOv8 blast-hole detector: ultralytics, loaded offline, thresholds as options.

A model is a model folder (`models/<name>/`) holding `weights.safetensors` and `model.json` (architecture, image
size, class names, thresholds, the weights' SHA-256), which is what `graspfill holes train` writes, or a bare
weights file: safetensors, an ONNX export, or a pickled ultralytics `.pt` only when the caller trusts it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill.errors import InputError, ModelError
from graspfill.holes.weights import (
    PICKLE_RISK,
    SAFE_SUFFIX,
    _one_line,
    check_sha256,
    detection_difference,
    load_pickled,
    load_safe,
    sha256_file,
    store_safe,
)
from graspfill.interfaces import HoleDetection, RGBDFrame

MODEL_FILE = "model.json"
WEIGHTS_FILE = "weights" + SAFE_SUFFIX
PICKLED_WEIGHTS_FILE = "weights.pt"
"""What ultralytics writes and older model folders hold; loaded only when trusted."""
MODEL_FORMAT = "graspfill-holes-yolo/2"

PAPER_IOU = 0.45
"""NMS / matching IoU of the paper's blast-hole evaluation."""
PAPER_CONFIDENCE = 0.6
"""Confidence threshold of the paper for faces seen head-on."""
PAPER_INCLINED_CONFIDENCE = 0.7
"""The paper's threshold when the face is inclined to the camera."""


@dataclass(frozen=True)
class DetectorOptions:
    """Inference settings. `conf` and `iou` default to the paper's; use `inclined()` for tilted faces."""

    conf: float = PAPER_CONFIDENCE
    iou: float = PAPER_IOU
    imgsz: int = 320
    max_det: int = 100
    inclined_conf: float = PAPER_INCLINED_CONFIDENCE
    device: str = "cpu"

    def __post_init__(self) -> None:
        for name in ("conf", "iou", "inclined_conf"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise InputError(f"detector option {name} must be in [0, 1], got {value}")
        if self.imgsz < 32 or self.imgsz % 32:
            raise InputError(f"detector image size must be a multiple of 32 and >= 32, got {self.imgsz}")

    def inclined(self) -> DetectorOptions:
        """The same options with the inclined-face confidence threshold."""
        return replace(self, conf=self.inclined_conf)


def resolve_model_path(path: str | Path, *, trust_pickled: bool = False) -> tuple[Path, dict[str, Any]]:
    """The weights file and the model.json content (empty when there is none) of a weights file or a model folder.

    A folder's weights must have the SHA-256 its model.json records; a pickled `.pt` is refused unless
    `trust_pickled` (see `graspfill.holes.weights`)."""
    p = Path(path).expanduser()
    if p.is_dir():
        folder = p
        has_weights = any((folder / name).is_file() for name in (WEIGHTS_FILE, PICKLED_WEIGHTS_FILE))
        if not has_weights and (folder / "model").is_dir():
            folder = folder / "model"  # a `graspfill holes train --out` folder
        weights = folder / WEIGHTS_FILE
        if not weights.is_file() and (folder / PICKLED_WEIGHTS_FILE).is_file():
            weights = folder / PICKLED_WEIGHTS_FILE
        if not weights.is_file():
            raise ModelError(f"model folder {p} has no {WEIGHTS_FILE}")
    elif p.is_file():
        if p.suffix not in (SAFE_SUFFIX, ".pt"):
            raise ModelError(f"hole detector weights must be a {SAFE_SUFFIX} or .pt file or a model folder, got {p}")
        weights, folder = p, p.parent
    else:
        raise ModelError(f"hole detector weights not found: {p}")
    if weights.suffix == ".pt" and not trust_pickled:
        raise ModelError(f"refusing to load {weights}: {PICKLE_RISK}")
    card_path = folder / MODEL_FILE
    card: dict[str, Any] = {}
    if card_path.is_file() and (weights.name in (WEIGHTS_FILE, PICKLED_WEIGHTS_FILE) or p.is_dir()):
        try:
            card = json.loads(card_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ModelError(f"cannot read {card_path}: {_one_line(exc)}") from exc
        if not isinstance(card, dict):
            raise ModelError(f"{card_path} must hold a JSON object")
        recorded_for = card.get("weights_file", WEIGHTS_FILE)
        if weights.suffix == SAFE_SUFFIX and recorded_for != weights.name:
            raise ModelError(f"{card_path} records the checksum of {recorded_for}, not of {weights.name}")
        if recorded_for == weights.name:
            check_sha256(weights, card.get("weights_sha256"), card_path)
    return weights, card


def load_yolo(weights: Path, *, trust_pickled: bool = False) -> Any:
    """An ultralytics YOLO detection model from a local safetensors, ONNX or (trusted) `.pt` file, offline; any
    failure is a one-line ModelError."""
    weights = Path(weights)
    if not weights.is_file():  # ultralytics would try to download a missing asset name
        raise ModelError(f"hole detector weights not found: {weights}")
    if weights.suffix == SAFE_SUFFIX:
        model = load_safe(weights)
    elif weights.suffix == ".pt":
        if not trust_pickled:
            raise ModelError(f"refusing to load {weights}: {PICKLE_RISK}")
        model = load_pickled(weights)
    elif weights.suffix == ".onnx":  # a protobuf graph, run by ONNX Runtime: data, not code
        model = load_pickled(weights)
    else:
        raise ModelError(f"hole detector weights must be {SAFE_SUFFIX}, .onnx or a trusted .pt, got {weights}")
    if getattr(model, "task", "detect") != "detect":
        raise ModelError(f"{weights} is a YOLO '{model.task}' model, the hole detector needs a detection model")
    return model


class YoloHoleDetector:
    """Blast holes in RGB images with an ultralytics YOLO detection model (implements `HoleDetector`)."""

    def __init__(
        self,
        model: Any,
        options: DetectorOptions | None = None,
        source: Path | None = None,
        sha256: str | None = None,
    ) -> None:
        self.model = model
        self.options = options or DetectorOptions()
        self.source = source
        self.sha256 = sha256
        names = getattr(model, "names", None) or {0: "hole"}
        self.class_names: list[str] = [names[k] for k in sorted(names)] if isinstance(names, dict) else list(names)

    @classmethod
    def from_path(
        cls,
        path: str | Path,
        *,
        conf: float | None = None,
        iou: float | None = None,
        imgsz: int | None = None,
        device: str = "cpu",
        trust_pickled: bool = False,
    ) -> YoloHoleDetector:
        """Load a model folder or a weights file; thresholds default to the folder's model.json, else the paper's.
        A pickled `.pt` loads only with `trust_pickled`."""
        weights, card = resolve_model_path(path, trust_pickled=trust_pickled)
        model = load_yolo(weights, trust_pickled=trust_pickled)
        thresholds = card.get("thresholds", {}) if isinstance(card.get("thresholds"), dict) else {}
        trained_imgsz = card.get("imgsz") or getattr(model, "overrides", {}).get("imgsz") or 320
        if isinstance(trained_imgsz, list | tuple):
            trained_imgsz = max(trained_imgsz)
        options = DetectorOptions(
            conf=conf if conf is not None else float(thresholds.get("conf", PAPER_CONFIDENCE)),
            iou=iou if iou is not None else float(thresholds.get("iou", PAPER_IOU)),
            inclined_conf=float(thresholds.get("inclined_conf", PAPER_INCLINED_CONFIDENCE)),
            imgsz=int(imgsz if imgsz is not None else trained_imgsz),
            device=device,
        )
        return cls(model, options, source=weights, sha256=card.get("weights_sha256") or sha256_file(weights))

    def with_options(self, **changes: Any) -> YoloHoleDetector:
        """A detector sharing this model with some options changed (e.g. `conf=0.7` for an inclined face)."""
        return YoloHoleDetector(self.model, replace(self.options, **changes), self.source, self.sha256)

    def detect(self, rgb: NDArray[np.uint8], *, conf: float | None = None) -> list[HoleDetection]:
        """Holes in an (H, W, 3) uint8 RGB image, most confident first."""
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputError(
                f"hole detection needs an (H, W, 3) uint8 RGB image, got {getattr(rgb, 'shape', None)} "
                f"{getattr(rgb, 'dtype', type(rgb).__name__)}"
            )
        bgr = np.ascontiguousarray(rgb[..., ::-1])  # ultralytics reads numpy images as BGR (OpenCV order)
        opts = self.options
        results = self.model.predict(
            source=bgr,
            conf=opts.conf if conf is None else conf,
            iou=opts.iou,
            imgsz=opts.imgsz,
            max_det=opts.max_det,
            device=opts.device,
            verbose=False,
        )
        boxes = results[0].boxes
        xyxy = boxes.xyxy.cpu().numpy().astype(float)
        confidence = boxes.conf.cpu().numpy().astype(float)
        order = np.argsort(-confidence, kind="stable")
        return [HoleDetection(box=tuple(float(v) for v in xyxy[i]), confidence=float(confidence[i])) for i in order]

    def detect_holes(self, frame: RGBDFrame) -> list[HoleDetection]:
        """Holes in the colour image of an RGB-D frame, most confident first."""
        return self.detect(frame.rgb)

    @property
    def parameters(self) -> int:
        """Number of parameters of the network (the paper's Table 3 column)."""
        net = getattr(self.model, "model", None)
        return int(sum(p.numel() for p in net.parameters())) if hasattr(net, "parameters") else 0

    def describe(self) -> dict[str, Any]:
        """What was loaded and how it runs (for logs and JSON output): the weights by file name and SHA-256, never
        by the path they were loaded from."""
        return {
            "weights": self.source.name if self.source else None,
            "sha256": self.sha256,
            "classes": self.class_names,
            "parameters": self.parameters,
            **asdict(self.options),
        }


def draw_detections(rgb: NDArray[np.uint8], detections: list[HoleDetection]) -> NDArray[np.uint8]:
    """A copy of the image with each box, its centre and its confidence drawn (RGB in, RGB out)."""
    import cv2

    out = np.ascontiguousarray(rgb.copy())
    for det in detections:
        x1, y1, x2, y2 = (round(v) for v in det.box)
        cx, cy = (round(v) for v in det.center)
        cv2.rectangle(out, (x1, y1), (x2, y2), (0, 255, 0), 1, cv2.LINE_AA)
        cv2.drawMarker(out, (cx, cy), (255, 0, 0), cv2.MARKER_CROSS, 6, 1)
        cv2.putText(out, f"{det.confidence:.2f}", (x1, max(8, y1 - 2)), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (0, 255, 0), 1)
    return out


def convert_to_model_folder(
    weights: Path, out: Path, *, imgsz: int | None = None, trust_pickled: bool = False
) -> dict[str, Any]:
    """Store a trusted pickled `.pt` as `out/weights.safetensors` + `out/model.json` (kept from the `.pt`'s folder
    when it has one, with the new checksum); refused unless both give the same detections. Returns model.json."""
    weights = Path(weights)
    if not trust_pickled:
        raise ModelError(f"refusing to load {weights}: {PICKLE_RISK}")
    source, card = resolve_model_path(weights, trust_pickled=True)
    if source.suffix != ".pt":
        raise ModelError(f"{weights} is not a pickled .pt: nothing to convert")
    out = Path(out)
    target = out / WEIGHTS_FILE
    old = load_pickled(source)
    info = store_safe(old, target, arch=card.get("arch"))
    size = int(imgsz or card.get("imgsz") or old.overrides.get("imgsz") or 320)
    diff = detection_difference(old, load_safe(target), size)
    if not diff <= 1e-4:
        target.unlink()
        raise ModelError(f"the converted {target} detects differently from {source} (by {diff:g}): not written")
    card = {
        **card,
        "format": MODEL_FORMAT,
        "arch": info["arch"],
        "imgsz": size,
        "names": info["names"],
        "weights_file": target.name,
        "weights_sha256": info["sha256"],
        "weights_bytes": info["bytes"],
    }
    card.setdefault(
        "thresholds", {"conf": PAPER_CONFIDENCE, "iou": PAPER_IOU, "inclined_conf": PAPER_INCLINED_CONFIDENCE}
    )
    (out / MODEL_FILE).write_text(json.dumps(card, indent=2) + "\n", encoding="utf-8")
    return card
