"""Running a campaign: the trials to run or resume, on an executor, then the summary."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspfill.campaign.files import (
    RUN_FILE,
    SUMMARY_FILE,
    Record,
    RunFn,
    campaign_inputs,
    read_record,
    trial_dir,
    trial_key,
    write_json_atomic,
)
from graspfill.campaign.grid import load_grid, write_cells
from graspfill.campaign.progress import Progress
from graspfill.campaign.summary import summarize
from graspfill.campaign.trial import commit_file, error_record, trial_task
from graspfill.errors import ConfigError, InputError
from graspfill.executors import Executor, Finished, Task, make_executor


@dataclass(frozen=True)
class TrialSpec:
    """Trial `index` runs `scenario_path` with `seed`; `tags` go into its record (a grid cell's name and levels)."""

    index: int
    scenario_path: str
    seed: int
    tags: dict[str, Any] = field(default_factory=dict)


def _check_resumable(record: Record, index: int, seed: int, scenario_path: str, key: str) -> None:
    """Refuse to mix trials of a different campaign into this one (same folder, other seed, scenario, models,
    calibration or remote: another trial key)."""
    got_seed = record.get("seed")
    if got_seed is not None and got_seed != seed:
        raise ConfigError(
            f"trial {index:04d} was run with seed {got_seed}, this campaign wants {seed} there: "
            "use the same --seed to resume, or a new --out folder"
        )
    got_path = record.get("scenario_path")
    if got_path is not None and Path(str(got_path)).name != Path(scenario_path).name:
        raise ConfigError(
            f"trial {index:04d} was run on scenario {got_path}, this campaign is {scenario_path}: "
            "use a new --out folder"
        )
    if record.get("trial_key") != key:
        raise ConfigError(
            f"trial {index:04d} was run with other inputs than this campaign's (the scenario's content, the models "
            "or their weights, the calibration or the remote service differ, or it records none): resuming would "
            "mix results; use a new --out folder"
        )


def run_campaign(
    scenario_path: str | Path,
    trials: int,
    seed: int,
    workers: int,
    out_dir: str | Path,
    run_fn: RunFn,
    run_kwargs: dict[str, Any] | None = None,
    *,
    retry_errors: bool = False,
    progress: bool = True,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Run (or resume) `trials` runs with seeds seed..seed+trials-1; write every run.json and summary.json.

    `workers` >= 1 runs trials in that many spawned processes (each with cores // workers torch threads, and a
    crash in native code costs only that trial); `workers == 0` runs them in this process, for debugging;
    `executor` (e.g. `graspfill.executors.make_executor(0, ray="auto")`) runs them elsewhere instead.
    Trials with a valid run.json are skipped; error records are kept unless `retry_errors`. Returns the summary.
    KeyboardInterrupt stops the campaign after writing what finished; running it again resumes.
    """
    if trials < 1:
        raise InputError(f"--trials must be at least 1, got {trials}")
    if not Path(scenario_path).is_file():
        raise ConfigError(f"scenario file not found: {scenario_path}")
    plan = [TrialSpec(i, str(scenario_path), seed + i) for i in range(trials)]
    about = {"scenario_path": str(scenario_path), "seed": seed, "trials": trials}
    return run_plan(
        plan,
        out_dir,
        run_fn,
        run_kwargs,
        about,
        workers=workers,
        executor=executor,
        retry_errors=retry_errors,
        progress=progress,
    )


def run_grid_campaign(
    grid_path: str | Path,
    seed: int,
    workers: int,
    out_dir: str | Path,
    run_fn: RunFn,
    run_kwargs: dict[str, Any] | None = None,
    *,
    trials_per_cell: int | None = None,
    retry_errors: bool = False,
    progress: bool = True,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Run (or resume) every cell of the grid file `grid_path` (see `graspfill.campaign.grid`), `trials_per_cell`
    trials each (default: the grid's). Replicate k of every cell uses seed seed + k, so the cells differ only in
    their overrides, not in the draws of everything else; trial c * trials_per_cell + k is replicate k of cell c.
    The cells' scenarios are written to out_dir/grid/; the summary's `grid` rows give each cell's rates."""
    spec, cells = load_grid(grid_path)
    per_cell = trials_per_cell or spec.trials_per_cell
    if per_cell < 1:
        raise InputError(f"--trials (per grid cell) must be at least 1, got {per_cell}")
    paths = write_cells(cells, Path(out_dir))
    plan = [
        TrialSpec(c.index * per_cell + k, str(path), seed + k, {"grid_cell": c.name, "grid_levels": c.levels})
        for c, path in zip(cells, paths, strict=True)
        for k in range(per_cell)
    ]
    about = {
        "grid": str(grid_path),
        "scenario_path": str(Path(grid_path).parent / spec.base),
        "seed": seed,
        "trials": len(plan),
        "cells": len(cells),
        "trials_per_cell": per_cell,
        "axes": {axis: list(levels) for axis, levels in spec.axes.items()},
    }
    return run_plan(
        plan,
        out_dir,
        run_fn,
        run_kwargs,
        about,
        workers=workers,
        executor=executor,
        retry_errors=retry_errors,
        progress=progress,
    )


def run_plan(
    plan: list[TrialSpec],
    out_dir: str | Path,
    run_fn: RunFn,
    run_kwargs: dict[str, Any] | None,
    about: dict[str, Any],
    *,
    workers: int = 1,
    executor: Executor | None = None,
    retry_errors: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the trials of `plan` under `out_dir` and write summary.json (with `about` in its
    `campaign` entry); see `run_campaign`."""
    if workers < 0:
        raise InputError(f"--workers must be 0 (in this process) or more, got {workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    kwargs = dict(run_kwargs or {})
    paths = sorted({t.scenario_path for t in plan})
    inputs = {p: campaign_inputs(p, kwargs) for p in paths}
    texts = {p: Path(p).read_text(encoding="utf-8") for p in paths}
    keys = {t.index: trial_key(inputs[t.scenario_path], t.seed) for t in plan}

    records: dict[int, Record] = {}
    todo: list[TrialSpec] = []
    for t in plan:
        record = read_record(trial_dir(out, t.index) / RUN_FILE)
        if record is not None:
            _check_resumable(record, t.index, t.seed, t.scenario_path, keys[t.index])
        if record is None or (retry_errors and "error" in record):
            todo.append(t)
        else:
            records[t.index] = record

    tasks = [
        Task(
            t.index,
            trial_task,
            (run_fn, t.index, t.scenario_path, texts[t.scenario_path], t.seed, kwargs, keys[t.index], t.tags),
            commit=(commit_file(t.index),),
        )
        for t in todo
    ]
    by_index = {t.index: t for t in todo}
    executor = executor or make_executor(workers)
    described = executor.describe()
    with Progress(len(plan), len(records), enabled=progress) as bar:
        for record in records.values():
            bar.tally(record, advance=False)
        if tasks:
            with executor as running, contextlib.closing(running.run(tasks, out)) as outcomes:
                described = running.describe()  # (a cluster's size is known once connected)
                for outcome in outcomes:
                    t = by_index[outcome.key]
                    if isinstance(outcome, Finished):
                        record = outcome.value
                    else:  # the task could not report (its worker died on every try): say so in its record
                        record = error_record(
                            t.index, t.seed, t.scenario_path, outcome.error, outcome.traceback, keys[t.index]
                        )
                        record.update(t.tags)
                    # The driver writes every record (the commit file: see Task), last of the trial's files.
                    write_json_atomic(trial_dir(out, t.index) / RUN_FILE, record)
                    records[t.index] = record
                    bar.tally(record)

    ordered = [records[i] for i in sorted(records)]
    summary = summarize(ordered)
    summary["campaign"] = {
        **about,
        "workers": workers,
        "executor": described,
        "resumed_trials": len(plan) - len(todo),
        "run_kwargs": {k: str(v) for k, v in kwargs.items()},
        "inputs": inputs[paths[0]] if len(paths) == 1 else inputs,
    }
    write_json_atomic(out / SUMMARY_FILE, summary)
    return summary
