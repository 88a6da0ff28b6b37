"""Per-cell accounting, the judge's view of a whole run: the cell's holes and cartridges, what the run detected
and the survey allowed, and what became of every hole left uncharged (scoring code: it reads the cell's truth).
"""

from __future__ import annotations

from typing import Any

import numpy as np

HOLE_MATCH_M = 0.03
"""A detected hole within this of a hole of the cell (its rim centre) is that hole."""


def cell_accounting(cell: Any, report: Any, cartridges: list[dict[str, Any]]) -> dict[str, Any]:
    """The cell's holes and cartridges and what became of each hole (judge's view): holes in the cell, detected,
    chargeable per the reach survey, charged (the judge's fills), cartridges on the platform at the start; every
    hole of the cell left uncharged with its kind (`not_detected`; the run's `refused_up_front`, `not_attempted`
    or the cycle's failure kind; `judged_not_filled` where the controller pushed it home and the judge disagrees).
    `holes_chargeable` is what the cell allows: its holes less those refused up front, at most one per cartridge."""
    truth = cell.truth.holes
    names = [h.name for h in truth]
    detected: dict[str, int] = {}
    for i, hole in enumerate(report.holes):
        nearest = min(truth, key=lambda h: float(np.linalg.norm(h.rim_center - hole.point)))
        if float(np.linalg.norm(nearest.rim_center - hole.point)) <= HOLE_MATCH_M:
            detected.setdefault(nearest.name, i)
    charged = {c["hole"] for c in cartridges if c.get("fill_ok") and c.get("hole")}
    judged = {c["hole"]: c for c in cartridges if c.get("hole") and not c.get("fill_ok")}
    why = {u.hole_index: u for u in report.uncharged}
    # Whether the platform was empty when the run found it so (the judge's look after the last cycle).
    left_empty = bool(cartridges and cartridges[-1].get("platform_empty"))
    uncharged = []
    for name in names:
        if name in charged:
            continue
        entry: dict[str, Any] = {"hole": name, "detected_index": detected.get(name)}
        i = detected.get(name)
        if i is None:
            entry.update(kind="not_detected", reason="the hole detector did not find it at P1", attempted=False)
        elif i in why and why[i].kind.value == "platform_empty" and not left_empty:
            # The controller found nothing more to pick, and the judge saw cartridges left: a perception miss.
            entry.update(kind="not_attempted", reason=f"{why[i].reason} (cartridges were left on the platform)",
                         attempted=False)  # fmt: skip
        elif i in why:
            entry.update(kind=why[i].kind.value, reason=why[i].reason, attempted=why[i].attempted)
        elif name in judged:
            entry.update(kind="judged_not_filled", reason=judged[name].get("fill_judgement"), attempted=True)
        else:
            entry.update(kind="judged_not_filled", reason="charged by the controller, not by the judge", attempted=True)
        uncharged.append(entry)
    refused = len(report.refused)
    available = len(cell.truth.cartridges)
    survey = report.survey
    return {
        "holes_in_cell": len(truth),
        "holes_detected": len(report.holes),
        "holes_reachable": len(survey.chargeable) if survey is not None else None,
        "holes_refused_up_front": refused,
        "cartridges_available": available,
        "cartridges_seen": len(survey.cartridges) if survey is not None else None,
        "holes_chargeable": min(len(truth) - refused, available),
        "holes_charged": len(charged),
        "uncharged": uncharged,
    }
