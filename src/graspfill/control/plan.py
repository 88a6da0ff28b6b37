"""Matching grasps to holes and the waypoints of one charging cycle, as data. Pure functions: no robot needed.

Frames used here:
- tool: the flange (what `Robot.move_linear` moves); every step's target is a flange pose `T_base_tool`.
- TCP: the point between the finger pads; z is the approach direction (out of the fingers), x the opening
  direction, y across the jaws, so a cylinder held across its diameter has its axis along TCP y. The flange pose
  of a TCP target is `T_base_tcp @ inv(T_tool_tcp)` with `T_tool_tcp` from the gripper's geometry.
- cartridge (held): origin on the cartridge axis level with the TCP, y along the axis towards the end that goes
  into the hole first, z as close to the TCP z as the axis allows. Nominally it coincides with the TCP frame;
  the wrist camera measures the real one (`graspfill.control.inhand`) and the fill is re-aimed with it.

Waypoints, with the paper's names (Fig. 4): P_home -> P1 (view the face) -> P2 (view the platform) -> above the
pick (P_pick + 0.2 m) -> pick -> lift -> P3 (clearance) -> 0.2 m in front of the hole (P_fill - 0.2 m along the
hole axis) -> insert -> release -> back off -> close -> push to depth -> retract.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from graspfill.config import CellSpec, MotionLimits
from graspfill.control.chain import BaseGrasp, BaseHole, window_points
from graspfill.errors import GraspfillError
from graspfill.frames import (
    Matrix4,
    invert,
    look_at,
    make_transform,
    rot_x,
    rotation_angle_between,
    transform_points,
    transform_to_pose,
)
from graspfill.interfaces import RGBDFrame

DOWN = np.array([0.0, 0.0, -1.0])


class InfeasiblePlan(GraspfillError):
    """No cycle can be planned for this grasp and hole (the cartridge does not fit, or is held too near its end)."""


@dataclass(frozen=True)
class GripperGeometry:
    """What the planner must know about the gripper. Take the values from the arm's `tcp` site and finger model
    (`GripperGeometry.with_opening_along` builds one from a TCP offset given in the flange's own axes)."""

    T_tool_tcp: Matrix4 = field(default_factory=lambda: make_transform(translation=(0.0, 0.0, 0.15)))
    """TCP in the flange frame, in this module's TCP convention (x = opening direction, z = approach)."""
    max_opening: float = 0.085
    pad_half_length: float = 0.011
    """Half the finger pad's size along a held cartridge's axis: how far the fingers reach along it."""
    fingertip_below_tcp: float = 0.010
    """How far the fingertips extend past the TCP along its z-axis (kept clear of the platform; they push)."""
    hand_ahead: float = 0.011
    """How far any part of the hand (fingers, palm, coupling, a wrist camera) reaches from the TCP along TCP +y,
    a held cartridge's axis: inserting that end first, the insertion stops before this meets the face."""
    hand_behind: float | None = None
    """The same along TCP -y (None: as `hand_ahead`). A camera on one side makes the hand longer there."""
    pad_reach: float = 0.012
    """Half the pads' length along the approach axis (TCP z): taking a cartridge's rear end along the hole axis,
    the pads hold this much either side of the TCP."""
    outline: tuple[tuple[float, float, float, float], ...] | None = None
    """The hand as slabs along TCP z (towards the fingertips): (z from, z to, reach along TCP +y, along -y), in
    the TCP frame. What lets a pitched grip (`CycleParams.grasp_pitches_deg`) put a short cartridge deeper into a
    hole: narrow fingers under a wide body. None: one box of `hand_ahead`/`hand_behind` from flange to tips."""

    def reach(self, direction_sign: float) -> float:
        """How far the hand reaches from the TCP along TCP y (+1) or -y (-1), at least the pads."""
        r = self.hand_ahead if direction_sign >= 0 or self.hand_behind is None else self.hand_behind
        return max(r, self.pad_half_length)

    @classmethod
    def from_arm(cls, arm: Any, opening_axis: Literal["x", "y"] = "y", camera_housing: float = 0.02) -> GripperGeometry:
        """From an arm description such as the simulated UR3's `ArmInfo` (read by attribute, nothing imported):
        `T_tool_tcp`, `max_width`, `T_tool_camera_nominal` and `gripper` with `finger_width`, `tip_z`, `tcp_z`,
        `half_extent_x`, `finger_thickness`, `pad_thickness`. The wrist camera, with `camera_housing` of box
        around its optical centre, makes the hand longer on its side of the jaws."""
        g = arm.gripper
        tcp_offset = float(np.asarray(arm.T_tool_tcp, dtype=float)[2, 3])
        base = cls.with_opening_along(opening_axis, tcp_offset)
        camera = invert(base.T_tool_tcp) @ np.asarray(arm.T_tool_camera_nominal, dtype=float)
        camera_reach = abs(float(camera[1, 3])) + camera_housing
        hand = float(g.half_extent_x)
        ahead, behind = (max(hand, camera_reach), hand) if camera[1, 3] >= 0 else (hand, max(hand, camera_reach))
        outline = None
        if getattr(g, "outline", None) is not None:
            # Slabs given in the flange frame along its x (TCP -y for an opening along y); the camera's box,
            # `camera_housing` round its optical centre, on its side.
            slabs = [(z0 - tcp_offset, z1 - tcp_offset, r, r) for z0, z1, r in g.outline]
            z_cam = float(camera[2, 3])
            cam = (z_cam - 2 * camera_housing, z_cam + 2 * camera_housing)
            slabs.append((*cam, camera_reach, 0.0) if camera[1, 3] >= 0 else (*cam, 0.0, camera_reach))
            outline = tuple((float(a), float(b), float(c), float(d)) for a, b, c, d in slabs)
        return replace(
            base,
            max_opening=float(arm.max_width),
            pad_half_length=float(g.finger_width) / 2.0,
            pad_reach=float(getattr(g, "pad_half_length", 0.012)),
            fingertip_below_tcp=float(g.tip_z - g.tcp_z),
            hand_ahead=ahead,
            hand_behind=behind,
            finger_thickness=float(g.finger_thickness + g.pad_thickness),
            outline=outline,
        )

    @property
    def short_side(self) -> float:
        """+1 or -1: the side of TCP y on which the hand reaches less (the end to insert first)."""
        return 1.0 if self.reach(1.0) <= self.reach(-1.0) else -1.0

    finger_thickness: float = 0.010
    """Each finger's size along the opening direction (the room it needs beside a cartridge)."""

    @classmethod
    def with_opening_along(cls, opening_axis: Literal["x", "y"], tcp_offset: float, **kw: float) -> GripperGeometry:
        """A gripper whose fingers open along the flange's x or y axis, TCP `tcp_offset` out along flange z.

        The simulated UR3's 2F-85 opens along tool y (a held cylinder's axis along tool x): use "y".
        """
        R = np.eye(3) if opening_axis == "x" else np.column_stack([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0, 1]])
        return cls(T_tool_tcp=make_transform(R, (0.0, 0.0, tcp_offset)), **kw)


