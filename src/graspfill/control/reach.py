"""The reach survey: before the first motion of a charge, which detected holes the arm can charge from the
platform and which of the cartridges seen it can pick, each refusal with what a person can change.

For each hole a whole cycle is planned as a run plans it, nothing moved: the pick of a cartridge seen on the
platform that fits the hole (`survey.choose_pick`, best first), the move to P3 from its lift
(`transfer.plan_clearance`) and the fill from P3 (`fill_plan.plan_fill`: the insertion, the release and the push
to depth), each checked and followed on the arm from where the run would have it. A hole is chargeable when one
such cycle passes. Where no cartridge seen fits the hole or can be picked, a cartridge of a kind that fits it,
lying at the platform's centre, stands in for it (the hole's question is the transfer and the fill). A refusal
is told by what the check found (`SafetyViolation.cause`), at which part of the cycle, and what to change.

The run (`cycle.run`) surveys after its first look at the face and at the platform (P2), charges the chargeable
holes and records the others as `refused_up_front`; `graspfill plan` and the dry run print the same table.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from graspfill import cell_limits
from graspfill.config import CellSpec
from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.matching import fits
from graspfill.control.phases.fill_plan import plan_fill
from graspfill.control.phases.survey import choose_pick, with_one_end
from graspfill.control.phases.transfer import MAX_P3, plan_clearance
from graspfill.control.phases.views import look_at_platform, without_back_via
from graspfill.control.rig import Rig, Start
from graspfill.control.state import CycleState, Hand, PlatformView
from graspfill.control.types import CyclePlan, InfeasiblePlan, Match, Step, StepName
from graspfill.errors import Cause, InputError, SafetyViolation
from graspfill.interfaces import RGBDFrame


@dataclass(frozen=True)
class HoleReach:
    """Whether one detected hole can be charged from the platform, and why not."""

    index: int
    point: tuple[float, float, float]
    diameter: float | None
    chargeable: bool
    reason: str | None = None
    """For a person: the part of the cycle refused, what the check found and what to change."""
    cause: Cause | None = None
    detail: str | None = None
    """The refusal as the check worded it."""
    planned_with: str | None = None
    """The cartridge the cycle was planned with ("cartridge 2", or a stand-in at the platform's centre)."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "hole_index": self.index,
            "point": [round(v, 4) for v in self.point],
            "diameter_mm": None if self.diameter is None else round(self.diameter * 1000.0, 1),
            "chargeable": self.chargeable,
            "reason": self.reason,
            "cause": None if self.cause is None else self.cause.value,
            "detail": self.detail,
            "planned_with": self.planned_with,
        }


@dataclass(frozen=True)
class CartridgeReach:
    """Whether one cartridge seen on the platform can be picked for a hole it fits, and why not."""

    index: int
    position: tuple[float, float, float]
    diameter: float
    pickable: bool
    fits_holes: tuple[int, ...] = ()
    reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "cartridge_index": self.index,
            "position": [round(v, 4) for v in self.position],
            "diameter_mm": round(self.diameter * 1000.0, 1),
            "pickable": self.pickable,
            "fits_holes": list(self.fits_holes),
            "reason": self.reason,
        }


