"""Package trained runs as shipped models: models/<name>/{weights.pt or weights.safetensors, model.json, card.json}.

Grasp models are state_dicts (`weights.pt`, loaded with weights_only=True); hole detectors are safetensors with
their SHA-256 in model.json (what `graspfill holes train` writes in its model/ folder), never pickled checkpoints.

Each card records the exact commands that made the data and the model (rebuilt from the datasets' own
dataset.json and the run's config.json, so they are what really ran), the training time and machine, and the
metrics on held-out sets generated with other seeds (measured here by running `graspfill ... eval`).

    .venv/bin/python scripts/ship_models.py --data data --runs runs --archs simam-grcnn grcnn cbam-grcnn

After a change to the code around the weights (preprocessing, post-processing), `--reevaluate WHY` only measures
the shipped grasp models again and updates their cards.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from graspfill._runtime import portable_path

ROOT = Path(__file__).resolve().parents[1]
GRASPFILL = [sys.executable, "-m", "graspfill.cli.main"]


def portable(path: str | Path) -> str:
    """A path as the recipe writes it: relative to the repo, with data/ for the data folder (often a link)."""
    return portable_path(path, ROOT)


def write_card(folder: Path, card: dict[str, Any]) -> None:
    """card.json with every machine path made repo-relative (data/ may be a link to another disk)."""
    text = json.dumps(card, indent=2) + "\n"
    text = text.replace(str((ROOT / "data").resolve()), "data").replace(str(ROOT.resolve()) + "/", "")
    (folder / "card.json").write_text(text)


def dataset_command(kind: str, summary: dict[str, Any], out: Path) -> str:
    scenario = f"scenarios/{summary['scenario']}.yaml"
    extra = f" --size {summary['size']}" if kind == "grasp" and "size" in summary else ""
    count, seed = summary["images"], summary["seed"]
    return f"graspfill data {kind} --scenario {scenario} --count {count} --seed {seed}{extra} --out {portable(out)}"


def datasets_under(root: Path) -> list[tuple[Path, dict[str, Any]]]:
    found = []
    for summary_path in sorted(root.rglob("dataset.json")):
        found.append((summary_path.parent, json.loads(summary_path.read_text())))
    return found


def as_cli(cmd: list[str]) -> str:
    """The command as a user types it (`graspfill ...`), with repo-relative paths."""
    words = ["graspfill", *cmd[len(GRASPFILL) :]] if cmd[: len(GRASPFILL)] == GRASPFILL else cmd
    return " ".join(portable(w) if w.startswith("/") else w for w in words)


def run_json(cmd: list[str]) -> dict[str, Any]:
    print("+", as_cli(cmd), file=sys.stderr)
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{done.stderr[-2000:]}")
    return json.loads(done.stdout)


def machine() -> str:
    import os

    return f"{platform.machine()}, {os.cpu_count()} CPU cores, {platform.system()} (no GPU)"


def grasp_train_command(config: dict[str, Any]) -> str:
    t = config["train"]
    return (
        f"graspfill grasp train --data {portable(t['data'])} --format {t['format']} --depth {t['depth']} "
        f"--arch {t['arch']} "
        f"--channels {t['channels']} --input-size {t['input_size']} --epochs {t['epochs']} "
        f"--batches-per-epoch {t['batches_per_epoch']} --batch-size {t['batch_size']} --optimizer {t['optimizer']} "
        f"--lr {t['lr']} --seed {t['seed']} --out {portable(t['out'])}"
    )


GRASP_KEYS = ("iou_accuracy", "accuracy", "precision", "recall", "f1", "ms_per_image", "n_images")


def evaluate_grasp(folder: Path, test_root: Path) -> tuple[list[str], dict[str, Any], dict[str, Any]]:
    """The eval command, its metrics on the whole held-out set and per scenario sub-folder."""
    eval_cmd = [
        *GRASPFILL,
        "grasp",
        "eval",
        "--data",
        str(test_root),
        "--weights",
        str(folder),
        "--format",
        "jacquard",
        "--depth",
        "stereo",
        "--split",
        "all",
        "--json",
    ]
    metrics = run_json(eval_cmd)
    by_scenario = {}
    for sub in sorted(p for p in test_root.iterdir() if p.is_dir()):
        sub_metrics = run_json([*eval_cmd[:6], str(sub), *eval_cmd[7:]])
        by_scenario[sub.name] = {k: sub_metrics[k] for k in GRASP_KEYS if k in sub_metrics}
    return eval_cmd, {k: metrics[k] for k in GRASP_KEYS if k in metrics}, by_scenario


def reevaluate_grasp(arch: str, data: Path, models: Path, why: str) -> dict[str, Any]:
    """Measure a shipped grasp model again (weights unchanged, the code around them changed): the card's
    metrics are replaced and the earlier ones kept under `earlier_metrics` with `why`."""
    folder = models / f"explosive-{arch}"
    card = json.loads((folder / "card.json").read_text())
    _, metrics, by_scenario = evaluate_grasp(folder, data / "grasp_test")
    earlier = {"why_replaced": why, "metrics": card["metrics"], "metrics_by_scenario": card["metrics_by_scenario"]}
    card["earlier_metrics"] = [*card.get("earlier_metrics", []), earlier]
    card["metrics"], card["metrics_by_scenario"] = metrics, by_scenario
    write_card(folder, card)
    return card


def ship_grasp(arch: str, data: Path, runs: Path, models: Path) -> dict[str, Any]:
    run = runs / f"explosive-{arch}"
    config = json.loads((run / "config.json").read_text())
    rows = list(csv.DictReader((run / "log.csv").open()))
    name = f"explosive-{arch}"
    folder = models / name
    export = [*GRASPFILL, "grasp", "export", "--weights", str(run / "best.pt"), "--out", str(folder)]
    subprocess.run(export, cwd=ROOT, check=True, capture_output=True)
    test_root = data / "grasp_test"
    eval_cmd, metrics, by_scenario = evaluate_grasp(folder, test_root)
    info = run_json(
        [
            *GRASPFILL,
            "grasp",
            "info",
            "--arch",
            arch,
            "--channels",
            str(config["model"]["channels"]),
            "--input-size",
            str(config["model"]["input_size"]),
            "--json",
        ]
    )
    train_sets = datasets_under(Path(config["train"]["data"]))
    test_sets = datasets_under(test_root)
    card = {
        "name": name,
        "task": "grasp detection (rectangle metric)",
        "arch": arch,
        "model": config["model"],
        "parameters": info.get("parameters"),
        "size_kb": info.get("size_kb"),
        "weights_bytes": (folder / "weights.pt").stat().st_size,
        "commands": [dataset_command("grasp", s, p) for p, s in train_sets + test_sets]
        + [
            grasp_train_command(config),
            "graspfill grasp export --weights " + str(run / "best.pt") + f" --out {folder}",
            as_cli(eval_cmd),
        ],
        "data": {
            "train": [{k: s[k] for k in ("scenario", "seed", "images") if k in s} for _, s in train_sets],
            "held_out": [{k: s[k] for k in ("scenario", "seed", "images") if k in s} for _, s in test_sets],
        },
        "training": {
            "epochs_done": len(rows),
            "seconds": round(sum(float(r["seconds"]) for r in rows), 1),
            "best_val_iou_accuracy": max(float(r["iou_accuracy"]) for r in rows),
            "machine": machine(),
            "log": [{k: float(v) for k, v in r.items()} for r in rows],
        },
        "metrics": metrics,
        "metrics_by_scenario": by_scenario,
    }
    write_card(folder, card)
    return card


HOLE_MODELS = {
    "holes-yolov8n": ("holes_field", "holes_test_field", None),
    "holes-yolov8n-lab": ("holes_lab", "holes_test_lab", 0.4),
}
"""Shipped hole detectors: (training set, held-out set) under --data, and the operating confidence where it is not
the paper's 0.6. The lab detector's, chosen on its training set's val split (80 images): recall 0.92 and precision
0.995 at 0.4, 0.86 and 1.0 at 0.5, against the paper's 0.6 where it finds 72 % of the held-out set's holes."""


def ship_holes(data: Path, runs: Path, models: Path, name: str = "holes-yolov8n") -> dict[str, Any]:
    train_dir, test_dir, conf = HOLE_MODELS[name]
    run = runs / name
    folder = models / name
    folder.mkdir(parents=True, exist_ok=True)
    for f in ("weights.safetensors", "model.json"):
        shutil.copyfile(run / "model" / f, folder / f)
    model_json = json.loads((folder / "model.json").read_text())
    if conf is not None:
        model_json["thresholds"]["conf"] = conf
        (folder / "model.json").write_text(json.dumps(model_json, indent=2) + "\n")
    test = data / test_dir
    eval_cmd = [*GRASPFILL, "holes", "eval", "--data", str(test), "--weights", str(folder), "--split", "all", "--json"]
    metrics = run_json(eval_cmd)
    train_sets = datasets_under(data / train_dir)
    test_sets = datasets_under(test)
    results = run / "ultralytics" / "results.csv"
    rows = list(csv.DictReader(results.open())) if results.is_file() else []
    tr = model_json.get("training", {})
    card = {
        "name": name,
        "task": "blast-hole detection",
        "arch": model_json.get("arch"),
        "parameters": model_json.get("parameters"),
        "weights_file": model_json.get("weights_file"),
        "weights_sha256": model_json.get("weights_sha256"),
        "weights_bytes": (folder / "weights.safetensors").stat().st_size,
        "commands": [dataset_command("holes", s, p) for p, s in train_sets + test_sets]
        + [
            f"graspfill holes train --data {tr.get('data')} "
            + (f"--init {tr['init']} " if tr.get("init") else f"--model {model_json.get('arch')} ")
            + f"--epochs {tr.get('epochs')} --imgsz {model_json.get('imgsz')} --batch {tr.get('batch')} "
            f"--seed {tr.get('seed')} --out {run}",
            as_cli(eval_cmd),
        ],
        "data": {
            "train": [{k: s[k] for k in ("scenario", "seed", "images") if k in s} for _, s in train_sets],
            "held_out": [{k: s[k] for k in ("scenario", "seed", "images") if k in s} for _, s in test_sets],
        },
        "training": {"epochs_done": len(rows), "machine": machine(), **tr, "data": portable(tr.get("data", ""))},
        "metrics": metrics,
    }
    write_card(folder, card)
    return card


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data"))
    parser.add_argument("--runs", type=Path, default=Path("runs"))
    parser.add_argument("--models", type=Path, default=ROOT / "models")
    parser.add_argument("--archs", nargs="*", default=["simam-grcnn", "grcnn", "cbam-grcnn"])
    parser.add_argument("--no-holes", action="store_true")
    parser.add_argument("--holes", nargs="*", default=["holes-yolov8n"], choices=sorted(HOLE_MODELS))
    parser.add_argument(
        "--reevaluate",
        metavar="WHY",
        help="only measure the shipped grasp models again on --data's grasp_test (their weights unchanged) and "
        "update their cards, keeping the earlier metrics with WHY",
    )
    args = parser.parse_args()
    if args.reevaluate:
        for arch in args.archs:
            card = reevaluate_grasp(arch, args.data, args.models, args.reevaluate)
            print(f"{card['name']}: {json.dumps(card['metrics'])}")
        return
    for arch in args.archs:
        card = ship_grasp(arch, args.data, args.runs, args.models)
        print(f"{card['name']}: {json.dumps(card['metrics'])}")
    for name in [] if args.no_holes else args.holes:
        card = ship_holes(args.data, args.runs, args.models, name)
        print(f"{name}: map50={card['metrics'].get('map50')}")


if __name__ == "__main__":
    main()
