"""`graspfill data ...`: synthetic dataset generators."""

from __future__ import annotations

from pathlib import Path

import typer

from graspfill.cli.common import console, emit_json, finite

app = typer.Typer(
    help="Generate synthetic datasets in the simulated cell (grasps: Jacquard format; holes: YOLO).",
    no_args_is_help=True,
)

SCENARIO_HELP = "Scenario YAML file (scenarios/field.yaml or scenarios/lab.yaml)."
WORKERS_HELP = "Worker processes (each renders whole groups of images; the output does not depend on it)."


def _report(summary: dict[str, object], json_out: bool) -> None:
    if json_out:
        emit_json(summary)
    else:
        console.print(
            f"wrote {summary['images']} images to {summary['out']} in {summary['seconds']} s "
            f"({summary['images_per_second']} images/s, {summary['workers']} worker(s))"
        )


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
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
) -> None:
    """A grasp dataset in the Jacquard format, seen from above the platform (see docs/sim.md)."""
    from graspfill.config import load_scenario
    from graspfill.synth.grasps import generate

    _report(generate(load_scenario(scenario), out, count, seed=seed, size=size, workers=workers), json_out)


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
    )
    _report(summary, json_out)
