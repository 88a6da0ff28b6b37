"""`graspfill serve | export`: the inference service and model export for edge boards."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from graspfill.cli.common import TRUST_PICKLED_HELP, console, emit_json
from graspfill.errors import InputError

if TYPE_CHECKING:
    from graspfill.service.server import ModelCard


def _weights_file(path: Path) -> Path:
    """The file whose bytes a grasp model is: a folder's weights.pt (shipped) or best.pt / last.pt (a run)."""
    if path.is_dir():
        for name in ("weights.pt", "best.pt", "last.pt"):
            if (path / name).is_file():
                return path / name
    return path


def _load_grasp_detector(path: Path, diameters_m: tuple[float, ...] = ()) -> tuple[Any, ModelCard]:
    """torch for checkpoints and model folders, ONNX Runtime for `.onnx` files written by `graspfill export`."""
    from graspfill.holes.weights import sha256_file
    from graspfill.service.server import ModelCard

    if path.suffix == ".onnx":
        from graspfill.service.export import OnnxGraspDetector

        detector: Any = OnnxGraspDetector(path, cartridge_diameters_m=diameters_m)
        backend = "onnxruntime"
    else:
        from graspfill.grasp.detector import GrcnnGraspDetector

        detector = GrcnnGraspDetector.from_path(path, cartridge_diameters_m=diameters_m)
        backend = "torch"
    details = {k: str(v) for k, v in detector.config.to_dict().items()}
    details["sha256"] = sha256_file(_weights_file(path))
    return detector, ModelCard("grasps", path.name, backend, details)


def _load_hole_detector(path: Path, imgsz: int, trust_pickled: bool) -> tuple[Any, ModelCard]:
    """A model folder or safetensors file (ultralytics), an `.onnx` export (ONNX Runtime), or a trusted `.pt`."""
    from graspfill.holes.detector import DetectorOptions, YoloHoleDetector
    from graspfill.service.server import ModelCard

    if path.suffix == ".onnx":
        from graspfill.errors import ModelError
        from graspfill.holes.detector import load_yolo
        from graspfill.holes.weights import sha256_file

        if not path.is_file():
            raise ModelError(f"hole detector ONNX file not found: {path}")
        detector = YoloHoleDetector(
            load_yolo(path), DetectorOptions(imgsz=imgsz), source=path, sha256=sha256_file(path)
        )
        backend = "onnxruntime"
    else:
        detector = YoloHoleDetector.from_path(path, trust_pickled=trust_pickled)
        backend = "torch"
    details = {k: str(v) for k, v in detector.describe().items()}
    return detector, ModelCard("holes", path.name, backend, details)


def serve(
    host: str = typer.Option(
        "127.0.0.1", help="Interface to listen on; any other than loopback needs a token or mTLS."
    ),
    port: int = typer.Option(50051, min=0, max=65535, help="TCP port (0 picks a free one)."),
    token_file: Path | None = typer.Option(
        None, "--token-file", help="File holding a bearer token every client must send."
    ),
    tls_cert: Path | None = typer.Option(None, "--tls-cert", help="PEM certificate chain of this server (TLS)."),
    tls_key: Path | None = typer.Option(None, "--tls-key", help="PEM private key of --tls-cert."),
    tls_client_ca: Path | None = typer.Option(
        None, "--tls-client-ca", help="PEM CA bundle: clients must show a certificate it signed (mutual TLS)."
    ),
    grasp_model: Path | None = typer.Option(
        None, "--grasp-model", help="Grasp network: run folder, checkpoint, models/NAME or an exported .onnx."
    ),
    hole_model: Path | None = typer.Option(
        None, "--hole-model", help="YOLO hole detector: models/NAME, a .safetensors or an exported .onnx."
    ),
    cartridge_mm: list[float] = typer.Option(
        [],
        "--cartridge-diameter-mm",
        help="A cartridge kind of the cell, mm (repeat for several): a scale-aware grasp model needs it.",
    ),
    trust_pickled: bool = typer.Option(False, "--trust-pickled-weights", help=TRUST_PICKLED_HELP),
    hole_imgsz: int = typer.Option(
        320, min=32, max=4096, help="YOLO input size for an .onnx hole model (fixed at export)."
    ),
    localize: bool = typer.Option(True, help="Return holes placed in the camera frame (plane fit on the depth)."),
    workers: int = typer.Option(8, min=1, max=256, help="Threads answering calls (model calls run one at a time)."),
    json_out: bool = typer.Option(False, "--json", help="Print the address and models as JSON once serving."),
) -> None:
    """Serve grasp and hole detection over gRPC until Ctrl-C (or SIGTERM)."""
    if grasp_model is None and hole_model is None:
        raise InputError("give at least one of --grasp-model and --hole-model")
    from graspfill.service.server import InferenceServer, read_token_file, server_tls

    token = read_token_file(token_file) if token_file is not None else None
    tls = server_tls(tls_cert, tls_key, tls_client_ca)
    InferenceServer.check_exposure(host, token, tls)  # before minutes of model loading
    cards: list[ModelCard] = []
    grasp_detector = hole_detector = localizer = None
    if grasp_model is not None:
        console.print(f"loading grasp model {grasp_model}")
        grasp_detector, card = _load_grasp_detector(grasp_model, tuple(d / 1000.0 for d in cartridge_mm))
        cards.append(card)
    if hole_model is not None:
        console.print(f"loading hole model {hole_model}")
        hole_detector, card = _load_hole_detector(hole_model, hole_imgsz, trust_pickled)
        cards.append(card)
        if localize:
            from graspfill.holes.localize import HoleLocalizer

            localizer = HoleLocalizer().localize
    server = InferenceServer(
        grasp_detector,
        hole_detector,
        localizer,
        host=host,
        port=port,
        token=token,
        tls=tls,
        models=cards,
        max_workers=workers,
    )
    server.start()
    auth = ", ".join(server.protection()) or "loopback only, no token"
    console.print(f"graspfill serve: listening on {server.address} ({auth}); Ctrl-C stops", highlight=False)
    if json_out:
        emit_json(
            {
                "address": server.address,
                "port": server.port,
                "token": bool(token),
                "tls": tls is not None,
                "mutual_tls": tls is not None and tls.client_ca is not None,
                "models": [card.__dict__ for card in cards],
            }
        )
    server.serve_until_signal()
    console.print("graspfill serve: stopped")


def export(
    model: Path = typer.Option(..., "--model", help="models/NAME, a run folder, a checkpoint or a YOLO .safetensors."),
    trust_pickled: bool = typer.Option(False, "--trust-pickled-weights", help=TRUST_PICKLED_HELP),
    fmt: str = typer.Option("onnx", "--format", help="Export format (onnx)."),
    out: Path | None = typer.Option(None, "--out", help="Output file (default: grasp.onnx / holes.onnx beside it)."),
    imgsz: int | None = typer.Option(
        None, min=32, max=4096, help="YOLO input size (default: the size it was trained at)."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the export summary as JSON."),
) -> None:
    """Export a grasp network or a YOLO hole detector to ONNX (for ONNX Runtime or TensorRT on a Jetson)."""
    from graspfill.service.export import export_model

    summary = export_model(model, fmt, out, imgsz=imgsz, trust_pickled=trust_pickled)
    console.print(f"wrote {summary['out']} ({summary['bytes'] / 1e6:.1f} MB, {summary['kind']} model)")
    if json_out:
        emit_json(summary)


def register(app: typer.Typer) -> None:
    """Add this module's top-level commands to the root app."""
    app.command("serve")(serve)
    app.command("export")(export)
