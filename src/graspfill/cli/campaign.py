"""`graspfill campaign`: repeated randomised runs with a summary and an HTML report."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this module's top-level commands to the root app."""
