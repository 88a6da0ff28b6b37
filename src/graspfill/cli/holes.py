"""`graspfill holes ...`: the YOLOv8 blast-hole detector (train, eval, detect)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from graspfill.cli.common import TRUST_PICKLED_HELP, console, emit_json, finite
from graspfill.errors import InputError

if TYPE_CHECKING:
    from graspfill.frames import Intrinsics

app = typer.Typer(help="Blast-hole detection with YOLOv8: train, eval, detect.", no_args_is_help=True)


def _progress(line: str) -> None:
    console.print(line, highlight=False, soft_wrap=True)


@app.command()
def train(
    data: Path = typer.Option(..., "--data", help="YOLO dataset folder (data.yaml, images/, labels/)."),
    model: str = typer.Option("yolov8n.yaml", "--model", help="Any ultralytics detection yaml: yolov8n/s, yolo11n..."),
    epochs: int = typer.Option(30, "--epochs", min=1, max=10000),
    imgsz: int = typer.Option(320, "--imgsz", min=32, max=4096, help="Training image size (multiple of 32)."),
    batch: int = typer.Option(16, "--batch", min=1),
    seed: int = typer.Option(0, "--seed"),
    out: Path = typer.Option(
        ..., "--out", help="Run folder: ultralytics run, model/ (weights.safetensors + model.json)."
    ),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last.pt."),
    workers: int = typer.Option(2, "--workers", min=0, help="Data-loader worker processes."),
    patience: int = typer.Option(100, "--patience", min=1, help="Stop after this many epochs without improvement."),
    device: str = typer.Option("cpu", "--device", help="torch device: cpu, 0 (first CUDA GPU), mps."),
    init: Path | None = typer.Option(
        None, "--init", help="Fine-tune this trained hole model (a model folder) instead of starting from --model."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Train a hole detector from a model yaml (no pretrained weights), or fine-tune one (--init); export a model
    folder."""
    from graspfill.holes.train import TrainConfig
    from graspfill.holes.train import train as run_training

    config = TrainConfig(
        data=data,
        model=model,
        epochs=epochs,
        imgsz=imgsz,
        batch=batch,
        seed=seed,
        out=out,
        workers=workers,
        patience=patience,
        resume=resume,
        device=device,
        init=init,
    )
    result = run_training(config, emit=_progress)
    if as_json:
        emit_json(result)
    else:
        typer.echo(f"model folder: {result['model_dir']}")


@app.command("eval")
def evaluate(
    data: Path = typer.Option(..., "--data", help="YOLO dataset folder (meta.jsonl adds colour/tilt breakdowns)."),
    weights: Path = typer.Option(..., "--weights", help="A model folder or a .safetensors file."),
    trust_pickled: bool = typer.Option(False, "--trust-pickled-weights", help=TRUST_PICKLED_HELP),
    split: str = typer.Option("val", "--split", help="Split of data.yaml to evaluate: val, train, test or all."),
    conf: float | None = typer.Option(
        None, "--conf", callback=finite(0.0, 1.0), help="Operating confidence (default: the model's, 0.6)."
    ),
    iou: float | None = typer.Option(
        None, "--iou", callback=finite(0.0, 1.0), help="NMS and matching IoU (default: the model's, 0.45)."
    ),
    imgsz: int | None = typer.Option(
        None, "--imgsz", min=32, max=4096, help="Inference size (default: the training size)."
    ),
    device: str = typer.Option("cpu", "--device", help="torch device: cpu, 0 (first CUDA GPU), mps."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
    out: Path | None = typer.Option(None, "--out", help="Also write the JSON here."),
) -> None:
    """mAP50, mAP50-95, precision, recall, fps, and the same by face colour and inclination."""
    from graspfill.holes.detector import YoloHoleDetector
    from graspfill.holes.evaluate import evaluate as run_eval

    detector = YoloHoleDetector.from_path(
        weights, conf=conf, iou=iou, imgsz=imgsz, device=device, trust_pickled=trust_pickled
    )
    report = run_eval(detector, data, split=split, emit=_progress)
    if as_json:
        emit_json(report, out)
    else:
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        typer.echo(
            f"{report['n_images']} images: mAP50 {report['map50']:.4f}  mAP50-95 {report['map50_95']:.4f}  "
            f"P {report['precision']:.3f}  R {report['recall']:.3f}  {report['fps']:.1f} fps"
        )
        for group in ("by_face_color", "by_tilt"):
            for name, row in report.get(group, {}).items():
                typer.echo(f"  {group[3:]} {name}: mAP50 {row['map50']:.4f} ({row['n_images']} images)")


def _read_intrinsics(path: Path) -> Intrinsics:
    from graspfill.frames import Intrinsics

    need = "a JSON object with numbers fx, fy, cx, cy and integers width, height"
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read intrinsics from {path} ({need}): {exc}") from None
    raw = raw.get("intrinsics", raw) if isinstance(raw, dict) else raw
    if not isinstance(raw, dict) or any(k not in raw for k in ("fx", "fy", "cx", "cy", "width", "height")):
        raise InputError(f"intrinsics in {path} must be {need}")
    numbers = [raw[k] for k in ("fx", "fy", "cx", "cy")]
    sizes = [raw["width"], raw["height"]]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in numbers) or not all(
        isinstance(v, int) and not isinstance(v, bool) for v in sizes
    ):
        raise InputError(f"intrinsics in {path} must be {need}")
    try:
        camera = Intrinsics(*map(float, numbers), *sizes)
    except ValueError as exc:
        raise InputError(f"intrinsics in {path}: {exc}") from None
    if not (0 <= camera.cx < camera.width and 0 <= camera.cy < camera.height):
        raise InputError(f"intrinsics in {path}: the principal point ({camera.cx}, {camera.cy}) is outside the image")
    return camera


