"""`graspfill data ...`: synthetic dataset generators."""

from __future__ import annotations

import typer

app = typer.Typer(
    help="Generate synthetic datasets in the simulated cell (grasps: Jacquard format; holes: YOLO).",
    no_args_is_help=True,
)
