"""How fast the arm moves, by what the hand holds, and how long it takes; the compute clock."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TypeVar

from graspfill.config import CellSpec
from graspfill.control.settings import ControllerConfig
from graspfill.control.types import Step

T = TypeVar("T")


@dataclass(frozen=True)
class Pacing:
    """The rates of joint and straight moves with the hand empty or holding a cartridge."""

    cell: CellSpec
    config: ControllerConfig

    def joint_rates(self, holding: bool) -> tuple[float, float]:
        """Joint speed and acceleration of a joint move: gentler with a cartridge in the hand. At full joint
        acceleration a 200 g field cartridge held 4 cm off its middle turned 7.5 deg in the grip on the way to
        the hole (the pads' friction cannot hold its inertia) and missed the hole mouth."""
        limits = self.cell.limits
        rate = self.config.params.max_rotation_rate
        if holding:
            speed = min(limits.max_joint_speed, rate) * self.config.held_joint_speed_scale
            return speed, min(limits.max_joint_acceleration, self.config.held_joint_acceleration)
        return min(limits.max_joint_speed, rate * self.config.empty_rotation_scale), limits.max_joint_acceleration

    def linear_rates(self, step: Step, holding: bool) -> tuple[float, float]:
        """Speed and acceleration of a straight move: the step's, capped while a cartridge is in the hand."""
        if not holding:
            return step.speed, step.acceleration
        cfg = self.config
        return min(step.speed, cfg.held_tcp_speed), min(step.acceleration, cfg.held_tcp_acceleration)

    def rotation_rate(self, holding: bool) -> float:
        """The cap on the tool's turn rate of straight moves (rad/s): the cartridge's, or faster when empty."""
        scale = 1.0 if holding else self.config.empty_rotation_scale
        return self.config.params.max_rotation_rate * scale


class Clock:
    """Seconds of compute spent planning and perceiving, for the run's record (the robot has its own clock)."""

    def __init__(self) -> None:
        self.total = 0.0
        self._depth = 0

    @contextmanager
    def timing(self) -> Iterator[None]:
        """Count the time inside; a timing inside another is already counted by the outer one (the survey,
        timed whole, runs the checks that time themselves: counted twice, a run's compute exceeded its wall)."""
        t0 = time.perf_counter()
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
            if self._depth == 0:
                self.total += time.perf_counter() - t0

    def timed(self, fn: Callable[[], T]) -> T:
        with self.timing():
            return fn()
