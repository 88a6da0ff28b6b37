"""The YOLOv8 blast-hole detector: ultralytics, loaded offline, thresholds as options.

A model is either a bare ultralytics `.pt` or a model folder (`models/<name>/`) holding `weights.pt` and
`model.json` (architecture, image size, class names, thresholds), which is what `graspfill holes train` writes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill._runtime import configure
from graspfill.errors import InputError, ModelError
from graspfill.interfaces import HoleDetection, RGBDFrame

MODEL_FILE = "model.json"
WEIGHTS_FILE = "weights.pt"
MODEL_FORMAT = "graspfill-holes-yolo/1"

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


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".strip().rstrip(":")


def resolve_model_path(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """The weights file and the model.json content (empty when there is none) of a `.pt` or a model folder."""
    p = Path(path).expanduser()
    if p.is_dir():
        folder = p
        if not (folder / WEIGHTS_FILE).is_file() and (folder / "model" / WEIGHTS_FILE).is_file():
            folder = folder / "model"  # a `graspfill holes train --out` folder
        weights = folder / WEIGHTS_FILE
        if not weights.is_file():
            raise ModelError(f"model folder {p} has no {WEIGHTS_FILE}")
    elif p.is_file():
        if p.suffix != ".pt":
            raise ModelError(f"hole detector weights must be a .pt file or a model folder, got {p}")
        weights, folder = p, p.parent
    else:
        raise ModelError(f"hole detector weights not found: {p}")
    card_path = folder / MODEL_FILE
    card: dict[str, Any] = {}
    if card_path.is_file() and (weights.name == WEIGHTS_FILE or p.is_dir()):
        try:
            card = json.loads(card_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ModelError(f"cannot read {card_path}: {_one_line(exc)}") from exc
        if not isinstance(card, dict):
            raise ModelError(f"{card_path} must hold a JSON object")
    return weights, card


def load_yolo(weights: Path) -> Any:
    """An ultralytics YOLO model from a local `.pt`, offline; any failure is a one-line ModelError."""
    configure()
    import ultralytics

    from graspfill._runtime import configure_ultralytics

    configure_ultralytics()
    if not weights.is_file():  # ultralytics would try to download a missing asset name
        raise ModelError(f"hole detector weights not found: {weights}")
    try:
        model = ultralytics.YOLO(str(weights))
    except Exception as exc:  # torch/pickle/ultralytics raise many types for a bad file
        raise ModelError(f"cannot load YOLO weights {weights}: {_one_line(exc)}") from exc
    if getattr(model, "task", "detect") != "detect":
        raise ModelError(f"{weights} is a YOLO '{model.task}' model, the hole detector needs a detection model")
    return model


class YoloHoleDetector:
    """Blast holes in RGB images with an ultralytics YOLO detection model (implements `HoleDetector`)."""

    def __init__(self, model: Any, options: DetectorOptions | None = None, source: Path | None = None) -> None:
        self.model = model
        self.options = options or DetectorOptions()
        self.source = source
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
    ) -> YoloHoleDetector:
        """Load a `.pt` or a model folder; thresholds default to the folder's model.json, else the paper's."""
        weights, card = resolve_model_path(path)
        model = load_yolo(weights)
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
        return cls(model, options, source=weights)

    def with_options(self, **changes: Any) -> YoloHoleDetector:
        """A detector sharing this model with some options changed (e.g. `conf=0.7` for an inclined face)."""
        return YoloHoleDetector(self.model, replace(self.options, **changes), self.source)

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
        """What was loaded and how it runs (for logs and JSON output)."""
        weights = str(self.source) if self.source else None
        return {"weights": weights, "classes": self.class_names, "parameters": self.parameters, **asdict(self.options)}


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
