"""The steps of a cycle planned from hand-made detections: pick, fill, P3, the whole cycle, pacing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from handmade import GEOMETRY, PARAMS, grasp, hole

from graspfill.config import CellSpec
from graspfill.control.chain import BaseGrasp
from graspfill.control.poses import (
    cartridge_frame_on_hole,
    grasp_shift,
    nominal_in_hand,
    tcp_from_tool,
)
from graspfill.control.steps import (
    clearance_step,
    fill_steps,
    limit_rotation_rate,
    pick_steps,
    plan_cycle,
    plan_pick,
    push_drop,
)
from graspfill.control.types import CycleParams, GripperGeometry, InfeasiblePlan, Match, Step
from graspfill.frames import invert, look_at, make_transform, rot_y, rot_z


def test_pick_steps_follow_the_paper_and_hang_the_flange_above_the_tcp() -> None:
    g = grasp(0.05, -0.30, 0.9, yaw=0.3)
    steps = pick_steps(g, GEOMETRY, PARAMS)
    assert [s.name for s in steps] == ["above_pick", "open_for_pick", "near_pick", "pick", "close_on_cartridge", "lift"]
    by = {s.name: s for s in steps}
    pick_tcp = tcp_from_tool(by["pick"].target, GEOMETRY)
    above_tcp = tcp_from_tool(by["above_pick"].target, GEOMETRY)
    # TCP at the cylinder's axis (top surface minus the radius), pointing down, opening along the yaw.
    np.testing.assert_allclose(pick_tcp[:3, 3], [0.05, -0.30, 0.016], atol=1e-12)
    np.testing.assert_allclose(pick_tcp[:3, 2], [0, 0, -1], atol=1e-12)
    assert abs(np.dot(pick_tcp[:3, 0], [np.cos(0.3), np.sin(0.3), 0.0])) == pytest.approx(1.0)
    np.testing.assert_allclose(above_tcp[:3, 3] - pick_tcp[:3, 3], [0, 0, 0.2], atol=1e-12)
    # The flange is the TCP moved back 0.16 m along the approach axis: straight above it.
    np.testing.assert_allclose(by["pick"].target[:3, 3], [0.05, -0.30, 0.176], atol=1e-12)
    assert by["pick"].speed == CellSpec().limits.approach_speed
    assert by["open_for_pick"].width == pytest.approx(0.032 + PARAMS.open_margin)
    with pytest.raises(InfeasiblePlan, match="too wide"):
        pick_steps(grasp(0, 0, 0.9, opening=0.084), GEOMETRY, PARAMS)


def test_fingertips_stay_above_the_platform_for_a_thin_cartridge() -> None:
    thin = grasp(0.0, -0.3, 0.9, opening=0.012)  # axis 6 mm up; fingertips reach 10 mm below the TCP
    pick_tcp = tcp_from_tool(pick_steps(thin, GEOMETRY, PARAMS)[3].target, GEOMETRY)
    assert pick_tcp[2, 3] == pytest.approx(GEOMETRY.fingertip_below_tcp + PARAMS.platform_clearance)


PUSH_NAMES = ["open_for_rear", "turn_for_rear", "behind_rear", "take_rear", "close_on_rear", "slide_in",
              "release_in_hole", "open_wide", "clear_rear", "close_for_push", "push_near", "push",
              "retract"]  # fmt: skip
PUSHING = {"turn_for_rear", "behind_rear", "take_rear", "slide_in", "clear_rear", "push_near", "push", "retract"}


@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_fill_steps_put_the_cartridge_axis_on_the_hole_axis(tilt_deg: float) -> None:
    # A hole drilled into the face and tilted down by tilt_deg.
    axis = rot_y(np.deg2rad(tilt_deg)) @ np.array([1.0, 0.0, 0.0])
    h = hole(0.05, axis=axis)
    in_hand = nominal_in_hand(0.032, 0.12, GEOMETRY)
    steps = fill_steps(h, in_hand, GEOMETRY, PARAMS)
    names = [s.name for s in steps]
    assert names == ["in_front_of_hole", "near_hole", "insert", "release", "let_go", "back_off", *PUSH_NAMES]
    by = {s.name: s for s in steps}
    tcp = {n: tcp_from_tool(by[n].target, GEOMETRY) for n in by if by[n].action == "move"}
    down = cartridge_frame_on_hole(h, 0.0)[:3, 2]
    drop = push_drop(h, in_hand, GEOMETRY, PARAMS)
    assert drop == pytest.approx(PARAMS.push_drop * (0.045 - 0.032) / 2.0)  # half way to the lying one's axis
    for name, T in tcp.items():
        # Holding the cartridge: its axis (TCP y) on the hole axis; taking its rear end: the fingertips (TCP z)
        # on it, the fingers opening up and down (TCP x) so closing lifts a drooping one; backing off it and
        # pushing: the tips part of the way down to where the released cartridge lies.
        pushing = name in PUSHING
        point = T[:3, 3] + (GEOMETRY.fingertip_below_tcp * T[:3, 2] if pushing else 0.0)
        offset = point - h.point
        low = drop if name in {"clear_rear", "push_near", "push", "retract"} else 0.0
        np.testing.assert_allclose(offset - np.dot(offset, axis) * axis, low * down, atol=1e-12)
        np.testing.assert_allclose(T[:3, 2 if pushing else 1], axis, atol=1e-12)
        if pushing:
            np.testing.assert_allclose(T[:3, 0], down, atol=1e-12)
    along = {n: float(np.dot(T[:3, 3] - h.point, axis)) for n, T in tcp.items()}
    tips = {n: along[n] + GEOMETRY.fingertip_below_tcp for n in PUSHING}
    # The paper's 0.2 m in front of the hole is the end effector's (the TCP's) position.
    assert along["in_front_of_hole"] == pytest.approx(-0.2)
    # Insertion stops with the hand (30 mm ahead of the TCP) face_clearance before the face; the hand backs out.
    assert along["insert"] == pytest.approx(-(0.030 + PARAMS.face_clearance))
    assert along["back_off"] == pytest.approx(along["insert"] - PARAMS.back_off)
    rear = along["insert"] - 0.06  # the released cartridge's rear face
    assert tips["turn_for_rear"] == pytest.approx(rear - PARAMS.turn_gap)
    assert tips["behind_rear"] == pytest.approx(rear - PARAMS.rear_gap)
    assert tips["take_rear"] == pytest.approx(rear + 2 * GEOMETRY.pad_reach)  # the pads over the rear end
    assert tips["slide_in"] == pytest.approx(-PARAMS.face_clearance)  # tips just short of the face
    assert tips["clear_rear"] < tips["slide_in"] - 2 * GEOMETRY.pad_reach  # pads off the cartridge
    assert tips["push"] == pytest.approx(PARAMS.charge_depth)
    assert tips["push_near"] == pytest.approx(PARAMS.charge_depth - PARAMS.push_slow_distance)
    assert tips["retract"] == pytest.approx(tips["turn_for_rear"])
    # The cartridge in the hole at the hole speed, the open hand backing out faster, the push slow at the end.
    assert by["insert"].speed == by["slide_in"].speed == min(PARAMS.hole_speed, CellSpec().limits.max_tcp_speed)
    assert by["back_off"].speed == by["behind_rear"].speed == PARAMS.hand_out_speed > by["insert"].speed
    assert by["push"].speed == PARAMS.push_slow_speed < by["push_near"].speed
    assert by["release_in_hole"].width == pytest.approx(0.032 + PARAMS.release_margin)
    assert by["release_in_hole"].speed == PARAMS.release_speed and not by["open_wide"].speed
    # Off the rear end wide enough to clear it, not fully (the close before the push starts nearer).
    assert by["open_wide"].width == pytest.approx(min(GEOMETRY.max_opening, 0.032 + PARAMS.rear_clear_margin))
    assert by["release_in_hole"].width < by["open_wide"].width and by["close_for_push"].width == 0.0
    assert by["push"].enters_hole and by["slide_in"].enters_hole and not by["insert"].enters_hole
    # Inserting, the gripper points as close to down as the hole allows.
    assert tcp["insert"][2, 2] < -0.9


def test_rolls_about_the_hole_axis_keep_the_cartridge_and_the_tips_on_it() -> None:
    h = hole(0.05)
    in_hand = nominal_in_hand(0.032, 0.12, GEOMETRY)
    straight = {s.name: s for s in fill_steps(h, in_hand, GEOMETRY, PARAMS)}
    rolled = {s.name: s for s in fill_steps(h, in_hand, GEOMETRY, PARAMS, insert_roll=0.5, push_roll=np.pi / 2)}
    for name, pushing in (("insert", False), ("push", True)):
        a, b = (tcp_from_tool(d[name].target, GEOMETRY) for d in (straight, rolled))
        reach = GEOMETRY.fingertip_below_tcp if pushing else 0.0
        np.testing.assert_allclose(a[:3, 3] + reach * a[:3, 2], b[:3, 3] + reach * b[:3, 2], atol=1e-12)
        k = 2 if pushing else 1
        np.testing.assert_allclose(a[:3, k], b[:3, k], atol=1e-12)  # same axis, turned about it
        turn = np.degrees(np.arccos(np.clip(a[:3, 0] @ b[:3, 0], -1, 1)))
        assert turn == pytest.approx(90.0 if pushing else np.degrees(0.5))


def test_p3_is_no_nearer_the_face_than_the_hole_approach() -> None:
    h = hole(0.05)  # filling point x = 0.42, drilled along +x
    in_hand = nominal_in_hand(0.032, 0.12, GEOMETRY)
    front = fill_steps(h, in_hand, GEOMETRY, PARAMS)[0].target
    # A lift point beyond the face plane's x (a platform reaching past the standoff): the chord's midpoint would
    # put P3, and the cartridge pointing from it into the face, deeper than the approach.
    lift = make_transform(tcp_from_tool(front, GEOMETRY)[:3, :3], (0.60, -0.20, 0.25)) @ invert(GEOMETRY.T_tool_tcp)
    free = tcp_from_tool(clearance_step(lift, front, GEOMETRY, PARAMS).target, GEOMETRY)[:3, 3]
    kept = tcp_from_tool(clearance_step(lift, front, GEOMETRY, PARAMS, axis=h.axis).target, GEOMETRY)[:3, 3]
    x_front = tcp_from_tool(front, GEOMETRY)[0, 3]
    assert free[0] > x_front + 0.1
    assert kept[0] == pytest.approx(x_front)
    np.testing.assert_allclose(kept[1:], free[1:], atol=1e-12)  # moved back along the axis only


def test_the_pick_moves_to_the_cartridge_middle_and_back_from_it() -> None:
    # Detected 4 cm off the middle: the depth image says the cartridge goes on 2 cm one way, 10 cm the other.
    g = grasp(0.0, -0.3, 0.9, yaw=0.0)
    g = BaseGrasp(g.position, g.yaw, g.opening, g.quality, g.depth, extent=(0.02, 0.10))
    fixed = CycleParams(grasp_shift=0.0)
    steps, in_hand = plan_pick(g, 0.12, GEOMETRY, fixed)
    pick = tcp_from_tool(steps[3].target, GEOMETRY)
    np.testing.assert_allclose(pick[:3, 3], [0.0, -0.26, 0.016], atol=1e-12)  # axis_direction is +y for yaw 0
    assert in_hand.front_length == in_hand.rear_length == pytest.approx(0.06)
    # Automatic shift: back from the middle so that half the length can go in before the hand meets the face.
    steps, in_hand = plan_pick(g, 0.12, GEOMETRY, PARAMS)
    shift = grasp_shift(0.12, GEOMETRY, PARAMS)
    assert shift == pytest.approx(0.030 + PARAMS.face_clearance + PARAMS.insert_fraction * 0.12 - 0.06)
    assert in_hand.front_length == pytest.approx(0.06 + shift)
    front = tcp_from_tool(steps[3].target, GEOMETRY)[:3, 1]
    moved = tcp_from_tool(steps[3].target, GEOMETRY)[:3, 3] - pick[:3, 3]
    np.testing.assert_allclose(moved, -shift * front, atol=1e-12)  # towards the rear end
    # ... never so far that the pads would slip off the end.
    assert grasp_shift(0.05, GEOMETRY, PARAMS) == pytest.approx(0.025 - 0.01 - PARAMS.end_margin)
    # Measured shorter than its kind (an end hidden): the pads stay on the stretch surely seen, which a pick
    # as far back as the kind's length allows would leave (0.08 of a 0.12 m kind: 4 cm each way of the middle).
    short = BaseGrasp(g.position, g.yaw, g.opening, g.quality, g.depth, extent=(0.0, 0.08))
    long_back = CycleParams(grasp_shift=0.045)
    steps, in_hand = plan_pick(short, 0.12, GEOMETRY, long_back)
    middle = g.position + np.array([0.0, 0.04, 0.0])
    along = float((tcp_from_tool(steps[3].target, GEOMETRY)[:3, 3] - middle) @ np.array([0.0, 1.0, 0.0]))
    assert abs(along) == pytest.approx(0.04 - 0.01 - PARAMS.end_margin)  # pads end end_margin short of it
    assert in_hand.rear_length == pytest.approx(0.06 - abs(along))


def test_a_cartridge_held_at_its_end_cannot_be_inserted() -> None:
    in_hand = nominal_in_hand(0.032, 0.12, GEOMETRY)
    stub = in_hand.__class__(in_hand.T_tool_cartridge, front_length=0.025, rear_length=0.095, diameter=0.032)
    with pytest.raises(InfeasiblePlan, match="grasp it nearer its rear end"):
        fill_steps(hole(0.0), stub, GEOMETRY, PARAMS)


def test_plan_cycle_lists_every_waypoint_in_order() -> None:
    cell = CellSpec()
    T_tool_camera = look_at((-0.06, 0.0, 0.03), (0.0, 0.0, 0.15), up=(-1.0, 0.0, 0.0))
    m = Match(grasp(0.0, -0.3, 0.9, yaw=np.pi / 2), hole(0.0), 0, 0)
    plan = plan_cycle(m, 0.12, cell, T_tool_camera, GEOMETRY, PARAMS)
    names = [s.name for s in plan.steps]
    expected = ["face_view_P1", "platform_view_P2", "above_pick", "open_for_pick", "near_pick", "pick",
                "close_on_cartridge", "lift", "clearance_P3", "in_front_of_hole", "near_hole", "insert", "release",
                "let_go", "back_off", *PUSH_NAMES]  # fmt: skip
    assert names == expected
    # P3 is above both the lift point and the hole approach.
    z = {s.name: tcp_from_tool(s.target, GEOMETRY)[2, 3] for s in plan.steps if s.action == "move"}
    assert z["clearance_P3"] > max(z["lift"], z["in_front_of_hole"])
    assert plan.to_dict()["steps"][5]["name"] == "pick"


def test_a_turning_straight_move_is_paced_to_the_rotation_rate_as_the_robot_reckons_its_length() -> None:
    # 0.1 m of travel and a 2 rad turn: at most 1 rad/s means 2 s. A robot that paces the move along the longer
    # of the travel and 0.2 m per radian (0.4 m here) needs 0.2 m/s for that; one that goes by travel, 0.05 m/s.
    end = make_transform(rot_z(2.0), (0.1, 0.0, 0.0))
    move = Step(name="turn", action="move", T_base_tool=end, speed=0.5, acceleration=1.2)
    (by_travel,) = limit_rotation_rate([move], np.eye(4), 1.0)
    (by_radius,) = limit_rotation_rate([move], np.eye(4), 1.0, rotation_radius=0.2)
    assert by_travel.speed == pytest.approx(0.05)
    assert by_radius.speed == pytest.approx(0.2)
    assert max(0.1, 0.2 * 2.0) / by_radius.speed == pytest.approx(2.0)
    # A move that turns slowly enough keeps its speed.
    (slow_turn,) = limit_rotation_rate([replace(move, speed=0.1)], np.eye(4), 1.0, rotation_radius=0.2)
    assert slow_turn.speed == pytest.approx(0.1)


def test_the_push_drops_no_lower_than_the_fingertips_have_room_for() -> None:
    # A lab bore (12 mm, a 7 mm cartridge) leaves closed 6 x 6 mm tips 1.8 mm round their corners: no drop.
    lab = GripperGeometry(pad_half_length=0.003, finger_thickness=0.003)
    in_hand = nominal_in_hand(0.007, 0.04, lab)
    assert push_drop(hole(0.05, diameter=0.012), in_hand, lab, PARAMS) == 0.0
    # A wide bore: half the lying cartridge's offset; no diameter known: none.
    assert push_drop(hole(0.05, diameter=0.030), in_hand, lab, PARAMS) == pytest.approx(0.5 * 0.023 / 2)
    assert push_drop(hole(0.05, diameter=None), in_hand, lab, PARAMS) == 0.0