@dataclass(frozen=True)
class CycleParams:
    """Distances and margins of one cycle, metres."""

    approach_height: float = 0.20
    """Height above the pick point of the approach and lift points (the paper: 0.2 m)."""
    standoff: float = 0.20
    """Distance of the TCP in front of the face before insertion (the paper: 0.2 m), at least the held cartridge's
    front length plus `slow_distance`, so its tip is clear of the face."""
    standoff_fallbacks: tuple[float, ...] = (0.15, 0.10, 0.06)
    """Shorter standoffs the executor tries, in turn, where the arm cannot reach the paper's."""
    slow_distance: float = 0.03
    """The last part of a pick or an insertion that is run at the approach speed."""
    open_margin: float = 0.010
    """Open this much wider than the cartridge before picking."""
    release_margin: float = 0.006
    """Open this much wider than the cartridge to let it go in the hole (not wider: the fingers stay clear of the
    rim)."""
    rear_clear_margin: float = 0.025
    """Letting go of the cartridge in the hole, and after the slide-in, the fingers open this much wider than the
    cartridge to back off it: 6 mm clear of a field cartridge lying on the bore's lower wall. Not fully: the
    close before the push then starts nearer (0.4 s less of finger travel a cycle), and the let-go ends sooner
    (they open fully on the turn to the rear end)."""
    release_speed: float = 0.02
    """Finger speed when letting go of a cartridge in the hole, m/s (slowly: a fast finger kicks it)."""
    platform_clearance: float = 0.0003
    """Fingertips stay this far above the platform (whose height is the cell's, not measured). A thin cartridge's
    equator is only its radius up, and the pads end 1 mm short of the fingertips: at 1 mm the pads closed on a
    7 mm cartridge 1.5 mm above their lower edge and it slid out of them on the way to the hole (lab seeds 110,
    112, 114; at 0.3 mm, 2.2 mm up, it held in all three). A UR3 repeats to 0.03 mm. The field's 32 mm
    cartridges are gripped at their axis, far above this."""
    face_clearance: float = 0.003
    """Insertion and the slide-in stop with the hand (or the fingertips) this far in front of the face surface."""
    back_off: float = 0.12
    """After the first release, the hand backs out along the hole axis this far before turning to the rear end."""
    rear_gap: float = 0.020
    """The fingertips line up on the hole axis this far behind the cartridge's rear face before taking it."""
    turn_gap: float = 0.080
    """The hand turns to point along the hole axis with its fingertips this far behind the rear face (a turn
    nearer sweeps the open fingers through the part that sticks out)."""
    hole_speed: float = 0.15
    """m/s of the moves at the hole that carry or take the cartridge without pushing it to depth: the insertion,
    taking its rear end, sliding it in and the pads backing off it (capped by the cell's `max_tcp_speed`). The
    hole leaves a field cartridge 6.5 mm a side: at 0.15 m/s the 12 field cells of seeds 100-111 had no stop in
    these moves (session 4 ran them at 0.05 m/s)."""
    hand_out_speed: float = 0.20
    """m/s of the open hand's moves along the hole axis clear of the cartridge: backing off after the first
    release, and lining up behind the rear end."""
    push_speed: float = 0.03
    """The push until `push_slow_distance` short of the depth: the fingertips meet the rear face on the way (at
    0.05 m/s that struck it at 157-178 N, a protective stop, twice in 12 field cells)."""
    push_slow_distance: float = 0.010
    push_slow_speed: float = 0.02
    """The last `push_slow_distance` of the push runs at this speed: a fast tip kicks a light cartridge past the
    target depth (at 0.01 m/s the 12 field cells' fills ended -0.32 to +0.01 mm from it, well inside the judge's
    2 mm, so session 7 went to 0.02 m/s: 0.5 s a cycle; the last 5 mm at 0.03 m/s wedged the cartridge under a
    finger at 171 N once)."""
    push_drop: float = 0.5
    """The push runs this share of the way from the hole's axis down to where a released cartridge lying on the
    bore's lower wall has its axis ((hole diameter - cartridge diameter) / 2)..."""
    push_room: float = 0.004
    """...as far as the closed fingertips' corners stay this far inside the bore (for the hole's localisation
    error: with 1.25 mm lower in the lab's 12-14 mm bores, both pushes of lab seed 102 were refused)."""
    charge_depth: float = 0.005
    """Target depth of the cartridge's rear face below the face surface (the push ends there)."""
    min_clearance: float = 0.002
    """The hole diameter must exceed the cartridge diameter by at least this much."""
    max_clearance: float | None = None
    """Holes wider than the cartridge by more than this are not used for it (None: no limit)."""
    min_insertion: float = 0.02
    """The held cartridge must reach at least this far into the hole before the release."""
    grasp_shift: float | None = None
    """Grasp this far behind the cartridge's middle; None: as far as `insert_fraction` asks (see grasp_shift)."""
    insert_fraction: float = 0.5
    """Share of the cartridge's length to have in the hole before the release, as far as the grip allows. Half:
    the released cartridge barely tips (one released with 35% inside tips 10 deg), and its rear end is taken
    again along the axis anyway; grasping nearer the end makes it stick out so far from the hand that the
    transfer sweeps it into the arm."""
    end_margin: float = 0.004
    """The finger pads stay this far from the cartridge's end."""
    grasp_pitches_deg: tuple[float, ...] = (0.0, 10.0, 15.0, 20.0)
    """Pitches of the grip tried in turn (see `grasp_pitch`) until `insert_fraction` of the cartridge can go into
    the hole: a short cartridge held square at its very end still leaves its middle outside, where the hand's
    body meets the face (lab: 32 of 80 mm in; in 12 lab cells four cartridges were gone from the hole mouth after
    the release)."""
    clearance_tcp: tuple[float, float, float] | None = None
    """P3 as a TCP position in the base frame; None: above the midpoint between the lift and the hole approach."""
    rolls_deg: tuple[float, ...] = (0, 30, -30, 60, -60, 90, -90, 120, -120, 150, -150, 180)
    """Rolls about the hole axis tried in turn for the insertion and for the push (both are free to roll) until
    one passes the checks and the arm can follow it: near the edge of a UR3's reach it is what makes it possible."""
    push_rolls_deg: tuple[float, ...] = (0, 180, 20, -20, 160, -160)
    """Rolls tried for taking the rear end and pushing: the fingers must open above and below the cartridge (roll
    near 0 or 180), since closing on a released cartridge that droops is what lifts it back onto the axis."""
    clearance_rise: float = 0.05
    clearance_on_arc: bool = False
    """P3 at the middle azimuth round the base instead of above the chord's midpoint (see `clearance_step`)."""
    base_clearance: float = 0.14
    """P3 keeps a held cartridge's ends this far from the robot's base axis."""
    max_rotation_rate: float = 1.0
    """rad/s of tool rotation the planner allows on any straight move (it slows the move to keep it)."""