@dataclass
class ReachSurvey:
    """The survey's table: every detected hole and every cartridge seen, and the cell's limits it checked."""

    holes: list[HoleReach] = field(default_factory=list)
    cartridges: list[CartridgeReach] = field(default_factory=list)
    limits: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    note: str | None = None
    """What the survey could not see (no platform view, a blinded frame)."""
    plans: list[CyclePlan] = field(default_factory=list, repr=False)
    """The cycle that passed for each chargeable hole (the dry run prints them)."""

    @property
    def chargeable(self) -> list[int]:
        return [h.index for h in self.holes if h.chargeable]

    @property
    def refused(self) -> list[HoleReach]:
        return [h for h in self.holes if not h.chargeable]

    @property
    def pickable(self) -> list[int]:
        return [c.index for c in self.cartridges if c.pickable]

    def to_dict(self) -> dict[str, Any]:
        return {
            "holes": [h.to_dict() for h in self.holes],
            "cartridges": [c.to_dict() for c in self.cartridges],
            "holes_chargeable": len(self.chargeable),
            "holes_refused": len(self.refused),
            "cartridges_pickable": len(self.pickable),
            "limits": self.limits,
            "seconds": self.seconds,
            "note": self.note,
        }

    def format(self) -> str:
        """The survey as a plain-text table, for a person."""
        lines = [f"reach survey ({self.seconds:.1f} s of planning, nothing moved)"]
        if self.note:
            lines.append(f"  note: {self.note}")
        ws = self.limits.get("workspace")
        if ws:
            lines.append(
                f"  workspace box min {tuple(ws['min'])} max {tuple(ws['max'])} ({self.limits.get('workspace_from')}; "
                f"floor at z = {self.limits.get('floor_z')} m); keep out: "
                + ", ".join(z["name"] for z in self.limits.get("keep_out", []))
            )
        lines.append("  hole  point (m)                  Ø mm   chargeable  why not")
        for h in self.holes:
            p = "(" + ", ".join(f"{v:+.3f}" for v in h.point) + ")"
            d = "  -  " if h.diameter is None else f"{h.diameter * 1000:5.1f}"
            lines.append(f"  {h.index:>4}  {p:<26} {d}  {'yes' if h.chargeable else 'NO':<10}  {h.reason or ''}")
        lines.append("  cartridge  position (m)               Ø mm   pickable  fits holes  why not")
        for c in self.cartridges:
            p = "(" + ", ".join(f"{v:+.3f}" for v in c.position) + ")"
            holes = ",".join(str(i) for i in c.fits_holes) or "-"
            lines.append(
                f"  {c.index:>9}  {p:<26} {c.diameter * 1000:5.1f}  {'yes' if c.pickable else 'NO':<8}  "
                f"{holes:<10}  {c.reason or ''}"
            )
        if not self.cartridges:
            lines.append("  (no cartridge seen)")
        lines.append(
            f"  {len(self.chargeable)} of {len(self.holes)} holes chargeable, "
            f"{len(self.pickable)} of {len(self.cartridges)} cartridges pickable"
        )
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- planning


def plan_cycle(rig: Rig, state: CycleState, match: Match, start: Start, quick: bool = False) -> CyclePlan:
    """One cycle as the run plans it from `start` (the arm at P2), nothing moved: the pick (`choose_pick`), the
    move to P3 from its lift (`plan_clearance`) and the fill from P3 (`plan_fill`), with the cartridge as the
    pick plans it in the hand. Raises SafetyViolation or InfeasiblePlan where refused. `quick`: P3 is the first
    that goes on into the hole straight (then the run's quickest, where the fill from the first fails)."""
    if match.grasp.extent is None:  # both ends not seen from P2: as the run after its closer looks
        (match,) = with_one_end(rig, [match], state.platform.frame)
    state, choice = choose_pick(rig, state, [match], start=start)
    if choice.pick is None:
        raise _PickRefused(choice.refusal or "no room for the fingers beside it")
    pick = choice.pick
    nominal = pick.planned_hand
    state = state.with_hand(Hand.holding(nominal))
    T_lift = pick.steps[-1].target
    lift = _start_after(rig, pick.steps, start, state)
    held = state
    # A P3 that goes on into the hole straight first (the quickest is the run's business; searching all of them
    # for each hole made the survey take 25 s a hole), then, where the fill from it fails, the run's own choice
    # and every other P3 the run could go on to (`transfer.from_another_p3`): a hole is refused only when the
    # fill fails from each (seen: refused from the quickest P3, charged from the other one).
    tried: list[np.ndarray] = []
    first_error: Exception | None = None
    for attempt in range(MAX_P3):
        try:
            state, p3, q_p3 = plan_clearance(
                rig, held, match.hole, nominal, T_lift, start=lift, first_way=quick and attempt == 0, skip=tried
            )
        except SafetyViolation:
            if first_error is None:
                raise
            break
        try:
            # From the other P3s as the run's recovery plans (`transfer.from_another_p3`): no detour on the way.
            fill = plan_fill(rig, state, match.hole, nominal, T_lift, allow_detour=attempt == 0,
                             start=(p3[-1].target, q_p3))  # fmt: skip
        except (SafetyViolation, InfeasiblePlan) as exc:
            first_error = first_error or exc
            tried.append(p3[-1].target)
            continue
        return CyclePlan(match=match, in_hand=nominal, steps=[*pick.steps, *p3, *fill])
    assert first_error is not None
    raise first_error


