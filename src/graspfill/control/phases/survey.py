"""Surveying the platform: which views to look from, and the first pick that fits a free hole and passes.

P2 first; while nothing there can be picked, the other views in turn (`platform_views`), with the looks that a
view's outcome asks for inserted after it: a blinded view again a little further from the base, a closer look
over a cartridge whose ends were not both seen. After the views, the fallbacks: a cartridge seen by one end
from P2, then a look over a pick whose fingers' place lay off the frame it was planned in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.matching import fingers_have_room, match_grasps_to_holes, seen_cartridges, with_other_holes
from graspfill.control.perceive import in_view, one_end_extent
from graspfill.control.phases.transfer import plan_clearance
from graspfill.control.phases.views import look_at_platform, without_back_via
from graspfill.control.poses import grasp_shift, pick_shifts, tcp_from_tool
from graspfill.control.records import FailureKind
from graspfill.control.rig import Rig, Start
from graspfill.control.state import CycleState, Hand, PlatformView
from graspfill.control.steps import plan_pick
from graspfill.control.types import InfeasiblePlan, InHand, Match, Step, StepName
from graspfill.errors import InputError, SafetyViolation
from graspfill.frames import Matrix4, invert, make_transform, rot_z
from graspfill.interfaces import RGBDFrame


@dataclass(frozen=True)
class Pick:
    """A pick that passed the checks: the match, its checked steps and the cartridge's planned pose in the hand."""

    match: Match
    steps: list[Step]
    planned_hand: InHand


@dataclass(frozen=True)
class Refusal:
    """Why no pick came of a look (`kind` decides what the cycle does: see records.STOPPING)."""

    kind: FailureKind
    detail: str


@dataclass(frozen=True)
class _Choice:
    pick: Pick | None
    refusal: str | None
    """The first refusal's reason; None with no pick when no cartridge has room for the fingers."""
    blind: tuple[list[Match], NDArray[np.float64]] | None
    """A pick refused because its fingers' place lay off the frame: the matches and that place (TCP position)."""


def platform_views(rig: Rig) -> list[Matrix4]:
    """P2, then views over the platform's four quarters (the 0.3 m view covers part of the platform only),
    then P2 with the camera turned a quarter turn either way about its axis.

    The turned views come last, for a cartridge none of the others showed: the arm reaches them in another
    configuration, which keeps its own forearm out of the view (a cell's last cartridge lay under it at P2,
    between the quarters' views), and the strips of the frame that the grasp network's square crop leaves out
    then run the other way over the platform. The network was trained on views at every roll."""
    hx, hy = (float(v) / 2.0 for v in rig.cell.platform_half)
    views = [rig.P2]
    for dx, dy in ((-hx, -hy), (hx, -hy), (-hx, hy), (hx, hy)):
        V = rig.P2.copy()
        V[:2, 3] += (dx, dy)
        views.append(V)
    T_camera = rig.P2 @ rig.T_tool_camera
    for turn in (-np.pi / 2.0, np.pi / 2.0):
        views.append(T_camera @ make_transform(rot_z(turn)) @ invert(rig.T_tool_camera))
    return views


# What a view shows when the platform offers nothing for the free holes (from P2: FailureKind.PLATFORM_EMPTY).
NO_GRASP = "no grasp detected on the platform"
NO_FITTING_CARTRIDGE = "no detected cartridge fits a free hole"
NO_ROOM = "no detected cartridge leaves room for the fingers beside it"