StepAction = Literal["move", "open", "close"]


@dataclass(frozen=True)
class Step:
    """One step of a cycle: a straight flange move, or a gripper action."""

    name: str
    action: StepAction
    T_base_tool: Matrix4 | None = None
    speed: float = 0.0
    acceleration: float = 0.0
    width: float | None = None
    """Opening for an `open` step, metres; for a `close` step the width it is expected to stop at (planning)."""
    enters_hole: bool = False
    """The fingers enter the hole mouth on purpose (keep-out zones do not apply to the TCP on this step)."""
    transit: bool = False
    """A move between work areas whose exact path does not matter: it may go round the base (see safety.route)."""
    held_may_touch: bool = False
    """A held cartridge meets the static cell on purpose (going into the hole, set down on the platform): it is
    not checked against the face and the platform on this step, only against the arm."""
    overlap: bool = False
    """For an `open` step: the fingers open while the next move runs, where the gripper can (`start_open` and
    `wait`: the simulated 2F-85 and the Robotiq driver); the executor waits for them at that move's end. The
    checks count the fingers open from this step on."""
    joint_move: bool = False
    """Run as a joint move (the straight line is not followable; safety.route checked the joint path)."""
    joint_target: NDArray[np.float64] | None = None
    """For a joint move: the arm configuration to go to (chosen so the straight moves after it can be followed)."""

    @property
    def target(self) -> Matrix4:
        """The target flange pose of a move step."""
        if self.T_base_tool is None:
            raise ValueError(f"step {self.name!r} is a gripper action, it has no target pose")
        return np.asarray(self.T_base_tool)

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"name": self.name, "action": self.action}
        if self.T_base_tool is not None:
            T = np.asarray(self.T_base_tool)
            out["pose"] = [round(float(v), 5) for v in transform_to_pose(T)]
            out["speed"] = self.speed
            out["acceleration"] = self.acceleration
        if self.width is not None:
            out["width"] = round(float(self.width), 5)
        return out


