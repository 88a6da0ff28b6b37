"""`graspfill data ...`: synthetic dataset generators."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from graspfill.cli.common import console, emit_json, finite

if TYPE_CHECKING:
    from graspfill.executors import Executor

app = typer.Typer(
    help="Generate synthetic datasets in the simulated cell (grasps: Jacquard format; holes: YOLO).",
    no_args_is_help=True,
)

SCENARIO_HELP = "Scenario YAML file (scenarios/field.yaml or scenarios/lab.yaml)."
WORKERS_HELP = "Worker processes (each renders whole groups of images; the output does not depend on it)."
RAY_HELP = (
    "Render every group of images as a Ray task (Ray: the cluster extra) on the cluster at ADDRESS (auto, "
    "HOST:6379, ray://HOST:10001), or with no ADDRESS on $RAY_ADDRESS, this machine's cluster or a new local "
    "instance; the files come back here. --workers is then unused."
)
SHARD_MEMORY_MB = 1024
"""What one group of images asks of a Ray node (rendering one built cell)."""


def _report(summary: dict[str, object], json_out: bool) -> None:
    if json_out:
        emit_json(summary)
    else:
        console.print(
            f"wrote {summary['images']} images to {summary['out']} in {summary['seconds']} s "
            f"({summary['images_per_second']} images/s, "
            + ("on Ray)" if summary.get("executor") == "ray" else f"{summary['workers']} worker(s))")
        )


def _executor(workers: int, ray: str | None) -> Executor | None:
    """Ray when asked for, else None: the generator's own choice from --workers."""
    from graspfill.executors import make_executor

    return None if ray is None else make_executor(workers, ray, memory_mb=SHARD_MEMORY_MB)


@app.command("grasp")
def grasp_command(
    scenario: Path = typer.Option(..., "--scenario", help=SCENARIO_HELP),
    count: int = typer.Option(500, "--count", min=1, help="Number of images."),
    seed: int = typer.Option(0, "--seed", help="Seed: the same seed writes the same files."),
    out: Path = typer.Option(..., "--out", help="Output folder (Jacquard layout: ID_RGB.png, ID_grasps.txt, ...)."),
    workers: int = typer.Option(1, "--workers", min=0, help=WORKERS_HELP),
    size: int = typer.Option(
        320, "--size", min=32, max=2048, help="Square image side in pixels (rendered at the camera's fovy)."
    ),
    ray: str | None = typer.Option(None, "--ray", metavar="[ADDRESS]", help=RAY_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
) -> None:
    """A grasp dataset in the Jacquard format, seen from above the platform (see docs/sim.md)."""
    from graspfill.config import load_scenario
    from graspfill.synth.grasps import generate

    spec = load_scenario(scenario)
    executor = _executor(workers, ray)
    _report(generate(spec, out, count, seed=seed, size=size, workers=workers, executor=executor), json_out)


@app.command("holes")
def holes_command(
    scenario: Path = typer.Option(..., "--scenario", help=SCENARIO_HELP),
    count: int = typer.Option(500, "--count", min=1, help="Number of images."),
    seed: int = typer.Option(0, "--seed", help="Seed: the same seed writes the same files."),
    out: Path = typer.Option(..., "--out", help="Output folder (YOLO layout: images/, labels/, data.yaml)."),
    workers: int = typer.Option(1, "--workers", min=0, help=WORKERS_HELP),
    vary_color: bool = typer.Option(
        True, "--vary-color/--no-vary-color", help="Draw the face colour from yellow | reddish-brown | silver-gray."
    ),
    augment_prob: float = typer.Option(
        0.5, "--augment-prob", callback=finite(0.0, 1.0), help="Share of images augmented (rotation, crop, brightness)."
    ),
    ray: str | None = typer.Option(None, "--ray", metavar="[ADDRESS]", help=RAY_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
) -> None:
    """A blast-hole dataset in YOLO format, seen from in front of the face, with per-image conditions."""
    from graspfill.config import load_scenario
    from graspfill.synth.holes import generate

    summary = generate(
        load_scenario(scenario),
        out,
        count,
        seed=seed,
        workers=workers,
        vary_color=vary_color,
        augment_prob=augment_prob,
        executor=_executor(workers, ray),
    )
    _report(summary, json_out)
