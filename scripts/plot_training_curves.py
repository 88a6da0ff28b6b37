"""The paper's Fig. 10: validation rectangle-metric accuracy and training and validation loss per epoch, read
from each model's card (the training log `graspfill grasp train` wrote) or from a training run's `log.csv`.

    .venv/bin/python scripts/plot_training_curves.py models/explosive-simam-grcnn models/explosive-grcnn \
        models/explosive-cbam-grcnn --out docs/results/grasp_training_curves.png
    .venv/bin/python scripts/plot_training_curves.py runs/ablation/* --out docs/results/grasp_ablation_curves.png
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from graspfill._runtime import configure


def training_log(folder: Path) -> tuple[str, list[dict[str, float]]]:
    """(label, rows per epoch) of a shipped model folder (card.json) or a training run folder (log.csv)."""
    card_path, log_path = folder / "card.json", folder / "log.csv"
    if card_path.is_file():
        card = json.loads(card_path.read_text(encoding="utf-8"))
        log = (card.get("training") or {}).get("log") or []
        if not log:
            raise SystemExit(f"{card_path} has no training log")
        return str(card.get("arch", folder.name)), log
    if log_path.is_file():
        with log_path.open(newline="", encoding="utf-8") as f:
            rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
        if not rows:
            raise SystemExit(f"{log_path} has no epoch logged")
        return folder.name, rows
    raise SystemExit(f"{folder} has neither card.json (a shipped model) nor log.csv (a training run)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", type=Path, help="model folders with card.json or run folders with log.csv")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    args = parser.parse_args(argv)
    configure()  # MPLCONFIGDIR and the Agg backend before matplotlib loads
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.6))
    acc, loss = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for folder in args.models:
        name, log = training_log(folder)
        epochs = [row["epoch"] for row in log]
        (line,) = acc.plot(epochs, [row["iou_accuracy"] for row in log], marker="o", label=name)
        loss.plot(epochs, [row["val_loss"] for row in log], marker="o", color=line.get_color(), label=f"{name} val")
        loss.plot(epochs, [row["train_loss"] for row in log], ls="--", color=line.get_color(), label=f"{name} train")
    acc.set(xlabel="epoch", ylabel="validation rectangle-metric accuracy", ylim=(0, 1))
    loss.set(xlabel="epoch", ylabel="loss", yscale="log")
    acc.legend(fontsize=8)
    loss.legend(fontsize=7, ncol=2)
    acc.grid(alpha=0.3)
    loss.grid(alpha=0.3)
    fig.suptitle("Grasp networks on the synthetic explosive set (same data and budget)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100, bbox_inches="tight")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
