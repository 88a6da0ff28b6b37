"""The Typer application and the entry point that turns project errors into one line and an exit code."""

from __future__ import annotations

import sys

import typer
from rich.markup import escape

from graspfill import __version__
from graspfill._runtime import configure
from graspfill.cli import campaign, data, doctor, grasp, gripper, holes, job, log, models, service, sim
from graspfill.cli.common import console, optional_values
from graspfill.errors import GraspfillError

app = typer.Typer(
    name="graspfill",
    help="Vision-guided grasping and blast-hole charging of explosive cartridges (simulated cell by default).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

# Groups appear once they have commands, so `--help` never lists an empty group.
for _name, _module in (
    ("grasp", grasp),
    ("holes", holes),
    ("sim", sim),
    ("data", data),
    ("gripper", gripper),
    ("log", log),
):
    if _module.app.registered_commands or _module.app.registered_groups:
        app.add_typer(_module.app, name=_name)

for _module in (job, campaign, models, service, doctor):
    _module.register(app)


def _version(value: bool) -> None:
    if value:
        print(f"graspfill {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """graspfill: YOLOv8 blast-hole detection + SimAM-GRCNN grasp detection + a task controller for a UR3."""


def run() -> None:
    """Console entry point: project errors become `error: ...` on stderr and a non-zero exit, never a traceback."""
    configure()
    try:
        app(args=optional_values(sys.argv[1:]), prog_name="graspfill")
    except GraspfillError as exc:
        # escape(): messages such as "pip install 'graspfill[hardware]'" must not be read as rich markup
        console.print(f"[bold red]error:[/] {type(exc).__name__}: {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        console.print("[yellow]interrupted[/]")
        sys.exit(130)


if __name__ == "__main__":
    run()
