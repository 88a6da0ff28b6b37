"""Running a campaign: the trials to run or resume, then the summary."""

from __future__ import annotations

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
from graspfill.campaign.pool import run_in_pool, run_trial
from graspfill.campaign.progress import Progress
from graspfill.campaign.summary import summarize
from graspfill.errors import ConfigError, InputError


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
) -> dict[str, Any]:
    """Run (or resume) `trials` runs with seeds seed..seed+trials-1; write every run.json and summary.json.

    `workers` >= 1 runs trials in that many spawned processes (each with cores // workers torch threads, and a
    crash in native code costs only that trial); `workers == 0` runs them in this process, for debugging.
    Trials with a valid run.json are skipped; error records are kept unless `retry_errors`. Returns the summary.
    KeyboardInterrupt stops the campaign after writing what finished; running it again resumes.
    """
    if trials < 1:
        raise InputError(f"--trials must be at least 1, got {trials}")
    if workers < 0:
        raise InputError(f"--workers must be 0 (in this process) or more, got {workers}")
    if not Path(scenario_path).is_file():
        raise ConfigError(f"scenario file not found: {scenario_path}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scenario = str(scenario_path)
    kwargs = dict(run_kwargs or {})
    inputs = campaign_inputs(scenario_path, kwargs)
    keys = {i: trial_key(inputs, seed + i) for i in range(trials)}

    records: dict[int, Record] = {}
    todo: list[int] = []
    for i in range(trials):
        record = read_record(trial_dir(out, i) / RUN_FILE)
        if record is not None:
            _check_resumable(record, i, seed + i, scenario, keys[i])
        if record is None or (retry_errors and "error" in record):
            todo.append(i)
        else:
            records[i] = record

    with Progress(trials, len(records), enabled=progress) as bar:
        for record in records.values():
            bar.tally(record, advance=False)
        if workers == 0:
            for i in todo:
                records[i] = run_trial(run_fn, i, scenario, seed + i, str(out), kwargs, keys[i])
                bar.tally(records[i])
        elif todo:
            run_in_pool(run_fn, todo, scenario, seed, out, kwargs, workers, records, bar, keys)

    ordered = [records[i] for i in sorted(records)]
    summary = summarize(ordered)
    summary["campaign"] = {
        "scenario_path": scenario,
        "seed": seed,
        "trials": trials,
        "workers": workers,
        "resumed_trials": trials - len(todo),
        "run_kwargs": {k: str(v) for k, v in kwargs.items()},
        "inputs": inputs,
    }
    write_json_atomic(out / SUMMARY_FILE, summary)
    return summary
