"""Model export for edge boards: the grasp network to ONNX (torch.onnx, TorchScript-based exporter) and the YOLO
hole detector to ONNX (ultralytics' exporter), plus `OnnxGraspDetector`, a `GraspDetector` on ONNX Runtime.

The grasp ONNX file carries its model settings and normalisation in its metadata (`graspfill` key), so the
detector needs nothing but the file. It runs the same `prepare_views` / `network_input` / `grasps_from_maps` as the
torch detector, so both give the same grasps up to float rounding.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill import _runtime
from graspfill.errors import InputError, ModelError
from graspfill.interfaces import ImageGrasp, RGBDFrame, validate_rgbd

METADATA_KEY = "graspfill"
GRASP_ONNX_FORMAT = "graspfill-grasp-onnx/1"
DEFAULT_OPSET = 17


def _one_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": ")


def export_grasp_onnx(model_path: str | Path, out: str | Path, opset: int = DEFAULT_OPSET) -> dict[str, Any]:
    """Export a grasp network (run folder, checkpoint or `models/<name>/`) to ONNX; returns a summary.

    The input is (batch, C, S, S) with S the network's input size (batch is dynamic); the output is the four maps
    (batch, 4, S, S): quality, cos 2θ, sin 2θ, width.
    """
    _runtime.configure_torch()
    import onnx
    import torch

    from graspfill.grasp.checkpoint import load_model
    from graspfill.grasp.preprocess import normalisation_constants

    model, config = load_model(model_path)
    model = model.eval()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    size = config.input_size
    dummy = torch.zeros(1, config.in_channels, size, size)
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # Tracing bakes the padding of the fixed input size into the graph (intended); silence its warnings.
            warnings.simplefilter("ignore", category=torch.jit.TracerWarning)
            warnings.simplefilter("ignore", category=DeprecationWarning)
            torch.onnx.export(
                model,
                (dummy,),
                str(out),
                input_names=["input"],
                output_names=["maps"],
                dynamic_axes={"input": {0: "batch"}, "maps": {0: "batch"}},
                opset_version=opset,
                dynamo=False,  # the dynamo exporter needs onnxscript; the TorchScript one does not
            )
    except Exception as exc:  # torch raises many types for unsupported graphs
        raise ModelError(f"ONNX export of {model_path} failed: {_one_line(exc)}") from exc
    proto = onnx.load(str(out))
    meta = {"format": GRASP_ONNX_FORMAT, "model_config": config.to_dict(), "normalisation": normalisation_constants()}
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(meta)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(out))
    max_diff = _compare_with_torch(model, out, (2, config.in_channels, size, size))
    return {
        "kind": "grasp",
        "source": str(model_path),
        "out": str(out),
        "opset": opset,
        "input_shape": ["batch", config.in_channels, size, size],
        "bytes": out.stat().st_size,
        "export_s": round(time.perf_counter() - start, 2),
        "max_abs_diff_vs_torch": max_diff,
        "model_config": config.to_dict(),
    }


def _compare_with_torch(model: Any, onnx_path: Path, shape: tuple[int, ...]) -> float:
    """Largest |ONNX Runtime - torch| on a random batch: an export that changed the numbers is refused."""
    import onnxruntime as ort
    import torch

    x = np.random.default_rng(0).standard_normal(shape).astype(np.float32)
    with torch.inference_mode():
        expected = model(torch.from_numpy(x)).numpy()
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = session.run(None, {session.get_inputs()[0].name: x})[0]
    diff = float(np.abs(got - expected).max())
    if not diff < 1e-3:
        raise ModelError(f"ONNX export of {onnx_path} disagrees with torch by {diff:.2e} (more than 1e-3)")
    return diff


def export_yolo_onnx(
    model_path: str | Path, out: str | Path, imgsz: int | None = None, *, trust_pickled: bool = False
) -> dict[str, Any]:
    """Export the YOLO hole detector (model folder, safetensors or a trusted `.pt`) to ONNX with ultralytics'
    exporter, offline."""
    from graspfill.holes.detector import load_yolo, resolve_model_path

    weights, card = resolve_model_path(model_path, trust_pickled=trust_pickled)
    size = int(imgsz or card.get("imgsz") or 320)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    # ultralytics writes the .onnx next to the weights: export from a scratch copy so models/ stays untouched.
    with tempfile.TemporaryDirectory(prefix="graspfill-export-") as tmp:
        scratch = Path(tmp) / f"weights{weights.suffix}"
        shutil.copyfile(weights, scratch)
        model = load_yolo(scratch, trust_pickled=trust_pickled)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", category=DeprecationWarning)  # ultralytics uses the legacy exporter
                written = model.export(format="onnx", imgsz=size, dynamic=False, simplify=True, device="cpu")
        except Exception as exc:
            raise ModelError(f"YOLO ONNX export of {model_path} failed: {_one_line(exc)}") from exc
        shutil.move(str(written), out)
    return {
        "kind": "holes",
        "source": str(model_path),
        "out": str(out),
        "imgsz": size,
        "bytes": out.stat().st_size,
        "export_s": round(time.perf_counter() - start, 2),
    }


def is_grasp_onnx(path: str | Path) -> bool:
    """True for an ONNX file written by `export_grasp_onnx` (it carries graspfill metadata)."""
    import onnx

    try:
        proto = onnx.load(str(path), load_external_data=False)
    except Exception:
        return False
    return any(p.key == METADATA_KEY for p in proto.metadata_props)


class OnnxGraspDetector:
    """A grasp network exported by `export_grasp_onnx`, on ONNX Runtime (CPU, or CUDA/TensorRT providers on a
    Jetson when onnxruntime-gpu is installed). Implements `graspfill.interfaces.GraspDetector`."""

    def __init__(
        self,
        path: str | Path,
        settings: Any | None = None,
        providers: list[str] | None = None,
        cartridge_diameters_m: tuple[float, ...] = (),
    ) -> None:
        """`cartridge_diameters_m`: the cell's cartridge kinds (metres); needed by a scale-aware model only."""
        import onnxruntime as ort

        from graspfill.grasp.model import ModelConfig
        from graspfill.grasp.postprocess import PostprocessSettings
        from graspfill.grasp.preprocess import normalisation_constants

        self.source = Path(path)
        if not self.source.is_file():
            raise ModelError(f"ONNX grasp model not found: {self.source}")
        options = ort.SessionOptions()
        options.intra_op_num_threads = _runtime.cpu_threads()
        try:
            self.session = ort.InferenceSession(
                str(self.source), options, providers=providers or ["CPUExecutionProvider"]
            )
        except Exception as exc:
            raise ModelError(f"ONNX Runtime cannot load {self.source}: {_one_line(exc)}") from exc
        raw = self.session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        if raw is None:
            raise ModelError(f"{self.source} has no graspfill metadata: export it with `graspfill export`")
        meta = json.loads(raw)
        if meta.get("normalisation") != normalisation_constants():
            raise ModelError(
                f"{self.source}: normalisation {meta.get('normalisation')} does not match this code's "
                f"{normalisation_constants()}"
            )
        self.config = ModelConfig.from_dict(meta["model_config"], source=str(self.source))
        self.settings = settings or PostprocessSettings()
        self.input_name = self.session.get_inputs()[0].name
        from graspfill.grasp.detector import check_diameters

        self.cartridge_diameters_m = check_diameters(self.config, cartridge_diameters_m, str(self.source))

    def predict_all(
        self, rgb: NDArray[np.uint8], depth: NDArray[np.floating], intrinsics: Any = None
    ) -> tuple[list[NDArray[np.float32]], list[Any]]:
        """Raw (4, S, S) maps of every view and the views that map them back to the image (as the torch detector:
        the same `prepare_views`)."""
        from graspfill.grasp.detector import scale_context
        from graspfill.grasp.preprocess import network_input, prepare_views

        context = scale_context(self.config, self.cartridge_diameters_m, intrinsics)
        prepared = prepare_views(rgb, depth, self.config.input_size, self.config.px_per_diameter, context)
        x = np.stack([network_input(r, d, self.config.in_channels) for r, d, _ in prepared])
        maps = self.session.run(None, {self.input_name: np.ascontiguousarray(x, dtype=np.float32)})[0]
        return list(maps), [view for _, _, view in prepared]

    def predict_maps(self, rgb: NDArray[np.uint8], depth: NDArray[np.floating]) -> tuple[NDArray[np.float32], Any]:
        """Raw (4, S, S) maps and the view that maps them back to the image (a model that is not scale-aware)."""
        maps, views = self.predict_all(rgb, depth)
        return maps[0], views[0]

    def detect(self, rgb: NDArray[np.uint8], depth: NDArray[np.floating], intrinsics: Any = None) -> list[ImageGrasp]:
        from graspfill.grasp.postprocess import grasps_in_image

        validate_rgbd(rgb, depth, intrinsics)
        maps, views = self.predict_all(rgb, depth, intrinsics)
        return grasps_in_image(maps, views, self.settings)

    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]:
        return self.detect(frame.rgb, frame.depth, frame.intrinsics)