CUT_OFF_NOTE = (
    "seen cut off by the frame's edge, its size and centre uncertain (a run looks at such a hole again, centred "
    "in the frame, before its survey)"
)


class _PickRefused(SafetyViolation):
    """The pick itself was refused (the cartridge's problem, not the hole's)."""


def _start_after(rig: Rig, steps: Sequence[Step], start: Start, state: CycleState) -> Start:
    """Where checked steps end: the last move's pose and the arm's configuration there."""
    _, q_end = rig.feasibility.follow(steps, start[0], start[1], None, state.scene)
    T_end = next(s.target for s in reversed(steps) if s.action == "move")
    return T_end, q_end


def start_at(rig: Rig, T: np.ndarray) -> Start:
    """A plan's start at pose `T`, with the arm's configuration there where the robot has IK."""
    abilities = rig.feasibility.abilities
    q_now = abilities.joints()
    ik = abilities.joint_ik
    q = None if ik is None or q_now is None else ik(T, q_now)
    return np.asarray(T, dtype=float), None if q is None else np.asarray(q, dtype=float)


def survey_reach(
    rig: Rig,
    state: CycleState,
    holes: Sequence[BaseHole],
    grasps: Sequence[BaseGrasp],
    frame: RGBDFrame | None,
    start: Start,
    tries: int = 2,
    note: str | None = None,
) -> ReachSurvey:
    """The survey from `start` (the arm at P2), with the face as `state` has it, the holes detected and the
    cartridges seen in `frame` (`grasps`, one per cartridge, best first). Nothing moves."""
    t0 = time.perf_counter()
    params = rig.params
    state = replace(state, platform=PlatformView(frame, tuple(grasps)), hand=Hand.empty())
    out = ReachSurvey(limits=cell_limits.describe(rig.cell), note=note)
    pickable: dict[int, bool] = {}
    for gi, grasp in enumerate(grasps):
        fitting = tuple(j for j, h in enumerate(holes) if fits(grasp.opening, h, params))
        position = tuple(float(v) for v in grasp.position)
        if not fitting:
            sizes = sorted({round(h.diameter * 1000.0) for h in holes if h.diameter is not None})
            reason = (
                f"fits no detected hole: Ø{grasp.opening * 1000:.0f} mm, the holes Ø{', '.join(map(str, sizes))} mm "
                f"({params.min_clearance * 1000:.0f} mm of clearance needed)"
            )
            out.cartridges.append(CartridgeReach(gi, position, grasp.opening, False, (), reason))  # type: ignore[arg-type]
            continue
        nearest = min(fitting, key=lambda j: float(np.linalg.norm(holes[j].point - grasp.position)))
        try:
            _pick(rig, state, Match(grasp, holes[nearest], gi, nearest), start)
            pickable[gi] = True
            out.cartridges.append(CartridgeReach(gi, position, grasp.opening, True, fitting))  # type: ignore[arg-type]
        except (SafetyViolation, InfeasiblePlan) as exc:
            pickable[gi] = False
            out.cartridges.append(
                CartridgeReach(gi, position, grasp.opening, False, fitting, explain(exc, rig.cell))  # type: ignore[arg-type]
            )
    for j, hole in enumerate(holes):
        reach = _hole_reach(rig, state, j, hole, grasps, pickable, start, tries, out.plans)
        if not reach.chargeable and hole.cut_off:
            # The run looks at such a hole again from a view centred on it before it surveys; a dry run does not.
            reach = replace(reach, reason=f"{CUT_OFF_NOTE}; {reach.reason}")
        out.holes.append(reach)
    out.seconds = time.perf_counter() - t0
    return out


def survey_here(rig: Rig, state: CycleState, holes: Sequence[BaseHole]) -> tuple[CycleState, ReachSurvey]:
    """The run's survey, after the face has been looked at: to P2, look at the platform, survey from there. A P2
    the arm cannot reach safely, or a blinded frame, leaves the cartridges unseen (the holes are planned with
    stand-ins); a protective stop on the way there is raised (`execute.ProtectiveStop`)."""
    note = None
    try:
        state, grasps = look_at_platform(rig, state, rig.P2)
        frame = state.platform.frame
    except (SafetyViolation, InputError) as exc:
        state = without_back_via(state)
        grasps, frame, note = [], None, f"no platform view from P2 ({exc}): holes planned with stand-ins"
    start = rig.here() if note is None else start_at(rig, rig.P2)
    survey = rig.timed(lambda: survey_reach(rig, state, holes, grasps, frame, start, note=note))
    return state, survey


