"""Load test of the inference service on loopback: K concurrent clients x N DetectGrasps requests.

Starts an in-process server with a grasp network (a shipped model with `--model`, else an untrained one of the
shipped size, which costs the same to run), or targets a running `graspfill serve` with `--address`. Each client
thread has its own channel. Prints JSON: throughput, latency percentiles, server compute time, error count.

    .venv/bin/python benchmarks/service_load.py --clients 4 --requests 50 [--model models/NAME] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np

from graspfill import _runtime
from graspfill.errors import GraspfillError
from graspfill.frames import Intrinsics
from graspfill.interfaces import RGBDFrame


def synthetic_frame(width: int, height: int, seed: int = 0) -> RGBDFrame:
    """A platform-like RGB-D frame: textured background at 0.3 m with a few raised boxes."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(90, 140, size=(height, width, 3), dtype=np.uint8)
    depth = np.full((height, width), 0.30, np.float32) + rng.normal(0, 0.0005, (height, width)).astype(np.float32)
    for _ in range(3):
        x, y = int(rng.integers(0, width - 80)), int(rng.integers(0, height - 40))
        rgb[y : y + 30, x : x + 70] = (222, 190, 40)
        depth[y : y + 30, x : x + 70] -= 0.03
    return RGBDFrame(rgb, depth, Intrinsics.from_fovy(np.deg2rad(42.5), width, height), np.eye(4))


def build_detector(model: str | None, channels: int, input_size: int) -> tuple[object, str]:
    _runtime.configure_torch()
    from graspfill.grasp.detector import GrcnnGraspDetector
    from graspfill.grasp.model import build_model

    if model:
        if model.endswith(".onnx"):
            from graspfill.service.export import OnnxGraspDetector

            return OnnxGraspDetector(model), model
        return GrcnnGraspDetector.from_path(model), model
    import torch

    torch.manual_seed(0)
    net = build_model("simam-grcnn", channels=channels, input_size=input_size)
    return GrcnnGraspDetector(net, net.config), f"untrained simam-grcnn c={channels} @{input_size}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=4)
    parser.add_argument("--requests", type=int, default=50, help="requests per client")
    parser.add_argument("--address", help="HOST:PORT of a running server (default: start one in-process)")
    parser.add_argument("--token", help="bearer token for --address")
    parser.add_argument("--model", help="grasp model for the in-process server (folder, checkpoint or .onnx)")
    parser.add_argument("--channels", type=int, default=32, help="width of the untrained network")
    parser.add_argument("--input-size", type=int, default=224)
    parser.add_argument("--frame", default="640x480", help="WIDTHxHEIGHT of the frames sent")
    parser.add_argument("--timeout", type=float, default=30.0, help="per-request deadline, seconds")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()

    from graspfill.service.client import ServiceClient
    from graspfill.service.server import InferenceServer

    width, height = (int(v) for v in args.frame.lower().split("x"))
    frame = synthetic_frame(width, height)
    server = None
    model_name = "remote"
    if args.address:
        address = args.address
    else:
        detector, model_name = build_detector(args.model, args.channels, args.input_size)
        server = InferenceServer(detector, port=0, max_workers=max(4, args.clients))
        server.start()
        address = server.address

    latencies: list[float] = []
    computes: list[float] = []
    errors: list[str] = []
    lock = threading.Lock()
    start_gate = threading.Barrier(args.clients)

    def client_loop() -> None:
        from graspfill.service import codec

        with ServiceClient(address, token=args.token, timeout=args.timeout) as client:
            message = codec.frame_to_message(frame)
            client.health()  # connect before the clock starts
            start_gate.wait()
            for _ in range(args.requests):
                t0 = time.perf_counter()
                try:
                    reply = client._call("DetectGrasps", message)
                except GraspfillError as exc:
                    with lock:
                        errors.append(str(exc))
                    continue
                dt = time.perf_counter() - t0
                with lock:
                    latencies.append(dt)
                    computes.append(reply.compute_s)

    # Warm-up: first calls pay for lazy initialisation in torch and gRPC.
    with ServiceClient(address, token=args.token, timeout=args.timeout) as warm:
        for _ in range(3):
            warm.detect_grasps(frame)

    threads = [threading.Thread(target=client_loop) for _ in range(args.clients)]
    t_start = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t_start
    if server is not None:
        server.stop(1.0)

    lat_ms = np.array(latencies) * 1000.0
    result = {
        "clients": args.clients,
        "requests_per_client": args.requests,
        "requests": args.clients * args.requests,
        "ok": len(latencies),
        "errors": len(errors),
        "first_error": errors[0] if errors else None,
        "wall_s": round(wall, 3),
        "throughput_rps": round(len(latencies) / wall, 2) if wall > 0 else None,
        "latency_ms": {
            "p50": round(float(np.percentile(lat_ms, 50)), 2) if lat_ms.size else None,
            "p90": round(float(np.percentile(lat_ms, 90)), 2) if lat_ms.size else None,
            "p99": round(float(np.percentile(lat_ms, 99)), 2) if lat_ms.size else None,
            "mean": round(float(lat_ms.mean()), 2) if lat_ms.size else None,
        },
        "server_compute_ms_p50": round(float(np.median(computes)) * 1000.0, 2) if computes else None,
        "frame": f"{width}x{height}",
        "payload_bytes": width * height * 7,
        "model": model_name,
        "address": address,
        "threads": _runtime.cpu_threads(),
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())