@dataclass(frozen=True)
class InHand:
    """How a cartridge sits in the gripper."""

    T_tool_cartridge: Matrix4
    front_length: float
    """From the cartridge frame's origin (level with the TCP) to the end that goes in first, metres."""
    rear_length: float
    diameter: float
    measured: bool = False
    pitch: float = 0.0
    """How far the grip leans the hand back from the front end, radians: the cartridge's front end points this
    much from TCP y towards the fingertips (0: held square, as the paper's gripper does)."""


@dataclass(frozen=True)
class Match:
    """A grasp chosen for a hole."""

    grasp: BaseGrasp
    hole: BaseHole
    grasp_index: int
    hole_index: int


# ---------------------------------------------------------------------------------------------- matching


def suppress_duplicate_grasps(grasps: Sequence[BaseGrasp], axis_reach: float = 0.15) -> list[BaseGrasp]:
    """Non-maximum suppression on cartridges: keep grasps by descending quality and drop any grasp whose centre
    lies on an already kept cartridge, i.e. within the kept grasp's half-opening of its axis line and within
    `axis_reach` along it. Two grasps on one long cartridge are then never both used."""
    kept: list[BaseGrasp] = []
    for g in sorted(grasps, key=lambda g: -g.quality):
        duplicate = False
        for k in kept:
            offset = g.position - k.position
            along = abs(float(np.dot(offset[:2], k.axis_direction[:2])))
            across = abs(float(np.dot(offset[:2], k.opening_direction[:2])))
            if along <= axis_reach and across <= max(k.opening, g.opening) / 2.0:
                duplicate = True
                break
        if not duplicate:
            kept.append(g)
    return kept


def fits(cartridge_diameter: float, hole: BaseHole, params: CycleParams) -> bool:
    """A cartridge fits a hole with at least the minimum clearance (and at most the maximum, if one is set).
    A hole whose diameter the localiser could not estimate is accepted."""
    if hole.diameter is None:
        return True
    slack = hole.diameter - cartridge_diameter
    if slack < params.min_clearance:
        return False
    return params.max_clearance is None or slack <= params.max_clearance


def match_grasps_to_holes(
    grasps: Sequence[BaseGrasp],
    holes: Sequence[BaseHole],
    params: CycleParams = CycleParams(),
    geometry: GripperGeometry = GripperGeometry(),
    skip_holes: Sequence[int] = (),
) -> list[Match]:
    """One-to-one matching as the paper does: grasps in descending quality each take the nearest free hole that
    the cartridge (diameter estimated from the grasp opening) fits. Grasps wider than the gripper are left out."""
    free = [i for i in range(len(holes)) if i not in set(skip_holes)]
    order = sorted(range(len(grasps)), key=lambda i: -grasps[i].quality)
    matches = []
    for gi in order:
        g = grasps[gi]
        if g.opening + 1e-6 >= geometry.max_opening:
            continue
        feasible = [hi for hi in free if fits(g.opening, holes[hi], params)]
        if not feasible:
            continue
        hi = min(feasible, key=lambda i: float(np.linalg.norm(holes[i].point - g.position)))
        free.remove(hi)
        matches.append(Match(grasp=g, hole=holes[hi], grasp_index=gi, hole_index=hi))
    return matches


# ---------------------------------------------------------------------------------------------- poses


def tool_from_tcp(T_base_tcp: Matrix4, geometry: GripperGeometry) -> Matrix4:
    return np.asarray(T_base_tcp) @ invert(geometry.T_tool_tcp)


def tcp_from_tool(T_base_tool: Matrix4, geometry: GripperGeometry) -> Matrix4:
    return np.asarray(T_base_tool) @ geometry.T_tool_tcp


def view_pose(
    target: Sequence[float], look_direction: Sequence[float], distance: float, T_tool_camera: Matrix4
) -> Matrix4:
    """Flange pose that puts the camera `distance` from `target`, looking along `look_direction`.

    Image up points away from the robot base (for a horizontal view: up), so the arm is not twisted.
    """
    d = np.asarray(look_direction, dtype=float)
    d = d / np.linalg.norm(d)
    t = np.asarray(target, dtype=float)
    horizontal = np.array([t[0], t[1], 0.0])
    up = horizontal / np.linalg.norm(horizontal) if abs(d[2]) > 0.9 and np.linalg.norm(horizontal) > 1e-6 else None
    T_base_camera = look_at(t - distance * d, t, up if up is not None else (0.0, 0.0, 1.0))
    return T_base_camera @ invert(T_tool_camera)


def face_view_pose(cell: CellSpec, T_tool_camera: Matrix4) -> Matrix4:
    """P1: the camera `view_distance` in front of the face centre, looking into the face (before tilt)."""
    return view_pose(cell.face_center, cell.face_inward, cell.view_distance, T_tool_camera)


def platform_view_pose(cell: CellSpec, T_tool_camera: Matrix4) -> Matrix4:
    """P2: the camera `view_distance` above the platform centre, looking down."""
    return view_pose(cell.platform_center, DOWN, cell.view_distance, T_tool_camera)


def _pick_rotation(yaw: float) -> NDArray[np.float64]:
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    y = np.cross(DOWN, x)
    return np.column_stack([x, y, DOWN])


