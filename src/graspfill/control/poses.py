"""The poses of one charging cycle: the flange, TCP and held-cartridge frames. Pure functions: no robot needed.

Frames used here:
- tool: the flange (what `Robot.move_linear` moves); every step's target is a flange pose `T_base_tool`.
- TCP: the point between the finger pads; z is the approach direction (out of the fingers), x the opening
  direction, y across the jaws, so a cylinder held across its diameter has its axis along TCP y. The flange pose
  of a TCP target is `T_base_tcp @ inv(T_tool_tcp)` with `T_tool_tcp` from the gripper's geometry.
- cartridge (held): origin on the cartridge axis level with the TCP, y along the axis towards the end that goes
  into the hole first, z as close to the TCP z as the axis allows. Nominally it coincides with the TCP frame;
  the wrist camera measures the real one (`graspfill.control.inhand`) and the fill is re-aimed with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from graspfill.config import CellSpec
from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.types import CycleParams, GripperGeometry, InHand
from graspfill.frames import Matrix4, invert, look_at, make_transform, rot_x, rotation_angle_between

DOWN = np.array([0.0, 0.0, -1.0])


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
