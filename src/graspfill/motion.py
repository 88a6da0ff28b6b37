"""Motion-profile arithmetic shared by the simulated arm (which runs the profiles) and the controller (which
estimates how long its plans take)."""

from __future__ import annotations

import math


def trapezoid_duration(length: float, speed: float, acceleration: float) -> float:
    """Seconds of a rest-to-rest trapezoidal profile over `length` (triangular when too short to reach `speed`)."""
    if length <= 0.0 or speed <= 0.0 or acceleration <= 0.0:
        return 0.0
    if length < speed * speed / acceleration:
        return 2.0 * math.sqrt(length / acceleration)
    return length / speed + speed / acceleration
