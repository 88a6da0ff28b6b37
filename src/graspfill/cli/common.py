"""Helpers shared by the CLI modules: printing results and JSON."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console

from graspfill.jsonsafe import to_json

console = Console(stderr=True)
"""Progress and human-readable messages go to stderr, so stdout carries only results (JSON)."""


def emit_json(obj: Any, out: Path | None = None) -> None:
    """Print JSON on stdout and, when `out` is given, write it there too."""
    text = to_json(obj)
    print(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n", encoding="utf-8")
