"""`graspfill serve | export`: the inference service and model export for edge boards."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from graspfill.cli.common import console, emit_json
from graspfill.errors import InputError


def _load_grasp_detector(path: Path) -> tuple[Any, dict[str, Any]]:
    """torch for checkpoints and model folders, ONNX Runtime for `.onnx` files written by `graspfill export`."""
    if path.suffix == ".onnx":
        from graspfill.service.export import OnnxGraspDetector

        detector = OnnxGraspDetector(path)
        return detector, {"backend": "onnxruntime", "config": detector.config.to_dict()}
    from graspfill.grasp.detector import GrcnnGraspDetector

    detector = GrcnnGraspDetector.from_path(path)
    return detector, {"backend": "torch", "config": detector.config.to_dict()}


def _load_hole_detector(path: Path, imgsz: int) -> tuple[Any, dict[str, Any]]:
    """ultralytics for `.pt` files and model folders; ultralytics runs `.onnx` exports with ONNX Runtime."""
    from graspfill.holes.detector import DetectorOptions, YoloHoleDetector

    if path.suffix == ".onnx":
        from graspfill.errors import ModelError
        from graspfill.holes.detector import load_yolo

        if not path.is_file():
            raise ModelError(f"hole detector ONNX file not found: {path}")
        detector = YoloHoleDetector(load_yolo(path), DetectorOptions(imgsz=imgsz), source=path)
        return detector, {"backend": "onnxruntime", **detector.describe()}
    detector = YoloHoleDetector.from_path(path)
    return detector, {"backend": "torch", **detector.describe()}


def serve(
    host: str = typer.Option("127.0.0.1", help="Interface to listen on (0.0.0.0 for every interface)."),
    port: int = typer.Option(50051, min=0, max=65535, help="TCP port (0 picks a free one)."),
    token_file: Path | None = typer.Option(
        None, "--token-file", help="File holding a bearer token every client must send."
    ),
    grasp_model: Path | None = typer.Option(
        None, "--grasp-model", help="Grasp network: run folder, checkpoint, models/NAME or an exported .onnx."
    ),
    hole_model: Path | None = typer.Option(
        None, "--hole-model", help="YOLO hole detector: .pt, models/NAME or an exported .onnx."
    ),
    hole_imgsz: int = typer.Option(320, help="YOLO input size for an .onnx hole model (fixed at export)."),
    localize: bool = typer.Option(True, help="Return holes placed in the camera frame (plane fit on the depth)."),
    workers: int = typer.Option(8, min=1, help="Threads answering calls (model calls run one at a time)."),
    json_out: bool = typer.Option(False, "--json", help="Print the address and models as JSON once serving."),
) -> None:
    """Serve grasp and hole detection over gRPC until Ctrl-C (or SIGTERM)."""
    if grasp_model is None and hole_model is None:
        raise InputError("give at least one of --grasp-model and --hole-model")
    from graspfill.service.server import InferenceServer, ModelCard, read_token_file

    token = read_token_file(token_file) if token_file is not None else None
    cards: list[ModelCard] = []
    grasp_detector = hole_detector = localizer = None
    if grasp_model is not None:
        console.print(f"loading grasp model {grasp_model}")
        grasp_detector, info = _load_grasp_detector(grasp_model)
        details = {k: str(v) for k, v in info.get("config", {}).items()}
        cards.append(ModelCard("grasps", str(grasp_model), info["backend"], details))
    if hole_model is not None:
        console.print(f"loading hole model {hole_model}")
        hole_detector, info = _load_hole_detector(hole_model, hole_imgsz)
        backend = info.pop("backend")
        cards.append(ModelCard("holes", str(hole_model), backend, {k: str(v) for k, v in info.items()}))
        if localize:
            from graspfill.holes.localize import HoleLocalizer

            localizer = HoleLocalizer().localize
    server = InferenceServer(
        grasp_detector, hole_detector, localizer, host=host, port=port, token=token, models=cards, max_workers=workers
    )
    server.start()
    auth = "token required" if token else "no token"
    console.print(f"graspfill serve: listening on {server.address} ({auth}); Ctrl-C stops", highlight=False)
    if json_out:
        emit_json(
            {
                "address": server.address,
                "port": server.port,
                "token": bool(token),
                "models": [card.__dict__ for card in cards],
            }
        )
    server.serve_until_signal()
    console.print("graspfill serve: stopped")


def export(
    model: Path = typer.Option(..., "--model", help="models/NAME, a run folder, a checkpoint or a YOLO .pt."),
    fmt: str = typer.Option("onnx", "--format", help="Export format (onnx)."),
    out: Path | None = typer.Option(None, "--out", help="Output file (default: grasp.onnx / holes.onnx beside it)."),
    imgsz: int | None = typer.Option(None, help="YOLO input size (default: the size it was trained at)."),
    json_out: bool = typer.Option(False, "--json", help="Print the export summary as JSON."),
) -> None:
    """Export a grasp network or a YOLO hole detector to ONNX (for ONNX Runtime or TensorRT on a Jetson)."""
    from graspfill.service.export import export_model

    summary = export_model(model, fmt, out, imgsz=imgsz)
    console.print(f"wrote {summary['out']} ({summary['bytes'] / 1e6:.1f} MB, {summary['kind']} model)")
    if json_out:
        emit_json(summary)


def register(app: typer.Typer) -> None:
    """Add this module's top-level commands to the root app."""
    app.command("serve")(serve)
    app.command("export")(export)