def find_pick(
    rig: Rig, state: CycleState, holes: list[BaseHole], unavailable: set[int]
) -> tuple[CycleState, Pick | Refusal]:
    """Look at the platform from P2 and, while nothing there can be picked, from the other platform views: the
    first pick that fits a free hole, leaves the fingers room and passes the checks, or why none did (the
    reason from P2 when no view did better)."""
    reasons: list[tuple[FailureKind, str]] = []
    views = platform_views(rig)
    remembered = list(state.platform.grasps)  # the last cycle's view: its cartridges lie there unless picked

    def ways(matches: list[Match]) -> list[Match]:
        return with_other_holes(matches, holes, rig.params, sorted(unavailable), rig.config.holes_per_pick)

    closer_looks = 0
    # The first view's matches with one end seen at most, and what it saw: the fallback when no closer look or
    # other view finds better (in the lab the look straight over a cell's last cartridge found no grasp on it
    # at all, 15 of 94 attempts with nothing picked).
    one_end_only: tuple[list[Match], PlatformView] | None = None
    moved_out: list[Matrix4] = []  # views tried again further from the base after a blinded frame
    blind: tuple[list[Match], NDArray[np.float64]] | None = None
    k = -1
    while k + 1 < len(views):
        k += 1
        view = views[k]
        try:
            state, grasps = look_at_platform(rig, state, view)
        except SafetyViolation as exc:  # a view the arm cannot reach safely from here: the next one
            state = without_back_via(state)
            reasons.append((FailureKind.NO_PICK, f"view {k} refused: {exc}"))
            continue
        except InputError as exc:  # a blinded frame (no valid depth): look from the next view
            state = without_back_via(state)
            reasons.append((FailureKind.NO_PICK, f"no usable frame at view {k}: {exc}"))
            if not any(view is v for v in moved_out):
                # Near the base the arm's own upper link fills the view; the quarter is looked at from a little
                # further out instead (a field cell's last cartridge lay in it, never seen).
                moved_out.append(moved_away(view, rig.config.blinded_view_shift))
                views.insert(k + 1, moved_out[-1])
            continue
        if not grasps:
            reasons.append((FailureKind.PLATFORM_EMPTY, NO_GRASP))
            continue
        matches = rig.timed(
            lambda g=grasps: match_grasps_to_holes(g, holes, rig.params, rig.geometry, sorted(unavailable))
        )
        if not matches:
            reasons.append((FailureKind.PLATFORM_EMPTY, NO_FITTING_CARTRIDGE))
            continue
        if all(m.grasp.extent is None for m in matches):
            if closer_looks < rig.config.closer_looks:
                # Not both ends of any of them in view: look again from straight over the best one's middle as
                # far as one end seen tells it (else over the grasp), next.
                closer_looks += 1
                if one_end_only is None:
                    one_end_only = (matches, state.platform)
                best = matches[0].grasp
                views.insert(k + 1, view_over(rig, middle_guess(rig, best, state.platform.frame), best.axis_direction))
                reasons.append((FailureKind.NO_PICK, "not both ends of a fitting cartridge in view"))
                continue
            # Looked closer and still not: one end seen and the kind's length will do (a walk that ran on into a
            # neighbour misplaces the middle, which a put-back costs; cluttered late in a run, most cartridges
            # lie so).
            matches = with_one_end(rig, matches, state.platform.frame)
        state, choice = choose_pick(rig, state, ways(matches), transfer=True)
        blind = blind or choice.blind
        if choice.pick is not None:
            return state, choice.pick
        if choice.refusal is None:
            reasons.append((FailureKind.PLATFORM_EMPTY, NO_ROOM))
        else:
            reasons.append((FailureKind.NO_PICK, f"pick refused before moving: {choice.refusal}"))
    if one_end_only is not None:
        matches, platform = one_end_only
        state = replace(state, platform=platform)
        state, choice = choose_pick(rig, state, ways(with_one_end(rig, matches, platform.frame)), transfer=True)
        blind = blind or choice.blind
        if choice.pick is not None:
            return state, choice.pick
        reasons.append((FailureKind.NO_PICK, f"one end seen: {choice.refusal or 'no room for the fingers'}"))
    if blind is not None:
        # A pick whose fingers' place was off the frame it was planned in (one end of a cartridge seen, the pads
        # planned near the other): look over that place and check the room there.
        matches, point = blind
        try:
            state, _ = look_at_platform(rig, state, view_over(rig, point))
        except (SafetyViolation, InputError) as exc:
            state = without_back_via(state)
            reasons.append((FailureKind.NO_PICK, f"the look over the pick refused: {exc}"))
        else:
            state, choice = choose_pick(rig, state, ways(matches), transfer=True)
            if choice.pick is not None:
                return state, choice.pick
            reasons.append(
                (FailureKind.NO_PICK, f"looked over the pick: {choice.refusal or 'no room for the fingers'}")
            )
    for grasp in remembered[: rig.config.remembered_looks]:
        # Seen before and not found now: looked at from straight over where it lay (measured: a lab cell's last
        # cartridge, 6 cm from the platform's edge nearest the base, was under the arm's own links in every
        # view of the next cycle, found before by a closer look over it; variety seed 9529).
        try:
            state, grasps = look_at_platform(rig, state, view_over(rig, grasp.position, grasp.axis_direction))
        except (SafetyViolation, InputError) as exc:
            state = without_back_via(state)
            reasons.append((FailureKind.NO_PICK, f"the look over a cartridge seen before refused: {exc}"))
            continue
        matches = match_grasps_to_holes(grasps, holes, rig.params, rig.geometry, sorted(unavailable))
        if not matches:
            continue
        state, choice = choose_pick(rig, state, ways(matches), transfer=True)
        if choice.pick is not None:
            return state, choice.pick
        reasons.append((FailureKind.NO_PICK, f"looked over a cartridge seen before: {choice.refusal or NO_ROOM}"))
    return state, _refusal(reasons)