def _pick(rig: Rig, state: CycleState, match: Match, start: Start) -> None:
    if match.grasp.extent is None:
        (match,) = with_one_end(rig, [match], state.platform.frame)
    _, choice = choose_pick(rig, state, [match], start=start)
    if choice.pick is None:
        raise _PickRefused(choice.refusal or "no room for the fingers beside it")


def _hole_reach(
    rig: Rig,
    state: CycleState,
    j: int,
    hole: BaseHole,
    grasps: Sequence[BaseGrasp],
    pickable: dict[int, bool],
    start: Start,
    tries: int,
    plans: list[CyclePlan],
) -> HoleReach:
    point = tuple(float(v) for v in hole.point)
    candidates = [gi for gi, g in enumerate(grasps) if pickable.get(gi) and fits(g.opening, hole, rig.params)]
    refusal: Exception | None = None
    for gi in candidates[:tries]:
        try:
            plans.append(plan_cycle(rig, state, Match(grasps[gi], hole, gi, j), start, quick=True))
            return HoleReach(j, point, hole.diameter, True, planned_with=f"cartridge {gi}")  # type: ignore[arg-type]
        except _PickRefused:
            continue
        except (SafetyViolation, InfeasiblePlan) as exc:
            refusal = refusal or exc
    if refusal is None:
        # No cartridge seen that fits it can be picked: a stand-in of a fitting kind at the platform's centre.
        stand_ins = _stand_ins(rig, hole)
        if not stand_ins:
            kinds = sorted({round(d * 1000.0) for d, _ in rig.config.cartridge_sizes})
            read = "" if hole.diameter is None else f"read Ø{hole.diameter * 1000:.0f} mm, "
            return HoleReach(
                j, point, hole.diameter, False,  # type: ignore[arg-type]
                reason=f"no cartridge kind of the cell fits it ({read}the cartridges Ø"
                f"{', '.join(map(str, kinds)) or '?'} mm need {rig.params.min_clearance * 1000:.0f} mm of "
                "clearance): drill it wider, or look at it again if it was misread",
            )  # fmt: skip
        empty = replace(state, platform=PlatformView(None, ()))
        for grasp in stand_ins:
            what = f"a Ø{grasp.opening * 1000:.0f} mm stand-in at the platform's centre"
            try:
                plans.append(plan_cycle(rig, empty, Match(grasp, hole, -1, j), start, quick=True))
                return HoleReach(j, point, hole.diameter, True, planned_with=what)  # type: ignore[arg-type]
            except (SafetyViolation, InfeasiblePlan) as exc:
                refusal = refusal or exc
    assert refusal is not None
    cause = getattr(refusal, "cause", None)
    return HoleReach(
        j, point, hole.diameter, False, reason=explain(refusal, rig.cell), cause=cause, detail=str(refusal),  # type: ignore[arg-type]
    )  # fmt: skip


def _stand_ins(rig: Rig, hole: BaseHole) -> list[BaseGrasp]:
    """A cartridge of each kind that fits the hole, lying across the platform's centre (its axis along base y),
    as a grasp with both ends seen."""
    x, y, z = (float(v) for v in rig.cell.platform_center)
    kinds = rig.config.cartridge_sizes or ((0.032, rig.config.default_length),)
    out = []
    for diameter, length in sorted(kinds, key=lambda k: -k[0]):
        if not fits(diameter, hole, rig.params):
            continue
        position = np.array([x, y, z + diameter])
        out.append(BaseGrasp(position, 0.0, diameter, 1.0, rig.cell.view_distance, extent=(length / 2, length / 2)))
    return out


# ---------------------------------------------------------------------------------------------- the reasons


CORE_RADIUS = 0.13
"""A UR3's flange cannot be nearer its base axis than about this (`benchmarks/cell_reach.py`, docs/control.md)."""
NEAR_CORE = 0.05
"""Within this of the core a refused pose is told as the core's: how near the axis the flange can go depends on
the hand's turn (seen: a push refused 0.14 m from the base axis, told as beyond the arm's 0.59 m reach)."""

