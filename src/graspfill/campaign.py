"""Evaluation campaigns: repeat one grasp-and-fill run over many seeds, resumably, and summarise the outcomes.

Trial `i` runs `run_fn(scenario_path=..., seed=seed + i, out_dir=out_dir/"trials"/f"{i:04d}", **run_kwargs)` and its
record (the run's `run.json` contents) is written atomically to that folder as soon as the trial ends, so a campaign
that is interrupted resumes where it stopped: trials with a valid `run.json` are not run again. A trial that raises is
recorded as an error (type, message, traceback) and the campaign goes on.

`summarize` turns the records into the numbers of the paper's Tables 7-9: success rates over all cartridge attempts,
with Wilson 95% intervals, and breakdowns by cartridge colour and size, hole size, face colour, inclination and
lighting. The definitions are in docs/campaign.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import multiprocessing
import os
import queue
import signal
import statistics
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from graspfill._runtime import cpu_threads
from graspfill.errors import ConfigError, InputError
from graspfill.jsonsafe import to_json
from graspfill.rates import count, is_attempt, wilson_interval

RunFn = Callable[..., dict[str, Any]]
Record = dict[str, Any]

RUN_FILE = "run.json"
SUMMARY_FILE = "summary.json"
TRIALS_DIR = "trials"

# Paper (Tables 7-9 and the result analysis): reference values shown beside ours, never mixed with them.
PAPER_REFERENCE: dict[str, float] = {"grasp_success_rate": 0.871, "fill_success_rate": 0.792, "mean_cycle_s": 119.67}
# The project's targets for 100 randomised cycles per scenario (issue 6), as benchmarks, not pass/fail tests.
PROJECT_TARGETS: dict[str, float] = {
    "grasp_success_rate": 0.98,
    "fill_success_rate": 0.95,
    "mean_cycle_s": 20.0,
    "mean_compute_s": 0.3,
}
# The judge's criteria (paper): grasp within ±5 mm of the gripper axis; fill within ±2 mm of depth, ±5 mm of centre.
GRASP_OFFSET_LIMIT_MM = 5.0
FILL_DEPTH_LIMIT_MM = 2.0
FILL_CENTRE_LIMIT_MM = 5.0

INCLINATION_BINS = ("0-15", "15-30", "30-45", ">45")  # [0, 15), [15, 30), [30, 45], above
LIGHTING_BINS = ("<90", "90-120", ">120")  # below 90, [90, 120] (the paper's best range), above 120
UNKNOWN = "unknown"


# ----------------------------------------------------------------------------------------------------------- files
def trial_dir(out_dir: Path, index: int) -> Path:
    """The folder of trial `index`: out_dir/trials/NNNN."""
    return Path(out_dir) / TRIALS_DIR / f"{index:04d}"


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to a temp file beside `path` and rename it over `path`, so readers never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(to_json(obj) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def is_valid_record(record: Any) -> bool:
    """A finished trial: a dict with either an `error` message or a `cartridges` list of dicts."""
    if not isinstance(record, dict):
        return False
    if isinstance(record.get("error"), str):
        return True
    cartridges = record.get("cartridges")
    return isinstance(cartridges, list) and all(isinstance(c, dict) for c in cartridges)


def read_record(path: Path) -> Record | None:
    """The record in `path`, or None when it is missing, unreadable or not a finished trial (it is then redone)."""
    try:
        record = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return record if is_valid_record(record) else None


def load_records(out_dir: Path) -> list[Record]:
    """Every finished trial record under out_dir/trials, in trial order (corrupt or missing ones left out)."""
    root = Path(out_dir) / TRIALS_DIR
    if not root.is_dir():
        return []
    records = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and p.name.isdigit()):
        record = read_record(folder / RUN_FILE)
        if record is not None:
            records.append(record)
    return records


# ----------------------------------------------------------------------------------------------------------- trials
def _worker_init(threads: int, pids: Any) -> None:
    """Runs in each fresh worker before any task is unpickled, so torch/OpenMP read these when first imported;
    the worker's pid goes to `pids` (a queue) so that an interrupted campaign can end its workers."""
    os.environ["GRASPFILL_THREADS"] = str(threads)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    pids.put(os.getpid())