def pick_tcp_pose(
    grasp: BaseGrasp, geometry: GripperGeometry, params: CycleParams, R_ref: NDArray[np.float64] | None = None
) -> Matrix4:
    """TCP at the grasp: level with the axis of a cylinder as wide as the opening, fingertips clear of the
    platform, pointing down, opening along the grasp's yaw (or the same grasp turned half a turn, whichever is
    nearer the reference orientation of the flange)."""
    radius = grasp.opening / 2.0
    axis_z = grasp.position[2] - radius
    platform_z = grasp.position[2] - grasp.opening
    z = max(axis_z, platform_z + geometry.fingertip_below_tcp + params.platform_clearance)
    position = np.array([grasp.position[0], grasp.position[1], z])
    candidates = [make_transform(_pick_rotation(grasp.yaw + k * np.pi), position) for k in (0, 1)]
    if R_ref is None:
        return candidates[0]
    R_tcp_tool = invert(geometry.T_tool_tcp)[:3, :3]
    return min(candidates, key=lambda T: rotation_angle_between(T[:3, :3] @ R_tcp_tool, R_ref))


def grasp_shift(length: float, geometry: GripperGeometry, params: CycleParams) -> float:
    """How far from the cartridge's middle to grasp it, towards its rear end.

    The hand meets the face `hand_ahead + face_clearance` ahead of the TCP, so a cartridge held at its middle
    goes in only `length / 2` minus that before the release; holding it further back puts more of it in the hole
    (it must not tip out when let go), within `end_margin` of the pads reaching its end.
    """
    most = max(0.0, length / 2 - geometry.pad_half_length - params.end_margin)
    if params.grasp_shift is not None:
        return float(np.clip(params.grasp_shift, 0.0, most))
    ahead = geometry.reach(geometry.short_side) + params.face_clearance
    need = ahead + params.insert_fraction * length - length / 2
    return float(np.clip(need, 0.0, most))


def pick_shifts(base: float, slides: Sequence[float], rear_most: float) -> list[float]:
    """The grasp shifts to try in turn (metres behind the cartridge's middle): `base`, then `base` plus each of
    `slides` that stays behind the middle, none further back than `rear_most` (or `base`, if that is further),
    each once."""
    furthest = max(base, rear_most)
    shifts = [base, *(min(base + d, furthest) for d in slides if base + d >= 0.0)]
    return list(dict.fromkeys(shifts))


def grasp_pitch(length: float, diameter: float, geometry: GripperGeometry, params: CycleParams) -> float:
    """The least pitch of the grip (radians, from `CycleParams.grasp_pitches_deg`) that puts `insert_fraction`
    of a cartridge held `grasp_shift` behind its middle into the hole before the hand meets the face; the
    deepest-going one where none does. 0 without the hand's `outline` (a box gains nothing by leaning).

    Pitched, the fingers grip the lying cartridge leaning back over its rear end (the pads stay vertical, on
    its sides); at the hole the hand's wide body is then that much further from the face than its fingers.
    """
    if geometry.outline is None:
        return 0.0
    shift = grasp_shift(length, geometry, params)
    flip = geometry.short_side < 0
    best, best_depth = 0.0, -np.inf
    for deg in params.grasp_pitches_deg:
        pitch = float(np.deg2rad(deg))
        hand = nominal_in_hand(diameter, length, geometry, flip=flip, shift=shift, pitch=pitch)
        depth = hand.front_length - hand_reach_along_cartridge(hand, geometry) - params.face_clearance
        if depth >= params.insert_fraction * length:
            return pitch
        if depth > best_depth + 1e-6:
            best, best_depth = pitch, depth
    return best


def nominal_in_hand(
    diameter: float,
    length: float,
    geometry: GripperGeometry,
    flip: bool = False,
    shift: float = 0.0,
    pitch: float = 0.0,
) -> InHand:
    """A cartridge held as planned: axis along TCP y through the TCP, `shift` behind its middle (so the end
    along TCP +y is `length / 2 + shift` ahead), its front end tipped `pitch` towards the fingertips."""
    T = np.asarray(geometry.T_tool_tcp, dtype=float)
    if pitch:
        T = T @ make_transform(rot_x(-pitch if flip else pitch))
    if flip:  # the other end goes in first: half a turn about the TCP z-axis
        T = T @ make_transform(np.diag([-1.0, -1.0, 1.0]))
    return InHand(
        T_tool_cartridge=T,
        front_length=length / 2.0 + shift,
        rear_length=length / 2.0 - shift,
        diameter=diameter,
        pitch=pitch,
    )


def held_cylinder(in_hand: InHand, margin: float = 0.0) -> tuple[float, float, Matrix4]:
    """The held cartridge as a cylinder in the flange frame for a robot's collision check: (radius, half length,
    T_tool_cylinder with z along the cartridge axis), grown by `margin` all round."""
    T = np.asarray(in_hand.T_tool_cartridge, dtype=float)
    y_to_z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # columns: x, -z, y of the cartridge
    centre = T[:3, 3] + T[:3, 1] * (in_hand.front_length - in_hand.rear_length) / 2.0
    half = (in_hand.front_length + in_hand.rear_length) / 2.0
    return in_hand.diameter / 2.0 + margin, half + margin, make_transform(T[:3, :3] @ y_to_z, centre)


def cartridge_frame_on_hole(hole: BaseHole, s: float) -> Matrix4:
    """The held cartridge's frame with its axis on the hole axis, origin `s` along the axis from the filling
    point (negative: in front of the face), z as close to straight down as the axis allows."""
    y = hole.axis / np.linalg.norm(hole.axis)
    z = DOWN - np.dot(DOWN, y) * y
    if np.linalg.norm(z) < 1e-6:  # a vertical hole: any z perpendicular to it
        z = np.array([1.0, 0.0, 0.0]) - y[0] * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return make_transform(np.column_stack([x, y, z]), hole.point + s * y)


