"""`graspfill campaign`: repeated randomised runs with a summary and an HTML report."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import typer

from graspfill.cli.common import (
    REMOTE_HELP,
    TLS_CA_HELP,
    TLS_CERT_HELP,
    TLS_KEY_HELP,
    TOKEN_FILE_HELP,
    console,
    emit_json,
    remote_service,
)
from graspfill.errors import ConfigError, GraspfillError, InputError

RAY_HELP = (
    "Run every trial as a Ray task (Ray: the cluster extra): on the cluster at ADDRESS (auto, HOST:6379, "
    "ray://HOST:10001), or with no ADDRESS on $RAY_ADDRESS, this machine's cluster or a new local instance. "
    "--workers is then unused."
)
TRIAL_MEMORY_MB = 2048
"""What one trial asks of a Ray node (a field trial peaks at about 1.3 GB resident: torch, YOLO, MuJoCo)."""


def _load_run_job() -> Any:
    """graspfill.runner.run_job, or a one-line project error when this build does not have it."""
    try:
        from graspfill.runner import run_job
    except ImportError as exc:
        raise ConfigError(f"`campaign` needs graspfill.runner.run_job, not available in this build ({exc})") from exc
    return run_job


def _check_accepts(run_job: Any, kwargs: dict[str, Any]) -> None:
    """Fail before any worker starts when the runner does not take an option the user passed."""
    try:
        signature = inspect.signature(run_job)
    except (TypeError, ValueError):
        return
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values())
    for name in kwargs:
        if not takes_any and name not in signature.parameters:
            raise InputError(f"--{name} is not supported by graspfill.runner.run_job in this build")


def _print_summary(summary: dict[str, Any]) -> None:
    from rich.table import Table

    from graspfill.campaign import BREAKDOWNS, PAPER_REFERENCE

    def pct(v: Any) -> str:
        return "–" if v is None else f"{100 * v:.1f}%"

    def ci(v: Any) -> str:
        return "" if not v else f"[{100 * v[0]:.1f}, {100 * v[1]:.1f}]"

    def sec(v: Any) -> str:
        return "–" if v is None else f"{v:.2f}"

    head = Table(title=f"campaign: {summary['n_trials']} trials, {summary['n_attempts']} cartridges")
    for name in ("", "ours", "Wilson 95% CI", "paper"):
        head.add_column(name, justify="left" if not name else "right")
    head.add_row(
        "grasp success",
        pct(summary["grasp_success_rate"]),
        ci(summary["grasp_success_ci95"]),
        pct(PAPER_REFERENCE["grasp_success_rate"]),
    )
    head.add_row(
        "fill success",
        pct(summary["fill_success_rate"]),
        ci(summary["fill_success_ci95"]),
        pct(PAPER_REFERENCE["fill_success_rate"]),
    )
    head.add_row("mean cycle s", sec(summary["mean_cycle_s"]), "", sec(PAPER_REFERENCE["mean_cycle_s"]))
    head.add_row("median cycle s", sec(summary["median_cycle_s"]), "", "")
    head.add_row("mean compute s", sec(summary["mean_compute_s"]), "", "")
    head.add_row("mean cycle + standing s", sec(summary.get("mean_cycle_with_standing_s")), "", "")
    head.add_row("trials with errors", str(summary["n_errors"]), "", "")
    console.print(head)

    table = Table(title="by condition (form of the paper's Tables 7-9)")
    for name, justify in (("breakdown", "left"), ("value", "left"), ("attempts", "right")):
        table.add_column(name, justify=justify)  # type: ignore[arg-type]
    for name in ("grasp", "fill", "cycle s"):
        table.add_column(name, justify="right")
    for key, (title, _, _) in BREAKDOWNS.items():
        for row in summary["breakdowns"].get(key, []):
            table.add_row(
                title,
                str(row["value"]),
                str(row["attempts"]),
                pct(row["grasp_success_rate"]),
                pct(row["fill_success_rate"]),
                sec(row["mean_cycle_s"]),
            )
    console.print(table)
    for error in summary.get("errors", [])[:5]:
        console.print(
            f"[red]trial {error['trial']} (seed {error['seed']}):[/] {error['error']}", highlight=False, soft_wrap=True
        )


def _print_grid(summary: dict[str, Any]) -> None:
    from rich.table import Table

    def rate(v: Any, interval: Any) -> str:
        return "–" if v is None else f"{100 * v:.0f}% [{100 * interval[0]:.0f}, {100 * interval[1]:.0f}]"

    table = Table(title="by grid cell (Wilson 95% intervals)")
    for name in ("cell", "trials", "errors", "attempts", "grasp", "fill"):
        table.add_column(name, justify="left" if name == "cell" else "right")
    for row in summary["grid"]:
        table.add_row(
            row["cell"],
            str(row["trials"]),
            str(row["errors"]),
            str(row["attempts"]),
            rate(row["grasp_success_rate"], row["grasp_success_ci95"]),
            rate(row["fill_success_rate"], row["fill_success_ci95"]),
        )
    console.print(table)


def campaign(
    scenario: Path | None = typer.Option(
        None, "--scenario", help="Scenario YAML file (default scenarios/field.yaml; not with --grid)."
    ),
    grid: Path | None = typer.Option(
        None, "--grid", help="Scenario grid YAML (see scenarios/grid.yaml): every cell's trials, rates per cell."
    ),
    trials: int | None = typer.Option(
        None,
        "--trials",
        min=1,
        max=100_000,
        help="Randomised runs (default 10); with --grid: per cell (default: the grid's).",
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of trial 0; trial i uses seed + i."),
    workers: int = typer.Option(1, "--workers", min=0, max=256, help="Worker processes (0: run in this process)."),
    out: Path = typer.Option(Path("runs/campaign"), "--out", help="Campaign folder (resumed if it has trials)."),
    calib: Path | None = typer.Option(None, "--calib", help="Hand-eye calibration YAML passed to every run."),
    remote: str | None = typer.Option(None, "--remote", help=REMOTE_HELP),
    token_file: Path | None = typer.Option(None, "--token-file", help=TOKEN_FILE_HELP),
    tls_ca: Path | None = typer.Option(None, "--tls-ca", help=TLS_CA_HELP),
    tls_cert: Path | None = typer.Option(None, "--tls-cert", help=TLS_CERT_HELP),
    tls_key: Path | None = typer.Option(None, "--tls-key", help=TLS_KEY_HELP),
    grasp_model: Path | None = typer.Option(None, "--grasp-model", help="Grasp model folder or checkpoint."),
    hole_model: Path | None = typer.Option(None, "--hole-model", help="Hole detector model folder or .pt."),
    retry_errors: bool = typer.Option(False, "--retry-errors", help="On resume, run again trials that raised."),
    backend: str = typer.Option(
        "sim", "--backend", help="sim (the cell's own devices) or hil (the hardware backends on the same cells)."
    ),
    max_cycles: int | None = typer.Option(None, "--max-cycles", min=1, help="Stop every run after this many cycles."),
    calib_views: int | None = typer.Option(
        None, "--calib-views", min=3, max=100, help="Views of every run's hand-eye calibration (run's default: 15)."
    ),
    ray: str | None = typer.Option(None, "--ray", metavar="[ADDRESS]", help=RAY_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
) -> None:
    """Repeat `graspfill run` over seeds; write trials/NNNN/run.json, summary.json and report.html (resumable)."""
    from graspfill.campaign import load_grid, load_records, run_campaign, run_grid_campaign
    from graspfill.config import load_scenario
    from graspfill.executors import make_executor
    from graspfill.report import write_report

    if grid is not None and scenario is not None:
        raise InputError("--grid names its base scenario: leave out --scenario")
    scenario = scenario or Path("scenarios/field.yaml")
    if grid is not None:
        load_grid(grid)  # a bad grid or cell fails here in one line, not in every worker
    else:
        load_scenario(scenario)  # a bad scenario fails here in one line, not in every worker
    if calib is not None and not calib.is_file():
        raise ConfigError(f"calibration file not found: {calib}")
    if remote is not None and (remote.count(":") != 1 or not remote.rsplit(":", 1)[1].isdigit()):
        raise InputError(f"--remote must be HOST:PORT, got {remote!r}")
    service = remote_service(remote, token_file, tls_ca, tls_cert, tls_key)
    if backend not in ("sim", "hil"):
        raise ConfigError(f"--backend must be sim or hil, got {backend!r}")
    run_kwargs: dict[str, Any] = {}
    if backend != "sim":
        run_kwargs["backend"] = backend
    if calib is not None:
        run_kwargs["calib"] = calib
    if service is not None:
        run_kwargs["remote"] = service  # paths only: each worker reads the token file itself
    for name, value in (("max_cycles", max_cycles), ("calib_views", calib_views)):
        if value is not None:
            run_kwargs[name] = value
    for name, model in (("grasp_model", grasp_model), ("hole_model", hole_model)):
        if model is not None:
            if not model.exists():
                raise ConfigError(f"--{name.replace('_', '-')}: {model} does not exist")
            run_kwargs[name] = model
    run_job = _load_run_job()
    _check_accepts(run_job, run_kwargs)

    executor = make_executor(workers, ray, memory_mb=TRIAL_MEMORY_MB)
    options: dict[str, Any] = {"retry_errors": retry_errors, "progress": True, "executor": executor}
    if grid is not None:
        summary = run_grid_campaign(grid, seed, workers, out, run_job, run_kwargs, trials_per_cell=trials, **options)
    else:
        summary = run_campaign(scenario, trials or 10, seed, workers, out, run_job, run_kwargs, **options)
    total = summary["campaign"]["trials"]
    records = [r for r in load_records(out) if isinstance(r.get("trial"), int) and r["trial"] < total]
    report = write_report(summary, records, out)
    _print_summary(summary)
    if summary["grid"]:
        _print_grid(summary)
    console.print(f"wrote {out / 'summary.json'} and {report}", highlight=False)
    if as_json:
        emit_json(summary)
    if summary["n_errors"] == summary["n_trials"]:  # nothing measured: say so through the exit code too
        raise GraspfillError(f"all {summary['n_trials']} trials failed; first: {summary['errors'][0]['error']}")


def register(app: typer.Typer) -> None:
    """Add this module's top-level commands to the root app."""
    app.command("campaign")(campaign)
