"""Tasks on a Ray cluster (`graspfill[cluster]`): each task one Ray task with its CPUs and memory declared.

A task runs in a temporary folder on its worker; its files come back with its value and the driver writes them
under the root (all but the task's `commit` files, which the caller writes from the value, with the worker's
paths in it moved to the root), so the workers need no shared file system and the driver's folder looks exactly
as if the task had run there. Ray retries a task whose worker process or node died, up to
`retries` times (never one that raised); after that the task is reported as crashed with Ray's cause.

This module imports Ray; nothing else in graspfill does, so without `--ray` Ray is never loaded.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import ray
import ray.exceptions

from graspfill.errors import ConfigError
from graspfill.executors.base import Failed, Finished, Outcome, Task, write_bytes_atomic

# What a worker needs in its environment to render headless (MuJoCo's EGL or OSMesa backend) and run offline.
_FORWARDED_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "YOLO_OFFLINE", "ULTRALYTICS_SAFE_LOAD", "GRASPFILL_CACHE_DIR")


def _rebase(value: Any, old: str, new: str) -> Any:
    """`value` with every string path under `old` (the worker's folder) moved under `new` (the driver's)."""
    if isinstance(value, str):
        return new + value[len(old) :] if value == old or value.startswith(old + os.sep) else value
    if isinstance(value, dict):
        return {k: _rebase(v, old, new) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_rebase(v, old, new) for v in value)
    return value


def _run_shipped(fn: Any, args: tuple[Any, ...], root: str) -> tuple[Any, list[tuple[str, bytes]]]:
    """Runs on the worker: the task in a fresh temporary folder, then its value and every file it wrote."""
    from graspfill._runtime import configure

    configure()
    tmp = tempfile.mkdtemp(prefix="graspfill-task-")
    try:
        value = _rebase(fn(tmp, *args), tmp, root)
        files = [(str(p.relative_to(tmp)), p.read_bytes()) for p in sorted(Path(tmp).rglob("*")) if p.is_file()]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return value, files


class RayExecutor:
    """Tasks as Ray tasks on the cluster at `address` ("auto", "HOST:6379", "ray://HOST:10001"; None: `ray.init()`'s
    own choice: $RAY_ADDRESS, else the cluster last started on this machine, else a new local instance). Each task
    asks for `cpus` CPUs and `memory_mb` of memory, and runs with as many torch/OpenMP threads as CPUs. Ray is
    started here only when it is not already."""

    def __init__(self, address: str | None, cpus: float = 1.0, memory_mb: int = 2048, retries: int = 2) -> None:
        if cpus <= 0 or memory_mb <= 0 or retries < 0:
            raise ConfigError(
                f"Ray tasks need cpus > 0, memory_mb > 0, retries >= 0; got {cpus}, {memory_mb}, {retries}"
            )
        self.address = address or None
        self.cpus = cpus
        self.memory_mb = memory_mb
        self.retries = retries
        self._started = False

    def __enter__(self) -> RayExecutor:
        if not ray.is_initialized():
            try:
                ray.init(address=self.address, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigError(f"--ray {self.address or ''}: cannot connect to a Ray cluster ({exc})") from exc
            self._started = True
        try:
            self._check_feasible()
        except ConfigError:
            self.__exit__()
            raise
        return self

    def _check_feasible(self) -> None:
        """A task that no node can hold would wait for ever: refuse it here instead, in one line."""
        nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
        if not any(r.get("CPU", 0) >= self.cpus and r.get("memory", 0) >= self.memory_mb * 2**20 for r in nodes):
            best = max(nodes, key=lambda r: r.get("memory", 0), default={})
            raise ConfigError(
                f"no Ray node can run a task of {self.cpus:g} CPU and {self.memory_mb} MB (the largest has "
                f"{best.get('CPU', 0):g} CPU, {best.get('memory', 0) / 2**20:.0f} MB): add a larger node"
            )

    def __exit__(self, *exc: object) -> None:
        if self._started:
            ray.shutdown()
            self._started = False

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "ray",
            "address": self.address,
            "cpus_per_task": self.cpus,
            "memory_mb_per_task": self.memory_mb,
            "retries": self.retries,
            "cluster_cpus": ray.cluster_resources().get("CPU") if ray.is_initialized() else None,
        }

    def _remote(self) -> Any:
        threads = str(max(1, int(self.cpus)))
        env = {k: os.environ[k] for k in _FORWARDED_ENV if k in os.environ}
        env.update({v: threads for v in ("GRASPFILL_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")})
        return ray.remote(_run_shipped).options(
            num_cpus=self.cpus,
            memory=self.memory_mb * 2**20,
            max_retries=self.retries,
            retry_exceptions=False,
            runtime_env={"env_vars": env},
        )

    def run(self, tasks: Sequence[Task], root: Path) -> Iterator[Outcome]:
        remote = self._remote()
        refs = {remote.remote(t.fn, t.args, str(root)): t for t in tasks}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    task = refs.pop(ref)
                    try:
                        value, files = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:  # the task itself raised
                        cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                        yield Failed(task.key, f"{type(cause).__name__}: {cause}", str(exc))
                        continue
                    except ray.exceptions.RayError as exc:  # its worker or node died on every try, OOM, ...
                        yield Failed(task.key, f"{type(exc).__name__}: {exc}", "", crashed=True)
                        continue
                    _write_files(root, files, task.commit)
                    yield Finished(task.key, value)
        except BaseException:  # Ctrl-C, or the caller stopped early: cancel what is still queued or running
            for ref in pending:
                ray.cancel(ref, force=True)
            raise


def _write_files(root: Path, files: list[tuple[str, bytes]], commit: tuple[str, ...]) -> None:
    for name, data in files:
        if name in commit:  # the caller writes it from the value (see Task)
            continue
        path = (root / name).resolve()
        if not path.is_relative_to(root.resolve()):
            raise ConfigError(f"a task returned a file outside its folder: {name}")
        write_bytes_atomic(path, data)
