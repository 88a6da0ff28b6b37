"""`graspfill log summary`: what a run log (`run.mcap`) holds, read without a GUI."""

from __future__ import annotations

from pathlib import Path

import typer

from graspfill.cli.common import console, emit_json

app = typer.Typer(help="Run logs (run.mcap, for Foxglove): see what one holds.", no_args_is_help=True)


@app.command("summary")
def summary(
    path: Path = typer.Argument(..., help="A run log: run.mcap in a run's folder."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Channels with their schema and message count, the number of messages and the duration on the robot's clock."""
    from graspfill.runlog.summary import format_summary, summarize

    info = summarize(path)
    if json_out:
        emit_json(info)
    else:
        console.print(format_summary(info), highlight=False, soft_wrap=True)