_PICK = {StepName.ABOVE_PICK, StepName.NEAR_PICK, StepName.PICK, StepName.LIFT, StepName.OPEN_FOR_PICK}
_INSERT = {StepName.IN_FRONT_OF_HOLE, StepName.NEAR_HOLE, StepName.INSERT, StepName.RELEASE, StepName.LET_GO,
           StepName.BACK_OFF}  # fmt: skip


def phase_of(step: str | None) -> str:
    """The part of the cycle a step belongs to, in words."""
    if step is None:
        return "the fill"
    base = step.split("_via")[0].removesuffix("_base")
    if base in _PICK:
        return "the pick"
    if base == StepName.CLEARANCE_P3:
        return "the move to P3 over the platform and the hole"
    if base in _INSERT:
        return "the insertion"
    if base in (StepName.FACE_VIEW_P1, StepName.PLATFORM_VIEW_P2, StepName.HOME):
        return "the move to a view"
    return "the push to depth"


def explain(exc: Exception, cell: CellSpec | None = None) -> str:
    """A refusal in words a person can act on: which part of the cycle, what the check found, what to change
    (`cell`: the limits it was checked against, to name them)."""
    cause = getattr(exc, "cause", None)
    step = getattr(exc, "step", None)
    point = getattr(exc, "point", None)
    phase = phase_of(step)
    where = "" if point is None else " at (" + ", ".join(f"{v:.2f}" for v in point) + ") m"
    if isinstance(exc, _PickRefused):
        return f"the pick: {exc}"
    box = cell_limits.workspace(cell) if cell is not None else None
    if cause is Cause.WORKSPACE and point is not None and box is not None and point[2] < box.min[2]:
        return (
            f"{phase} takes the hand down to z = {point[2]:.2f} m, below the workspace box's floor (the cell's "
            f"floor + {cell_limits.FLOOR_MARGIN:.2f} m): raise the face, or state the floor's height (cell.floor_z)"
        )
    if cause is Cause.WORKSPACE:
        return f"{phase} leaves the workspace box{where}: move the face nearer the robot, or widen cell.workspace"
    if cause is Cause.KEEP_OUT:
        zones = cell_limits.keep_out(cell) if cell is not None and point is not None else []
        inside = [k for k, z in enumerate(zones) if z.contains(point)]
        zone = cell_limits.keep_out_name(cell, inside[0]) if cell is not None and inside else "a keep-out zone"
        return f"{phase} enters {zone}{where}: move the face and the platform further apart"
    if cause is Cause.REACH and point is not None:
        r = float(np.hypot(point[0], point[1]))
        if r < CORE_RADIUS + NEAR_CORE:
            return (
                f"{phase} passes through or near the arm's unreachable core round its base axis ({r:.2f} m from "
                f"it){where}: move the face further out or turn it (cell.face_yaw_deg) so the hole's axis passes "
                "the base wider"
            )
        return (
            f"{phase} is out of the arm's reach{where} ({r:.2f} m from the base axis; a UR3's flange reaches "
            f"{cell_limits.ARM_REACH:.2f} m): move the face nearer the robot"
        )
    if cause is Cause.FOLLOW:
        return (
            f"the arm cannot follow {phase} on one configuration{where} (a singularity or a joint limit on the "
            "way): move the face, or turn it (cell.face_yaw_deg), so the hole's axis passes the base differently"
        )
    if cause is Cause.COLLISION:
        return (
            f"the arm or the cartridge would strike the cell in {phase}{where}: give the arm room there (move the "
            "face away from the platform and the floor, or raise it)"
        )
    if cause is Cause.FACE:
        return f"the hand would touch the face in {phase}{where}: the hole lies too near the face's edge or too steep"
    if cause is Cause.HELD_AT_FACE:
        return f"the held cartridge would touch the face in {phase}{where}: give the approach more room"
    if cause is Cause.HELD_NEAR_BASE:
        return (
            f"the held cartridge would pass too near the robot's base axis in {phase}{where}: move the face "
            "further from the robot's base, or turn it (cell.face_yaw_deg)"
        )
    if cause is Cause.DETOUR:
        return (
            f"{phase} is reached only by swinging round the robot's base with a cartridge in the hand (not "
            "allowed): place the face and the platform nearer each other round the robot"
        )
    if cause is Cause.SPEED:
        return f"{phase} needs a move over the cell's speed caps (cell.limits): {exc}"
    return str(exc)
