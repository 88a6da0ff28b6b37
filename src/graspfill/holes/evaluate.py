"""Evaluate a hole detector on a YOLO dataset: mAP through ultralytics val, plus breakdowns by face colour and
inclination when the dataset has `meta.jsonl`.

Two kinds of numbers, both reported:
- `map50`, `map50_95`, `precision`, `recall`: ultralytics val (conf 0.001, NMS IoU = the detector's IoU, matching
  at IoU 0.5 for mAP50 and 0.5:0.95 for mAP50-95; precision/recall at the confidence of maximum F1). The
  breakdowns run ultralytics val again on one temporary image-list data yaml per condition.
- `operating`: the paper's validity rule, by our own greedy matching: a detection at confidence >= the detector's
  threshold is a true positive when it overlaps an unmatched ground-truth box with IoU >= the detector's IoU
  (0.45). Its `mean_tp_confidence` and `frac_holes_conf_ge_0.8` per tilt bin check "confidence >= 0.8 up to 30 deg".
"""

from __future__ import annotations

import json
import logging
import math
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspfill.errors import DatasetError
from graspfill.holes.detector import YoloHoleDetector
from graspfill.holes.train import resolve_dataset, write_data_yaml
from graspfill.interfaces import HoleDetection

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
TILT_BINS: tuple[tuple[float, float], ...] = ((0.0, 15.0), (15.0, 30.0), (30.0, 45.0))
"""Inclination bins in degrees, closed above: 0-15 holds 0 and 15, 15-30 holds (15, 30], 30-45 holds (30, 45]."""
HIGH_CONFIDENCE = 0.8


def tilt_bin(tilt_deg: float) -> str:
    """The label of the inclination bin holding `tilt_deg` (absolute value; above 45 deg is '>45')."""
    t = abs(float(tilt_deg))
    for lo, hi in TILT_BINS:
        if t <= hi + 1e-9:
            return f"{lo:g}-{hi:g}"
    return f">{TILT_BINS[-1][1]:g}"


