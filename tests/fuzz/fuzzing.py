"""What every fuzz target shares: one bound (so the suite stays within seconds on two cores) and a count of the
inputs each target tried, which the run prints at its end (see conftest.py)."""

from __future__ import annotations

from collections import Counter

from hypothesis import HealthCheck, settings

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,  # the same inputs every run: a CI failure reproduces locally
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    database=None,
)

TRIED: Counter[str] = Counter()
"""Inputs tried per fuzz target in this session (a target adds one per example it runs)."""


def tried(target: str) -> None:
    TRIED[target] += 1


# Numbers an attacker or a careless file would hold: the edges of float, NaN, infinities, zero, negatives.
ADVERSARIAL_FLOATS = (float("nan"), float("inf"), float("-inf"), 0.0, -0.0, -1.0, 1e-300, 1e300, 3e38, -3e38)