def _roll_about_y(roll: float) -> Matrix4:
    c, s = np.cos(roll), np.sin(roll)
    return make_transform(np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]))


def fill_tool_pose(hole: BaseHole, in_hand: InHand, s: float, roll: float = 0.0) -> Matrix4:
    """Flange pose that puts the held cartridge's axis on the hole axis, its origin `s` along it, rolled `roll`
    radians about the axis (0: the approach axis as near straight down as the hole axis allows)."""
    return cartridge_frame_on_hole(hole, s) @ _roll_about_y(roll) @ invert(in_hand.T_tool_cartridge)


def front_side(in_hand: InHand, geometry: GripperGeometry) -> float:
    """+1 when the held cartridge's front end points along TCP +y, -1 along -y."""
    T_tcp_cartridge = invert(geometry.T_tool_tcp) @ np.asarray(in_hand.T_tool_cartridge)
    return 1.0 if T_tcp_cartridge[1, 1] >= 0 else -1.0


def choose_insertion_end(
    hole: BaseHole, in_hand: InHand, R_ref: NDArray[np.float64] | None, geometry: GripperGeometry
) -> InHand:
    """Insert the end that goes deepest before the hand meets the face (its length past the hand's reach on that
    side); between two that go equally deep, the one that needs the least wrist rotation."""
    flipped = replace(
        in_hand,
        T_tool_cartridge=np.asarray(in_hand.T_tool_cartridge) @ make_transform(np.diag([-1.0, -1.0, 1.0])),
        front_length=in_hand.rear_length,
        rear_length=in_hand.front_length,
    )
    side = front_side(in_hand, geometry)
    depth_as_is = in_hand.front_length - geometry.reach(side)
    depth_flipped = in_hand.rear_length - geometry.reach(-side)
    if in_hand.pitch:  # the hand leans back from one end only: towards the other it leans forward
        depth_as_is = in_hand.front_length - hand_reach_along_cartridge(in_hand, geometry)
        depth_flipped = in_hand.rear_length - hand_reach_along_cartridge(flipped, geometry)
    if abs(depth_as_is - depth_flipped) > 0.01:
        return in_hand if depth_as_is >= depth_flipped else flipped
    if R_ref is None:
        return in_hand
    a = fill_tool_pose(hole, in_hand, -0.2)[:3, :3]
    b = fill_tool_pose(hole, flipped, -0.2)[:3, :3]
    return in_hand if rotation_angle_between(a, R_ref) <= rotation_angle_between(b, R_ref) else flipped


# ---------------------------------------------------------------------------------------------- steps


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
        _move("above_pick", tool_from_tcp(T_above, geometry), fast, limits, transit=True),
        # Opened on the way down (0.4 s a cycle): in the air 0.2 m over the platform, the frame already taken.
        Step(name="open_for_pick", action="open", width=width, overlap=True),
        _move("near_pick", tool_from_tcp(T_near, geometry), fast, limits, held_may_touch=True),
        _move("pick", tool_from_tcp(T_pick, geometry), slow, limits, held_may_touch=True),
        Step(name="close_on_cartridge", action="close"),
        _move("lift", tool_from_tcp(T_above, geometry), fast * 0.6, limits),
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


def released_cartridge(
    hole: BaseHole, in_hand: InHand, geometry: GripperGeometry, params: CycleParams, margin: float = 0.004
) -> tuple[float, float, Matrix4]:
    """The cartridge let go of in the hole, as a cylinder (radius, half length, T_base_cylinder with z along the
    hole axis) where the insertion leaves it: for the arm's collision check while it turns to push it. `margin`
    widens it for the droop onto the bore's lower wall."""
    _, s_rear = insertion_depths(in_hand, geometry, params)
    length = in_hand.front_length + in_hand.rear_length
    axis = np.asarray(hole.axis, dtype=float) / np.linalg.norm(hole.axis)
    T = cartridge_frame_on_hole(hole, s_rear + length / 2.0)
    # cartridge_frame_on_hole has y along the hole axis: make z the cylinder's axis.
    R = np.column_stack([T[:3, 2], np.cross(axis, T[:3, 2]), axis])
    return in_hand.diameter / 2.0 + margin, length / 2.0, make_transform(R, T[:3, 3])


