"""`graspfill serve | export`: the inference service and model export for edge boards."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this module's top-level commands to the root app."""
