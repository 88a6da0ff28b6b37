"""Run a generator's image groups in worker processes with a progress bar and an images-per-second report.

Images are made in groups (one built cell per group, several images per cell, because compiling a cell costs
more than rendering from it). Image i's randomness comes from (seed, i) and its group's cell from (seed, group),
so the output does not depend on the number of workers or the order they finish in.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

GROUP_SIZE = 10


@dataclass(frozen=True)
class RunStats:
    images: int
    seconds: float
    workers: int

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
) -> tuple[list[dict[str, Any]], RunStats]:
    """Call `work(job, group, indices)` for every group, in this process (workers <= 1) or in a pool of spawned
    processes (spawn: each worker gets its own fresh GL context). Returns the records sorted by image index."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)  # progress on stderr: stdout carries only results

    todo = groups(count)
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

        for batch in _execute(work, job, todo, workers):
            advance(batch)
    seconds = time.perf_counter() - start
    records.sort(key=lambda r: r["index"])
    return records, RunStats(images=len(records), seconds=seconds, workers=max(1, workers))


def _execute(
    work: Callable[[Any, int, range], list[dict[str, Any]]], job: Any, todo: list[tuple[int, range]], workers: int
) -> Iterator[list[dict[str, Any]]]:
    if workers <= 1:
        for g, indices in todo:
            yield work(job, g, indices)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(work, job, g, indices) for g, indices in todo]
        for future in as_completed(futures):
            yield future.result()