def seen_cartridges(
    grasps: Sequence[BaseGrasp],
    target: BaseGrasp,
    length_for: Callable[[float], float],
    platform_z: float,
    limit: int = 8,
) -> list[tuple[float, float, Matrix4]]:
    """The other cartridges seen on the platform as cylinders (radius, half length, T_base_cylinder with z along
    the axis) for a robot's collision check, nearest the target first: from each grasp's diameter, its measured
    extent along the axis (else its kind's length about the grasp) and the platform height. A grasp on the
    target cartridge itself (its centre within a radius of the target's axis line) is left out."""
    out = []
    for g in grasps:
        offset = np.asarray(g.position, dtype=float) - np.asarray(target.position, dtype=float)
        along = float(np.dot(offset[:2], target.axis_direction[:2]))
        across = abs(float(np.dot(offset[:2], target.opening_direction[:2])))
        if g is target or (across < target.opening / 2.0 and abs(along) < length_for(target.opening) / 2.0):
            continue
        r = g.opening / 2.0
        if g.extent is not None:
            back, forward = g.extent
            centre = np.asarray(g.position, dtype=float) + g.axis_direction * (forward - back) / 2.0
            half = (back + forward) / 2.0
        else:
            centre, half = np.asarray(g.position, dtype=float).copy(), length_for(g.opening) / 2.0
        centre[2] = platform_z + r
        r, half = max(r, 0.002), max(half, 0.01)  # a sliver of a detection still marks something there
        z = g.axis_direction
        x = np.array([0.0, 0.0, 1.0])
        out.append((r, half, make_transform(np.column_stack([x, np.cross(z, x), z]), centre)))
    out.sort(key=lambda c: float(np.linalg.norm(c[2][:2, 3] - np.asarray(target.position)[:2])))
    return out[:limit]


