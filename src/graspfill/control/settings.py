"""The task controller's settings: tolerances, limits of trust, speeds for a held cartridge, and the retries."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from graspfill.config import Scenario
from graspfill.control.types import CycleParams, GripperGeometry
from graspfill.errors import InputError


@dataclass(frozen=True)
class ControllerConfig:
    geometry: GripperGeometry = field(default_factory=GripperGeometry)
    params: CycleParams = field(default_factory=CycleParams)
    max_grasp_attempts: int = 3
    max_insert_attempts: int = 2
    width_tolerance: float = 0.006
    """A grasp is good when the gripper closes to within this of the expected cartridge diameter."""
    min_grasp_width: float = 0.004
    """Closing below this means the fingers met each other: nothing was grasped."""
    slip_tolerance: float = 0.003
    """The width may change at most this much during the lift."""
    reaim_tolerance: float = 0.002
    """A cartridge front end seen this far from where it was believed to be, at the hole's standoff, re-plans the
    fill from there..."""
    max_transfer_slide: float = 0.010
    """...unless it is seen further than this from there: then the reading is taken for a misreading and P3's
    stands. Seen: a reading at the standoff 29 mm short of P3's, where the cartridge had moved 1.6 mm in the
    grip, after which the fingers closed on nothing behind its rear end (field seed 103, base unwound)."""
    held_joint_speed_scale: float = 1.0
    held_joint_acceleration: float = 3.2
    """Joint moves with a cartridge in the hand run at this fraction of `CycleParams.max_rotation_rate` and at
    most this acceleration, rad/s^2, whatever the cell's cap (1 rad/s and 3.2 rad/s^2 by default: 12 field
    cells had no cartridge turned in the grip at these rates, half of them also held). At 1.5 rad/s a field
    cartridge slid along the pads into a fingertip at 212 N on the way to P3 (a protective stop)."""
    base_centre: float | None = 0.0
    """With an angle (rad), the empty hand's joint moves turn the base to within half a turn of it where the
    joint's range allows, not to the nearest whole-turn equivalent of the target (None). In the field cell the
    nearest-equivalent views wind the base a full turn one way (face, platform view, pick) towards the joint's
    +2 pi limit, so each transfer with a cartridge went the long way round: 4.2-4.7 rad as a held joint move at
    1 rad/s, 5 s of a 20 s cycle. Unwound, the transfer is a straight move (field seed 101: 17.3 s a cycle
    against 20.5 s). It first failed 6 of 23 cycles on field seeds 101-108: readings at the standoff 29-35 mm
    off P3's (a finger hiding the cartridge's far end) misplaced the rear end; `max_transfer_slide` sets those
    aside. One insertion then stopped the arm (seed 106): a cartridge slid to the pads' end of its range had
    turned in the grip (`slide_end_margin`)."""
    empty_rotation_scale: float = 3.0
    """With the hand empty, joint moves and the tool's rotation on straight moves may run this many times
    `CycleParams.max_rotation_rate` (joint moves within the cell's `max_joint_speed`, a UR3's 3.14 rad/s by
    default): the rotation cap is there for what the hand holds."""
    held_tcp_speed: float = 0.4
    held_tcp_acceleration: float = 1.2
    """Straight moves with a cartridge in the hand run at most this fast (m/s, m/s^2) whatever the cell's caps (the
    pads hold a 200 g cartridge by friction alone). They matter where a cell raises its caps: the shipped
    scenarios allow 0.5 m/s, the full speed for the empty hand only."""
    released_margin: float = 0.010
    """The open fingers keep this much further off a cartridge just let go of in a hole than its radius while the
    hand turns to its rear end: it droops about the rim (9 deg, its rear end lower), which the controller's
    model of it on the hole axis does not show."""
    held_margin: float = 0.006
    """A held cartridge is checked against the arm as a cylinder this much larger all round than believed (the
    in-hand estimate's error and the motion between checked samples)."""
    close_force: float | None = None
    cartridge_sizes: tuple[tuple[float, float], ...] = ()
    """(diameter, length) of the cartridge kinds in the cell, metres; the length is looked up by diameter."""
    cartridge_masses: tuple[tuple[float, float], ...] = ()
    """(diameter m, mass kg) of the cartridge kinds: the payload the robot is told while one is held."""
    default_length: float = 0.20
    grasp_opening_margin: float = 0.0
    """The grasp network predicts the jaw opening its training labels used: the cartridge's diameter plus this
    margin (`graspfill data grasp` labels openings so). Subtracted to estimate the diameter."""
    snap_tolerance: float = 0.004
    """An estimated diameter within this of a known cartridge kind is taken as that kind."""
    hole_diameters: tuple[float, ...] = ()
    """The drilled holes' diameters, metres (the drilling plan's bits: the scenario's face.holes.diameter_mm). A
    localised hole's diameter within `hole_snap_tolerance` of one is taken as it: the localiser reads the lab's
    Ø12 and Ø14 mm holes 0.3-1.1 mm small, and a Ø12 read 10.9 mm refused the cell's last Ø9 mm cartridge (2 mm of
    clearance needed, lab seed 114)."""
    hole_snap_tolerance: float = 0.002
    hole_grid: tuple[int, int, float] | None = None
    """The drilling plan's grid: (rows, columns, spacing in metres), centred on the cell's `face_center` (the
    scenario's face.holes); None where not known. Holes of the plan not seen at P1 are looked for where the plan
    puts them (`views.look_for_planned_holes`)."""
    max_plan_looks: int = 4
    """At most this many looks for holes of the drilling plan not seen at P1."""
    measure_in_hand: bool = True
    max_in_hand_tilt_deg: float = 10.0
    trusted_in_hand_tilt_deg: float = 8.0
    """An in-hand reading tilted more than this is recorded but not used (the nominal pose is) unless it has
    `sure_in_hand_points`: a parallel grip on a cylinder lying on a flat platform holds it within a fraction of a
    degree (the judge measured < 0.5 mm off), while the fit misreads a short cartridge whose far end is out of
    the wrist camera's view by up to 20 deg."""
    sure_in_hand_points: int = 3000
    """A tilt beyond `trusted_in_hand_tilt_deg` is believed from this many points: the whole visible part of the
    cartridge fitted (seen: 5056 points at 0.23 mm RMS, 28 deg and true to 0.1 deg, after a detour)."""
    trusted_in_hand_min_points: int = 1000
    trusted_in_hand_max_rms_mm: float = 0.5
    """A reading from fewer wrist-camera points, or fitting them worse, is not used either: in the simulated cell
    readings at 0.7-0.8 mm RMS (500-700 points, most of the cartridge hidden behind a finger) were 3-15 deg off
    where the judge saw the cartridge square in the grip, and re-aiming by them blocked the insertion, as did one
    of 416 points at 0.39 mm RMS (5.5 deg, the cartridge square); readings at 0.2-0.3 mm RMS from thousands of
    points were within 0.6 deg."""
    max_in_hand_offset: float = 0.015
    reach_tolerance: float = 0.004
    """A move that ends farther than this from its target was blocked (e.g. a cartridge against the hole rim)."""
    pick_slides: tuple[float, ...] = (0.02, -0.02, 0.04)
    """Where the fingers have no room at the planned pick, these shifts (metres, + towards the rear end) of the
    pick along the cartridge are tried, in order. Not more than 2 cm towards the middle: a field cartridge
    held 4 cm nearer its middle went in 87 mm before the release and tipped out of line when let go."""
    slide_end_margin: float = 0.015
    """A shift towards the rear end keeps the pads at least this far from it (the planned pick itself keeps
    `CycleParams.end_margin`): a field cartridge gripped with the pads 4 mm from its rear end turned 9.5 deg in
    the grip, too far off square for the wrist camera's fit, and its insertion stopped the arm (seed 106)."""
    hole_match_distance: float = 0.03
    """A re-detected hole within this distance of the old estimate replaces it."""
    max_cycles: int | None = None
    max_failed_cycles_in_a_row: int = 2
    detour_with_cartridge: bool = False
    """Whether the transfer to P3 and the fill may go through a detour round the base as a last resort. Off: in
    12-cell field campaigns each of the four such detours turned the cartridge 16-28 deg in the
    grip or ran it into the face (the via moves turn the wrist fast with the cartridge sticking out of the hand)."""
    approach_fallbacks: tuple[float, ...] = (0.12, 0.07)
    """Lower approach (and lift) heights above a pick, metres, tried in turn where the paper's 0.2 m
    (`CycleParams.approach_height`) is out of reach or refused."""
    blinded_view_shift: float = 0.05
    """A platform view whose frame has no valid depth (near the base the arm's own upper link fills it) is tried
    once more this far further out from the base axis, metres."""
    reach_survey: bool = True
    """Whether a run surveys, after its first look at the face and at the platform, which holes it can charge
    from the platform (`control.reach`), charges those and records the others as refused up front."""
    holes_per_pick: int = 3
    """A cartridge is planned for this many free holes it fits at most, nearest first, before the next cartridge
    is tried: a pick is chosen only with a way from its lift to P3 for its hole (variety seed 9405: the best
    cartridge's way to its nearest hole passed the base's core, picked and put back two cycles running while the
    next-nearest hole had a way)."""
    remembered_looks: int = 3
    """Where no platform view gives a pick, look from straight over each cartridge the last cycle's view held (the
    one picked since among them), at most this many."""
    closer_looks: int = 2
    """Where not both ends of any fitting cartridge are in a platform view, look again from straight over the best
    one (at most this many times a cycle); then one end seen will do (with the kind's length)."""

    @classmethod
    def for_scenario(cls, scenario: Scenario, **overrides: Any) -> ControllerConfig:
        """Cartridge sizes and the charge depth from a scenario (task data, not ground truth)."""
        sizes = tuple((c.diameter, c.length) for c in scenario.cartridges)
        masses = tuple((c.diameter, c.mass_g / 1000.0) for c in scenario.cartridges)
        params = overrides.pop("params", CycleParams())
        geometry = overrides.get("geometry")
        if geometry is not None and not isinstance(geometry, GripperGeometry):
            if hasattr(geometry, "gripper") and hasattr(geometry, "T_tool_tcp"):
                overrides["geometry"] = GripperGeometry.from_arm(geometry)  # an arm description (sim ArmInfo)
            else:
                raise InputError(
                    f"geometry must be a graspfill.control.types.GripperGeometry or an arm description, got "
                    f"{type(geometry).__name__}: pass the arm (e.g. cell.arm), not its finger model"
                )
        depth_mm = scenario.face.holes.charge_depth_mm
        if depth_mm is not None:
            params = replace(params, charge_depth=depth_mm / 1000.0)
        grid = scenario.face.holes
        holes = tuple(d / 1000.0 for d in grid.diameters_mm)
        overrides.setdefault("hole_grid", (grid.rows, grid.cols, grid.spacing_mm / 1000.0))
        return cls(cartridge_sizes=sizes, cartridge_masses=masses, hole_diameters=holes, params=params, **overrides)

    def hole_diameter_for(self, estimate: float | None) -> float | None:
        """A localised hole's diameter, snapped to the nearest drilled size when within `hole_snap_tolerance`."""
        if estimate is None or not self.hole_diameters:
            return estimate
        nearest = min(self.hole_diameters, key=lambda d: abs(d - estimate))
        return nearest if abs(nearest - estimate) <= self.hole_snap_tolerance else estimate

    def diameter_for(self, opening: float, height: float | None = None) -> float:
        """The cartridge diameter a predicted grasp opening stands for, snapped to a known kind when close.

        With `height` (how far the grasped surface stands above the platform: a lying cylinder's top is one
        diameter up) that measurement is used instead of the network's opening, which is the less precise of
        the two (its error is several millimetres; the depth camera's at 0.3 m is about one)."""
        if height is not None and height > 1e-3:
            diameter = float(height)
        else:
            diameter = max(opening - self.grasp_opening_margin, 1e-3)
        if self.cartridge_sizes:
            nearest = min((s[0] for s in self.cartridge_sizes), key=lambda d: abs(d - diameter))
            if abs(nearest - diameter) <= self.snap_tolerance:
                return nearest
        return diameter

    def mass_for(self, diameter: float) -> float:
        """The mass (kg) of the cartridge kind nearest `diameter`; 0 where the cell's kinds are not known."""
        if not self.cartridge_masses:
            return 0.0
        return min(self.cartridge_masses, key=lambda m: abs(m[0] - diameter))[1]

    def length_for(self, diameter: float) -> float:
        if not self.cartridge_sizes:
            return self.default_length
        return min(self.cartridge_sizes, key=lambda s: abs(s[0] - diameter))[1]