def _refusal(reasons: list[tuple[FailureKind, str]]) -> Refusal:
    """P2's reason (and kind) first, then the other views' distinct ones."""
    if not reasons:
        return Refusal(FailureKind.NO_PICK, "no platform view")
    kind, first = reasons[0]
    if len(reasons) == 1:
        return Refusal(kind, first)
    distinct = list(dict.fromkeys(detail for _, detail in reasons[1:]))
    return Refusal(kind, f"{first} (in {len(reasons) - 1} other views: {'; '.join(distinct)})")


def choose_pick(
    rig: Rig, state: CycleState, matches: Sequence[Match], start: Start | None = None, transfer: bool = False
) -> tuple[CycleState, _Choice]:
    """The best match whose planned pick leaves the fingers room (seen in the last platform frame) and passes
    the safety check from `start` (default: where the arm is), with the cartridges seen beside it as the scene's
    obstacles; else the first refusal's reason, or none when no cartridge has room for the fingers. `transfer`:
    and from whose planned lift a move to P3 for its hole can be planned (`transfer.plan_clearance`), so that
    no cartridge is picked only to be put back."""
    T_start, q_start = start or rig.here()
    refusal: str | None = None
    blind: tuple[list[Match], NDArray[np.float64]] | None = None
    if all(m.grasp.extent is None for m in matches):
        # Neither end of any of them in view: where along the cartridge the fingers would close is a guess (the
        # network's grasp point can lie anywhere along it; seen 8-12 cm off its middle, past its end).
        return state, _Choice(None, "no end of a fitting cartridge in view, so not where its middle is", None)
    config, geometry, params = rig.config, rig.geometry, rig.params
    frame = state.platform.frame
    top = float(rig.cell.platform_center[2])
    for match in matches:
        if match.grasp.extent is None:
            continue
        state = state.with_obstacles(seen_cartridges(list(state.platform.grasps), match.grasp, config.length_for, top))
        length = config.length_for(match.grasp.opening)
        base = grasp_shift(length, geometry, params)
        # The planned place along the cartridge first, then nearer its middle and further back: a neighbour
        # lying at an angle may leave the fingers room a few centimetres along.
        rear_most = length / 2.0 - geometry.pad_half_length - config.slide_end_margin
        for shift in pick_shifts(base, config.pick_slides, rear_most):
            try:
                planned, hand = _plan_pick(rig, match, length, shift, params.approach_height)
            except InfeasiblePlan as exc:
                refusal = refusal or str(exc)
                break
            pick = next(s for s in planned if s.name == StepName.PICK)
            width = next(s.width for s in planned if s.name == StepName.OPEN_FOR_PICK) or match.grasp.opening
            T_pick_tcp = tcp_from_tool(pick.target, geometry)
            if frame is not None and not fingers_have_room(
                T_pick_tcp, match.grasp.opening, width, frame, rig.T_tool_camera, geometry
            ):
                if blind is None and not in_view(frame, rig.T_tool_camera, T_pick_tcp[:3, 3]):
                    blind = (list(matches), T_pick_tcp[:3, 3].copy())
                continue
            # Lower approaches where the paper's 0.2 m above the pick is out of reach (a cartridge at the
            # platform's far corners, 0.47 m out from the base axis).
            error: SafetyViolation | None = None
            for approach in (params.approach_height, *config.approach_fallbacks):
                if approach != params.approach_height:
                    planned, hand = _plan_pick(rig, match, length, shift, approach)
                try:
                    checked = rig.feasibility.check(planned, T_start, state.hand.in_hand, state.scene)
                    checked, q_lift = rig.feasibility.follow(checked, T_start, q_start, None, state.scene)
                    if transfer:
                        way_to_p3(rig, state, match, checked, hand, q_lift)
                    return state, _Choice(Pick(match, checked, hand), None, blind)
                except SafetyViolation as exc:
                    error = error or exc
            refusal = refusal or str(error)
            break
    return state, _Choice(None, refusal, blind)


