"""Run a generator's image groups in worker processes with a progress bar and an images-per-second report.

Images are made in groups (one built cell per group, several images per cell, because compiling a cell costs
more than rendering from it). Image i's randomness comes from (seed, i) and its group's cell from (seed, group),
so the output does not depend on the number of workers or the order they finish in.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspfill.errors import SimulationError
from graspfill.executors import Executor, Failed, InProcess, Task, make_executor

GROUP_SIZE = 10


@dataclass(frozen=True)
class RunStats:
    images: int
    seconds: float
    workers: int
    executor: str = "in-process"

    @property
    def images_per_second(self) -> float:
        return self.images / self.seconds if self.seconds > 0 else float("nan")


def groups(count: int, size: int = GROUP_SIZE) -> list[tuple[int, range]]:
    """(group index, image indices) covering 0..count-1."""
    return [(g, range(start, min(start + size, count))) for g, start in enumerate(range(0, count, size))]


def run_groups(
    work: Callable[[Any, int, range], list[dict[str, Any]]],
    job: Any,
    count: int,
    workers: int,
    label: str,
    show_progress: bool = True,
    executor: Executor | None = None,
) -> tuple[list[dict[str, Any]], RunStats]:
    """Call `work(job, group, indices)` for every group, in this process (workers <= 1), in a pool of spawned
    processes (spawn: each worker gets its own fresh GL context) or on `executor` (e.g. Ray), which writes the
    group's files under `job.out`. Returns the records sorted by image index."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)  # progress on stderr: stdout carries only results

    todo = groups(count, GROUP_SIZE)
    records: list[dict[str, Any]] = []
    start = time.perf_counter()
    with Progress(
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]:.1f} img/s"),
        TimeRemainingColumn(),
        console=console,
        disable=not show_progress,
    ) as progress:
        task = progress.add_task(label, total=count, rate=0.0)

        def advance(batch: list[dict[str, Any]]) -> None:
            records.extend(batch)
            elapsed = time.perf_counter() - start
            progress.update(task, advance=len(batch), rate=len(records) / max(elapsed, 1e-9))

        executor = executor or (InProcess() if workers <= 1 else make_executor(workers))
        for batch in _execute(executor, work, job, todo):
            advance(batch)
    seconds = time.perf_counter() - start
    records.sort(key=lambda r: r["index"])
    kind = str(executor.describe()["kind"])
    return records, RunStats(images=len(records), seconds=seconds, workers=max(1, workers), executor=kind)


def group_task(
    root: str, work: Callable[[Any, int, range], list[dict[str, Any]]], job: Any, group: int, indices: range
) -> list[dict[str, Any]]:
    """The executor task of one group: `work` with the job's output folder moved to `root` (the same folder
    here; a temporary one on a Ray worker, whose files the driver then writes into the job's folder)."""
    return work(dataclasses.replace(job, out=Path(root)), group, indices)


def _execute(
    executor: Executor, work: Callable[[Any, int, range], list[dict[str, Any]]], job: Any, todo: list[tuple[int, range]]
) -> Iterator[list[dict[str, Any]]]:
    tasks = [Task(g, group_task, (work, job, g, indices)) for g, indices in todo]
    with executor as running, contextlib.closing(running.run(tasks, Path(job.out))) as outcomes:
        for outcome in outcomes:
            if isinstance(outcome, Failed):  # a dataset with a hole in it is no dataset: stop, say which group
                raise SimulationError(f"image group {outcome.key} failed: {outcome.error}")
            yield outcome.value
