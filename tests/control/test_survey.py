"""The platform survey's fallbacks: a refused view, a blinded view looked at again further out, the look over a pick
planned off the frame."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from fakes import make_world
from test_controller import build

from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.phases import survey
from graspfill.control.records import FailureKind
from graspfill.control.state import PlatformView
from graspfill.errors import InputError, SafetyViolation

HOLE = BaseHole(point=np.array([0.42, 0.0, 0.20]), axis=np.array([1.0, 0.0, 0.0]), diameter=0.045)
GRASP = BaseGrasp(np.array([0.1, -0.3, 0.032]), 0.0, 0.032, 0.9, 0.3, extent=(0.06, 0.06))


def _looks(monkeypatch, outcomes):
    """Patch the survey's look at the platform: each call takes the next outcome (an exception to raise, or the
    grasps seen) and records the view it was asked for."""
    views = []

    def look(rig, state, view):
        views.append(np.asarray(view).copy())
        outcome = outcomes[min(len(views), len(outcomes)) - 1]
        if isinstance(outcome, Exception):
            raise outcome
        return replace(state, platform=PlatformView(object(), tuple(outcome))), list(outcome)

    monkeypatch.setattr(survey, "look_at_platform", look)
    return views


def _picks_anything(monkeypatch):
    def choose(rig, state, matches, start=None, transfer=False):
        return state, survey._Choice(survey.Pick(matches[0], [], None), None, None)

    monkeypatch.setattr(survey, "choose_pick", choose)


def test_a_refused_view_gives_way_to_the_next_and_a_blinded_one_is_looked_at_again_further_out(monkeypatch) -> None:
    controller, _, _ = build(make_world(1))
    rig = controller.rig
    views = _looks(monkeypatch, [SafetyViolation("step 'platform_view_P2': refused (test)"), InputError("blind"),
                                 [GRASP]])  # fmt: skip
    _picks_anything(monkeypatch)
    _, found = survey.find_pick(rig, controller.initial_state(), [HOLE], set())
    assert isinstance(found, survey.Pick)
    quarters = survey.platform_views(rig)
    np.testing.assert_allclose(views[0], quarters[0])  # P2, refused
    np.testing.assert_allclose(views[1], quarters[1])  # the first quarter, blinded
    expected = survey.moved_away(quarters[1], rig.config.blinded_view_shift)
    np.testing.assert_allclose(views[2], expected)  # ...looked at again 5 cm further from the base axis
    out = np.hypot(*views[2][:2, 3]) - np.hypot(*quarters[1][:2, 3])
    assert abs(out - rig.config.blinded_view_shift) < 1e-9


def test_no_view_gives_a_pick_the_refusal_names_p2_s_reason_and_kind(monkeypatch) -> None:
    controller, _, _ = build(make_world(1))
    _looks(monkeypatch, [[]])  # every view: nothing detected
    _, found = survey.find_pick(controller.rig, controller.initial_state(), [HOLE], set())
    assert isinstance(found, survey.Refusal) and found.kind is FailureKind.PLATFORM_EMPTY
    assert found.detail.startswith(survey.NO_GRASP) and "in 6 other views" in found.detail


def test_a_pick_planned_off_the_frame_is_checked_again_from_a_look_over_that_place(monkeypatch) -> None:
    controller, _, _ = build(make_world(1))
    rig = controller.rig
    place = np.array([0.12, -0.42, 0.016])
    views = _looks(monkeypatch, [[GRASP]])
    calls = []

    def choose(rig, state, matches, start=None, transfer=False):
        calls.append(len(views))
        if len(calls) <= len(survey.platform_views(rig)):  # every view: the fingers' place off the frame
            return state, survey._Choice(None, None, (list(matches), place))
        return state, survey._Choice(survey.Pick(matches[0], [], None), None, None)

    monkeypatch.setattr(survey, "choose_pick", choose)
    _, found = survey.find_pick(rig, controller.initial_state(), [HOLE], set())
    assert isinstance(found, survey.Pick)
    np.testing.assert_allclose(views[-1], survey.view_over(rig, place))  # the last look: over the pick's place


def test_a_cartridge_the_last_view_held_is_looked_for_from_over_where_it_lay(monkeypatch) -> None:
    """No view of this cycle finds anything, but the last cycle's view held a cartridge: the last look is from
    straight over where it lay, and it is picked from there (variety seed 9529: under the arm's own links in
    every view of the next cycle)."""
    controller, _, _ = build(make_world(1))
    rig = controller.rig
    n_views = len(survey.platform_views(rig))
    views = _looks(monkeypatch, [[]] * n_views + [[GRASP]])
    _picks_anything(monkeypatch)
    state = replace(controller.initial_state(), platform=PlatformView(None, (GRASP,)))
    _, found = survey.find_pick(rig, state, [HOLE], set())
    assert isinstance(found, survey.Pick) and len(views) == n_views + 1
    np.testing.assert_allclose(views[-1], survey.view_over(rig, GRASP.position, GRASP.axis_direction))
    # Nothing remembered (the run's first look, or the last view's cartridge taken since): no such look.
    views.clear()
    _, found = survey.find_pick(rig, controller.initial_state(), [HOLE], set())
    assert isinstance(found, survey.Refusal) and len(views) == n_views


def test_the_cartridge_filled_is_no_longer_remembered_on_the_platform(monkeypatch) -> None:
    """After a fill the cycle's view is kept without the grasp of the cartridge that left the platform."""
    import graspfill.control.cycle as cycle

    controller, _, _ = build(make_world(2))
    seen, after = [], []
    original = cycle.find_pick

    def spying(rig, state, holes, unavailable):
        seen.append({tuple(np.round(g.position[:2], 2)) for g in state.platform.grasps})
        state, found = original(rig, state, holes, unavailable)
        after.append(({tuple(np.round(g.position[:2], 2)) for g in state.platform.grasps}, found))
        return state, found

    monkeypatch.setattr(cycle, "find_pick", spying)
    report = controller.run()
    assert len(report.filled_holes) == 2
    (view, first), _ = after[:2]
    picked = tuple(np.round(first.match.grasp.position[:2], 2))
    assert picked in view and seen[1] == view - {picked}