def fingers_have_room(
    T_pick_tcp: Matrix4,
    opening: float,
    width: float,
    frame: RGBDFrame,
    T_tool_camera: Matrix4,
    geometry: GripperGeometry,
    min_seen: int = 20,
    max_hits: int = 3,
) -> bool:
    """Whether both open fingers can go down beside the cartridge at a planned pick: no point of the depth image
    (seen from above at P2) lies where a finger will be, i.e. in the box beside the cartridge that the finger
    sweeps (from `width / 2` to `width / 2 + finger_thickness` across the axis, the pad's length along it) higher
    than a third of the cartridge's height above the platform. A neighbouring cartridge there would be struck
    by the fingertip, not grasped.

    Points, not the landing spots' pixels: the wrist camera looks at a pick obliquely, and the ray to the
    platform beside a cartridge often meets the cartridge's own flank first, which is no obstacle. More than
    `max_hits` points in a finger's box (depth noise makes single ones) refuse it; fewer than `min_seen` valid
    points where its box projects (off the image, no depth) refuse it too: do not go down blind."""
    T_pick_tcp = np.asarray(T_pick_tcp, dtype=float)
    T_base_camera = np.asarray(frame.T_base_tool) @ np.asarray(T_tool_camera)
    T_camera_base = invert(T_base_camera)
    T_tcp_camera = invert(T_pick_tcp) @ T_base_camera
    axis_z = float(T_pick_tcp[2, 3])
    platform_z = axis_z - opening / 2.0  # a lying cylinder's axis is a radius above the platform
    low = platform_z + opening / 3.0
    high = axis_z + opening  # the fingers come down from above: anything up to this height is in their way
    for side in (-1.0, 1.0):
        x0, x1 = sorted((side * width / 2.0, side * (width / 2.0 + geometry.finger_thickness)))
        y0, y1 = -geometry.pad_half_length, geometry.pad_half_length
        corners_tcp = np.array([[x, y, 0.0, 1.0] for x in (x0, x1) for y in (y0, y1)])
        corners = (T_pick_tcp @ corners_tcp.T).T[:, :3]
        up = np.array([0.0, 0.0, 1.0])
        corners = np.vstack([corners + (low - axis_z) * up, corners + (high - axis_z) * up])
        cam = transform_points(T_camera_base, corners)
        if np.any(cam[:, 2] <= 0):
            return False
        uv = frame.intrinsics.project(cam)
        pts_cam = window_points(frame, (*uv.min(axis=0), *uv.max(axis=0)))
        if pts_cam is None or len(pts_cam) < min_seen:
            return False  # the finger's place is off the image or not seen: do not go down blind
        pts = transform_points(T_tcp_camera, pts_cam)
        height = transform_points(T_base_camera, pts_cam)[:, 2]
        inside = (
            (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
            & (height > low) & (height < high)
        )  # fmt: skip
        if int(inside.sum()) > max_hits:
            return False
    return True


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
    return _move("clearance_P3", tool_from_tcp(T, geometry), limits.max_tcp_speed, limits, transit=True)


def push_tcp_frame(
    hole: BaseHole, s_tips: float, geometry: GripperGeometry, roll: float = 0.0, drop: float = 0.0
) -> Matrix4:
    """TCP pose for working along the hole axis with the fingertips: the approach axis (TCP z) along the hole axis,
    the tips `s_tips` along it from the filling point (negative: in front of the face) and `drop` below it, the
    opening direction (TCP x) rolled `roll` radians about the axis from straight down, so the fingers open above
    and below the cartridge: closing on a cartridge lying on the bore's lower wall lifts it back onto the axis."""
    T_cart = cartridge_frame_on_hole(hole, 0.0)
    axis, down, side = T_cart[:3, 1], T_cart[:3, 2], T_cart[:3, 0]
    x = np.cos(roll) * down + np.sin(roll) * side
    tips = hole.point + s_tips * axis + drop * down
    return make_transform(np.column_stack([x, np.cross(axis, x), axis]), tips - geometry.fingertip_below_tcp * axis)


def insertion_depths(in_hand: InHand, geometry: GripperGeometry, params: CycleParams) -> tuple[float, float]:
    """Where the held cartridge's origin (level with the TCP) and its rear face end along the hole axis after the
    insertion, which stops with the hand `face_clearance` in front of the face."""
    s_insert = -(hand_reach_along_cartridge(in_hand, geometry) + params.face_clearance)
    return s_insert, s_insert - in_hand.rear_length


def hand_reach_along_cartridge(in_hand: InHand, geometry: GripperGeometry) -> float:
    """How far the hand reaches ahead of the held cartridge's origin towards its front end: the hand as a box
    in the TCP frame (its reach either way along TCP y, the open fingers' width along x, from the flange to
    the fingertips along z) seen in the cartridge's frame. Held square this is the reach on the front side; a
    cartridge tilted in the grip brings the far corner of the hand (the coupling at the flange, 15 cm up)
    forward by that distance times the tilt's sine, which at 3 deg is 8 mm: more than the face clearance."""
    T_cartridge_tcp = invert(np.asarray(in_hand.T_tool_cartridge, dtype=float)) @ np.asarray(geometry.T_tool_tcp)
    half_x = geometry.max_opening / 2.0 + geometry.finger_thickness
    flange = -float(np.asarray(geometry.T_tool_tcp, dtype=float)[2, 3])
    # The outline for a pitched grip only: a square one keeps the one box its campaigns were measured with.
    slabs = (
        geometry.outline
        if in_hand.pitch and geometry.outline is not None
        else ((flange, geometry.fingertip_below_tcp, geometry.reach(1.0), geometry.reach(-1.0)),)
    )
    corners = np.array(
        [
            [x, y, z, 1.0]
            for z0, z1, plus, minus in slabs
            for x in (-half_x, half_x)
            for y in (-minus, plus)
            for z in (z0, z1)
        ]
    )
    return float(max((T_cartridge_tcp @ corners.T)[1]))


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
        _move("in_front_of_hole", fill_tool_pose(hole, in_hand, s_front, roll), fast, limits, transit=True),
        _move("near_hole", fill_tool_pose(hole, in_hand, s_near, roll), fast * 0.6, limits),
        _move("insert", fill_tool_pose(hole, in_hand, s_insert, roll), params.hole_speed, limits, held_may_touch=True),
        Step(name="release", action="open", width=release_width, speed=params.release_speed),
        # Then wider: a released cartridge droops onto the lower finger, which dragged it back out of the hole
        # in the back-off (seen in 3 of 101 field cycles). The hand's reach counts the fingers fully open.
        Step(name="let_go", action="open", width=off_width),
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
    # hole's (a field cartridge pushed at the hole's axis jammed at 159 N, field seed 123, on the bore's seams
    # that the simulated cell has since lost: see docs/control.md).
    drop = push_drop(hole, in_hand, geometry, params)

    def at(
        name: str, s_tips: float, speed: float, enters_hole: bool = False, transit: bool = False, low: bool = False
    ) -> Step:
        T = tool_from_tcp(push_tcp_frame(hole, s_tips, geometry, roll, drop if low else 0.0), geometry)
        return _move(name, T, speed, limits, enters_hole=enters_hole, transit=transit)

    return [
        # Fully open to take the rear end (a drooping one meets the tips otherwise), and on the way to it.
        Step(name="open_for_rear", action="open", width=geometry.max_opening, overlap=True),
        at("turn_for_rear", s_rear - params.turn_gap, fast, transit=True),
        at("behind_rear", s_rear - params.rear_gap, out),
        at("take_rear", s_take, slow, enters_hole=True),
        Step(name="close_on_rear", action="close", width=in_hand.diameter),
        at("slide_in", s_slid, slow, enters_hole=True),
        Step(name="release_in_hole", action="open", width=release_width, speed=params.release_speed),
        Step(name="open_wide", action="open", width=clear_width),  # off it: no need to go slowly
        at("clear_rear", s_clear, slow, enters_hole=True, low=True),
        Step(name="close_for_push", action="close", width=0.0),
        at("push_near", params.charge_depth - params.push_slow_distance, params.push_speed, True, low=True),
        at("push", params.charge_depth, params.push_slow_speed, enters_hole=True, low=True),
        at("retract", s_rear - params.turn_gap, fast * 0.6, enters_hole=True, low=True),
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


@dataclass(frozen=True)
class CyclePlan:
    """Every step of one cycle, from the face view to the retract, with what it was planned from."""

    match: Match
    in_hand: InHand
    steps: list[Step]

    def to_dict(self) -> dict[str, object]:
        return {
            "grasp": self.match.grasp.to_dict(),
            "hole": self.match.hole.to_dict(),
            "hole_index": self.match.hole_index,
            "steps": [s.to_dict() for s in self.steps],
        }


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

    P1 face view -> P2 platform view -> pick -> P3 -> fill; the executor re-plans the fill after measuring the
    cartridge in the hand, and the safety check runs on every step before anything moves.
    """
    limits = cell.limits
    P1 = face_view_pose(cell, T_tool_camera)
    P2 = platform_view_pose(cell, T_tool_camera)
    views = [
        _move("face_view_P1", P1, limits.max_tcp_speed, limits, transit=True),
        _move("platform_view_P2", P2, limits.max_tcp_speed, limits, transit=True),
    ]
    pick, in_hand = plan_pick(match.grasp, cartridge_length, geometry, params, limits, R_ref=P2[:3, :3])
    chosen, rest = transfer_and_fill_steps(match.hole, in_hand, pick[-1].target, geometry, params, limits)
    steps = [*views, *pick, *rest]
    start = T_start if T_start is not None else P1
    return CyclePlan(match=match, in_hand=chosen, steps=limit_rotation_rate(steps, start, params.max_rotation_rate))
