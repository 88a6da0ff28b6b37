"""Success rates of cartridge attempts and their Wilson interval (hand-checked)."""

from __future__ import annotations

import pytest

from graspfill.rates import count, is_attempt, wilson_interval


def test_attempts_grasps_and_fills_are_counted_as_the_paper_does() -> None:
    cartridges = [
        {"grasp_ok": True, "fill_ok": True},
        {"grasp_ok": True, "fill_ok": False},
        {"grasp_ok": False, "fill_ok": True},  # a fill counts only after a grasp
        {"grasp_ok": False, "fill_ok": False, "platform_empty": True},  # nothing left to pick: no attempt
        "not a cartridge record",
    ]
    counted = count(cartridges)
    assert (counted.attempts, counted.grasps, counted.fills) == (3, 2, 1)
    assert counted.grasp_rate == pytest.approx(2 / 3) and counted.fill_rate == pytest.approx(1 / 3)
    assert not is_attempt(cartridges[3]) and not is_attempt(cartridges[4])
    nothing = count([])
    assert nothing.attempts == 0 and nothing.grasp_rate is None and nothing.fill_rate is None


def test_wilson_interval() -> None:
    assert wilson_interval(0, 0) is None
    low, high = wilson_interval(10, 10)
    assert high == pytest.approx(1.0) and low == pytest.approx(10 / (10 + 1.959963984540054**2))
    low, high = wilson_interval(5, 10)
    assert low < 0.5 < high and 0.5 - low == pytest.approx(high - 0.5)


def test_a_cycle_the_operator_stopped_is_not_an_attempt() -> None:
    from graspfill.control.records import FailureKind

    kinds = {FailureKind.OPERATOR_STOP.value, FailureKind.OPERATOR_HALT.value}
    stopped = [{"grasp_ok": True, "fill_ok": False, "failure": kind} for kind in sorted(kinds)]
    assert count([*stopped, {"grasp_ok": True, "fill_ok": True}]).fill_rate == 1.0
    assert not any(is_attempt(c) for c in stopped)
