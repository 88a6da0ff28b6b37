"""Calling something at a fixed rate of simulated time, whatever moves the arm (robot, gripper, calibration)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def every(stepper: Any, period: float, fn: Callable[[], None]) -> Iterator[None]:
    """Call `fn` once now and then each time `period` seconds of simulated time have passed, from the physics
    stepper's `tick` (wrapped for the duration of the block, as `video.OverviewRecorder` does)."""
    original = stepper.tick
    next_at = [stepper.time + period]

    def tick(*args: Any, **kwargs: Any) -> Any:
        result = original(*args, **kwargs)
        if stepper.time >= next_at[0]:
            while next_at[0] <= stepper.time:  # one call however many periods a long tick spans
                next_at[0] += period
            fn()
        return result

    fn()
    stepper.tick = tick
    try:
        yield
    finally:
        stepper.tick = original
