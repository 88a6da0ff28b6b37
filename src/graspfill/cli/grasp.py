"""`graspfill grasp ...`: the grasp network (info, train, eval, predict)."""

from __future__ import annotations

import typer

app = typer.Typer(help="Grasp detection with the SimAM-GRCNN family: info, train, eval, predict.", no_args_is_help=True)
