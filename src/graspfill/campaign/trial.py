"""One trial of a campaign, as an executor task: run it, write its record, turn any exception into an error
record. The scenario travels as text too, so a worker without the driver's files (a Ray node) can run it."""

from __future__ import annotations

import shutil
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from graspfill.campaign.files import RUN_FILE, TRIALS_DIR, Record, RunFn, is_valid_record, trial_dir, write_json_atomic
from graspfill.errors import InputError


def error_record(
    index: int,
    seed: int,
    scenario_path: str,
    error: BaseException | str,
    tb: str | None = None,
    trial_key: str | None = None,
) -> Record:
    """The record of a trial that raised `error` (an exception, or its "Type: message" text)."""
    if isinstance(error, BaseException):
        message = f"{type(error).__name__}: {error}"
        tb = tb if tb is not None else "".join(traceback.format_exception(error))
    else:
        message = error
    return {
        "trial": index,
        "seed": seed,
        "trial_key": trial_key,
        "scenario_path": scenario_path,
        "error": message,
        "traceback": tb or "",
        "cartridges": [],
    }


def run_trial(
    run_fn: RunFn,
    index: int,
    scenario_path: str,
    seed: int,
    out_dir: str,
    run_kwargs: dict[str, Any],
    trial_key: str | None = None,
    tags: dict[str, Any] | None = None,
) -> Record:
    """Run one trial and write its record (with its `trial_key` and `tags`, e.g. its grid cell); an exception
    becomes an error record instead of escaping."""
    folder = trial_dir(Path(out_dir), index)
    folder.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    try:
        record = run_fn(scenario_path=scenario_path, seed=seed, out_dir=folder, **run_kwargs)
        if not isinstance(record, dict):
            raise InputError(f"the run function returned {type(record).__name__}, expected the run.json dict")
        record = dict(record)
        record.setdefault("scenario_path", scenario_path)
        record.setdefault("seed", seed)
        record.setdefault("wall_s", time.perf_counter() - started)
        record.setdefault("cartridges", [])
        record["trial"] = index
        record["trial_key"] = trial_key
        if not is_valid_record(record):
            raise InputError("the run record's 'cartridges' is not a list of dicts")
    except Exception as exc:  # one failed trial must not stop the campaign: record why and go on
        record = error_record(index, seed, scenario_path, exc, trial_key=trial_key)
        record["wall_s"] = time.perf_counter() - started
    record.update(tags or {})
    write_json_atomic(folder / RUN_FILE, record)
    return record


def trial_task(
    root: str,
    run_fn: RunFn,
    index: int,
    scenario_path: str,
    scenario_text: str,
    seed: int,
    run_kwargs: dict[str, Any],
    trial_key: str,
    tags: dict[str, Any],
) -> Record:
    """The executor task of trial `index` under the campaign folder `root`. Where `scenario_path` does not hold
    `scenario_text` (another machine), the text is run from a temporary file of the same name; the record names
    the driver's path either way."""
    path = Path(scenario_path)
    local = None
    try:
        if not (path.is_file() and path.read_text(encoding="utf-8") == scenario_text):
            local = Path(tempfile.mkdtemp(prefix="graspfill-scenario-"))
            (local / path.name).write_text(scenario_text, encoding="utf-8")
        run_path = str(local / path.name) if local else scenario_path
        record = run_trial(run_fn, index, run_path, seed, root, run_kwargs, trial_key, tags)
        if local is not None:
            record["scenario_path"] = scenario_path
            write_json_atomic(trial_dir(Path(root), index) / RUN_FILE, record)
        return record
    finally:
        if local is not None:
            shutil.rmtree(local, ignore_errors=True)


def commit_file(index: int) -> str:
    """The file (relative to the campaign folder) whose presence marks trial `index` finished."""
    return f"{TRIALS_DIR}/{index:04d}/{RUN_FILE}"