def _error_record(
    index: int, seed: int, scenario_path: str, exc: BaseException, tb: str | None = None, trial_key: str | None = None
) -> Record:
    return {
        "trial": index,
        "seed": seed,
        "trial_key": trial_key,
        "scenario_path": scenario_path,
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": tb if tb is not None else "".join(traceback.format_exception(exc)),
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
) -> Record:
    """Run one trial and write its record (with its `trial_key`); an exception becomes an error record instead of
    escaping."""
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
        record = _error_record(index, seed, scenario_path, exc, trial_key=trial_key)
        record["wall_s"] = time.perf_counter() - started
    write_json_atomic(folder / RUN_FILE, record)
    return record


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fingerprint(value: Any) -> Any:
    """What decides a run in one run_kwargs value: a file or folder by the SHA-256 of its contents (a model folder:
    every file in it), a remote service by its address, CA and the models it reports, anything else as text."""
    if isinstance(value, Path):
        if value.is_file():
            return {"file": value.name, "sha256": _file_digest(value)}
        if value.is_dir():
            files = sorted(p for p in value.rglob("*") if p.is_file())
            return {"folder": value.name, "files": {str(p.relative_to(value)): _file_digest(p) for p in files}}
        return {"missing": str(value)}
    if hasattr(value, "fingerprint"):  # graspfill.service.client.Remote (not imported: no grpc needed here)
        return {**value.fingerprint(), "models": value.model_checksums()}
    return str(value)


def campaign_inputs(scenario_path: str | Path, run_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Everything but the seed that determines a trial: the scenario file's content, the run options (calibration,
    models, remote) by content, and, run in process, the models the scenario charges with by default."""
    inputs: dict[str, Any] = {"scenario_sha256": _file_digest(Path(scenario_path))}
    inputs["run_kwargs"] = {k: _fingerprint(v) for k, v in sorted(run_kwargs.items())}
    if "remote" not in run_kwargs:
        from graspfill.config import load_scenario
        from graspfill.wiring import scenario_models

        grasp, holes = scenario_models(
            load_scenario(scenario_path), run_kwargs.get("grasp_model"), run_kwargs.get("hole_model")
        )
        inputs["models"] = {"grasp": _fingerprint(Path(grasp)), "holes": _fingerprint(Path(holes))}
    return inputs


def trial_key(inputs: dict[str, Any], seed: int) -> str:
    """SHA-256 of a trial's inputs and seed: two trials with the same key ran the same experiment."""
    return hashlib.sha256(json.dumps({"inputs": inputs, "seed": seed}, sort_keys=True).encode()).hexdigest()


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

    with _Progress(trials, len(records), enabled=progress) as bar:
        for record in records.values():
            bar.tally(record, advance=False)
        if workers == 0:
            for i in todo:
                records[i] = run_trial(run_fn, i, scenario, seed + i, str(out), kwargs, keys[i])
                bar.tally(records[i])
        elif todo:
            _run_in_pool(run_fn, todo, scenario, seed, out, kwargs, workers, records, bar, keys)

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


def _run_in_pool(
    run_fn: RunFn,
    todo: list[int],
    scenario: str,
    seed: int,
    out: Path,
    kwargs: dict[str, Any],
    workers: int,
    records: dict[int, Record],
    bar: _Progress,
    keys: dict[int, str],
) -> None:
    """Run `todo` in spawned workers; a dead worker breaks the pool, so rebuild it and retry its trials once."""
    threads = max(1, cpu_threads() // workers)
    context = multiprocessing.get_context("spawn")  # fork would copy MuJoCo/EGL and torch thread state
    crashes: Counter[int] = Counter()
    pending = list(todo)
    while pending:
        broken: list[int] = []
        pids = context.Queue()  # this pool's workers (a rebuilt pool's dead ones are not killed by pid later)
        pool = ProcessPoolExecutor(
            max_workers=min(workers, len(pending)),
            mp_context=context,
            initializer=_worker_init,
            initargs=(threads, pids),
        )
        try:
            futures: dict[Future[Record], int] = {
                pool.submit(run_trial, run_fn, i, scenario, seed + i, str(out), kwargs, keys[i]): i for i in pending
            }
            not_done = set(futures)
            while not_done:
                done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                for future in done:
                    i = futures[future]
                    try:
                        records[i] = future.result()
                    except BrokenProcessPool:
                        broken.append(i)
                        continue
                    except Exception as exc:  # e.g. the record could not be pickled back
                        records[i] = _error_record(i, seed + i, scenario, exc, trial_key=keys[i])
                        write_json_atomic(trial_dir(out, i) / RUN_FILE, records[i])
                    bar.tally(records[i])
        except BaseException:  # Ctrl-C (or a bug here): stop now; finished trials are already on disk
            pool.shutdown(wait=False, cancel_futures=True)
            _terminate_workers(pids)
            raise
        pool.shutdown(wait=True)
        pending = []
        for i in sorted(broken):
            crashes[i] += 1
            if crashes[i] >= 2:  # died twice (the second time maybe beside fewer others): it is this trial
                exc = RuntimeError("the worker process died while running this trial (a crash in native code?)")
                records[i] = _error_record(i, seed + i, scenario, exc, tb="", trial_key=keys[i])
                write_json_atomic(trial_dir(out, i) / RUN_FILE, records[i])
                bar.tally(records[i])
            else:
                pending.append(i)


def _terminate_workers(pids: Any) -> None:
    """End the pool's worker processes, named by the pids they reported (queued trials would otherwise still run
    after an interrupt)."""
    while True:
        try:
            pid = pids.get(timeout=0.2)  # (a queue's items reach the reader through a feeder thread)
        except queue.Empty:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGTERM)


