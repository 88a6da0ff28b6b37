"""The campaign's progress bar on stderr, with the running grasp and fill rates."""

from __future__ import annotations

from collections import Counter
from typing import Any

from graspfill.campaign.files import Record
from graspfill.rates import count


class Progress:
    """A rich progress bar on stderr with the running grasp and fill rates; silent when disabled."""

    def __init__(self, total: int, completed: int, enabled: bool) -> None:
        self.enabled = enabled
        self.total = total
        self.completed = completed
        self.counts = Counter()
        self._bar: Any = None

    def __enter__(self) -> Progress:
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
