"""The charging cycle's data types and parameters: gripper geometry, cycle distances, steps, a held cartridge."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.errors import GraspfillError
from graspfill.frames import Matrix4, invert, make_transform, transform_to_pose


class InfeasiblePlan(GraspfillError):
    """No cycle can be planned for this grasp and hole (the cartridge does not fit, or is held too near its end)."""


@dataclass(frozen=True)
class GripperGeometry:
    """What the planner must know about the gripper. Take the values from the arm's `tcp` site and finger model
    (`GripperGeometry.with_opening_along` builds one from a TCP offset given in the flange's own axes)."""

    T_tool_tcp: Matrix4 = field(default_factory=lambda: make_transform(translation=(0.0, 0.0, 0.15)))
    """TCP in the flange frame, in the TCP convention of `control.poses` (x = opening direction, z = approach)."""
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
    """Shorter standoffs the fill planning tries, in turn, where the arm cannot reach the paper's."""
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
    these moves (three times the 0.05 m/s they were measured at first)."""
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
    2 mm, and 0.02 m/s saves 0.5 s a cycle; the last 5 mm at 0.03 m/s wedged the cartridge under a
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


class StepName(StrEnum):
    """The names of the cycle's steps, as the step builders make them. Steps made at run time derive theirs from
    these: a detour's via moves (`Step.via_of`), a joint path's base turn (`<name>_base`), the retakes of a rear
    end (`take_further_in_<k>`)."""

    ABOVE_PICK = "above_pick"
    NEAR_PICK = "near_pick"
    PICK = "pick"
    LIFT = "lift"
    OPEN_FOR_PICK = "open_for_pick"
    CLOSE_ON_CARTRIDGE = "close_on_cartridge"
    CLEARANCE_P3 = "clearance_P3"
    IN_FRONT_OF_HOLE = "in_front_of_hole"
    NEAR_HOLE = "near_hole"
    INSERT = "insert"
    RELEASE = "release"
    LET_GO = "let_go"
    BACK_OFF = "back_off"
    OPEN_FOR_REAR = "open_for_rear"
    TURN_FOR_REAR = "turn_for_rear"
    BEHIND_REAR = "behind_rear"
    TAKE_REAR = "take_rear"
    CLOSE_ON_REAR = "close_on_rear"
    SLIDE_IN = "slide_in"
    RELEASE_IN_HOLE = "release_in_hole"
    OPEN_WIDE = "open_wide"
    CLEAR_REAR = "clear_rear"
    CLOSE_FOR_PUSH = "close_for_push"
    PUSH_NEAR = "push_near"
    PUSH = "push"
    RETRACT = "retract"
    FACE_VIEW_P1 = "face_view_P1"
    PLATFORM_VIEW_P2 = "platform_view_P2"
    HOME = "home"
    BACK_OUT = "back_out"
    OPEN_TO_PUT_BACK = "open_to_put_back"
    OPEN_AFTER_MISS = "open_after_miss"
    OPEN_TO_TAKE_FURTHER_IN = "open_to_take_further_in"
    CLOSE_FURTHER_IN = "close_further_in"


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
    """A move between work areas whose exact path does not matter: it may go round the base (see routing.route)."""
    held_may_touch: bool = False
    """A held cartridge meets the static cell on purpose (going into the hole, set down on the platform): it is
    not checked against the face and the platform on this step, only against the arm."""
    overlap: bool = False
    """For an `open` step: the fingers open while the next move runs, where the gripper can (`start_open` and
    `wait`: the simulated 2F-85 and the Robotiq driver); the step runner waits for them at that move's end. The
    checks count the fingers open from this step on."""
    joint_move: bool = False
    """Run as a joint move (the straight line is not followable; routing.route checked the joint path)."""
    joint_target: NDArray[np.float64] | None = None
    """For a joint move: the arm configuration to go to (chosen so the straight moves after it can be followed)."""
    via_of: str | None = None
    """For a via move of a detour round the base: the name of the step it leads to."""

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
