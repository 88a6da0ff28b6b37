"""Perception wall time per cycle with the shipped models: what the controller spends seeing, not planning.

    .venv/bin/python benchmarks/perception_time.py [--scenario scenarios/field.yaml] [--seeds 0 1 2] [--repeats 5]

For each seed a simulated cell is built and its face and platform are rendered from the viewing points (with
the scenario's D435i depth noise; rendering is the camera's time, not counted). Then, timed: hole detection and
the localisation of every detected hole (what P1 costs, once per run) and grasp detection on the platform frame
(what P2 costs, every cycle). Prints JSON: medians over repeats after a warm-up, per seed and overall, and the
threads used. The project's target is 0.3 s per cycle on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

from graspfill._runtime import configure, cpu_threads, portable_path

configure()
ROOT = Path(__file__).resolve().parents[1]

from graspfill.config import load_scenario  # noqa: E402
from graspfill.interfaces import RGBDFrame  # noqa: E402
from graspfill.wiring import perception, scenario_models  # noqa: E402


def _frames(scenario_path: Path, seed: int) -> tuple[RGBDFrame, RGBDFrame]:
    import numpy as np

    from graspfill.sim.camera import CellRenderer
    from graspfill.sim.noise import make_noise
    from graspfill.sim.scene import build_cell

    scenario = load_scenario(scenario_path)
    cell = build_cell(scenario, seed, with_arm=False)
    noise = make_noise(scenario.camera.depth_noise)
    rng = np.random.default_rng(seed)
    frames = []
    with CellRenderer(cell.model, scenario.camera.width, scenario.camera.height) as renderer:
        for name in ("face_view", "platform_view"):
            out = renderer.render(cell.data, camera=name)
            assert out.depth is not None
            depth = out.depth if noise is None else noise.apply(out.depth, out.rgb, rng)
            # The frame's flange pose is the camera's here (T_tool_camera = identity for this benchmark).
            frames.append(RGBDFrame(out.rgb, depth, out.intrinsics, out.T_world_camera))
    return frames[0], frames[1]


def _median_s(fn: Any, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", type=Path, default=Path("scenarios/field.yaml"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--grasp-model", default=None, help="default: the scenario's, else the shipped model")
    parser.add_argument("--hole-model", default=None, help="default: the scenario's, else the shipped model")
    args = parser.parse_args(argv)
    # The networks load before the first render (see graspfill._runtime.preload_triton).
    senses = perception(*scenario_models(load_scenario(args.scenario), args.grasp_model, args.hole_model))
    rows = []
    try:
        for seed in args.seeds:
            face, platform = _frames(args.scenario, seed)

            def holes(frame: RGBDFrame = face) -> int:
                found = senses.hole_detector.detect_holes(frame)
                for detection in found:
                    senses.localiser(detection, frame)
                return len(found)

            def grasps(frame: RGBDFrame = platform) -> int:
                return len(senses.grasp_detector.detect_grasps(frame))

            rows.append(
                {
                    "seed": seed,
                    "holes_found": holes(),
                    "grasps_found": grasps(),
                    "holes_s": _median_s(holes, args.repeats),
                    "grasps_s": _median_s(grasps, args.repeats),
                }
            )
    finally:
        senses.close()
    report = {
        "scenario": str(args.scenario),
        "threads": cpu_threads(),
        "models": {k: portable_path(v, ROOT) for k, v in senses.description.items()},
        "per_seed": rows,
        "median_holes_s": statistics.median(r["holes_s"] for r in rows),
        "median_grasps_s": statistics.median(r["grasps_s"] for r in rows),
        "target_per_cycle_s": 0.3,
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