@app.command()
def detect(
    weights: Path = typer.Option(..., "--weights", help="A model folder or a .safetensors file."),
    trust_pickled: bool = typer.Option(False, "--trust-pickled-weights", help=TRUST_PICKLED_HELP),
    image: Path = typer.Option(..., "--image", help="RGB image file."),
    out: Path | None = typer.Option(None, "--out", help="Write an overlay PNG with boxes, centres, confidences."),
    conf: float | None = typer.Option(
        None, "--conf", callback=finite(0.0, 1.0), help="Confidence threshold (default: the model's, 0.6)."
    ),
    iou: float | None = typer.Option(None, "--iou", callback=finite(0.0, 1.0), help="NMS IoU (default 0.45)."),
    inclined: bool = typer.Option(False, "--inclined", help="Use the inclined-face threshold (0.7)."),
    device: str = typer.Option("cpu", "--device", help="torch device: cpu, 0 (first CUDA GPU), mps."),
    depth: Path | None = typer.Option(None, "--depth", help="Aligned float32 depth TIFF (metres) to place holes."),
    intrinsics: Path | None = typer.Option(None, "--intrinsics", help="JSON with fx, fy, cx, cy, width, height."),
    method: str = typer.Option("plane", "--method", help="Localisation: plane (robust) or paper."),
    as_json: bool = typer.Option(False, "--json", help="Print the detections as JSON on stdout."),
) -> None:
    """Detect holes in one image; with --depth and --intrinsics also place them in the camera frame."""
    import cv2

    from graspfill.errors import LocalizationError
    from graspfill.holes.detector import YoloHoleDetector, draw_detections
    from graspfill.holes.localize import LocalizerOptions, localize

    bgr = cv2.imread(str(image), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"cannot read image {image}")
    rgb = bgr[..., ::-1].copy()
    # Everything the user gave is read before the model loads, so a bad file fails at once.
    if (depth is None) != (intrinsics is None):
        raise InputError("--depth and --intrinsics go together")
    placement = None
    if depth is not None and intrinsics is not None:
        depth_image = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)
        if depth_image is None or depth_image.ndim != 2:
            raise InputError(f"cannot read a single-channel depth image from {depth}")
        if method not in ("plane", "paper"):
            raise InputError(f"--method must be plane or paper, got {method}")
        options = LocalizerOptions(method="plane" if method == "plane" else "paper")
        placement = (depth_image.astype("float32"), _read_intrinsics(intrinsics), options)
    detector = YoloHoleDetector.from_path(weights, conf=conf, iou=iou, device=device, trust_pickled=trust_pickled)
    if inclined:
        detector = detector.with_options(conf=detector.options.inclined_conf)
    detections = detector.detect(rgb)
    rows: list[dict[str, Any]] = [
        {"box": list(d.box), "center": list(d.center), "confidence": d.confidence} for d in detections
    ]
    if placement is not None:
        for row, det in zip(rows, detections, strict=True):
            try:
                est = localize(det, *placement)
                row.update(point_m=est.point, axis=est.axis, diameter_m=est.diameter, method=est.method)
            except LocalizationError as exc:
                row["localization_error"] = str(exc)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(out), draw_detections(rgb, detections)[..., ::-1])
        console.print(f"overlay written to {out}", highlight=False)
    if as_json:
        emit_json({"image": str(image), "weights": str(detector.source), "detections": rows})
    else:
        typer.echo(f"{len(detections)} holes")
        for row in rows:
            u, v = row["center"]
            typer.echo(f"  conf {row['confidence']:.3f} centre ({u:.1f}, {v:.1f})")


@app.command()
def convert(
    weights: Path = typer.Option(..., "--weights", help="A pickled ultralytics .pt detection model."),
    out: Path = typer.Option(..., "--out", help="Model folder to write (weights.safetensors + model.json)."),
    trust_pickled: bool = typer.Option(False, "--trust-pickled-weights", help=TRUST_PICKLED_HELP),
    imgsz: int | None = typer.Option(None, "--imgsz", min=32, max=4096, help="Training size (default: the .pt's)."),
    as_json: bool = typer.Option(False, "--json", help="Print the new model.json as JSON on stdout."),
) -> None:
    """Re-store a trusted ultralytics .pt as a model folder that loads without unpickling; the two must give the
    same detections on a test image."""
    from graspfill.holes.detector import convert_to_model_folder

    card = convert_to_model_folder(weights, out, imgsz=imgsz, trust_pickled=trust_pickled)
    if as_json:
        emit_json(card)
    else:
        typer.echo(f"wrote {out} (sha256 {card['weights_sha256'][:12]}…, same detections as {weights})")
