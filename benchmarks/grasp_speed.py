"""Batch-1 inference speed of the grasp networks: plain path against the optimised ones, as JSON on stdout.

    .venv/bin/python benchmarks/grasp_speed.py [--sizes 224 300] [--archs simam-grcnn grcnn cbam-grcnn]
        [--repeats 20] [--no-onnx] [--compile] [--out results.json]

Plain: `model.eval()` under `torch.no_grad()`, NCHW. Candidates: `torch.inference_mode()` + channels-last, the
same with BatchNorm folded into the convolutions (`fuse_for_inference`, what the live detector runs),
ONNX Runtime (CPU provider; the 9x9 decoder layer is a Conv2d, which ORT runs well) and, with `--compile`,
`torch.compile`. The fastest candidate is the optimised path; its outputs must equal the plain path's within
1e-4 (`agree`). Weights are freshly initialised: speed does not depend on their values. Time is the median of
`--repeats` runs after warm-up, in milliseconds per image, on whatever this process may use
(`GRASPFILL_THREADS` threads or every core).
"""

from __future__ import annotations

import argparse
import io
import json
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

from graspfill import _runtime

_runtime.configure_torch()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from graspfill.grasp.model import PRESETS, build_model, fuse_for_inference  # noqa: E402

TOLERANCE = 1e-4


def median_ms(run: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        run()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def onnx_session(model: torch.nn.Module, x: torch.Tensor) -> Callable[[np.ndarray], np.ndarray] | None:
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    buffer = io.BytesIO()
    torch.onnx.export(model, (x,), buffer, dynamo=False, input_names=["x"], output_names=["maps"], opset_version=17)
    options = ort.SessionOptions()
    options.intra_op_num_threads = _runtime.cpu_threads()
    session = ort.InferenceSession(buffer.getvalue(), options, providers=["CPUExecutionProvider"])
    return lambda array: session.run(None, {"x": array})[0]


def bench(
    arch: str, size: int, repeats: int, use_onnx: bool, use_compile: bool, channels: int = 32
) -> dict[str, object]:
    torch.manual_seed(0)
    model = build_model(arch, channels=channels, input_size=size).eval()
    x = torch.randn(1, 4, size, size)
    with torch.no_grad():
        reference = model(x).numpy()

    def plain() -> object:
        with torch.no_grad():
            return model(x)

    paths: dict[str, float] = {}
    diffs: dict[str, float] = {}
    fast = build_model(arch, channels=channels, input_size=size).eval()
    fast.load_state_dict(model.state_dict())
    fast = fast.to(memory_format=torch.channels_last)
    fused = fuse_for_inference(model).to(memory_format=torch.channels_last)
    x_cl = x.contiguous(memory_format=torch.channels_last)

    def channels_last() -> torch.Tensor:
        with torch.inference_mode():
            return fast(x_cl)

    def fused_run() -> torch.Tensor:
        with torch.inference_mode():
            return fused(x_cl)

    candidates: dict[str, Callable[[], object]] = {
        "inference_mode+channels_last": channels_last,
        "fused_bn+inference_mode+channels_last": fused_run,
    }
    outputs: dict[str, Callable[[], np.ndarray]] = {
        "inference_mode+channels_last": lambda: channels_last().numpy(),
        "fused_bn+inference_mode+channels_last": lambda: fused_run().numpy(),
    }
    if use_onnx:
        session = onnx_session(model, x)
        if session is not None:
            array = x.numpy()
            candidates["onnxruntime"] = lambda: session(array)
            outputs["onnxruntime"] = lambda: session(array)
    if use_compile:
        compiled = torch.compile(fast)

        def compiled_run() -> torch.Tensor:
            with torch.inference_mode():
                return compiled(x_cl)

        candidates["torch.compile"] = compiled_run
        outputs["torch.compile"] = lambda: compiled_run().numpy()

    plain_ms = median_ms(plain, repeats)
    for name, run in candidates.items():
        paths[name] = median_ms(run, repeats)
        diffs[name] = float(np.abs(outputs[name]() - reference).max())
    agreeing = {name: ms for name, ms in paths.items() if diffs[name] <= TOLERANCE}
    best = min(agreeing, key=agreeing.__getitem__) if agreeing else min(paths, key=paths.__getitem__)
    return {
        "arch": arch,
        "input_size": size,
        "plain_ms": plain_ms,
        "paths_ms": paths,
        "max_abs_diff": diffs,
        "optimised_path": best,
        "optimised_ms": paths[best],
        "agree": diffs[best] <= TOLERANCE,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[224, 300], help="input sides in pixels")
    parser.add_argument("--archs", nargs="+", default=list(PRESETS), choices=list(PRESETS), help="presets to time")
    parser.add_argument("--repeats", type=int, default=20, help="timed runs per path (median reported)")
    parser.add_argument("--channels", type=int, default=32, help="base width (32: the paper's; shipped models: 16)")
    parser.add_argument("--no-onnx", action="store_true", help="skip the ONNX Runtime candidate")
    parser.add_argument("--compile", action="store_true", help="also try torch.compile (slow to compile)")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)  # ONNX export of shape arithmetic
    warnings.filterwarnings("ignore", category=DeprecationWarning, module="torch.onnx")  # legacy exporter notice
    warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
    results = [
        bench(arch, size, args.repeats, not args.no_onnx, args.compile, args.channels)
        for arch in args.archs
        for size in args.sizes
    ]
    report = {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "channels": args.channels,
        "machine": platform.processor() or platform.machine(),
        "tolerance": TOLERANCE,
        "target": {"arch": "simam-grcnn", "input_size": 224, "max_ms": 50.0},
        "results": results,
    }
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0 if all(r["agree"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
