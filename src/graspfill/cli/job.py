"""`graspfill calibrate | run | campaign`: the whole job in the simulated cell (or on hardware)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this module's top-level commands to the root app."""
