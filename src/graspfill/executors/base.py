"""The executor interface: tasks that write files under a root folder, run somewhere, reported as they finish."""

from __future__ import annotations

import os
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol


@dataclass(frozen=True)
class Task:
    """One unit of work: `fn(root, *args)` writes its files under the folder `root` and returns a picklable value.

    `fn` must be importable by name (a module-level function) where it runs. `commit` names the files (relative
    to `root`) whose presence marks the task done and that the caller writes itself from the reported value: an
    executor that ships files back from another folder leaves them out (they would name the worker's paths)."""

    key: int
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()
    commit: tuple[str, ...] = field(default=())


@dataclass(frozen=True)
class Finished:
    key: int
    value: Any


@dataclass(frozen=True)
class Failed:
    """A task that raised (`crashed` False), or whose worker died on every try (`crashed` True)."""

    key: int
    error: str
    """"Type: message" of the exception, or of the executor's report of the dead worker."""
    traceback: str = ""
    crashed: bool = False


Outcome = Finished | Failed


class Executor(Protocol):
    """Runs tasks and yields one outcome per task as each finishes (in any order). Used as a context manager
    (it may start and stop worker processes or a cluster connection). KeyboardInterrupt, or closing the iterator
    early, stops the tasks still running; the files of finished ones are already under `root`."""

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...

    def run(self, tasks: Sequence[Task], root: Path) -> Iterator[Outcome]: ...

    def describe(self) -> dict[str, Any]: ...


def failure(key: int, exc: BaseException, crashed: bool = False) -> Failed:
    return Failed(key, f"{type(exc).__name__}: {exc}", "".join(traceback.format_exception(exc)), crashed)


class InProcess:
    """Runs every task in this process, one after another (for debugging, and for one worker)."""

    def __enter__(self) -> InProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def run(self, tasks: Sequence[Task], root: Path) -> Iterator[Outcome]:
        for task in tasks:
            try:
                value = task.fn(str(root), *task.args)
            except Exception as exc:
                yield failure(task.key, exc)
            else:
                yield Finished(task.key, value)

    def describe(self) -> dict[str, Any]:
        return {"kind": "in-process"}


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write to a temp file beside `path` and rename it over `path`, so readers never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