def image_to_label_path(image: Path) -> Path:
    """YOLO convention: .../images/<split>/x.png -> .../labels/<split>/x.txt (last `images` path part)."""
    parts = list(image.parts)
    for i in range(len(parts) - 1, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            return Path(*parts).with_suffix(".txt")
    return image.with_suffix(".txt")


def list_images(root: Path, entry: str | list[str]) -> list[Path]:
    """Images of a data.yaml split entry: a folder, an image-list .txt, or a list of either."""
    entries = entry if isinstance(entry, list) else [entry]
    images: list[Path] = []
    for item in entries:
        path = Path(item) if Path(item).is_absolute() else root / item
        if path.is_dir():
            images += sorted(p for p in path.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
        elif path.suffix == ".txt" and path.is_file():
            for line in path.read_text(encoding="utf-8").splitlines():
                if line.strip():
                    p = Path(line.strip())
                    images.append(p if p.is_absolute() else (path.parent / p).resolve())
        else:
            raise DatasetError(f"split entry {item} is neither a folder nor an image-list .txt")
    return images


def read_labels(label_path: Path, width: int, height: int) -> list[tuple[float, float, float, float]]:
    """Pixel boxes (x1, y1, x2, y2) of a YOLO label file (missing file = no objects)."""
    if not label_path.is_file():
        return []
    boxes = []
    for n, line in enumerate(label_path.read_text(encoding="utf-8").splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 5:
            raise DatasetError(f"{label_path}:{n}: expected 'class cx cy w h', got {line!r}")
        try:
            cx, cy, w, h = (float(v) for v in fields[1:])
        except ValueError:
            raise DatasetError(f"{label_path}:{n}: expected 'class cx cy w h' numbers, got {line!r}") from None
        if not all(math.isfinite(v) for v in (cx, cy, w, h)) or not (0.0 < w <= 1.0 and 0.0 < h <= 1.0):
            raise DatasetError(
                f"{label_path}:{n}: a box needs finite numbers and a width and height in (0, 1] (normalised), "
                f"got {line!r}"
            )
        boxes.append(((cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width, (cy + h / 2) * height))
    return boxes


def read_meta(root: Path) -> dict[Path, dict[str, Any]]:
    """meta.jsonl records keyed by the absolute image path (empty when the dataset has no metadata)."""
    path = root / "meta.jsonl"
    if not path.is_file():
        return {}
    records: dict[Path, dict[str, Any]] = {}
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{path}:{n}: not JSON ({exc.msg})") from exc
        if not isinstance(record, dict) or "image" not in record:
            raise DatasetError(f"{path}:{n}: each line must be an object with an 'image' key")
        records[(root / record["image"]).resolve()] = record
    return records


def box_iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def match_detections(
    detections: list[HoleDetection], truth: list[tuple[float, float, float, float]], iou_threshold: float
) -> tuple[list[float], int, int]:
    """Greedy matching, most confident first: (confidences of true positives, false positives, missed holes)."""
    unmatched = list(range(len(truth)))
    tp_conf: list[float] = []
    fp = 0
    for det in sorted(detections, key=lambda d: -d.confidence):
        ious = [box_iou(det.box, truth[j]) for j in unmatched]
        best = int(np.argmax(ious)) if ious else -1
        if best >= 0 and ious[best] >= iou_threshold:
            tp_conf.append(det.confidence)
            unmatched.pop(best)
        else:
            fp += 1
    return tp_conf, fp, len(unmatched)


@dataclass
class _Tally:
    tp_conf: list[float] = field(default_factory=list)
    fp: int = 0
    fn: int = 0
    n_images: int = 0

    def add(self, tp_conf: list[float], fp: int, fn: int) -> None:
        self.tp_conf += tp_conf
        self.fp += fp
        self.fn += fn
        self.n_images += 1

    def summary(self) -> dict[str, Any]:
        tp = len(self.tp_conf)
        n_holes = tp + self.fn
        return {
            "n_images": self.n_images,
            "n_holes": n_holes,
            "tp": tp,
            "fp": self.fp,
            "fn": self.fn,
            "precision": tp / (tp + self.fp) if tp + self.fp else None,
            "recall": tp / n_holes if n_holes else None,
            "mean_tp_confidence": float(np.mean(self.tp_conf)) if tp else None,
            f"frac_holes_conf_ge_{HIGH_CONFIDENCE}": (
                sum(c >= HIGH_CONFIDENCE for c in self.tp_conf) / n_holes if n_holes else None
            ),
        }


def ultralytics_val(
    detector: YoloHoleDetector, desc: dict[str, Any], images: list[Path] | None, workdir: Path, batch: int = 16
) -> dict[str, float]:
    """mAP50, mAP50-95, precision and recall from ultralytics val on the dataset's val split or on `images`."""
    from ultralytics.utils import LOGGER

    subset = dict(desc)
    tag = "all"
    if images is not None:
        tag = f"subset{len(list(workdir.glob('*.txt')))}"
        listing = workdir / f"{tag}.txt"
        listing.write_text("".join(f"{p}\n" for p in images), encoding="utf-8")
        subset["val"] = str(listing)
    subset.pop("test", None)
    data_yaml = write_data_yaml(subset, workdir / f"{tag}.yaml")
    level = LOGGER.level
    LOGGER.setLevel(logging.ERROR)  # ultralytics prints its table and warnings at INFO/WARNING
    try:
        metrics = detector.model.val(
            data=str(data_yaml),
            split="val",
            imgsz=detector.options.imgsz,
            batch=batch,
            conf=0.001,
            iou=detector.options.iou,
            device=detector.options.device,
            workers=0,
            plots=False,
            verbose=False,
            project=str(workdir),
            name=tag,
            exist_ok=True,
        )
    finally:
        LOGGER.setLevel(level)
    box = metrics.box
    return {"map50": float(box.map50), "map50_95": float(box.map), "precision": float(box.mp), "recall": float(box.mr)}


def evaluate(
    detector: YoloHoleDetector,
    data: Path,
    split: str = "val",
    batch: int = 16,
    emit: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """All metrics of `detector` on a dataset's split (see the module docstring for the definitions)."""
    import cv2

    emit = emit or log.info
    root, desc = resolve_dataset(data)
    if split == "all":  # a held-out set generated with another seed: every image of it is unseen
        entries = [e for key in ("train", "val", "test") if key in desc for e in _as_list(desc[key])]
    elif split in desc:
        entries = _as_list(desc[split])
    else:
        raise DatasetError(f"{root / 'data.yaml'} has no '{split}' split (use train, val, test or all)")
    images = list_images(root, entries)
    if not images:
        raise DatasetError(f"no images in the '{split}' split of {root}")
    desc = {**desc, "val": entries}
    meta = read_meta(root)

    overall = _Tally()
    by_color: dict[str, _Tally] = defaultdict(_Tally)
    by_tilt: dict[str, _Tally] = defaultdict(_Tally)
    groups: dict[str, dict[str, list[Path]]] = {"face_color": defaultdict(list), "tilt": defaultdict(list)}
    seconds = 0.0
    emit(f"detecting in {len(images)} images of {root} ({split}) one at a time (operating point, fps)")
    for i, image_path in enumerate(images):
        bgr = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DatasetError(f"cannot read image {image_path}")
        rgb = np.ascontiguousarray(bgr[..., ::-1])
        if i == 0:
            detector.detect(rgb)  # warm-up: the first call builds the model's fused graph
        t0 = time.perf_counter()
        detections = detector.detect(rgb)
        seconds += time.perf_counter() - t0
        truth = read_labels(image_to_label_path(image_path), bgr.shape[1], bgr.shape[0])
        result = match_detections(detections, truth, detector.options.iou)
        overall.add(*result)
        record = meta.get(image_path.resolve())
        if record is None:
            continue
        if "face_color" in record:
            by_color[str(record["face_color"])].add(*result)
            groups["face_color"][str(record["face_color"])].append(image_path)
        if "tilt_deg" in record:
            by_tilt[tilt_bin(record["tilt_deg"])].add(*result)
            groups["tilt"][tilt_bin(record["tilt_deg"])].append(image_path)

    emit("mAP with ultralytics val" + (" (overall, then per face colour and tilt bin)" if meta else ""))
    with tempfile.TemporaryDirectory(prefix="graspfill-holes-eval-") as tmp:
        workdir = Path(tmp)
        report: dict[str, Any] = ultralytics_val(detector, desc, None, workdir, batch)
        report.update(
            {
                "fps": len(images) / seconds if seconds > 0 else None,
                "n_images": len(images),
                "n_holes": overall.summary()["n_holes"],
                "split": split,
                "data": str(root),
                "weights": str(detector.source) if detector.source else None,
                "parameters": detector.parameters,
                "imgsz": detector.options.imgsz,
                "conf": detector.options.conf,
                "iou": detector.options.iou,
                "operating": overall.summary(),
            }
        )
        if meta:
            report["breakdown_method"] = (
                "ultralytics val on one temporary image list per condition; 'operating' by greedy matching "
                f"at conf >= {detector.options.conf} and IoU >= {detector.options.iou}"
            )
            report["by_face_color"] = _breakdown(detector, desc, groups["face_color"], by_color, workdir, batch, emit)
            report["by_tilt"] = _breakdown(detector, desc, groups["tilt"], by_tilt, workdir, batch, emit)
    return report


def _breakdown(
    detector: YoloHoleDetector,
    desc: dict[str, Any],
    groups: dict[str, list[Path]],
    tallies: dict[str, _Tally],
    workdir: Path,
    batch: int,
    emit: Callable[[str], None],
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in _ordered(groups):
        emit(f"  subset {name}: {len(groups[name])} images")
        out[name] = {
            **ultralytics_val(detector, desc, groups[name], workdir, batch),
            "n_images": len(groups[name]),
            "operating": tallies[name].summary(),
        }
    return out


def _as_list(entry: str | list[str]) -> list[str]:
    return list(entry) if isinstance(entry, list) else [entry]


def _ordered(names: Iterable[str]) -> list[str]:
    def key(name: str) -> tuple[float, str]:
        head = name.lstrip(">").split("-")[0]
        try:
            return (float(head) + (0.5 if name.startswith(">") else 0.0), name)
        except ValueError:
            return (float("inf"), name)

    return sorted(names, key=key)
