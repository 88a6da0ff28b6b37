"""Success rates of cartridge attempts: what counts as an attempt, a grasp and a fill, and their Wilson interval."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

_Z95 = 1.959963984540054  # two-sided 95% normal quantile


OPERATOR_KINDS = ("operator_stop", "operator_halt")
"""The failure kinds of a cycle the operator ended (`control.records.FailureKind`): not the system's result."""


def is_attempt(cartridge: Any) -> bool:
    """A cycle counts as a cartridge attempt unless the judge found the platform empty (nothing left to pick) or
    the operator stopped it."""
    return (
        isinstance(cartridge, dict)
        and not cartridge.get("platform_empty")
        and cartridge.get("failure") not in OPERATOR_KINDS
    )


def _fill_success(cartridge: dict[str, Any]) -> bool:
    """Combined rate, as the paper's: a fill counts only when the grasp also succeeded."""
    return bool(cartridge.get("grasp_ok")) and bool(cartridge.get("fill_ok"))


@dataclass(frozen=True)
class Counts:
    """Cartridge attempts and how many of them were grasped and filled (a fill only after a grasp)."""

    attempts: int
    grasps: int
    fills: int

    @property
    def grasp_rate(self) -> float | None:
        """Grasp successes over attempts; None without an attempt."""
        return self.grasps / self.attempts if self.attempts else None

    @property
    def fill_rate(self) -> float | None:
        """Fill successes over attempts; None without an attempt."""
        return self.fills / self.attempts if self.attempts else None


def count(cartridges: Iterable[Any]) -> Counts:
    """The attempts among `cartridges` (per-cartridge records with `grasp_ok`, `fill_ok`, `platform_empty`)."""
    attempts = [c for c in cartridges if is_attempt(c)]
    return Counts(
        attempts=len(attempts),
        grasps=sum(bool(c.get("grasp_ok")) for c in attempts),
        fills=sum(_fill_success(c) for c in attempts),
    )


def wilson_interval(successes: int, n: int, z: float = _Z95) -> tuple[float, float] | None:
    """Wilson score interval for a binomial proportion (good at small n and near 0 or 1); None when n is 0."""
    if n <= 0:
        return None
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)
