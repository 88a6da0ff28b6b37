"""`graspfill sim ...`: the simulated charging cell."""

from __future__ import annotations

import typer

app = typer.Typer(help="The simulated charging cell (MuJoCo): view a scenario.", no_args_is_help=True)
