"""Inference speed of every grasp-network candidate in one process, idle and with another core busy, as JSON.

    .venv/bin/python benchmarks/grasp_speed.py [--archs simam-grcnn grcnn cbam-grcnn] [--widths 16 32]
        [--sizes 160 224] [--loads idle busy] [--batch 1] [--repeats 10] [--no-onnx] [--compile]
        [--out results.json]

Every combination of architecture x width (base channels) x input side is timed with each runtime:

- `torch-plain`: `model.eval()` under `torch.no_grad()`, NCHW;
- `torch-channels-last`: `torch.inference_mode()` + channels-last;
- `torch-fused`: the same with BatchNorm folded into the convolutions (`fuse_for_inference`: what
  `GrcnnGraspDetector` runs today);
- `onnxruntime`: the network exported as `graspfill export` does (opset 17) on ONNX Runtime's CPU provider
  (what `OnnxGraspDetector` and `graspfill serve --grasp-model x.onnx` run);
- `torch-compile` with `--compile` (slow to compile).

under each load: `idle`, and `busy`, where a child process spins a pure-Python loop for the whole measurement
(pinned to the last CPU this process may use, when the OS allows), standing in for the planner that shares a
cell's computer. The loads alternate per configuration, so a drift of the machine touches both alike. Times
are the median of `--repeats` runs after warm-up, ms per call of `--batch` images (a scale-aware model runs a
lab frame's tiles as one batch: 4 for a 2x2 tiling), on `GRASPFILL_THREADS` threads or every core. Each
runtime's outputs must equal `torch-plain`'s within 1e-4 (`agree`). Weights are freshly initialised: speed does
not depend on their values.

The report gives, per load, the fastest agreeing runtime of every configuration, how many configurations each
runtime wins, and `ratio_to_baseline`: each configuration's fastest time over the time of today's shipped live
path (`simam-grcnn`, 16 channels, 160 px, `torch-fused`) under the same load; issue 24's speed target (a new
shipped model at most 1.2x today's) reads off it directly.
"""

from __future__ import annotations

import argparse
import io
import json
import multiprocessing as mp
import os
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from graspfill import _runtime

_runtime.configure_torch()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from graspfill.grasp.model import PRESETS, build_model, fuse_for_inference  # noqa: E402

TOLERANCE = 1e-4
BASELINE = {"arch": "simam-grcnn", "channels": 16, "input_size": 160, "runtime": "torch-fused"}
"""Today's shipped live path: models/explosive-simam-grcnn in GrcnnGraspDetector."""


