"""Tasks in spawned worker processes on this machine; a task whose worker dies is retried a bounded number of times."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import signal
from collections import Counter
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from graspfill._runtime import cpu_threads
from graspfill.executors.base import Failed, Finished, Outcome, Task, failure

DIED = "RuntimeError: the worker process died while running this task (a crash in native code?)"


def _worker_init(threads: int, pids: Any) -> None:
    """Runs in each fresh worker before any task is unpickled, so torch/OpenMP read these when first imported;
    the worker's pid goes to `pids` (a queue) so that an interrupted run can end its workers."""
    os.environ["GRASPFILL_THREADS"] = str(threads)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    pids.put(os.getpid())


class ProcessPool:
    """`workers` spawned processes (spawn: a forked child would inherit MuJoCo's GL context and torch's thread
    pool), each with cores // workers threads. A dead worker breaks the whole pool, and which of the running tasks
    killed it is unknown: the pool is rebuilt and every task that was running is tried again, up to `retries`
    times; a task whose worker died on every try is reported as crashed."""

    def __init__(self, workers: int, retries: int = 1) -> None:
        self.workers = max(1, workers)
        self.retries = retries

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def describe(self) -> dict[str, Any]:
        return {"kind": "process-pool", "workers": self.workers, "retries": self.retries}

    def run(self, tasks: Sequence[Task], root: Path) -> Iterator[Outcome]:
        threads = max(1, cpu_threads() // self.workers)
        context = multiprocessing.get_context("spawn")
        crashes: Counter[int] = Counter()
        pending = list(tasks)
        while pending:
            broken: list[Task] = []
            pids = context.Queue()  # this pool's workers (a rebuilt pool's dead ones are not killed by pid later)
            pool = ProcessPoolExecutor(
                max_workers=min(self.workers, len(pending)),
                mp_context=context,
                initializer=_worker_init,
                initargs=(threads, pids),
            )
            try:
                futures: dict[Future[Any], Task] = {pool.submit(t.fn, str(root), *t.args): t for t in pending}
                not_done = set(futures)
                while not_done:
                    done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                    for future in done:
                        task = futures[future]
                        try:
                            value = future.result()
                        except BrokenProcessPool:
                            broken.append(task)
                            continue
                        except Exception as exc:  # raised in the task, or its value could not be pickled back
                            yield failure(task.key, exc)
                            continue
                        yield Finished(task.key, value)
            except BaseException:  # Ctrl-C, or the caller stopped early: end the workers; finished files stay
                pool.shutdown(wait=False, cancel_futures=True)
                _terminate_workers(pids)
                raise
            pool.shutdown(wait=True)
            pending = []
            for task in broken:
                crashes[task.key] += 1
                if crashes[task.key] > self.retries:
                    yield Failed(task.key, DIED, "", crashed=True)
                else:
                    pending.append(task)


def _terminate_workers(pids: Any) -> None:
    """End the pool's worker processes, named by the pids they reported (queued tasks would otherwise still run
    after an interrupt)."""
    while True:
        try:
            pid = pids.get(timeout=0.2)  # (a queue's items reach the reader through a feeder thread)
        except queue.Empty:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGTERM)
