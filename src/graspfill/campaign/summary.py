"""Campaign numbers: rates over cartridge attempts with Wilson intervals, breakdowns as the paper's Tables 7-9."""

from __future__ import annotations

import math
import statistics
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

from graspfill.campaign.files import Record
from graspfill.rates import count, is_attempt, wilson_interval

# Paper (Tables 7-9 and the result analysis): reference values shown beside ours, never mixed with them.
PAPER_REFERENCE: dict[str, float] = {"grasp_success_rate": 0.871, "fill_success_rate": 0.792, "mean_cycle_s": 119.67}
# The project's targets for 100 randomised cycles per scenario (issue 6), as benchmarks, not pass/fail tests.
PROJECT_TARGETS: dict[str, float] = {
    "grasp_success_rate": 0.98,
    "fill_success_rate": 0.95,
    "mean_cycle_s": 20.0,
    "mean_compute_s": 0.3,
    "charged_of_chargeable": 0.98,
}
# The judge's criteria (paper): grasp within ±5 mm of the gripper axis; fill within ±2 mm of depth, ±5 mm of centre.
GRASP_OFFSET_LIMIT_MM = 5.0
FILL_DEPTH_LIMIT_MM = 2.0
FILL_CENTRE_LIMIT_MM = 5.0

INCLINATION_BINS = ("0-15", "15-30", "30-45", ">45")  # [0, 15), [15, 30), [30, 45], above
LIGHTING_BINS = ("<90", "90-120", ">120")  # below 90, [90, 120] (the paper's best range), above 120
UNKNOWN = "unknown"


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def _mean(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.fmean(kept) if kept else None


def _median(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.median(kept) if kept else None


def inclination_bin(tilt_deg: Any) -> str:
    """0-15, 15-30, 30-45 (45 included) or >45 degrees of face inclination, sign ignored."""
    value = _number(tilt_deg)
    if value is None:
        return UNKNOWN
    value = abs(value)
    if value < 15.0:
        return "0-15"
    if value < 30.0:
        return "15-30"
    return "30-45" if value <= 45.0 else ">45"


def lighting_bin(lux: Any) -> str:
    """<90, 90-120 (both ends included: the paper's best range) or >120 lux."""
    value = _number(lux)
    if value is None:
        return UNKNOWN
    if value < 90.0:
        return "<90"
    return "90-120" if value <= 120.0 else ">120"


def _category(value: Any) -> str:
    if value is None:
        return UNKNOWN
    number = _number(value)
    return f"{number:g}" if number is not None else str(value)


def _attempts(records: list[Record]) -> list[tuple[Record, dict[str, Any]]]:
    return [(r, c) for r in records if "error" not in r for c in (r.get("cartridges") or []) if is_attempt(c)]


def _rates(attempts: list[dict[str, Any]]) -> dict[str, Any]:
    counted = count(attempts)
    return {
        "attempts": counted.attempts,
        "grasp_successes": counted.grasps,
        "fill_successes": counted.fills,
        "grasp_success_rate": counted.grasp_rate,
        "fill_success_rate": counted.fill_rate,
        "grasp_success_ci95": wilson_interval(counted.grasps, counted.attempts),
        "fill_success_ci95": wilson_interval(counted.fills, counted.attempts),
        "mean_cycle_s": _mean(_number(c.get("cycle_s")) for c in attempts),
    }


# Breakdown name -> (title, key function of (record, cartridge), fixed row order or None for sorted).
BREAKDOWNS: dict[str, tuple[str, Callable[[Record, dict[str, Any]], str], tuple[str, ...] | None]] = {
    "cartridge_color": ("Cartridge colour", lambda r, c: _category(c.get("color")), None),
    "cartridge_diameter_mm": ("Cartridge diameter (mm)", lambda r, c: _category(c.get("diameter_mm")), None),
    "hole_diameter_mm": ("Hole diameter (mm)", lambda r, c: _category(c.get("hole_diameter_mm")), None),
    "face_color": ("Face colour", lambda r, c: _category((r.get("conditions") or {}).get("face_color")), None),
    "inclination_deg": (
        "Face inclination (deg)",
        lambda r, c: inclination_bin((r.get("conditions") or {}).get("tilt_deg")),
        INCLINATION_BINS,
    ),
    "lighting_lux": (
        "Lighting (lux)",
        lambda r, c: lighting_bin((r.get("conditions") or {}).get("lux")),
        LIGHTING_BINS,
    ),
    # A variety scenario's draw (run.json's `variant`; "unknown" for a scenario that is one cell).
    "kit": ("Kit (variety)", lambda r, c: _category((r.get("variant") or {}).get("kit")), None),
    "hole_rows": ("Rows of holes (variety)", lambda r, c: _category((r.get("variant") or {}).get("rows")), None),
    "cartridge_layout": (
        "Cartridge layout (variety)",
        lambda r, c: _category((r.get("variant") or {}).get("cartridge_layout")),
        None,
    ),
}


def _sort_key(label: str) -> tuple[int, float, str]:
    number = _number(_try_float(label))
    return (label == UNKNOWN, number if number is not None else math.inf, label)


def _try_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def breakdown(records: list[Record], name: str) -> list[dict[str, Any]]:
    """Rows of one breakdown (see BREAKDOWNS): one per value seen, each with attempts, both rates, mean cycle."""
    _, key, order = BREAKDOWNS[name]
    groups: dict[str, list[dict[str, Any]]] = {}
    for record, cartridge in _attempts(records):
        groups.setdefault(key(record, cartridge), []).append(cartridge)
    if order is not None:
        labels = [v for v in order if v in groups] + sorted(set(groups) - set(order), key=_sort_key)
    else:
        labels = sorted(groups, key=_sort_key)
    return [{"value": label, **_rates(groups[label])} for label in labels]


def grid_cells(records: list[Record]) -> list[dict[str, Any]]:
    """One row per grid cell (records tagged `grid_cell`), in trial order: trials, errors, attempts, both rates
    with Wilson 95% intervals, mean cycle."""
    cells: dict[str, list[Record]] = {}
    for record in records:
        if isinstance(record.get("grid_cell"), str):
            cells.setdefault(record["grid_cell"], []).append(record)
    return [
        {
            "cell": name,
            "levels": dict(group[0].get("grid_levels") or {}),
            "trials": len(group),
            "errors": sum("error" in r for r in group),
            **_rates([c for _, c in _attempts(group)]),
        }
        for name, group in cells.items()
    ]


def grid_levels(records: list[Record]) -> dict[str, list[dict[str, Any]]]:
    """Per grid axis, one row per level over every cell with that level (more attempts than one cell: the
    marginal rates, with Wilson 95% intervals)."""
    groups: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for record, cartridge in _attempts(records):
        for axis, level in (record.get("grid_levels") or {}).items():
            groups.setdefault(str(axis), {}).setdefault(str(level), []).append(cartridge)
    return {axis: [{"value": lv, **_rates(rows)} for lv, rows in levels.items()] for axis, levels in groups.items()}


def accounting(records: list[Record]) -> dict[str, Any]:
    """Per cell: holes in the cell, detected, chargeable by the reach survey, charged, cartridges available (each
    run.json's `accounting`); over the campaign, holes charged of holes chargeable (Wilson interval) and every hole
    left uncharged with its kind. Cells run before the accounting existed are left out (`cells_without`)."""
    cells, uncharged = [], []
    without = 0
    for r in records:
        if "error" in r:
            continue
        a = r.get("accounting")
        if not isinstance(a, dict):
            without += 1
            continue
        cells.append(
            {
                "trial": r.get("trial"),
                "seed": r.get("seed"),
                **{k: a.get(k) for k in ACCOUNTED},
                "not_attempted": sum(u.get("kind") == "not_attempted" for u in a.get("uncharged") or []),
            }
        )
        for u in a.get("uncharged") or []:
            uncharged.append({"trial": r.get("trial"), "seed": r.get("seed"), **u})
    charged = sum(int(c.get("holes_charged") or 0) for c in cells)
    chargeable = sum(int(c.get("holes_chargeable") or 0) for c in cells)
    kinds = Counter(str(u.get("kind")) for u in uncharged)
    return {
        "cells": cells,
        "cells_without": without,
        "holes_in_cells": sum(int(c.get("holes_in_cell") or 0) for c in cells),
        "holes_charged": charged,
        "holes_chargeable": chargeable,
        "charged_of_chargeable": charged / chargeable if chargeable else None,
        "charged_of_chargeable_ci95": wilson_interval(charged, chargeable),
        "holes_refused_up_front": sum(int(c.get("holes_refused_up_front") or 0) for c in cells),
        "runs_with_holes_not_attempted": sum(1 for c in cells if c["not_attempted"]),
        "uncharged_kinds": dict(kinds.most_common()),
        "uncharged": uncharged,
    }


ACCOUNTED = (
    "holes_in_cell",
    "holes_detected",
    "holes_reachable",
    "holes_refused_up_front",
    "holes_chargeable",
    "holes_charged",
    "cartridges_available",
)
"""The per-cell counts of run.json's `accounting` that the campaign summary lists."""


def summarize(records: list[Record]) -> dict[str, Any]:
    """Campaign numbers over every cartridge attempt of every finished trial (see docs/campaign.md)."""
    attempts = _attempts(records)
    cartridges = [c for _, c in attempts]
    totals = _rates(cartridges)
    grasped = [c for c in cartridges if c.get("grasp_ok")]
    cycles = [_number(c.get("cycle_s")) for c in cartridges]
    computes = [_number(c.get("compute_s")) for c in cartridges]
    # What an operator waits per cartridge: the robot's time plus the compute it stood still for (records from
    # before `standing_s` existed: all of their compute, none of it ran during motion).
    standing = [_number(c.get("standing_s", c.get("compute_s"))) for c in cartridges]
    with_standing = [None if a is None or b is None else a + b for a, b in zip(cycles, standing, strict=True)]
    calibrations = [r.get("calibration") or {} for r in records if "error" not in r]
    reasons = Counter(str(c["reason"]) for c in cartridges if c.get("reason"))
    # Each attempt not filled, by the controller's failure kind (or the judge's verdict where the controller
    # believed it done).
    kinds = Counter(str(c.get("failure") or "judged_not_filled") for c in cartridges if not c.get("fill_ok"))
    errors = [{"trial": r.get("trial"), "seed": r.get("seed"), "error": r["error"]} for r in records if "error" in r]
    return {
        "n_trials": len(records),
        "n_errors": len(errors),
        "n_attempts": totals["attempts"],
        "n_grasp_successes": totals["grasp_successes"],
        "n_fill_successes": totals["fill_successes"],
        "grasp_success_rate": totals["grasp_success_rate"],
        "fill_success_rate": totals["fill_success_rate"],
        "grasp_success_ci95": wilson_interval(totals["grasp_successes"], totals["attempts"]),
        "fill_success_ci95": wilson_interval(totals["fill_successes"], totals["attempts"]),
        "ci_method": "Wilson score interval, 95%, over cartridge attempts",
        "mean_cycle_s": _mean(cycles),
        "median_cycle_s": _median(cycles),
        "mean_compute_s": _mean(computes),
        "max_compute_s": max((v for v in computes if v is not None), default=None),
        "mean_standing_s": _mean(standing),
        "max_standing_s": max((v for v in standing if v is not None), default=None),
        "mean_cycle_with_standing_s": _mean(with_standing),
        "mean_retries": _mean(_number(c.get("retries")) for c in cartridges),
        "mean_grasp_offset_mm": _mean(_number(c.get("grasp_offset_mm")) for c in grasped),
        "mean_abs_depth_error_mm": _mean(
            abs(v) for v in (_number(c.get("depth_error_mm")) for c in grasped) if v is not None
        ),
        "mean_centre_error_mm": _mean(_number(c.get("centre_error_mm")) for c in grasped),
        "mean_wall_s_per_trial": _mean(_number(r.get("wall_s")) for r in records if "error" not in r),
        "calibration": {
            "mean_translation_error_mm": _mean(_number(c.get("translation_error_mm")) for c in calibrations),
            "mean_rotation_error_deg": _mean(_number(c.get("rotation_error_deg")) for c in calibrations),
        },
        "failure_kinds": dict(kinds.most_common()),
        "failure_reasons": dict(reasons.most_common()),
        "errors": errors,
        "breakdowns": {name: breakdown(records, name) for name in BREAKDOWNS},
        "grid": grid_cells(records),
        "grid_levels": grid_levels(records),
        "holes": accounting(records),
        "criteria": {
            "grasp_offset_limit_mm": GRASP_OFFSET_LIMIT_MM,
            "fill_depth_limit_mm": FILL_DEPTH_LIMIT_MM,
            "fill_centre_limit_mm": FILL_CENTRE_LIMIT_MM,
        },
        "paper_reference": dict(PAPER_REFERENCE),
        "project_targets": dict(PROJECT_TARGETS),
    }
