"""A run's per-cell accounting (accounting.cell_accounting): every hole of the cell charged or listed with its kind."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from graspfill.accounting import cell_accounting
from graspfill.control.chain import BaseHole
from graspfill.control.records import CartridgeOutcome, FailureKind, RunReport


def _cell(n_holes: int, n_cartridges: int) -> SimpleNamespace:
    holes = [SimpleNamespace(name=f"hole_{k}", rim_center=np.array([0.3, 0.1 * k, 0.0])) for k in range(n_holes)]
    return SimpleNamespace(truth=SimpleNamespace(holes=holes, cartridges=[object()] * n_cartridges))


def _seen(k: int) -> BaseHole:
    return BaseHole(np.array([0.3, 0.1 * k + 0.004, 0.0]), np.array([1.0, 0.0, 0.0]), 0.045)


def test_every_hole_of_the_cell_is_charged_or_listed_with_its_kind() -> None:
    cell = _cell(5, 4)
    report = RunReport(holes=[_seen(k) for k in (0, 1, 2, 3)], filled_holes=[0, 1], refused={2: "out of reach"})
    failed = CartridgeOutcome(index=2, hole_index=3, grasp_ok=True)
    failed.fail(FailureKind.INSERTION_BLOCKED, "insertion failed 2 times")
    report.outcomes = [CartridgeOutcome(index=0, hole_index=0, fill_done=True),
                       CartridgeOutcome(index=1, hole_index=1, fill_done=True), failed]  # fmt: skip
    cartridges = [
        {"hole": "hole_0", "fill_ok": True},
        {"hole": "hole_1", "fill_ok": False, "fill_judgement": "2.6 mm short of the depth"},
        {"hole": None, "fill_ok": False},
    ]
    a = cell_accounting(cell, report, cartridges)
    assert (a["holes_in_cell"], a["holes_detected"], a["holes_refused_up_front"]) == (5, 4, 1)
    assert a["holes_charged"] == 1 and a["holes_chargeable"] == min(5 - 1, 4)
    kinds = {u["hole"]: (u["kind"], u["detected_index"]) for u in a["uncharged"]}
    assert kinds == {
        "hole_1": ("judged_not_filled", 1),  # pushed home, and the judge says not filled
        "hole_2": ("refused_up_front", 2),
        "hole_3": ("insertion_blocked", 3),
        "hole_4": ("not_detected", None),
    }
    assert next(u for u in a["uncharged"] if u["hole"] == "hole_1")["reason"] == "2.6 mm short of the depth"
