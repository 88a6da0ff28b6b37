"""The steps of one charging cycle as data, from the face view to the retract. Pure functions: no robot needed.

Waypoints, with the paper's names (Fig. 4): P_home -> P1 (view the face) -> P2 (view the platform) -> above the
pick (P_pick + 0.2 m) -> pick -> lift -> P3 (clearance) -> 0.2 m in front of the hole (P_fill - 0.2 m along the
hole axis) -> insert -> release -> back off -> close -> push to depth -> retract.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from graspfill.config import CellSpec, MotionLimits
from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.poses import (
    choose_insertion_end,
    face_view_pose,
    fill_tool_pose,
    grasp_pitch,
    grasp_shift,
    insertion_depths,
    nominal_in_hand,
    pick_tcp_pose,
    platform_view_pose,
    push_tcp_frame,
    tcp_from_tool,
    tool_from_tcp,
)
from graspfill.control.types import (
    CycleParams,
    CyclePlan,
    GripperGeometry,
    InfeasiblePlan,
    InHand,
    Match,
    Step,
    StepName,
)
from graspfill.frames import Matrix4, make_transform, rot_x, rotation_angle_between


def _move(
    name: str,
    T: Matrix4,
    speed: float,
    limits: MotionLimits,
    enters_hole: bool = False,
    transit: bool = False,
    held_may_touch: bool = False,
) -> Step:
    return Step(
        name=name,
        action="move",
        T_base_tool=np.asarray(T, dtype=float),
        speed=float(min(speed, limits.max_tcp_speed)),
        acceleration=float(limits.max_tcp_acceleration),
        enters_hole=enters_hole,
        transit=transit,
        held_may_touch=held_may_touch,
    )


def plan_pick(
    grasp: BaseGrasp,
    length: float,
    geometry: GripperGeometry = GripperGeometry(),
    params: CycleParams = CycleParams(),
    limits: MotionLimits = MotionLimits(),
    R_ref: NDArray[np.float64] | None = None,
    front_toward: NDArray[np.float64] | None = None,
) -> tuple[list[Step], InHand]:
    """above_pick -> open -> near_pick -> pick (slow) -> close -> lift (back to above_pick), and how the
    cartridge will sit in the hand if the grasp goes as planned. With `front_toward` (the hole), the grasp is
    turned half a turn if needed so that the end that goes in first points towards it.

    The pick point is the cartridge's middle (from the grasp's measured extent along the axis when known, else
    the grasp centre) moved `grasp_shift` towards the end that will be the rear.
    """
    if grasp.opening + params.open_margin / 2 > geometry.max_opening:
        raise InfeasiblePlan(
            f"grasp opening {grasp.opening * 1000:.1f} mm is too wide for the gripper "
            f"({geometry.max_opening * 1000:.0f} mm)"
        )
    T_pick = pick_tcp_pose(grasp, geometry, params, R_ref)
    if front_toward is not None:
        # Pick so that the end going in first already points towards the hole: the transfer then turns the
        # wrist least, and a cartridge held near its end sticking out of the hand is not swept round the arm.
        to_hole = np.asarray(front_toward, dtype=float)[:2] - T_pick[:2, 3]
        if float(np.dot(geometry.short_side * T_pick[:2, 1], to_hole)) < 0:
            T_pick[:3, :3] = T_pick[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    if grasp.extent is not None:
        back, forward = grasp.extent
        T_pick[:3, 3] += grasp.axis_direction * (forward - back) / 2.0
    shift = grasp_shift(length, geometry, params)
    if grasp.extent is not None:
        # Only the stretch measured is surely cartridge: seen shorter than its kind (an end hidden or the walk
        # stopped short), the middle is a guess, and the pads go no further back than that stretch allows (seen:
        # 60 of 80 mm measured, the pads planned 7 mm from the rear end closed 2 mm past it, lab seed 100).
        seen = float(sum(grasp.extent))
        shift = min(shift, max(0.0, seen / 2.0 - geometry.pad_half_length - params.end_margin))
    front = geometry.short_side * T_pick[:3, 1]  # the end that goes in first: where the hand is shortest
    T_pick[:3, 3] -= shift * np.array([front[0], front[1], 0.0]) / max(np.linalg.norm(front[:2]), 1e-9)
    # The pitch of the place the cartridge kind is planned to be held at: a pick slid nearer the middle (a
    # neighbour in the way) keeps it (pitched for its own shift, a field pick was turned 15 deg and the insertion
    # ended in a protective stop, seed 103; held square it fills).
    pitch = grasp_pitch(length, grasp.opening, geometry, replace(params, grasp_shift=None))
    if pitch:
        # Lean the hand back over the rear end about the opening direction (the pads stay on the cartridge's
        # sides); the fingertips' front corners then reach lower: lift the TCP to keep them off the platform.
        flip = geometry.short_side < 0
        T_pick[:3, :3] = T_pick[:3, :3] @ rot_x(pitch if flip else -pitch)
        lowest = geometry.fingertip_below_tcp * np.cos(pitch) + geometry.pad_half_length * np.sin(pitch)
        platform_z = grasp.position[2] - grasp.opening
        T_pick[2, 3] = max(T_pick[2, 3], platform_z + lowest + params.platform_clearance)
    up = np.array([0.0, 0.0, 1.0])
    T_above = T_pick.copy()
    T_above[:3, 3] += params.approach_height * up
    T_near = T_pick.copy()
    T_near[:3, 3] += min(params.slow_distance, params.approach_height) * up
    width = min(geometry.max_opening, grasp.opening + params.open_margin)
    fast, slow = limits.max_tcp_speed, limits.approach_speed
    steps = [
        _move(StepName.ABOVE_PICK, tool_from_tcp(T_above, geometry), fast, limits, transit=True),
        # Opened on the way down (0.4 s a cycle): in the air 0.2 m over the platform, the frame already taken.
        Step(name=StepName.OPEN_FOR_PICK, action="open", width=width, overlap=True),
        _move(StepName.NEAR_PICK, tool_from_tcp(T_near, geometry), fast, limits, held_may_touch=True),
        _move(StepName.PICK, tool_from_tcp(T_pick, geometry), slow, limits, held_may_touch=True),
        Step(name=StepName.CLOSE_ON_CARTRIDGE, action="close"),
        _move(StepName.LIFT, tool_from_tcp(T_above, geometry), fast * 0.6, limits),
    ]
    hand = nominal_in_hand(grasp.opening, length, geometry, flip=geometry.short_side < 0, shift=shift, pitch=pitch)
    below = T_pick[2, 3] - (grasp.position[2] - grasp.opening / 2.0)
    if below > 0:
        # A thin cartridge's axis lies lower than the fingertips let the TCP go: the pads close on it there
        # (a 7 mm one 3 mm below the TCP, which put its tip that much low at the hole).
        T = np.array(hand.T_tool_cartridge, dtype=float)
        T[:3, 3] += np.asarray(geometry.T_tool_tcp, dtype=float)[:3, :3] @ (T_pick[:3, :3].T @ [0.0, 0.0, -below])
        hand = replace(hand, T_tool_cartridge=T)
    return steps, hand


def pick_steps(
    grasp: BaseGrasp,
    geometry: GripperGeometry = GripperGeometry(),
    params: CycleParams = CycleParams(),
    limits: MotionLimits = MotionLimits(),
    R_ref: NDArray[np.float64] | None = None,
    length: float = 0.0,
) -> list[Step]:
    """The pick steps of `plan_pick` (with `length` 0 the grasp is taken where it was detected)."""
    return plan_pick(grasp, length, geometry, params, limits, R_ref)[0]


def clearance_step(
    T_lift_tool: Matrix4,
    T_front_tool: Matrix4,
    geometry: GripperGeometry = GripperGeometry(),
    params: CycleParams = CycleParams(),
    limits: MotionLimits = MotionLimits(),
    min_radius: float = 0.0,
    axis: NDArray[np.float64] | None = None,
) -> Step:
    """P3: a waypoint above both the lift point and the hole approach, with the insertion orientation, at least
    `min_radius` from the robot's base axis (so a long cartridge in the hand stays clear of the arm's shoulder)
    and, given the hole `axis`, no nearer the face along it than the hole approach (a platform reaching as far
    towards the face as the standoff would otherwise put a held cartridge's front end into the rock)."""
    p_lift = tcp_from_tool(T_lift_tool, geometry)[:3, 3]
    T_front_tcp = tcp_from_tool(T_front_tool, geometry)
    if params.clearance_tcp is not None:
        p = np.asarray(params.clearance_tcp, dtype=float)
    else:
        # Above the midpoint of the lift and the hole approach, pushed out to `min_radius`; or (clearance_on_arc)
        # at their middle azimuth round the base and no nearer its axis than either end, so the straight moves
        # there and on stay out from the base (the chord's midpoint between two points far apart round the base
        # comes close to its axis, and the held cartridge with it).
        p_front = T_front_tcp[:3, 3]
        z = max(p_lift[2], p_front[2]) + params.clearance_rise
        if params.clearance_on_arc:
            az_a, az_b = float(np.arctan2(p_lift[1], p_lift[0])), float(np.arctan2(p_front[1], p_front[0]))
            az = az_a + ((az_b - az_a + np.pi) % (2 * np.pi) - np.pi) / 2
            r = max(float(np.hypot(*p_lift[:2])), float(np.hypot(*p_front[:2])), min_radius)
            p = np.array([r * np.cos(az), r * np.sin(az), z])
        else:
            p = 0.5 * (p_lift + p_front)
            p[2] = z
            r = float(np.hypot(p[0], p[1]))
            if 1e-6 < r < min_radius:
                p[:2] *= min_radius / r
        if axis is not None:
            a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
            p = p - max(0.0, float((p - p_front) @ a)) * a
    T = make_transform(T_front_tcp[:3, :3], p)
    return _move(StepName.CLEARANCE_P3, tool_from_tcp(T, geometry), limits.max_tcp_speed, limits, transit=True)


def insertion_steps(
    hole: BaseHole,
    in_hand: InHand,
    geometry: GripperGeometry = GripperGeometry(),
    params: CycleParams = CycleParams(),
    limits: MotionLimits = MotionLimits(),
    roll: float = 0.0,
) -> list[Step]:
    """in_front_of_hole -> near_hole -> insert (slow) -> release -> back_off: the cartridge on the hole axis from
    the paper's standoff until the hand is `face_clearance` from the face, let go, the hand backed out along the
    axis. Held near its rear end, most of the cartridge is in the hole when it is let go."""
    s_insert, _ = insertion_depths(in_hand, geometry, params)
    reach = in_hand.front_length + s_insert
    if reach < params.min_insertion:
        raise InfeasiblePlan(
            f"the cartridge sticks out only {in_hand.front_length * 1000:.0f} mm ahead of the TCP: it would "
            f"enter the hole {max(reach, 0) * 1000:.0f} mm before the hand meets the face (need "
            f"{params.min_insertion * 1000:.0f} mm); grasp it nearer its rear end (CycleParams.grasp_shift)"
        )
    # The paper's (P_fill, 0, -0.2, 0): the end effector 0.2 m in front, and the tip clear of the face.
    s_front = -max(params.standoff, in_hand.front_length + params.slow_distance)
    s_near = min(-(params.slow_distance + in_hand.front_length), s_insert)
    release_width, off_width = _release_widths(in_hand, geometry, params)
    fast = limits.max_tcp_speed
    return [
        _move(StepName.IN_FRONT_OF_HOLE, fill_tool_pose(hole, in_hand, s_front, roll), fast, limits, transit=True),
        _move(StepName.NEAR_HOLE, fill_tool_pose(hole, in_hand, s_near, roll), fast * 0.6, limits),
        _move(
            StepName.INSERT,
            fill_tool_pose(hole, in_hand, s_insert, roll),
            params.hole_speed,
            limits,
            held_may_touch=True,
        ),
        Step(name=StepName.RELEASE, action="open", width=release_width, speed=params.release_speed),
        # Then wider: a released cartridge droops onto the lower finger, which dragged it back out of the hole
        # in the back-off (seen in 3 of 101 field cycles). The hand's reach counts the fingers fully open.
        Step(name=StepName.LET_GO, action="open", width=off_width),
        # Let go in the hole: the cartridge stays there (the plan checks the sequence as if it were still held).
        _move(
            "back_off",
            fill_tool_pose(hole, in_hand, s_insert - params.back_off, roll),
            params.hand_out_speed,
            limits,
            held_may_touch=True,
        ),
    ]


def _release_widths(in_hand: InHand, geometry: GripperGeometry, params: CycleParams) -> tuple[float, float]:
    """The fingers' opening to let a cartridge go in the hole (slowly, just clear of it), and to be off it
    (`rear_clear_margin` wider than it)."""
    release = min(geometry.max_opening, in_hand.diameter + params.release_margin)
    return release, min(geometry.max_opening, max(release, in_hand.diameter + params.rear_clear_margin))


def push_drop(hole: BaseHole, in_hand: InHand, geometry: GripperGeometry, params: CycleParams) -> float:
    """How far below the hole's axis the closed fingertips push: `push_drop` of the way down to a released
    cartridge lying on the bore's lower wall, as far as the tips keep `push_room` of the bore to spare (a lab
    bore leaves them 2-3 mm round their corners: none of it to give)."""
    if hole.diameter is None:
        return 0.0
    lying = max(0.0, (hole.diameter - in_hand.diameter) / 2.0)
    spare = hole.diameter / 2.0 - float(np.hypot(geometry.finger_thickness, geometry.pad_half_length))
    return float(min(params.push_drop * lying, max(0.0, spare - params.push_room)))


def push_steps(
    hole: BaseHole,
    in_hand: InHand,
    geometry: GripperGeometry = GripperGeometry(),
    params: CycleParams = CycleParams(),
    limits: MotionLimits = MotionLimits(),
    roll: float = 0.0,
) -> list[Step]:
    """After the release: take the rear end along the hole axis and push the cartridge to `charge_depth`.

    open_for_rear -> turn_for_rear (tips on the axis `turn_gap` behind the rear face) -> behind_rear (`rear_gap`
    behind it) -> take_rear (the pads over
    the rear end) -> close_on_rear -> slide_in (tips `face_clearance` short of the face) -> release_in_hole
    (slowly: with the fingers above and below it the cartridge rests on the lower one, which would drag it
    back out) -> open_wide -> clear_rear (pads back off it) -> close_for_push -> push_near -> push (the last
    `push_slow_distance` slowly, tips at the charge depth) -> retract (to where the hand turned)."""
    _, s_rear = insertion_depths(in_hand, geometry, params)
    fast, slow, out = limits.max_tcp_speed, params.hole_speed, params.hand_out_speed
    pad = geometry.pad_reach
    s_take = min(s_rear + 2.0 * pad, -params.face_clearance)
    s_slid = -params.face_clearance
    s_clear = s_slid - (2.0 * pad + 0.01)
    release_width, clear_width = _release_widths(in_hand, geometry, params)

    # The released cartridge lies on the bore's lower wall: the closed fingertips push nearer its axis than the
    # hole's (a field cartridge pushed at the hole's axis jammed in the bore at 159 N, field seed 123: see
    # docs/control.md, "Push").
    drop = push_drop(hole, in_hand, geometry, params)

    def at(
        name: str, s_tips: float, speed: float, enters_hole: bool = False, transit: bool = False, low: bool = False
    ) -> Step:
        T = tool_from_tcp(push_tcp_frame(hole, s_tips, geometry, roll, drop if low else 0.0), geometry)
        return _move(name, T, speed, limits, enters_hole=enters_hole, transit=transit)

    return [
        # Fully open to take the rear end (a drooping one meets the tips otherwise), and on the way to it.
        Step(name=StepName.OPEN_FOR_REAR, action="open", width=geometry.max_opening, overlap=True),
        at(StepName.TURN_FOR_REAR, s_rear - params.turn_gap, fast, transit=True),
        at(StepName.BEHIND_REAR, s_rear - params.rear_gap, out),
        at(StepName.TAKE_REAR, s_take, slow, enters_hole=True),
        Step(name=StepName.CLOSE_ON_REAR, action="close", width=in_hand.diameter),
        at(StepName.SLIDE_IN, s_slid, slow, enters_hole=True),
        Step(name=StepName.RELEASE_IN_HOLE, action="open", width=release_width, speed=params.release_speed),
        Step(name=StepName.OPEN_WIDE, action="open", width=clear_width),  # off it: no need to go slowly
        at(StepName.CLEAR_REAR, s_clear, slow, enters_hole=True, low=True),
        Step(name=StepName.CLOSE_FOR_PUSH, action="close", width=0.0),
        at(StepName.PUSH_NEAR, params.charge_depth - params.push_slow_distance, params.push_speed, True, low=True),
        at(StepName.PUSH, params.charge_depth, params.push_slow_speed, enters_hole=True, low=True),
        at(StepName.RETRACT, s_rear - params.turn_gap, fast * 0.6, enters_hole=True, low=True),
    ]


def fill_steps(
    hole: BaseHole,
    in_hand: InHand,
    geometry: GripperGeometry = GripperGeometry(),
    params: CycleParams = CycleParams(),
    limits: MotionLimits = MotionLimits(),
    insert_roll: float = 0.0,
    push_roll: float = 0.0,
) -> list[Step]:
    """The insertion (`insertion_steps`) and then the push to depth (`push_steps`), each with its own roll about
    the hole axis."""
    return [
        *insertion_steps(hole, in_hand, geometry, params, limits, insert_roll),
        *push_steps(hole, in_hand, geometry, params, limits, push_roll),
    ]


def limit_rotation_rate(
    steps: Sequence[Step], T_start: Matrix4, max_rate: float, rotation_radius: float = 0.0
) -> list[Step]:
    """Slow down any straight move whose rotation would turn the tool faster than `max_rate` rad/s.

    `rotation_radius` (m) is how the robot paces a straight move that turns: its speed holds along the longer of
    the flange's travel and this radius times the turn (the simulated arm's controller: 0.2 m). Slowing such a
    move by its travel alone would turn it slower than asked (seen: a transfer turning 2.5 rad over 23 cm ran
    5.7 s, at 0.45 rad/s)."""
    out, T_prev = [], np.asarray(T_start, dtype=float)
    for step in steps:
        if step.action == "move" and step.T_base_tool is not None:
            travel = float(np.linalg.norm(step.T_base_tool[:3, 3] - T_prev[:3, 3]))
            angle = rotation_angle_between(T_prev[:3, :3], step.T_base_tool[:3, :3])
            length = max(travel, rotation_radius * angle)
            if angle > 1e-6 and length > 1e-6 and length / step.speed < angle / max_rate:
                step = replace(step, speed=max(length * max_rate / angle, 1e-3))
            T_prev = step.T_base_tool
        out.append(step)
    return out


def transfer_and_fill_steps(
    hole: BaseHole,
    in_hand: InHand,
    T_lift_tool: Matrix4,
    geometry: GripperGeometry,
    params: CycleParams,
    limits: MotionLimits,
    insert_roll: float = 0.0,
    push_roll: float = 0.0,
) -> tuple[InHand, list[Step]]:
    """P3 and the fill steps for a cartridge held as `in_hand` (the insertion end chosen here)."""
    chosen = choose_insertion_end(hole, in_hand, np.asarray(T_lift_tool)[:3, :3], geometry)
    fill = fill_steps(hole, chosen, geometry, params, limits, insert_roll, push_roll)
    reach = max(chosen.front_length, chosen.rear_length) + params.base_clearance
    p3 = clearance_step(T_lift_tool, fill[0].target, geometry, params, limits, min_radius=reach, axis=hole.axis)
    return chosen, [p3, *fill]


def plan_cycle(
    match: Match,
    cartridge_length: float,
    cell: CellSpec,
    T_tool_camera: Matrix4,
    geometry: GripperGeometry = GripperGeometry(),
    params: CycleParams = CycleParams(),
    T_start: Matrix4 | None = None,
) -> CyclePlan:
    """The whole cycle for one matched grasp and hole, with the cartridge assumed held as planned.

    P1 face view -> P2 platform view -> pick -> P3 -> fill; the cycle re-plans the fill after measuring the
    cartridge in the hand, and the safety check runs on every step before anything moves.
    """
    limits = cell.limits
    P1 = face_view_pose(cell, T_tool_camera)
    P2 = platform_view_pose(cell, T_tool_camera)
    views = [
        _move(StepName.FACE_VIEW_P1, P1, limits.max_tcp_speed, limits, transit=True),
        _move(StepName.PLATFORM_VIEW_P2, P2, limits.max_tcp_speed, limits, transit=True),
    ]
    pick, in_hand = plan_pick(match.grasp, cartridge_length, geometry, params, limits, R_ref=P2[:3, :3])
    chosen, rest = transfer_and_fill_steps(match.hole, in_hand, pick[-1].target, geometry, params, limits)
    steps = [*views, *pick, *rest]
    start = T_start if T_start is not None else P1
    return CyclePlan(match=match, in_hand=chosen, steps=limit_rotation_rate(steps, start, params.max_rotation_rate))