class _Progress:
    """A rich progress bar on stderr with the running grasp and fill rates; silent when disabled."""

    def __init__(self, total: int, completed: int, enabled: bool) -> None:
        self.enabled = enabled
        self.total = total
        self.completed = completed
        self.counts = Counter()
        self._bar: Any = None

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(
                TextColumn("campaign"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.description}"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=False,
            )
            self._bar.start()
            self._task = self._bar.add_task("", total=self.total, completed=self.completed)
        return self

    def tally(self, record: Record, advance: bool = True) -> None:
        if "error" in record:
            self.counts["errors"] += 1
        counted = count(record.get("cartridges") or [])
        self.counts["attempts"] += counted.attempts
        self.counts["grasps"] += counted.grasps
        self.counts["fills"] += counted.fills
        if self._bar is not None:
            n = max(1, self.counts["attempts"])
            text = f"grasp {self.counts['grasps'] / n:.1%} fill {self.counts['fills'] / n:.1%}"
            if self.counts["errors"]:
                text += f" errors {self.counts['errors']}"
            self._bar.update(self._task, advance=1 if advance else 0, description=text)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()


# ----------------------------------------------------------------------------------------------------------- summary
def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def _mean(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.fmean(kept) if kept else None


def _median(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.median(kept) if kept else None


def inclination_bin(tilt_deg: Any) -> str:
    """0-15, 15-30, 30-45 (45 included) or >45 degrees of face inclination, sign ignored."""
    value = _number(tilt_deg)
    if value is None:
        return UNKNOWN
    value = abs(value)
    if value < 15.0:
        return "0-15"
    if value < 30.0:
        return "15-30"
    return "30-45" if value <= 45.0 else ">45"


def lighting_bin(lux: Any) -> str:
    """<90, 90-120 (both ends included: the paper's best range) or >120 lux."""
    value = _number(lux)
    if value is None:
        return UNKNOWN
    if value < 90.0:
        return "<90"
    return "90-120" if value <= 120.0 else ">120"


def _category(value: Any) -> str:
    if value is None:
        return UNKNOWN
    number = _number(value)
    return f"{number:g}" if number is not None else str(value)


def _attempts(records: list[Record]) -> list[tuple[Record, dict[str, Any]]]:
    return [(r, c) for r in records if "error" not in r for c in (r.get("cartridges") or []) if is_attempt(c)]


def _rates(attempts: list[dict[str, Any]]) -> dict[str, Any]:
    counted = count(attempts)
    return {
        "attempts": counted.attempts,
        "grasp_successes": counted.grasps,
        "fill_successes": counted.fills,
        "grasp_success_rate": counted.grasp_rate,
        "fill_success_rate": counted.fill_rate,
        "mean_cycle_s": _mean(_number(c.get("cycle_s")) for c in attempts),
    }


# Breakdown name -> (title, key function of (record, cartridge), fixed row order or None for sorted).
BREAKDOWNS: dict[str, tuple[str, Callable[[Record, dict[str, Any]], str], tuple[str, ...] | None]] = {
    "cartridge_color": ("Cartridge colour", lambda r, c: _category(c.get("color")), None),
    "cartridge_diameter_mm": ("Cartridge diameter (mm)", lambda r, c: _category(c.get("diameter_mm")), None),
    "hole_diameter_mm": ("Hole diameter (mm)", lambda r, c: _category(c.get("hole_diameter_mm")), None),
    "face_color": ("Face colour", lambda r, c: _category((r.get("conditions") or {}).get("face_color")), None),
    "inclination_deg": (
        "Face inclination (deg)",
        lambda r, c: inclination_bin((r.get("conditions") or {}).get("tilt_deg")),
        INCLINATION_BINS,
    ),
    "lighting_lux": (
        "Lighting (lux)",
        lambda r, c: lighting_bin((r.get("conditions") or {}).get("lux")),
        LIGHTING_BINS,
    ),
}


def _sort_key(label: str) -> tuple[int, float, str]:
    number = _number(_try_float(label))
    return (label == UNKNOWN, number if number is not None else math.inf, label)


def _try_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def breakdown(records: list[Record], name: str) -> list[dict[str, Any]]:
    """Rows of one breakdown (see BREAKDOWNS): one per value seen, each with attempts, both rates, mean cycle."""
    _, key, order = BREAKDOWNS[name]
    groups: dict[str, list[dict[str, Any]]] = {}
    for record, cartridge in _attempts(records):
        groups.setdefault(key(record, cartridge), []).append(cartridge)
    if order is not None:
        labels = [v for v in order if v in groups] + sorted(set(groups) - set(order), key=_sort_key)
    else:
        labels = sorted(groups, key=_sort_key)
    return [{"value": label, **_rates(groups[label])} for label in labels]


def summarize(records: list[Record]) -> dict[str, Any]:
    """Campaign numbers over every cartridge attempt of every finished trial (see docs/campaign.md)."""
    attempts = _attempts(records)
    cartridges = [c for _, c in attempts]
    totals = _rates(cartridges)
    grasped = [c for c in cartridges if c.get("grasp_ok")]
    cycles = [_number(c.get("cycle_s")) for c in cartridges]
    computes = [_number(c.get("compute_s")) for c in cartridges]
    calibrations = [r.get("calibration") or {} for r in records if "error" not in r]
    reasons = Counter(str(c["reason"]) for c in cartridges if c.get("reason"))
    # Each attempt not filled, by the controller's failure kind (or the judge's verdict where the controller
    # believed it done).
    kinds = Counter(str(c.get("failure") or "judged_not_filled") for c in cartridges if not c.get("fill_ok"))
    errors = [{"trial": r.get("trial"), "seed": r.get("seed"), "error": r["error"]} for r in records if "error" in r]
    return {
        "n_trials": len(records),
        "n_errors": len(errors),
        "n_attempts": totals["attempts"],
        "n_grasp_successes": totals["grasp_successes"],
        "n_fill_successes": totals["fill_successes"],
        "grasp_success_rate": totals["grasp_success_rate"],
        "fill_success_rate": totals["fill_success_rate"],
        "grasp_success_ci95": wilson_interval(totals["grasp_successes"], totals["attempts"]),
        "fill_success_ci95": wilson_interval(totals["fill_successes"], totals["attempts"]),
        "ci_method": "Wilson score interval, 95%, over cartridge attempts",
        "mean_cycle_s": _mean(cycles),
        "median_cycle_s": _median(cycles),
        "mean_compute_s": _mean(computes),
        "max_compute_s": max((v for v in computes if v is not None), default=None),
        "mean_retries": _mean(_number(c.get("retries")) for c in cartridges),
        "mean_grasp_offset_mm": _mean(_number(c.get("grasp_offset_mm")) for c in grasped),
        "mean_abs_depth_error_mm": _mean(
            abs(v) for v in (_number(c.get("depth_error_mm")) for c in grasped) if v is not None
        ),
        "mean_centre_error_mm": _mean(_number(c.get("centre_error_mm")) for c in grasped),
        "mean_wall_s_per_trial": _mean(_number(r.get("wall_s")) for r in records if "error" not in r),
        "calibration": {
            "mean_translation_error_mm": _mean(_number(c.get("translation_error_mm")) for c in calibrations),
            "mean_rotation_error_deg": _mean(_number(c.get("rotation_error_deg")) for c in calibrations),
        },
        "failure_kinds": dict(kinds.most_common()),
        "failure_reasons": dict(reasons.most_common()),
        "errors": errors,
        "breakdowns": {name: breakdown(records, name) for name in BREAKDOWNS},
        "criteria": {
            "grasp_offset_limit_mm": GRASP_OFFSET_LIMIT_MM,
            "fill_depth_limit_mm": FILL_DEPTH_LIMIT_MM,
            "fill_centre_limit_mm": FILL_CENTRE_LIMIT_MM,
        },
        "paper_reference": dict(PAPER_REFERENCE),
        "project_targets": dict(PROJECT_TARGETS),
    }