def way_to_p3(
    rig: Rig, state: CycleState, match: Match, pick: Sequence[Step], hand: InHand, q_lift: np.ndarray | None
) -> None:
    """Raise SafetyViolation where no move to P3 for the match's hole can be planned from the pick's lift with the
    cartridge held as planned (the first way that goes on into the hole will do: the run chooses its own at the
    lift)."""
    T_lift = next(s.target for s in reversed(pick) if s.action == "move")
    holding = state.with_hand(Hand.holding(hand))
    try:
        plan_clearance(rig, holding, match.hole, hand, T_lift, start=(T_lift, q_lift), first_way=True)
    except InfeasiblePlan as exc:
        raise SafetyViolation(f"no way from the lift to P3 for hole {match.hole_index}: {exc}") from exc


def _plan_pick(rig: Rig, match: Match, length: float, shift: float, approach: float) -> tuple[list[Step], InHand]:
    params = replace(rig.params, grasp_shift=shift, approach_height=approach)
    return plan_pick(
        match.grasp, length, rig.geometry, params, rig.cell.limits, rig.P2[:3, :3], front_toward=match.hole.point
    )


def with_one_end(rig: Rig, matches: Sequence[Match], frame: RGBDFrame | None) -> list[Match]:
    """The matches with their extents measured from a platform frame, one end seen being enough."""
    return [replace(m, grasp=replace(m.grasp, extent=one_end_extent(rig, m.grasp, frame))) for m in matches]


def middle_guess(rig: Rig, grasp: BaseGrasp, frame: RGBDFrame | None) -> NDArray[np.float64]:
    """Where a cartridge's middle is from the one end of it seen in a platform frame and its kind's length; the
    grasp point when no end is seen."""
    one_end = one_end_extent(rig, grasp, frame)
    if one_end is None:
        return np.asarray(grasp.position, dtype=float)
    back, forward = one_end
    return np.asarray(grasp.position, dtype=float) + np.asarray(grasp.axis_direction) * (forward - back) / 2.0


def moved_away(view: Matrix4, distance: float) -> Matrix4:
    """The view moved level by `distance` away from the base axis."""
    V = np.array(view, dtype=float)
    out = np.array([V[0, 3], V[1, 3], 0.0])
    V[:3, 3] += distance * out / max(float(np.linalg.norm(out)), 1e-9)
    return V


def view_over(rig: Rig, point: NDArray[np.float64], along: NDArray[np.float64] | None = None) -> Matrix4:
    """P2 moved level so that the wrist camera's optical axis meets the platform at `point`. Where the arm cannot
    reach that pose (a cartridge lying near the base axis), the view is moved out from the base axis, square
    to the cartridge's axis `along` when given, a few centimetres at a time. (Turning the view so that the
    cartridge lies along the image's width was tried: the grasp network then found nothing on it in two of 12
    field cells, and the arm's own upper link came into view.)"""
    V = rig.P2.copy()
    T_cam = V @ rig.T_tool_camera
    ray = T_cam[:3, 2]
    if abs(float(ray[2])) < 1e-6:
        return V
    t = (float(point[2]) - float(T_cam[2, 3])) / float(ray[2])
    hit = T_cam[:3, 3] + t * ray
    V[:2, 3] += np.asarray(point[:2], dtype=float) - hit[:2]
    out = np.array([V[0, 3], V[1, 3], 0.0])
    if along is not None:
        flat = np.array([along[0], along[1], 0.0]) / max(float(np.hypot(along[0], along[1])), 1e-9)
        out -= float(out @ flat) * flat
    out /= max(float(np.linalg.norm(out)), 1e-9)
    for shift in (0.0, 0.03, 0.06, 0.09):
        W = V.copy()
        W[:3, 3] += shift * out
        if rig.robot.is_reachable(W):
            return W
    return V
