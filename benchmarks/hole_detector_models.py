"""The paper's Table 3 on our data: hole detectors of different YOLO families trained on the same data and budget,
evaluated one after another in one process on the same held-out set (so their fps are comparable).

    .venv/bin/python benchmarks/hole_detector_models.py --data data/holes_test_field \
        runs/holes-yolov8n/model runs/holes-yolov8s/model runs/holes-yolo11n/model > docs/results/hole_models.json

Each model folder is what `graspfill holes train` exports (`weights.safetensors` + `model.json`). Prints JSON: per model
the parameters, mAP50, mAP50-95, precision and recall (ultralytics val), fps (one image at a time on this
machine's CPU, after a warm-up), and the share of holes found with confidence >= 0.8 overall and per tilt bin.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from graspfill._runtime import configure, portable_path

configure()
ROOT = Path(__file__).resolve().parents[1]

from graspfill.holes.detector import YoloHoleDetector  # noqa: E402
from graspfill.holes.evaluate import evaluate  # noqa: E402


def _training(model_dir: Path) -> dict[str, Any]:
    info_path = model_dir / "model.json"
    if not info_path.is_file():
        return {}
    info = json.loads(info_path.read_text(encoding="utf-8"))
    training = info.get("training") or {}
    keys = ("epochs", "epochs_done", "batch", "seed", "train_seconds_this_call", "threads", "data")
    out = {"arch": info.get("arch"), **{k: training[k] for k in keys if k in training}}
    if "data" in out:
        out["data"] = portable_path(out["data"], ROOT)
    return out


def measure(model_dir: Path, data: Path, split: str) -> dict[str, Any]:
    detector = YoloHoleDetector.from_path(model_dir)
    report = evaluate(detector, data, split=split, emit=lambda msg: print(msg, file=sys.stderr))
    by_tilt = {
        name: {
            "map50": row["map50"],
            "frac_holes_conf_ge_0.8": (row.get("operating") or {}).get("frac_holes_conf_ge_0.8"),
        }
        for name, row in (report.get("by_tilt") or {}).items()
    }
    return {
        "model": portable_path(model_dir, ROOT),
        **_training(model_dir),
        "parameters": report["parameters"],
        "map50": report["map50"],
        "map50_95": report["map50_95"],
        "precision": report["precision"],
        "recall": report["recall"],
        "fps": report["fps"],
        "frac_holes_conf_ge_0.8": report["operating"].get("frac_holes_conf_ge_0.8"),
        "by_tilt": by_tilt,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", type=Path, help="model folders exported by graspfill holes train")
    parser.add_argument("--data", type=Path, required=True, help="held-out YOLO dataset folder")
    parser.add_argument("--split", default="all", help="split to evaluate (default: all of a held-out set)")
    args = parser.parse_args(argv)
    rows = [measure(m, args.data, args.split) for m in args.models]
    report = {"data": portable_path(args.data, ROOT), "split": args.split, "models": rows}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
