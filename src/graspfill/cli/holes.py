"""`graspfill holes ...`: the YOLOv8 blast-hole detector (train, eval, detect)."""

from __future__ import annotations

import typer

app = typer.Typer(help="Blast-hole detection with YOLOv8: train, eval, detect.", no_args_is_help=True)