def median_ms(run: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        run()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def _spin(stop: Any, cpu: int | None) -> None:
    if cpu is not None:
        with suppress(AttributeError, OSError):
            os.sched_setaffinity(0, {cpu})
    x = 0
    while not stop.is_set():
        for _ in range(10_000):
            x = (x * 1103515245 + 12345) & 0x7FFFFFFF


@contextmanager
def load(kind: str) -> Iterator[dict[str, Any]]:
    """`idle`: nothing; `busy`: one spinning child process on the last CPU this process may use."""
    if kind == "idle":
        yield {"load": "idle"}
        return
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except AttributeError:
        cpus = []
    cpu = cpus[-1] if len(cpus) > 1 else None
    stop = mp.get_context("spawn").Event()
    child = mp.get_context("spawn").Process(target=_spin, args=(stop, cpu), daemon=True)
    child.start()
    time.sleep(0.2)  # let it start spinning
    try:
        yield {"load": "busy", "busy_cpu": cpu}
    finally:
        stop.set()
        child.join(timeout=5)
        if child.is_alive():
            child.terminate()


def onnx_runner(model: torch.nn.Module, x: torch.Tensor) -> Callable[[np.ndarray], np.ndarray] | None:
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    buffer = io.BytesIO()
    torch.onnx.export(
        model,
        (x,),
        buffer,
        dynamo=False,
        input_names=["input"],
        output_names=["maps"],
        opset_version=17,
        dynamic_axes={"input": {0: "batch"}, "maps": {0: "batch"}},
    )
    options = ort.SessionOptions()
    options.intra_op_num_threads = _runtime.cpu_threads()
    session = ort.InferenceSession(buffer.getvalue(), options, providers=["CPUExecutionProvider"])
    return lambda array: session.run(None, {"input": array})[0]


def candidates(
    arch: str, channels: int, size: int, batch: int, use_onnx: bool, use_compile: bool
) -> tuple[dict[str, Callable[[], np.ndarray]], np.ndarray]:
    """Each runtime as a call returning its output maps, and the plain path's output (the reference)."""
    torch.manual_seed(0)
    model = build_model(arch, channels=channels, input_size=size).eval()
    x = torch.randn(batch, 4, size, size)
    x_cl = x.contiguous(memory_format=torch.channels_last)
    array = x.numpy()
    with torch.no_grad():
        reference = model(x).numpy()
    cl = build_model(arch, channels=channels, input_size=size).eval()
    cl.load_state_dict(model.state_dict())
    cl = cl.to(memory_format=torch.channels_last)
    fused = fuse_for_inference(model).to(memory_format=torch.channels_last)

    def plain() -> np.ndarray:
        with torch.no_grad():
            return model(x).numpy()

    def on(net: Callable[[torch.Tensor], torch.Tensor]) -> Callable[[], np.ndarray]:
        def run() -> np.ndarray:
            with torch.inference_mode():
                return net(x_cl).numpy()

        return run

    runs: dict[str, Callable[[], np.ndarray]] = {
        "torch-plain": plain,
        "torch-channels-last": on(cl),
        "torch-fused": on(fused),
    }
    if use_onnx:
        session = onnx_runner(model, x)
        if session is not None:
            runs["onnxruntime"] = lambda: session(array)
    if use_compile:
        runs["torch-compile"] = on(torch.compile(cl))
    return runs, reference


def bench(
    arch: str, channels: int, size: int, batch: int, loads: list[str], repeats: int, use_onnx: bool, use_compile: bool
) -> list[dict[str, Any]]:
    runs, reference = candidates(arch, channels, size, batch, use_onnx, use_compile)
    diffs = {name: float(np.abs(run() - reference).max()) for name, run in runs.items()}
    rows = []
    for kind in loads:
        with load(kind) as conditions:
            times = {name: median_ms(run, repeats) for name, run in runs.items()}
        agreeing = {name: ms for name, ms in times.items() if diffs[name] <= TOLERANCE}
        fastest = min(agreeing or times, key=(agreeing or times).__getitem__)
        rows.append(
            {
                "arch": arch,
                "channels": channels,
                "input_size": size,
                "batch": batch,
                **conditions,
                "ms": times,
                "max_abs_diff": diffs,
                "fastest": fastest,
                "fastest_ms": times[fastest],
                "agree": diffs[fastest] <= TOLERANCE,
            }
        )
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per load: wins per runtime, the baseline's time and each configuration's ratio to it."""
    out: dict[str, Any] = {}
    for kind in sorted({r["load"] for r in rows}):
        mine = [r for r in rows if r["load"] == kind]
        wins: dict[str, int] = {}
        for r in mine:
            wins[r["fastest"]] = wins.get(r["fastest"], 0) + 1
        base = next(
            (
                r
                for r in mine
                if (r["arch"], r["channels"], r["input_size"])
                == (BASELINE["arch"], BASELINE["channels"], BASELINE["input_size"])
            ),
            None,
        )
        base_ms = base["ms"].get(BASELINE["runtime"]) if base else None
        if base_ms:
            for r in mine:
                r["ratio_to_baseline"] = r["fastest_ms"] / base_ms
        out[kind] = {
            "wins": wins,
            "baseline_ms": base_ms,
            "fastest_overall": min(mine, key=lambda r: r["fastest_ms"])["fastest"] if mine else None,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archs", nargs="+", default=list(PRESETS), choices=list(PRESETS), help="presets to time")
    parser.add_argument(
        "--widths", "--channels", nargs="+", type=int, default=[16, 32], help="base widths (16: shipped, 32: paper)"
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[160, 224], help="input sides in pixels")
    parser.add_argument("--loads", nargs="+", default=["idle", "busy"], choices=["idle", "busy"], help="CPU loads")
    parser.add_argument("--batch", type=int, default=1, help="images per call (tiles of one scale-aware frame)")
    parser.add_argument("--repeats", type=int, default=10, help="timed runs per runtime (median reported)")
    parser.add_argument("--no-onnx", action="store_true", help="skip the ONNX Runtime candidate")
    parser.add_argument("--compile", action="store_true", help="also try torch.compile (slow to compile)")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)  # ONNX export of shape arithmetic
    warnings.filterwarnings("ignore", category=DeprecationWarning, module="torch.onnx")  # legacy exporter notice
    warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
    t0 = time.perf_counter()
    load_average = os.getloadavg() if hasattr(os, "getloadavg") else None
    rows = [
        row
        for arch in args.archs
        for channels in args.widths
        for size in args.sizes
        for row in bench(arch, channels, size, args.batch, args.loads, args.repeats, not args.no_onnx, args.compile)
    ]
    try:
        import onnxruntime

        ort_version: str | None = onnxruntime.__version__
    except ImportError:
        ort_version = None
    report = {
        "command": " ".join(["benchmarks/grasp_speed.py", *(argv if argv is not None else sys.argv[1:])]),
        "torch": torch.__version__,
        "onnxruntime": ort_version,
        "threads": torch.get_num_threads(),
        "cpus": _runtime.cpu_threads(),
        "machine": platform.processor() or platform.machine(),
        "load_average_at_start": load_average,
        "tolerance": TOLERANCE,
        "repeats": args.repeats,
        "baseline": BASELINE,
        "seconds": None,
        "summary": summarise(rows),
        "results": rows,
    }
    report["seconds"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0 if all(r["agree"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
