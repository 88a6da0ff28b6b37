"""The recovery policy: for each failure kind, the recoveries tried in order before the failure is recorded.

The table is data: the phases look up what to try here and try it in this order; a recovery that works is
recorded in the outcome's `recoveries` (its value). What each one does and the evidence for it is in
docs/control.md ("Recoveries").
"""

from __future__ import annotations

from enum import StrEnum

from graspfill.control.records import FailureKind


class Recovery(StrEnum):
    OTHER_HOLE = "another hole"
    """The nearest other free hole the cartridge fits, with a fill planned from this P3 without a detour."""
    WITH_DETOUR = "a detour round the base"
    """This hole, then the others, allowing a detour round the base with the cartridge held (only where
    `ControllerConfig.detour_with_cartridge` allows it)."""
    ANOTHER_P3 = "another P3"
    """The other clearance waypoint (round the base instead of over the chord, or back) and a fill of any fitting
    free hole planned from there."""
    PUT_BACK = "put back"
    """Set the cartridge down where it was picked, open, lift: the cycle ends, the cartridge stays available."""
    BACK_OUT_AND_RETRY = "backed out and inserted again"
    """Out along the hole axis, measure in the hand, back to P3, look at the hole again and plan the fill anew
    (up to `ControllerConfig.max_insert_attempts` insertions in all)."""
    TAKE_FURTHER_IN = "rear end taken further in"
    """Open and close a pad's length further in each time behind a released cartridge whose rear end was not
    between the fingers."""
    RETRY_GRASP = "grasp tried again"
    """Put back what was grasped, look at the platform again and pick anew (up to `max_grasp_attempts`)."""


RECOVERIES: dict[FailureKind, tuple[Recovery, ...]] = {
    FailureKind.GRASP_FAILED: (Recovery.PUT_BACK, Recovery.RETRY_GRASP),
    FailureKind.FILL_REFUSED: (Recovery.OTHER_HOLE, Recovery.WITH_DETOUR, Recovery.ANOTHER_P3, Recovery.PUT_BACK),
    FailureKind.INSERTION_BLOCKED: (Recovery.BACK_OUT_AND_RETRY, Recovery.PUT_BACK),
    FailureKind.TURNED_IN_GRIP: (Recovery.PUT_BACK,),
    FailureKind.LOST_AT_HOLE: (Recovery.TAKE_FURTHER_IN,),
    # A move refused with a cartridge in the hand (before it started): set it down where it was picked, if that
    # is safe from where the arm stands, and only the cycle ends (`cycle._put_back_after`).
    FailureKind.MOVE_REFUSED: (Recovery.PUT_BACK,),
    FailureKind.UNREACHABLE: (Recovery.PUT_BACK,),
}
"""Kinds not listed have no recovery: the failure is recorded as it happens."""

FIRST_ATTEMPT_ONLY: frozenset[Recovery] = frozenset({Recovery.OTHER_HOLE, Recovery.WITH_DETOUR})
"""Recoveries of a refused fill tried only before the first insertion: once an insertion has been tried and the
hole looked at again, the fill stays with that hole unless it is planned from another P3."""


def recoveries_for(kind: FailureKind, first_attempt: bool = True) -> tuple[Recovery, ...]:
    """The recoveries to try for a failure of `kind`, in order."""
    listed = RECOVERIES.get(kind, ())
    return listed if first_attempt else tuple(r for r in listed if r not in FIRST_ATTEMPT_ONLY)
