"""Running trials: one in process, or many in spawned worker processes that are retried once when one dies."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import signal
import time
import traceback
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from graspfill._runtime import cpu_threads
from graspfill.campaign.files import RUN_FILE, Record, RunFn, is_valid_record, trial_dir, write_json_atomic
from graspfill.campaign.progress import Progress
from graspfill.errors import InputError


def _worker_init(threads: int, pids: Any) -> None:
    """Runs in each fresh worker before any task is unpickled, so torch/OpenMP read these when first imported;
    the worker's pid goes to `pids` (a queue) so that an interrupted campaign can end its workers."""
    os.environ["GRASPFILL_THREADS"] = str(threads)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    pids.put(os.getpid())


def error_record(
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
        record = error_record(index, seed, scenario_path, exc, trial_key=trial_key)
        record["wall_s"] = time.perf_counter() - started
    write_json_atomic(folder / RUN_FILE, record)
    return record


def run_in_pool(
    run_fn: RunFn,
    todo: list[int],
    scenario: str,
    seed: int,
    out: Path,
    kwargs: dict[str, Any],
    workers: int,
    records: dict[int, Record],
    bar: Progress,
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
                        records[i] = error_record(i, seed + i, scenario, exc, trial_key=keys[i])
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
                records[i] = error_record(i, seed + i, scenario, exc, tb="", trial_key=keys[i])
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