def export_model(
    model: str | Path,
    fmt: str,
    out: str | Path | None = None,
    imgsz: int | None = None,
    *,
    trust_pickled: bool = False,
) -> dict[str, Any]:
    """Export a grasp or a hole model (told apart by their files) to `fmt` (only "onnx" for now); a pickled
    ultralytics `.pt` only with `trust_pickled`."""
    if fmt != "onnx":
        raise InputError(f"export format must be 'onnx', got {fmt!r} (build TensorRT engines from the ONNX file)")
    path = Path(model)
    if not path.exists():
        raise ModelError(f"model not found: {path}")
    kind = model_kind(path)
    default_out = (path if path.is_dir() else path.parent) / ("grasp.onnx" if kind == "grasp" else "holes.onnx")
    target = Path(out) if out is not None else default_out
    if kind == "grasp":
        return export_grasp_onnx(path, target)
    return export_yolo_onnx(path, target, imgsz=imgsz, trust_pickled=trust_pickled)


def model_kind(path: Path) -> str:
    """'grasp' or 'holes' from what the model's files say (model.json `format`/`arch`, or the checkpoint)."""
    folder = path if path.is_dir() else path.parent
    card_path = folder / "model.json"
    if card_path.is_file():
        try:
            card = json.loads(card_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ModelError(f"cannot read {card_path}: {_one_line(exc)}") from exc
        if isinstance(card, dict):
            if str(card.get("format", "")).startswith("graspfill-holes"):
                return "holes"
            if "arch" in card and "in_channels" in card:
                return "grasp"
    if path.is_dir() and ((path / "best.pt").is_file() or (path / "last.pt").is_file()):
        return "grasp"
    if path.is_file() and path.suffix == ".safetensors":
        return "holes"
    if path.is_file() and path.suffix == ".pt":
        _runtime.configure_torch()
        import torch

        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
        except Exception:  # an ultralytics .pt holds pickled modules, which weights_only refuses
            return "holes"
        return "grasp" if isinstance(payload, dict) and "model_config" in payload else "holes"
    raise ModelError(f"cannot tell whether {path} is a grasp or a hole model (no model.json or checkpoint)")
