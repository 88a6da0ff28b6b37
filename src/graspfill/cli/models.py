"""`graspfill models`: list the shipped models and their metrics."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from graspfill.cli.common import console, emit_json
from graspfill.errors import ModelError

DEFAULT_MODELS_DIR = Path(__file__).resolve().parents[3] / "models"
"""models/ of the source checkout (the package is installed in editable mode by scripts/setup.sh)."""


def register(app: typer.Typer) -> None:
    app.command("models")(list_models)


def read_cards(models_dir: Path) -> list[dict]:
    """Every `models/<name>/card.json`, with the folder name added as `name`."""
    if not models_dir.is_dir():
        raise ModelError(f"{models_dir}: no models folder (pass --dir)")
    cards = []
    for card_path in sorted(models_dir.glob("*/card.json")):
        try:
            card = json.loads(card_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ModelError(f"{card_path}: unreadable model card ({exc})") from None
        card.setdefault("name", card_path.parent.name)
        cards.append(card)
    return cards


def list_models(
    models_dir: Path = typer.Option(DEFAULT_MODELS_DIR, "--dir", help="Folder holding one sub-folder per model."),
    json_out: bool = typer.Option(False, "--json", help="Print the model cards as JSON."),
) -> None:
    """List the shipped models (models/<name>/card.json): task, architecture, held-out metrics."""
    cards = read_cards(models_dir)
    if json_out:
        emit_json(cards)
        return
    from rich.table import Table

    table = Table(title=f"models in {models_dir}")
    for column in ("name", "task", "arch", "held-out metrics"):
        table.add_column(column)
    for card in cards:
        metrics = card.get("metrics", {})
        scalars = {k: v for k, v in metrics.items() if isinstance(v, int | float) and not isinstance(v, bool)}
        shown = ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in scalars.items())
        table.add_row(card["name"], str(card.get("task", "")), str(card.get("arch", "")), shown or "-")
    console.print(table)
    if not cards:
        console.print("no models found")
