"""Where a campaign's trials and a generator's image groups run: in this process, in a pool of spawned processes
on this machine, or as tasks on a Ray cluster, behind one interface (`Executor`).

A task writes its files under a root folder and returns a value; the executor yields each task's outcome as it
finishes. Ray is imported only when `make_executor` is asked for it (`graspfill[cluster]`).
"""

from __future__ import annotations

from graspfill.errors import ConfigError
from graspfill.executors.base import Executor, Failed, Finished, InProcess, Outcome, Task, write_bytes_atomic
from graspfill.executors.pool import ProcessPool

__all__ = [
    "Executor",
    "Failed",
    "Finished",
    "InProcess",
    "Outcome",
    "ProcessPool",
    "Task",
    "make_executor",
    "write_bytes_atomic",
]


def make_executor(workers: int, ray: str | None = None, *, memory_mb: int = 2048) -> Executor:
    """A Ray executor when `ray` is given ("" for `ray.init()`'s default, else the cluster address), else `workers`
    spawned processes, or this process when `workers` is 0. `memory_mb` is what each Ray task asks for."""
    if ray is not None:
        try:
            from graspfill.executors.ray_tasks import RayExecutor
        except ImportError as exc:
            raise ConfigError(f"--ray needs Ray: pip install 'graspfill[cluster]' ({exc})") from exc
        return RayExecutor(ray or None, memory_mb=memory_mb)
    if workers < 0:
        raise ConfigError(f"--workers must be 0 (in this process) or more, got {workers}")
    return InProcess() if workers == 0 else ProcessPool(workers)
