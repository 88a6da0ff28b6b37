"""The task controller: detect, match, plan, check, execute, verify, retry, record.

It sees only the protocols of `graspfill.interfaces` (Robot, Gripper, Camera, GraspDetector, HoleDetector), a
localiser that places a hole box in 3-D, and the calibrated camera mount. Per cartridge it records what happened
in a `CartridgeOutcome`; nothing raises out of a cycle. Scoring against ground truth is the caller's business,
through the `Hooks` called after the lift and after the push.

Beyond the paper (which runs the waypoints open loop):
- every grasp is verified by the width the gripper closed to (against the opening the network asked for, which
  is the cartridge's diameter) and again after the lift (a slipped cartridge lets the fingers close);
- the cartridge's pose in the hand is measured with the wrist camera and the insertion is re-aimed with it;
- a failed grasp is re-detected and retried, a blocked insertion is backed out, the hole re-detected and retried,
  up to limits; what cannot succeed is skipped with a recorded reason;
- every sequence is safety-checked before its first motion, and a protective stop ends the run at once.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill.config import CellSpec, Scenario
from graspfill.control.chain import (
    BaseGrasp,
    BaseHole,
    extent_along_axis,
    grasps_to_base,
    hole_to_base,
    refine_on_cylinder,
)
from graspfill.control.inhand import InHandMeasurement, measure_in_hand
from graspfill.control.matching import (
    fingers_have_room,
    fits,
    match_grasps_to_holes,
    seen_cartridges,
    suppress_duplicate_grasps,
)
from graspfill.control.poses import (
    face_view_pose,
    front_side,
    grasp_shift,
    held_cylinder,
    pick_shifts,
    platform_view_pose,
    released_cartridge,
    tcp_from_tool,
)
from graspfill.control.safety import (
    FacePlane,
    check_poses,
    check_steps,
    detour_candidates,
    held_base_radius,
    held_ends,
    joint_path_poses,
    joint_solver,
    route,
)
from graspfill.control.steps import limit_rotation_rate, plan_cycle, plan_pick, push_steps, transfer_and_fill_steps
from graspfill.control.types import CycleParams, CyclePlan, GripperGeometry, InfeasiblePlan, InHand, Match, Step
from graspfill.errors import GraspfillError, InputError, LocalizationError, SafetyViolation, UnreachableError
from graspfill.frames import Matrix4, invert, make_transform, rot_z, rotation_angle_between, transform_points
from graspfill.interfaces import (
    Camera,
    GraspDetector,
    Gripper,
    HoleDetection,
    HoleDetector,
    HoleEstimate,
    RGBDFrame,
    Robot,
)
from graspfill.motion import trapezoid_duration

Localiser = Callable[[HoleDetection, RGBDFrame], HoleEstimate]
"""Places a hole box in 3-D in the camera frame (e.g. graspfill.holes.localize)."""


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
    most this acceleration, rad/s^2, whatever the cell's cap (1 rad/s and 3.2 rad/s^2 by default: session 4 ran
    0.5 and 1.6; doubled, 12 field cells had no cartridge turned in the grip). 1.5 rad/s was tried in session
    7: a field cartridge slid along the pads into a fingertip at 212 N on the way to P3 (a protective stop,
    seed 118)."""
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
    scenarios allow 0.5 m/s, the full speed for the empty hand only (session 4 held 0.25 m/s)."""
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
    the 12-cell field campaigns of session 4 each of the four such detours turned the cartridge 16-28 deg in the
    grip or ran it into the face (the via moves turn the wrist fast with the cartridge sticking out of the hand)."""
    approach_fallbacks: tuple[float, ...] = (0.12, 0.07)
    """Lower approach (and lift) heights above a pick, metres, tried in turn where the paper's 0.2 m
    (`CycleParams.approach_height`) is out of reach or refused."""
    blinded_view_shift: float = 0.05
    """A platform view whose frame has no valid depth (near the base the arm's own upper link fills it) is tried
    once more this far further out from the base axis, metres."""
    closer_looks: int = 2
    """Where not both ends of any fitting cartridge are in a platform view, look again from straight over the best
    one (at most this many times a cycle); then one end seen will do (with the kind's length)."""

    @classmethod
    def for_scenario(cls, scenario: Scenario, **overrides: Any) -> ControllerConfig:
        """Cartridge sizes and the charge depth from a scenario (task data, not ground truth)."""
        sizes = tuple((c.diameter, c.length) for c in scenario.cartridges)
        params = overrides.pop("params", CycleParams())
        geometry = overrides.get("geometry")
        if geometry is not None and not isinstance(geometry, GripperGeometry):
            if hasattr(geometry, "gripper") and hasattr(geometry, "T_tool_tcp"):
                overrides["geometry"] = GripperGeometry.from_arm(geometry)  # an arm description (sim ArmInfo)
            else:
                raise InputError(
                    f"geometry must be a graspfill.control.plan.GripperGeometry or an arm description, got "
                    f"{type(geometry).__name__}: pass the arm (e.g. cell.arm), not its finger model"
                )
        depth_mm = scenario.face.holes.charge_depth_mm
        if depth_mm is not None:
            params = replace(params, charge_depth=depth_mm / 1000.0)
        holes = tuple(d / 1000.0 for d in scenario.face.holes.diameters_mm)
        return cls(cartridge_sizes=sizes, hole_diameters=holes, params=params, **overrides)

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

    def length_for(self, diameter: float) -> float:
        if not self.cartridge_sizes:
            return self.default_length
        return min(self.cartridge_sizes, key=lambda s: abs(s[0] - diameter))[1]


@dataclass
class CycleEvent:
    """What a hook is told: the cycle, the target hole, the chosen grasp and the width the gripper reached."""

    index: int
    hole_index: int
    hole: BaseHole
    grasp: BaseGrasp
    width: float | None
    T_base_tool: Matrix4


Hook = Callable[[CycleEvent], Mapping[str, Any] | None]


@dataclass
class Hooks:
    """Callbacks for the caller; what `after_lift`/`after_push` return is stored in the outcome's `scores`."""

    after_lift: Hook | None = None
    after_push: Hook | None = None
    on_detections: Callable[[str, RGBDFrame, list[Any]], None] | None = None
    """Called with ("holes" | "grasps", frame, detections) for drawing the detections."""
    on_outcome: Callable[[CartridgeOutcome], None] | None = None


@dataclass
class CartridgeOutcome:
    """What happened to one cartridge (one cycle)."""

    index: int
    hole_index: int | None = None
    grasp_ok: bool = False
    """By the controller's own check (width reached, no slip in the lift)."""
    fill_done: bool = False
    """The push to depth ran to its end (whether the fill succeeded is for a judge to say)."""
    grasp_retries: int = 0
    insert_retries: int = 0
    reason: str | None = None
    """Why the cycle did not complete; None when it did."""
    cycle_robot_s: float = 0.0
    compute_s: float = 0.0
    width_reached: float | None = None
    expected_diameter: float | None = None
    grasp: dict[str, Any] | None = None
    hole: dict[str, Any] | None = None
    in_hand: dict[str, Any] | None = None
    scores: dict[str, Any] = field(default_factory=dict)
    recoveries: list[str] = field(default_factory=list)
    """The recoveries this cycle needed and that worked, in order (e.g. "rear end taken further in")."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class RunReport:
    outcomes: list[CartridgeOutcome] = field(default_factory=list)
    holes: list[BaseHole] = field(default_factory=list)
    filled_holes: list[int] = field(default_factory=list)
    stopped: str | None = None
    """Why the run ended before every hole was charged (None when all were)."""
    protective_stop: bool = False
    robot_s: float = 0.0
    compute_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "outcomes": [o.to_dict() for o in self.outcomes],
            "holes": [h.to_dict() for h in self.holes],
            "filled_holes": self.filled_holes,
            "stopped": self.stopped,
            "protective_stop": self.protective_stop,
            "robot_s": self.robot_s,
            "compute_s": self.compute_s,
        }


@dataclass
class DryRun:
    """What would run: the viewing waypoints, the planned cycles, and every safety problem found."""

    view_steps: list[Step]
    cycles: list[CyclePlan]
    violations: list[str]
    holes: list[BaseHole] = field(default_factory=list)
    grasps: list[BaseGrasp] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "violations": self.violations,
            "view_steps": [s.to_dict() for s in self.view_steps],
            "cycles": [c.to_dict() for c in self.cycles],
            "holes": [h.to_dict() for h in self.holes],
            "grasps": [g.to_dict() for g in self.grasps],
        }

    def format(self) -> str:
        """A plain-text listing of every step, for a person to read."""
        lines = ["views:"] + [_format_step(s) for s in self.view_steps]
        for i, c in enumerate(self.cycles):
            lines.append(f"cycle {i}: hole {c.match.hole_index}, grasp q={c.match.grasp.quality:.2f}")
            lines += [_format_step(s) for s in c.steps]
        lines += [f"VIOLATION: {v}" for v in self.violations] or ["safety: all steps pass"]
        return "\n".join(lines)


def _format_step(step: Step) -> str:
    if step.action == "move" and step.T_base_tool is not None:
        p = step.T_base_tool[:3, 3]
        return f"  {step.name:<18} move to ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m at {step.speed:.3f} m/s"
    width = f" to {step.width * 1000:.1f} mm" if step.width is not None else ""
    return f"  {step.name:<18} gripper {step.action}{width}"


class _ProtectiveStop(Exception):
    def __init__(self, step: str, why: str | None = None) -> None:
        super().__init__(f"protective stop during step '{step}'" + (f" ({why})" if why else ""))
        self.step = step


def finger_pixels(
    frame: RGBDFrame, T_tool_camera: Matrix4, geometry: GripperGeometry, width: float
) -> NDArray[np.float64]:
    """Where the wrist camera sees the hand's own fingers opened to `width`: pixels (N, 2) of points along each
    finger from 4 cm above the TCP to its tip (those in front of the camera)."""
    T_camera_tcp = invert(np.asarray(T_tool_camera, dtype=float)) @ np.asarray(geometry.T_tool_tcp, dtype=float)
    side = width / 2.0 + geometry.finger_thickness / 2.0
    along = np.linspace(-0.04, geometry.fingertip_below_tcp, 9)
    cam = transform_points(T_camera_tcp, np.array([[x, 0.0, z] for x in (-side, side) for z in along]))
    cam = cam[cam[:, 2] > 1e-3]
    return frame.intrinsics.project(cam).reshape(-1, 2)


def covers_any(box: tuple[float, float, float, float], pixels: NDArray[np.float64], margin_px: float = 10.0) -> bool:
    """Whether an image box (x1, y1, x2, y2), `margin_px` larger all round, holds any of `pixels` (N, 2)."""
    x1, y1, x2, y2 = box
    inside = (pixels[:, 0] >= x1 - margin_px) & (pixels[:, 0] <= x2 + margin_px)
    inside &= (pixels[:, 1] >= y1 - margin_px) & (pixels[:, 1] <= y2 + margin_px)
    return bool(inside.any())


def in_view(frame: RGBDFrame, T_tool_camera: Matrix4, point: NDArray[np.float64], margin_px: float = 20.0) -> bool:
    """Whether a base-frame point projects into the frame, `margin_px` inside its edges, in front of the camera."""
    cam = transform_points(invert(np.asarray(frame.T_base_tool) @ np.asarray(T_tool_camera)), np.asarray(point)[None])
    if cam[0, 2] <= 0:
        return False
    u, v = frame.intrinsics.project(cam)[0]
    h, w = frame.depth.shape
    return bool(margin_px <= u <= w - 1 - margin_px and margin_px <= v <= h - 1 - margin_px)


def shorter_than_any_kind(
    extent: tuple[float, float] | None, sizes: Sequence[tuple[float, float]], fraction: float = 0.5
) -> bool:
    """Whether an object measured from end to end (`extent`: back and forward of the grasp, metres) is shorter
    than `fraction` of the shortest cartridge kind's length (`sizes`: (diameter, length)); False when either is
    unknown."""
    if extent is None or not sizes:
        return False
    return sum(extent) < fraction * min(length for _, length in sizes)


class _Blocked(Exception):
    """A move ended short of its target."""


class _TurnedInGrip(_Blocked):
    """A trusted reading in the hand, at the hole, finds the cartridge too far off to insert: put it back."""


class _Dropped(Exception):
    """The fingers closed past where the cartridge was: it left the hand on the way to the hole."""


class TaskController:
    """Charges holes with cartridges: one call of `run` does every cycle until the holes or cartridges run out."""

    def __init__(
        self,
        robot: Robot,
        gripper: Gripper,
        camera: Camera,
        grasp_detector: GraspDetector,
        hole_detector: HoleDetector,
        localiser: Localiser,
        T_tool_camera: Matrix4,
        cell: CellSpec,
        config: ControllerConfig | None = None,
        hooks: Hooks | None = None,
        T_home: Matrix4 | None = None,
    ) -> None:
        self.robot = robot
        self.gripper = gripper
        self.camera = camera
        self.grasp_detector = grasp_detector
        self.hole_detector = hole_detector
        self.localiser = localiser
        self.T_tool_camera = np.asarray(T_tool_camera, dtype=float)
        self.cell = cell
        self.config = config or ControllerConfig()
        self.hooks = hooks or Hooks()
        self.T_home = None if T_home is None else np.asarray(T_home, dtype=float)
        self._q_home: NDArray[np.float64] | None = None
        """The arm configuration the run started in, when home is where it started."""
        self.geometry = self.config.geometry
        self.params = self.config.params
        self.P1 = face_view_pose(cell, self.T_tool_camera)
        self.P2 = platform_view_pose(cell, self.T_tool_camera)
        self._compute = 0.0
        self._last_clearance: Matrix4 | None = None
        self._obstacles: list[tuple[float, float, Matrix4]] = []
        """The other cartridges seen on the platform (for the arm's collision check at the pick)."""
        self._obstacles_vs_fingers = False
        """The fingers too must keep off the seen obstacles (planning the turn to a released cartridge's rear)."""
        self._last_grasps: list[BaseGrasp] = []
        self._p3: Matrix4 | None = None
        self._roll_hint: float | None = None
        self._planned_width: float | None = None
        """While checking a plan: the finger opening the gripper will have at the move being checked."""
        """The roll about the hole axis (degrees) that P3 was planned with: tried first for the fill."""
        # A joint move sweeps the hand along a curve nobody checked against a held cartridge: only when empty.
        self._holding = False
        self._platform_frame: RGBDFrame | None = None
        # The first pick of a cycle refused because its fingers' place was off the frame (matches, TCP position).
        self._blind_pick: tuple[list[Match], NDArray[np.float64]] | None = None
        self._held: InHand | None = None
        """How the held cartridge sits, once known (the safety check keeps its ends off the robot's base)."""
        # The face as the cell describes it (its inward normal before tilt) until the holes have been seen.
        self.face: FacePlane | None = FacePlane(np.asarray(cell.face_center, dtype=float), np.asarray(cell.face_inward))

    # ------------------------------------------------------------------ motion primitives

    def _move_step(self, name: str, T: Matrix4, speed: float | None = None) -> Step:
        limits = self.cell.limits
        return Step(
            name=name,
            action="move",
            T_base_tool=np.asarray(T, dtype=float),
            speed=min(speed or limits.max_tcp_speed, limits.max_tcp_speed),
            acceleration=limits.max_tcp_acceleration,
            transit=speed is None,
        )

    def _checked(
        self,
        steps: Sequence[Step],
        start: Matrix4 | None = None,
        held: InHand | str | None = "now",
        allow_joint_moves: bool | None = None,
        q_start: NDArray[np.float64] | None = None,
    ) -> list[Step]:
        """Slow rotation-heavy moves and safety-check the steps from the current pose (or `start`, with `held` in
        the hand), before any motion."""
        t0 = time.perf_counter()
        in_hand = self._held if isinstance(held, str) else held
        rate = self.params.max_rotation_rate * (1.0 if in_hand is not None else self.config.empty_rotation_scale)
        out = route(
            steps,
            self.robot.tool_pose() if start is None else start,
            self.cell,
            self.geometry,
            self.robot,
            rate,
            face=self.face,
            held=in_hand,
            allow_joint_moves=True if allow_joint_moves is None else allow_joint_moves,
            q_start=q_start,
            rotation_radius=self._rotation_radius,
        )
        self._compute += time.perf_counter() - t0
        return out

    @property
    def _rotation_radius(self) -> float:
        """How the robot paces a turning straight move (see `limit_rotation_rate`); 0 where it does not say."""
        return float(getattr(self.robot, "rotation_radius", 0.0))

    def _stop_reason(self) -> str | None:
        """What the robot says stopped it, where it says (the simulated arm and ur_rtde's safety status do)."""
        reason = getattr(self.robot, "protective_stop_reason", None)
        return str(reason) if reason else None

    def _execute(self, steps: Sequence[Step], check_reached: Sequence[str] = ()) -> float | None:
        """Run checked steps; returns the last width a gripper action reached."""
        width = None
        steps = list(steps)
        opening = False  # an overlapped opening is under way
        i = 0
        while i < len(steps):
            step = steps[i]
            if opening and step.action != "move":
                width, opening = self.gripper.wait(), False  # type: ignore[attr-defined]
            if step.action == "move" and step.joint_target is not None:
                self.robot.move_joints(step.joint_target, *self._joint_rates())
            elif step.action == "move" and step.joint_move:
                if not self._joint_transit(step):
                    self._detour(step, depth=2)
                steps[i + 1 :] = self._followed_from_here(step, steps[i + 1 :])
            elif step.action == "move" and (run := self._straight_run(steps, i, check_reached)) > 1:
                chain = steps[i : i + run]
                rates = [self._linear_rates(s) for s in chain]
                self.robot.move_linear_path(  # type: ignore[attr-defined]
                    [s.target for s in chain], [v for v, _ in rates], min(a for _, a in rates)
                )
                i += run - 1
                step = steps[i]
            elif step.action == "move":
                try:
                    self.robot.move_linear(step.target, *self._linear_rates(step))
                except UnreachableError:
                    # The robot refuses, before moving, a path its controller cannot follow (a singularity
                    # between the sampled checks). A transit then finds another way to the end of its chain.
                    if not step.transit:
                        raise
                    base = step.name.split("_via")[0]
                    i = next((j for j in range(i, len(steps)) if steps[j].name == base), -1)
                    if i < 0:
                        raise
                    step = steps[i]
                    if not self._joint_transit(step):
                        self._detour(step, depth=2)
                    steps[i + 1 :] = self._followed_from_here(step, steps[i + 1 :])
            elif step.action == "open" and step.overlap and self._overlaps and i + 1 < len(steps):
                self.gripper.start_open(step.width, speed=step.speed or None)  # type: ignore[attr-defined]
                opening = True
            elif step.action == "open":
                width = self.gripper.open(step.width, speed=step.speed or None)
            else:
                width = self.gripper.close(self.config.close_force, speed=step.speed or None)
            if self.robot.is_protective_stopped():
                raise _ProtectiveStop(step.name, self._stop_reason())
            if step.action == "move" and step.name in check_reached:
                miss = float(np.linalg.norm(self.robot.tool_pose()[:3, 3] - step.target[:3, 3]))
                if miss > self.config.reach_tolerance:
                    raise _Blocked(f"step '{step.name}' stopped {miss * 1000:.1f} mm short of its target")
            if opening and step.action == "move":
                width, opening = self.gripper.wait(), False  # type: ignore[attr-defined]
            i += 1
        if opening:
            width = self.gripper.wait()  # type: ignore[attr-defined]
        return width

    def _straight_run(self, steps: Sequence[Step], i: int, check_reached: Sequence[str]) -> int:
        """How many steps from `i` on are straight moves along one line without turning the tool (planned to
        stop in between only because their speeds differ: the pick's last 3 cm, the insertion after the
        approach to the hole, taking the rear end after lining up behind it), for a robot that runs such a path
        without stopping (`move_linear_path`). The path is the same as step by step; the speed changes at a
        segment's start instead of falling to zero there (0.2-0.3 s each). A transit (its way may change at
        run time) or a step whose arrival is checked ends a run."""
        if not callable(getattr(self.robot, "move_linear_path", None)):
            return 1
        T_prev = self.robot.tool_pose()
        direction: NDArray[np.float64] | None = None
        n = 0
        for step in steps[i:]:
            if step.action != "move" or step.joint_move or step.joint_target is not None or step.transit:
                break
            d = step.target[:3, 3] - T_prev[:3, 3]
            length = float(np.linalg.norm(d))
            if length < 1e-6 or rotation_angle_between(T_prev[:3, :3], step.target[:3, :3]) > 1e-3:
                break
            # Along the line within 0.8 deg (the arm stands a fraction of a millimetre off the planned pose): the
            # speed kept through the bend jumps sideways by 4 mm/s at most.
            if direction is not None and float(d @ direction) / length < 1.0 - 1e-4:
                break
            direction, T_prev, n = d / length, step.target, n + 1
            if step.name in check_reached:
                break
        return max(n, 1)

    @property
    def _overlaps(self) -> bool:
        """Whether the gripper can open while the arm moves (`start_open`, `wait`)."""
        return callable(getattr(self.gripper, "start_open", None)) and callable(getattr(self.gripper, "wait", None))

    def _followed_from_here(self, step: Step, rest: list[Step]) -> list[Step]:
        """The steps after a way found at run time (a joint move or a detour), checked again from the arm
        configuration it arrived in: they were planned from another, or not followed at all."""
        if not any(s.action == "move" for s in rest):
            return rest
        try:
            followed, _ = self._followed(rest, self.robot.tool_pose(), self._joints(), self._held)
        except SafetyViolation as exc:
            raise _Blocked(f"after the way round to '{step.name}': {exc}") from None
        return followed

    def _joint_rates(self) -> tuple[float, float]:
        """Joint speed and acceleration of a joint move: gentler with a cartridge in the hand. At full joint
        acceleration a 200 g field cartridge held 4 cm off its middle turned 7.5 deg in the grip on the way to
        the hole (the pads' friction cannot hold its inertia) and missed the hole mouth."""
        limits = self.cell.limits
        rate = self.params.max_rotation_rate
        if self._holding:
            speed = min(limits.max_joint_speed, rate) * self.config.held_joint_speed_scale
            return speed, min(limits.max_joint_acceleration, self.config.held_joint_acceleration)
        return min(limits.max_joint_speed, rate * self.config.empty_rotation_scale), limits.max_joint_acceleration

    def _linear_rates(self, step: Step) -> tuple[float, float]:
        """Speed and acceleration of a straight move: the step's, capped while a cartridge is in the hand."""
        if not self._holding:
            return step.speed, step.acceleration
        return min(step.speed, self.config.held_tcp_speed), min(step.acceleration, self.config.held_tcp_acceleration)

    def _joint_paths(
        self, step: Step, q0: NDArray[np.float64], held: InHand | None
    ) -> Iterator[list[NDArray[np.float64]]]:
        """Joint paths (lists of configurations) to a transit's target whose moves pass the pose checks and keep
        the arm clear, for a robot with inverse and forward kinematics: the nearest configuration first, then the
        robot's other IK branches; to each straight in joint space or the base first with the arm's shape frozen
        (out of the face view the straight joint path swings the wrist into the face). Holding a cartridge, the
        base turn comes first (what the paper's clearance waypoint does: the cartridge sticking out of the hand
        is not swept past the arm)."""
        ik = joint_solver(self.robot)
        if ik is None:
            return
        q1 = ik(step.target, q0)
        targets = [np.asarray(q1, dtype=float)] if q1 is not None and self._within_limits(np.asarray(q1)) else []
        targets += [b for b in self._branches(step.target, q0) if not targets or np.abs(b - targets[0]).max() > 1e-3]
        if held is None and self.config.base_centre is not None:
            targets = [self._base_unwound(q1) for q1 in targets]
        for q1 in targets:
            q_turn = q0.copy()
            q_turn[0] = q1[0]
            ways = [[q1], [q_turn, q1]] if abs(q1[0] - q0[0]) > 0.05 else [[q1]]
            if held is not None:
                ways.reverse()
            for way in ways:
                starts = [q0, *way[:-1]]
                if all(self._joint_move_ok(step, a, b, held) for a, b in zip(starts, way, strict=True)):
                    yield way

    def _base_unwound(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """`q` with the base turned by whole turns to within half a turn of `ControllerConfig.base_centre`, where
        the joint limits allow; else `q`."""
        centre = float(self.config.base_centre or 0.0)
        out = np.array(q, dtype=float)
        out[0] = centre + (out[0] - centre + np.pi) % (2.0 * np.pi) - np.pi
        return out if self._within_limits(out) else np.asarray(q, dtype=float)

    def _joint_transit(self, step: Step) -> bool:
        """Go to a transit's target with the first of `_joint_paths`. Returns False when there is none (no IK, no
        solution, or every path is refused)."""
        q0 = np.asarray(self.robot.joint_positions(), dtype=float)
        path = next(iter(self._joint_paths(step, q0, self._held)), None)
        if path is None:
            return False
        try:
            for q in path:
                self.robot.move_joints(q, *self._joint_rates())
        except UnreachableError:
            return False
        return True

    def _detour(self, step: Step, depth: int) -> None:
        """Reach a transit's target through via poses (`detour_candidates`), each way safety-checked first."""
        for vias in detour_candidates(self.robot.tool_pose(), step.target):
            moves = [replace(step, name=f"{step.name}_via{k + 1}", T_base_tool=V) for k, V in enumerate(vias)]
            start = self.robot.tool_pose()
            try:
                planned = limit_rotation_rate(
                    [*moves, step], start, self.params.max_rotation_rate, self._rotation_radius
                )
                check_steps(planned, start, self.cell, self.geometry, self.robot, face=self.face, held=self._held)
                # Followable on one branch, the arm and a held cartridge clear of the cell, where the robot tells.
                followed, _ = self._followed(
                    [replace(m, transit=False) for m in planned], start, self._joints(), self._held
                )
            except SafetyViolation:
                continue
            if any(m.joint_move for m in followed):
                continue
            for k, move in enumerate(planned):
                try:
                    self.robot.move_linear(move.target, *self._linear_rates(move))
                except UnreachableError:
                    if k == 0:
                        break  # nothing moved: try the next way
                    if depth > 0:  # part of the way is done: look for a way on from here
                        self._detour(step, depth - 1)
                        return
                    raise
                if self.robot.is_protective_stopped():
                    raise _ProtectiveStop(move.name, self._stop_reason())
            else:
                return
        raise UnreachableError(f"step '{step.name}': no straight path there, nor round the base")

    def _go(self, steps: Sequence[Step], check_reached: Sequence[str] = ()) -> float | None:
        checked = self._checked(steps)
        checked, _ = self._followed(checked, self.robot.tool_pose(), self._joints(), self._held)
        return self._execute(checked, check_reached)

    def _clearance(self) -> Matrix4:
        if self._p3 is None:
            raise SafetyViolation("no clearance waypoint P3 has been planned in this cycle")
        return self._p3

    def _route_to(self, name: str, T: Matrix4) -> None:
        """Move to a viewing pose. Coming back from the face with the hand empty, straight there (the checked
        move, or joint path, that `_go` finds: 1.5-2 s sooner than by the last clearance waypoint), through P3
        when that is refused or a cartridge is held."""
        view = self._move_step(name, T)
        ways = [[view]]
        if self._last_clearance is not None:
            via_p3 = [self._move_step("clearance_P3", self._last_clearance), view]
            ways = [via_p3] if self._holding else [[view], via_p3]
            self._last_clearance = None
        for k, way in enumerate(ways):
            try:
                self._go(way)
                return
            except SafetyViolation:
                if k + 1 == len(ways):
                    raise

    # ------------------------------------------------------------------ perception

    def _timed(self, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        try:
            return fn()
        finally:
            self._compute += time.perf_counter() - t0

    def holes_from_frame(self, frame: RGBDFrame) -> list[BaseHole]:
        """Detect, localise and place every hole of a face frame in the base frame (unplaceable ones are left out)."""

        def work() -> list[BaseHole]:
            detections = self.hole_detector.detect_holes(frame)
            if self.hooks.on_detections:
                self.hooks.on_detections("holes", frame, list(detections))
            # The wrist camera sees the hand's own fingers at the bottom of the face view, and the lab's detector
            # takes them for holes (two of eight "holes" in lab cells, session 9; their depth is the face's).
            fingers = finger_pixels(frame, self.T_tool_camera, self.geometry, self.gripper.state().width)
            detections = [d for d in detections if not covers_any(d.box, fingers)]
            holes = []
            for det in detections:
                try:
                    estimate = self.localiser(det, frame)
                    hole = hole_to_base(estimate, frame.T_base_tool, self.T_tool_camera)
                    holes.append(replace(hole, diameter=self.config.hole_diameter_for(hole.diameter)))
                except LocalizationError:
                    continue
            return holes

        return self._timed(work)

    def grasps_from_frame(self, frame: RGBDFrame) -> list[BaseGrasp]:
        """Detect grasps, place them in the base frame and keep one per cartridge."""

        def work() -> list[BaseGrasp]:
            detections = self.grasp_detector.detect_grasps(frame)
            if self.hooks.on_detections:
                self.hooks.on_detections("grasps", frame, list(detections))
            placed, _ = grasps_to_base(list(detections), frame, self.T_tool_camera, with_extent=False)
            # Nothing on the platform stands higher than the thickest cartridge: a grasp above that is on the
            # robot's own fingers, which the wrist camera sees at the edge of its view.
            thickest = max((s[0] for s in self.config.cartridge_sizes), default=0.05)
            highest = float(self.cell.platform_center[2]) + 1.5 * thickest + 0.02
            # ...and a grasp whose surface is lower than half the thinnest cartridge is on the bare platform.
            thinnest = min((s[0] for s in self.config.cartridge_sizes), default=0.0)
            lowest = float(self.cell.platform_center[2]) + 0.5 * thinnest
            placed = [b for b in placed if lowest <= float(b.position[2]) <= highest]
            # From here on a grasp's `opening` is the estimated cartridge diameter (from the height of its top
            # above the platform; the network's opening includes the labels' margin and is less precise), and
            # the cartridge's extent along its axis is measured, both ends in view (a pick is planned only then: see
            # _choose_pick) and checked against its kind's length.
            top = float(self.cell.platform_center[2])
            placed = [
                replace(b, opening=self.config.diameter_for(b.opening, float(b.position[2]) - top)) for b in placed
            ]
            placed = [refine_on_cylinder(b, frame, self.T_tool_camera, b.opening, top) for b in placed]
            placed = [
                replace(
                    b,
                    extent=extent_along_axis(
                        b, frame, self.T_tool_camera, length=self._length_seen(b), one_end_enough=False
                    ),
                )
                for b in placed
            ]
            # Both ends seen closer together than any kind is long: the grasp's axis runs across a cartridge (its
            # extent measured is about a diameter; seen: a 20 mm "cartridge" at a field cartridge's end, picked
            # three times on nothing, field seed 112) or over something else.
            placed = [b for b in placed if not shorter_than_any_kind(b.extent, self.config.cartridge_sizes)]
            kept = suppress_duplicate_grasps(placed, axis_reach=max(s[1] for s in self._sizes()) / 2 + 0.02)
            self._last_grasps = kept
            return kept

        return self._timed(work)

    def _platform_slab(self) -> tuple[NDArray[np.float64], Matrix4]:
        """The space over the platform up to its loads' top (plus 3 cm), with 2 cm round it: the upper arm and
        forearm keep out of it, since cartridges the camera has not seen may lie anywhere there."""
        thickest = max((s[0] for s in self.config.cartridge_sizes), default=0.05)
        hz = (thickest + 0.03) / 2.0
        hx, hy = self.cell.platform_half
        centre = np.asarray(self.cell.platform_center, dtype=float) + np.array([0.0, 0.0, hz])
        return np.array([hx + 0.02, hy + 0.02, hz]), make_transform(None, centre)

    def _length_seen(self, grasp: BaseGrasp) -> float | None:
        """The length of the cartridge kind this grasp's diameter belongs to, when the cell's kinds are known."""
        kinds = dict(self.config.cartridge_sizes)
        return kinds.get(grasp.opening)  # openings are snapped to a kind's diameter when close (diameter_for)

    def _sizes(self) -> tuple[tuple[float, float], ...]:
        return self.config.cartridge_sizes or ((0.0, self.config.default_length),)

    def detect_holes(self) -> list[BaseHole]:
        """Move to P1, look at the face, return the holes in the base frame (and take the face plane from them)."""
        self._route_to("face_view_P1", self.P1)
        holes = self.holes_from_frame(self.camera.capture())
        if holes:
            self.face = FacePlane.from_holes([h.point for h in holes], [h.axis for h in holes])
        return holes

    def detect_grasps(self, view: Matrix4 | None = None) -> list[BaseGrasp]:
        """Move to P2 (or another platform `view`), look at the platform, return one grasp per cartridge, best
        first."""
        self._route_to("platform_view_P2", self.P2 if view is None else view)
        self._platform_frame = self.camera.capture()
        return self.grasps_from_frame(self._platform_frame)

    # ------------------------------------------------------------------ dry run

    def dry_run(self, face_frame: RGBDFrame | None = None, platform_frame: RGBDFrame | None = None) -> DryRun:
        """Plan and safety-check without moving anything.

        The viewing waypoints are always planned and checked. With a face frame and a platform frame (captured
        earlier at P1 and P2, or rendered there), the cycles for the matched grasps and holes are planned and
        checked too. Every violation is collected rather than raised.
        """
        violations: list[str] = []
        start = self.robot.tool_pose()
        views = [self._move_step("face_view_P1", self.P1), self._move_step("platform_view_P2", self.P2)]
        try:
            views = route(
                views,
                start,
                self.cell,
                self.geometry,
                self.robot,
                self.params.max_rotation_rate,
                face=self.face,
                rotation_radius=self._rotation_radius,
            )
        except SafetyViolation as exc:
            violations.append(str(exc))
        holes = self.holes_from_frame(face_frame) if face_frame is not None else []
        grasps = self.grasps_from_frame(platform_frame) if platform_frame is not None else []
        face = FacePlane.from_holes([h.point for h in holes], [h.axis for h in holes]) if holes else self.face
        cycles = []
        T_prev = self.P2
        for match in match_grasps_to_holes(grasps, holes, self.params, self.geometry):
            try:
                plan = plan_cycle(
                    match,
                    self.config.length_for(match.grasp.opening),
                    self.cell,
                    self.T_tool_camera,
                    self.geometry,
                    self.params,
                    T_start=T_prev,
                )
            except InfeasiblePlan as exc:
                violations.append(f"hole {match.hole_index}: {exc}")
                continue
            try:
                plan = replace(
                    plan,
                    steps=route(
                        plan.steps,
                        T_prev,
                        self.cell,
                        self.geometry,
                        self.robot,
                        self.params.max_rotation_rate,
                        face=face,
                        rotation_radius=self._rotation_radius,
                    ),
                )
            except SafetyViolation as exc:
                violations.append(f"hole {match.hole_index}: {exc}")
            cycles.append(plan)
            T_prev = plan.steps[-1].target
        return DryRun(view_steps=views, cycles=cycles, violations=violations, holes=holes, grasps=grasps)

    # ------------------------------------------------------------------ run

    def run(self, max_cycles: int | None = None) -> RunReport:
        """Charge every detected hole; never raises for what happens in a cycle."""
        report = RunReport()
        robot_t0 = self.robot.elapsed()
        self._compute = 0.0
        limit = max_cycles if max_cycles is not None else self.config.max_cycles
        try:
            if self.T_home is None:
                self.T_home = self.robot.tool_pose()
                self._q_home = self._joints()
            report.holes = self.detect_holes()
        except _ProtectiveStop as exc:
            report.stopped, report.protective_stop = str(exc), True
            return self._finish(report, robot_t0, go_home=False)
        except GraspfillError as exc:
            report.stopped = f"could not look at the face: {exc}"
            return self._finish(report, robot_t0, go_home=False)
        if not report.holes:
            report.stopped = "no hole detected on the face"
            return self._finish(report, robot_t0)
        skipped: set[int] = set()
        index, failed_in_a_row = 0, 0
        while limit is None or index < limit:
            free = [i for i in range(len(report.holes)) if i not in set(report.filled_holes) | skipped]
            if not free:
                break
            outcome = self._cycle(index, report.holes, set(report.filled_holes) | skipped)
            report.outcomes.append(outcome)
            if self.hooks.on_outcome:
                self.hooks.on_outcome(outcome)
            index += 1
            if outcome.fill_done and outcome.hole_index is not None:
                report.filled_holes.append(outcome.hole_index)
            elif outcome.hole_index is not None and outcome.grasp_ok:
                skipped.add(outcome.hole_index)  # the insertion failed for this hole: do not try it again
            if outcome.reason and outcome.reason.startswith("protective stop"):
                report.stopped, report.protective_stop = outcome.reason, True
                return self._finish(report, robot_t0, go_home=False)
            if outcome.reason and outcome.reason.startswith(("no grasp", "no detected cartridge", "stopped:")):
                report.stopped = outcome.reason
                break
            failed_in_a_row = 0 if outcome.fill_done else failed_in_a_row + 1
            if failed_in_a_row >= self.config.max_failed_cycles_in_a_row:
                report.stopped = f"{failed_in_a_row} cycles in a row charged nothing (last: {outcome.reason})"
                break
        else:
            report.stopped = f"stopped after {limit} cycles (limit)"
        if report.stopped is None and len(report.filled_holes) < len(report.holes):
            report.stopped = f"{len(report.holes) - len(report.filled_holes)} hole(s) left uncharged"
        return self._finish(report, robot_t0)

    def _finish(self, report: RunReport, robot_t0: float, go_home: bool = True) -> RunReport:
        if go_home and self.T_home is not None:
            try:
                self._go_home(self.T_home)
            except _ProtectiveStop as exc:
                report.stopped, report.protective_stop = str(exc), True
            except GraspfillError as exc:
                note = f"could not return home: {exc}"
                report.stopped = f"{report.stopped}; {note}" if report.stopped else note
        report.robot_s = self.robot.elapsed() - robot_t0
        report.compute_s = self._compute
        return report

    def _go_home(self, T_home: Matrix4) -> None:
        """Back to where the run started: as to a viewing pose (`_route_to`), else by a checked joint move to the
        arm configuration the run started in, or another that reaches the home pose (seen: lab seeds 105 and 113,
        the arm left at the face after the last fill, the straight way and the way through P3 both refused)."""
        try:
            self._route_to("home", T_home)
            return
        except SafetyViolation as exc:
            refused = exc
        q_now = self._joints()
        if q_now is None:
            raise refused
        step = replace(self._move_step("home", T_home), joint_move=True)
        started = [self._q_home] if self._q_home is not None else []
        for q in [*started, *self._branches(T_home, q_now)]:
            if self._problem_at(step, q, None) is None and self._joint_move_ok(step, q_now, q, None):
                self._execute([replace(step, joint_target=q)])
                return
        raise refused

    def _cycle(self, index: int, holes: list[BaseHole], unavailable: set[int]) -> CartridgeOutcome:
        outcome = CartridgeOutcome(index=index)
        t_robot, c0 = self.robot.elapsed(), self._compute
        try:
            self._grasp_and_fill(outcome, holes, unavailable)
        except _ProtectiveStop as exc:
            outcome.reason = str(exc)
        except _Blocked as exc:
            outcome.reason = f"stopped: {exc}"
        except SafetyViolation as exc:
            outcome.reason = f"stopped: safety check refused a recovery move: {exc}"
        except GraspfillError as exc:
            outcome.reason = f"stopped: {type(exc).__name__}: {exc}"
        except Exception as exc:  # a bug or a driver fault: record it, end the run, keep the cell still
            outcome.reason = f"stopped: internal error {type(exc).__name__}: {exc}"
        outcome.cycle_robot_s = self.robot.elapsed() - t_robot
        outcome.compute_s = self._compute - c0
        return outcome

    def _grasp_and_fill(self, outcome: CartridgeOutcome, holes: list[BaseHole], unavailable: set[int]) -> None:
        cfg = self.config
        failures: list[str] = []
        for attempt in range(cfg.max_grasp_attempts):
            outcome.grasp_retries = attempt
            choice, why = self._find_pick(holes, unavailable)
            if choice is None:
                outcome.reason = why
                return
            match, pick, planned_hand = choice
            outcome.hole_index, outcome.expected_diameter = match.hole_index, match.grasp.opening
            outcome.grasp, outcome.hole = match.grasp.to_dict(), match.hole.to_dict()
            close_at = next(i for i, s in enumerate(pick) if s.action == "close")
            width = self._execute(pick[: close_at + 1])
            self._holding = width is not None and width >= cfg.min_grasp_width
            outcome.width_reached = width
            problem = self._check_width(width, match.grasp.opening)
            if problem is None:
                self._execute(pick[close_at + 1 :])
                after = self.gripper.state().width
                if abs(after - (width or 0.0)) > cfg.slip_tolerance or after < cfg.min_grasp_width:
                    before_mm = (width or 0.0) * 1000
                    problem = f"the cartridge slipped in the lift (width {before_mm:.1f} -> {after * 1000:.1f} mm)"
            outcome.scores.update(self._hook(self.hooks.after_lift, outcome, match, width))
            if problem is None:
                assert width is not None
                planned_hand = replace(planned_hand, diameter=width)
                try:
                    in_hand, problem = self._to_clearance_and_measure(
                        outcome, match.hole, planned_hand, pick[-1].target
                    )
                except InfeasiblePlan as exc:  # no transfer to this hole can be planned for this grasp
                    outcome.grasp_ok = True
                    outcome.reason = f"fill refused before moving: {exc}"
                    self._put_back(pick)
                    return
            if problem is None:
                outcome.grasp_ok = True
                others = [(i, h) for i, h in enumerate(holes) if i not in unavailable and i != match.hole_index]
                self._fill(outcome, match, in_hand, width, pick, others)
                return
            failures.append(problem)
            self._put_back(pick)
        outcome.reason = f"grasp failed {cfg.max_grasp_attempts} times: " + "; ".join(failures)

    def platform_views(self) -> list[Matrix4]:
        """P2, then views over the platform's four quarters (the 0.3 m view covers part of the platform only),
        then P2 with the camera turned a quarter turn either way about its axis.

        The turned views come last, for a cartridge none of the others showed: the arm reaches them in another
        configuration, which keeps its own forearm out of the view (lab seed 113: the last cartridge lay under
        it at P2, between the quarters' views), and the strips of the frame that the grasp network's square crop
        leaves out then run the other way over the platform. The network was trained on views at every roll."""
        hx, hy = (float(v) / 2.0 for v in self.cell.platform_half)
        views = [self.P2]
        for dx, dy in ((-hx, -hy), (hx, -hy), (-hx, hy), (hx, hy)):
            V = self.P2.copy()
            V[:2, 3] += (dx, dy)
            views.append(V)
        T_camera = self.P2 @ self.T_tool_camera
        for turn in (-np.pi / 2.0, np.pi / 2.0):
            views.append(T_camera @ make_transform(rot_z(turn)) @ invert(self.T_tool_camera))
        return views

    def _find_pick(
        self, holes: list[BaseHole], unavailable: set[int]
    ) -> tuple[tuple[Match, list[Step], InHand] | None, str]:
        """Look at the platform from P2 and, while nothing there can be picked, from the other platform views:
        the first pick that fits a free hole, leaves the fingers room and passes the checks, or why none did
        (the reason from P2 when no view did better)."""
        reasons: list[str] = []
        views = self.platform_views()
        closer_looks = 0
        # The first view's matches with one end seen at most, and what it saw: the fallback when no closer look
        # or other view finds better (seen in the lab: the look straight over a cell's last cartridge found no
        # grasp on it at all, 15 of 94 attempts with nothing picked).
        one_end_only: tuple[list[Match], RGBDFrame | None, list[BaseGrasp]] | None = None
        moved_out: list[Matrix4] = []  # views tried again further from the base after a blinded frame
        self._blind_pick = None
        k = -1
        while k + 1 < len(views):
            k += 1
            view = views[k]
            try:
                grasps = self.detect_grasps(view)
            except SafetyViolation as exc:  # a view the arm cannot reach safely from here: the next one
                reasons.append(f"view {k} refused: {exc}")
                continue
            except InputError as exc:  # a blinded frame (no valid depth): look from the next view
                reasons.append(f"no usable frame at view {k}: {exc}")
                if not any(view is v for v in moved_out):
                    # Near the base the arm's own upper link fills the view; the quarter is looked at from a
                    # little further out instead (field seed 101: the last cartridge lay in it, never seen).
                    moved_out.append(self._moved_out(view, self.config.blinded_view_shift))
                    views.insert(k + 1, moved_out[-1])
                continue
            if not grasps:
                reasons.append("no grasp detected on the platform")
                continue
            matches = self._timed(
                lambda g=grasps: match_grasps_to_holes(g, holes, self.params, self.geometry, sorted(unavailable))
            )
            if not matches:
                reasons.append("no detected cartridge fits a free hole")
                continue
            if all(m.grasp.extent is None for m in matches):
                if closer_looks < self.config.closer_looks:
                    # Not both ends of any of them in view: look again from straight over the best one's middle
                    # as far as one end seen tells it (else over the grasp), next.
                    closer_looks += 1
                    if one_end_only is None:
                        one_end_only = (matches, self._platform_frame, self._last_grasps)
                    best = matches[0].grasp
                    views.insert(k + 1, self._view_over(self._middle_guess(best), best.axis_direction))
                    reasons.append("not both ends of a fitting cartridge in view")
                    continue
                # Looked closer and still not: one end seen and the kind's length will do (a walk that ran on
                # into a neighbour misplaces the middle, which a put-back costs; cluttered late in a run, most
                # cartridges lie so).
                matches = self._with_one_end(matches)
            choice = self._choose_pick(matches)
            if choice is None:
                reasons.append("no detected cartridge leaves room for the fingers beside it")
            elif isinstance(choice, str):
                reasons.append(f"pick refused before moving: {choice}")
            else:
                return choice, ""
        if one_end_only is not None:
            matches, self._platform_frame, self._last_grasps = one_end_only
            choice = self._choose_pick(self._with_one_end(matches))
            if isinstance(choice, tuple):
                return choice, ""
            reasons.append(f"one end seen: {choice or 'no room for the fingers'}")
        if self._blind_pick is not None:
            # A pick whose fingers' place was off the frame it was planned in (one end of a cartridge seen, the
            # pads planned near the other, lab seed 107): look over that place and check the room there.
            matches, point = self._blind_pick
            try:
                self.detect_grasps(self._view_over(point))
            except (SafetyViolation, InputError) as exc:
                reasons.append(f"the look over the pick refused: {exc}")
            else:
                choice = self._choose_pick(matches)
                if isinstance(choice, tuple):
                    return choice, ""
                reasons.append(f"looked over the pick: {choice or 'no room for the fingers'}")
        if not reasons:
            return None, "no platform view"
        if len(reasons) == 1:
            return None, reasons[0]
        distinct = list(dict.fromkeys(reasons[1:]))
        return None, f"{reasons[0]} (in {len(reasons) - 1} other views: {'; '.join(distinct)})"

    def _with_one_end(self, matches: Sequence[Match]) -> list[Match]:
        """The matches with their extents measured from the last platform frame, one end seen being enough."""
        return [replace(m, grasp=replace(m.grasp, extent=self._one_end_extent(m.grasp))) for m in matches]

    def _one_end_extent(self, grasp: BaseGrasp) -> tuple[float, float] | None:
        """The grasp's extent along the cartridge in the last platform frame, one end seen being enough."""
        frame = self._platform_frame
        if frame is None:
            return None
        return extent_along_axis(grasp, frame, self.T_tool_camera, length=self._length_seen(grasp))

    def _middle_guess(self, grasp: BaseGrasp) -> NDArray[np.float64]:
        """Where a cartridge's middle is from the one end of it seen in the last platform frame and its kind's
        length; the grasp point when no end is seen."""
        one_end = self._one_end_extent(grasp)
        if one_end is None:
            return np.asarray(grasp.position, dtype=float)
        back, forward = one_end
        return np.asarray(grasp.position, dtype=float) + np.asarray(grasp.axis_direction) * (forward - back) / 2.0

    @staticmethod
    def _moved_out(view: Matrix4, distance: float) -> Matrix4:
        """The view moved level by `distance` away from the base axis."""
        V = np.array(view, dtype=float)
        out = np.array([V[0, 3], V[1, 3], 0.0])
        V[:3, 3] += distance * out / max(float(np.linalg.norm(out)), 1e-9)
        return V

    def _view_over(self, point: NDArray[np.float64], along: NDArray[np.float64] | None = None) -> Matrix4:
        """P2 moved level so that the wrist camera's optical axis meets the platform at `point`. Where the arm
        cannot reach that pose (a cartridge lying near the base axis: field seed 100), the view is moved out from
        the base axis, square to the cartridge's axis `along` when given, a few centimetres at a time. (Turning
        the view so that the cartridge lies along the image's width was tried: the grasp network then found
        nothing on it in two of 12 field cells, and the arm's own upper link came into view.)"""
        V = self.P2.copy()
        T_cam = V @ self.T_tool_camera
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
            if self.robot.is_reachable(W):
                return W
        return V

    def _choose_pick(self, matches: Sequence[Match]) -> tuple[Match, list[Step], InHand] | str | None:
        """The best match whose planned pick leaves the fingers room (seen in the last platform frame) and passes
        the safety check: (match, checked steps, planned in-hand pose); else the first refusal's reason, or None
        when no cartridge has room for the fingers."""
        refusal = None
        seen = self._last_grasps
        if all(m.grasp.extent is None for m in matches):
            # Neither end of any of them in view: where along the cartridge the fingers would close is a guess
            # (the network's grasp point can lie anywhere along it; seen 8-12 cm off its middle, past its end).
            return "no end of a fitting cartridge in view, so not where its middle is"
        for match in matches:
            if match.grasp.extent is None:
                continue
            top = float(self.cell.platform_center[2])
            self._obstacles = seen_cartridges(seen, match.grasp, self.config.length_for, top)
            length = self.config.length_for(match.grasp.opening)
            base = grasp_shift(length, self.geometry, self.params)
            # The planned place along the cartridge first, then nearer its middle and further back: a neighbour
            # lying at an angle may leave the fingers room a few centimetres along.
            rear_most = length / 2.0 - self.geometry.pad_half_length - self.config.slide_end_margin
            for shift in pick_shifts(base, self.config.pick_slides, rear_most):
                try:
                    planned, hand = self._plan_pick(match, length, shift, self.params.approach_height)
                except InfeasiblePlan as exc:
                    refusal = refusal or str(exc)
                    break
                frame = self._platform_frame
                pick = next(s for s in planned if s.name == "pick")
                width = next(s.width for s in planned if s.name == "open_for_pick") or match.grasp.opening
                T_pick_tcp = tcp_from_tool(pick.target, self.geometry)
                if frame is not None and not fingers_have_room(
                    T_pick_tcp, match.grasp.opening, width, frame, self.T_tool_camera, self.geometry
                ):
                    if self._blind_pick is None and not in_view(frame, self.T_tool_camera, T_pick_tcp[:3, 3]):
                        self._blind_pick = (list(matches), T_pick_tcp[:3, 3].copy())
                    continue
                # Lower approaches where the paper's 0.2 m above the pick is out of reach (a cartridge at the
                # platform's far corners, 0.47 m out from the base axis).
                error: SafetyViolation | None = None
                for approach in (self.params.approach_height, *self.config.approach_fallbacks):
                    if approach != self.params.approach_height:
                        planned, hand = self._plan_pick(match, length, shift, approach)
                    try:
                        checked = self._checked(planned)
                        checked, _ = self._followed(checked, self.robot.tool_pose(), self._joints(), None)
                        return match, checked, hand
                    except SafetyViolation as exc:
                        error = error or exc
                refusal = refusal or str(error)
                break
        return refusal

    def _plan_pick(self, match: Match, length: float, shift: float, approach: float) -> tuple[list[Step], InHand]:
        params = replace(self.params, grasp_shift=shift, approach_height=approach)
        return plan_pick(
            match.grasp, length, self.geometry, params, self.cell.limits, self.P2[:3, :3], front_toward=match.hole.point
        )

    def _check_width(self, width: float | None, expected: float) -> str | None:
        if width is None:
            return "the gripper reported no width"
        if width < self.config.min_grasp_width:
            return f"the fingers closed to {width * 1000:.1f} mm: nothing was grasped"
        if abs(width - expected) > self.config.width_tolerance:
            return f"closed to {width * 1000:.1f} mm, expected {expected * 1000:.1f} mm"
        return None

    def _put_back(self, pick: Sequence[Step]) -> None:
        """After a failed grasp or fill: set down whatever is held where it was picked, open, go back up."""
        # The pick's moves as planned, not as they were checked from P2: an arm configuration chosen then for a
        # joint move is no good from here (seen: a joint move from P3 to it swung the wrist into the face).
        by_name = {s.name: replace(s, joint_move=False, joint_target=None) for s in pick}
        # Set down, the cartridge meets the platform: the last move may bring it there. (Still refused on the way
        # down from P3 after a refused fill in field seeds 114 and 122, the run stopping with it in the hand: open.)
        by_name["pick"] = replace(by_name["pick"], held_may_touch=True)
        current = self.robot.tool_pose()
        low = by_name["pick"].target
        if float(np.linalg.norm(current[:3, 3] - low[:3, 3])) > 0.01:
            self._go([by_name["above_pick"], by_name["near_pick"], by_name["pick"]])
        self._execute([Step(name="open_to_put_back", action="open", width=by_name["open_for_pick"].width)])
        self._holding, self._held = False, None
        self._go([by_name["lift"]])

    def _hook(self, hook: Hook | None, outcome: CartridgeOutcome, match: Match, width: float | None) -> dict[str, Any]:
        if hook is None:
            return {}
        event = CycleEvent(outcome.index, match.hole_index, match.hole, match.grasp, width, self.robot.tool_pose())
        try:
            return dict(hook(event) or {})
        except Exception as exc:  # a scoring hook must not break the cell's cycle
            return {"hook_error": f"{type(exc).__name__}: {exc}"}

    def _to_clearance_and_measure(
        self, outcome: CartridgeOutcome, hole: BaseHole, nominal: InHand, T_lift: Matrix4
    ) -> tuple[InHand, str | None]:
        """Carry the cartridge to P3 and measure it in the hand there. Returns the in-hand pose and a problem
        (held too far off to insert) or None."""
        self._held = nominal
        p3 = self._plan_clearance(hole, nominal, T_lift)
        self._p3 = p3[-1].target
        self._execute(p3)
        in_hand, info = self._trusted_measure(nominal)
        self._held = in_hand
        outcome.in_hand = info
        return in_hand, self._too_far_off(info)

    def _distrust(self, info: dict[str, Any]) -> str | None:
        """Why an in-hand reading should not be used (None: use it)."""
        cfg = self.config
        if not info.get("measured"):
            return None
        if info["n_points"] < cfg.trusted_in_hand_min_points or info["rms_mm"] > cfg.trusted_in_hand_max_rms_mm:
            return f"{info['n_points']} points at {info['rms_mm']:.2f} mm RMS"
        if info["tilt_deg"] > cfg.trusted_in_hand_tilt_deg and info["n_points"] < cfg.sure_in_hand_points:
            return f"tilt {info['tilt_deg']:.1f} deg from {info['n_points']} points"
        return None

    def _plan_clearance(self, hole: BaseHole, nominal: InHand, T_lift: Matrix4) -> list[Step]:
        """The checked move to P3, already in the insertion orientation: the first roll about the hole axis (and
        rise over the lift) for which P3 can be reached from the lift and the arm can follow it; the fill is
        planned again from there with the in-hand measurement, trying this roll first."""
        error: SafetyViolation | None = None
        rises = (self.params.clearance_rise, 0.0, -0.05)
        best: tuple[float, float, list[Step]] | None = None
        q_now = self._joints()
        candidates = [(roll, rise, arc) for arc in (False, True) for roll in self.params.rolls_deg or (0.0,)
                      for rise in rises]  # fmt: skip
        tried: set[tuple[float, bool]] = set()
        for roll_deg, rise, on_arc in candidates:
            if on_arc and best is not None and best[0] < 10.0:
                break  # P3 over the chord reaches the hole without a detour: no need for the arc
            if (roll_deg, on_arc) in tried:
                continue  # this roll already has its P3 (the first rise that worked)
            params = replace(self.params, clearance_rise=rise, clearance_on_arc=on_arc)
            _, planned = self._timed(
                lambda p=params, r=float(np.deg2rad(roll_deg)): transfer_and_fill_steps(
                    hole, nominal, T_lift, self.geometry, p, self.cell.limits, insert_roll=r
                )
            )
            try:
                steps = self._checked([planned[0]])
                if not self.config.detour_with_cartridge and any("_via" in s.name for s in steps):
                    # (seen: the via move turned the cartridge 19 deg in the grip and into the face)
                    raise SafetyViolation("step 'clearance_P3': reached only through a detour round the base")
                steps, q_p3 = self._followed(steps, self.robot.tool_pose(), self._joints(), self._held)
            except SafetyViolation as exc:
                error = error or exc
                continue
            # On from P3 into the hole as the fill planning will go (`_insertion_from`), with no detour round the
            # base: a detour swings the cartridge sticking out of the hand past the arm (seen: into it).
            n_insert = next(i for i, s in enumerate(planned) if s.name == "back_off") + 1
            onward, _, _ = self._insertion_from(planned[1:n_insert], steps[-1].target, q_p3)
            if not onward or any("_via" in s.name for s in onward):
                detour_cost = 10.0  # the fill planning decides (another standoff or hole)
            else:  # a joint move to the standoff is checked but swings the cartridge more than a straight one
                detour_cost = 1.0 if onward[0].joint_move else 0.0
            # The roll that gets the cartridge to the standoff soonest: a long wrist turn (or a change of the
            # arm's branch on the way on, 5 s at the held joint rates, seen) also sweeps a cartridge held near
            # its end round the forearm.
            # P3 lower than planned only where no higher one will do: chosen by time alone, a P3 9 cm below the
            # lift swept the fingertips into a cartridge the camera had not seen (212 N, field seed 118).
            low_cost = 0.0 if rise >= self.params.clearance_rise else (2.0 if rise >= 0.0 else 10.0)
            cost = (
                self._estimated_seconds(steps, self.robot.tool_pose(), q_now)
                + self._estimated_seconds(onward, steps[-1].target, q_p3)
                + detour_cost
                + low_cost
            )
            if best is None or cost < best[0]:
                best = (cost, float(roll_deg), steps)
            tried.add((roll_deg, on_arc))
        if best is None:
            raise error or SafetyViolation("no roll about the hole axis configured (CycleParams.rolls_deg is empty)")
        self._roll_hint = best[1]
        return best[2]

    def _trusted_measure(self, belief: InHand) -> tuple[InHand, dict[str, Any]]:
        """A reading in the hand, used only if trusted (`_distrust`): else the belief stands."""
        measured, info = self._measure(belief)
        distrust = self._distrust(info)
        if distrust:
            return belief, {**info, "measured": False, "note": f"reading not trusted: {distrust}"}
        return measured, info

    def _too_far_off(self, info: dict[str, Any]) -> str | None:
        """Why a trusted reading says the cartridge sits too far off in the hand to be inserted (None: it does
        not)."""
        cfg = self.config
        if info.get("measured") and (
            info["tilt_deg"] > cfg.max_in_hand_tilt_deg or info["offset_mm"] > cfg.max_in_hand_offset * 1000
        ):
            return f"cartridge held {info['tilt_deg']:.1f} deg / {info['offset_mm']:.1f} mm off in the hand"
        return None

    def _measure(self, nominal: InHand) -> tuple[InHand, dict[str, Any]]:
        """The cartridge's pose in the hand from the wrist camera, or the nominal one if it cannot be seen."""
        width, length = nominal.diameter, nominal.front_length + nominal.rear_length
        if not self.config.measure_in_hand:
            return nominal, {"measured": False}
        try:
            frame = self.camera.capture()
        except InputError as exc:  # e.g. a frame with no valid depth at all: the camera is blinded
            return nominal, {"measured": False, "note": f"no usable wrist frame: {exc}"}
        try:
            m: InHandMeasurement = self._timed(
                lambda: measure_in_hand(
                    frame,
                    self.T_tool_camera,
                    self.geometry,
                    width,
                    expected_length=length,
                    expected_front=nominal.front_length,
                    front_sign=front_side(nominal, self.geometry),
                    pitch=nominal.pitch,
                )
            )
        except LocalizationError as exc:
            return nominal, {"measured": False, "note": str(exc)}
        return m.in_hand, {"measured": True, **m.to_dict()}

    def _fill(
        self,
        outcome: CartridgeOutcome,
        match: Match,
        in_hand: InHand,
        width: float,
        pick: Sequence[Step],
        others: Sequence[tuple[int, BaseHole]] = (),
    ) -> None:
        """From P3: re-aimed approach, insertion, release, back off, close, push to depth, retract. When no safe
        fill can be planned for the matched hole, the other free holes the cartridge fits are tried, nearest
        first, before the cartridge is put back."""
        cfg = self.config
        hole = match.hole
        T_lift = pick[-1].target
        for attempt in range(cfg.max_insert_attempts):
            outcome.insert_retries = attempt
            try:
                steps = self._plan_fill(hole, in_hand, T_lift, allow_detour=attempt > 0 or not others)
            except (SafetyViolation, InfeasiblePlan) as exc:
                alternative = None
                if attempt == 0:  # another hole reached without a detour, else this one with it, else any
                    alternative = self._other_hole(in_hand, T_lift, others, match.hole.point, allow_detour=False)
                    if alternative is None:
                        try:
                            alternative = (match.hole_index, hole, self._plan_fill(hole, in_hand, T_lift))
                        except (SafetyViolation, InfeasiblePlan):
                            alternative = self._other_hole(in_hand, T_lift, others, match.hole.point)
                if alternative is None:
                    moved = self._from_another_p3(in_hand, T_lift, [(match.hole_index, hole), *others])
                    if moved is not None:
                        move, alternative = moved
                        self._execute(move)
                        self._p3 = move[-1].target
                        outcome.recoveries.append("another P3")
                if alternative is None:
                    outcome.reason = f"fill refused before moving: {exc}"
                    self._put_back(pick)
                    return
                index, hole, steps = alternative
                match = Match(match.grasp, hole, match.grasp_index, index)
                outcome.hole_index, outcome.hole = index, hole.to_dict()
            self._last_clearance = self._p3
            try:
                steps, in_hand = self._approach_and_reaim(outcome, hole, in_hand, T_lift, steps)
                release = next(i for i, s in enumerate(steps) if s.name == "release")
                after_release = next(i for i, s in enumerate(steps) if s.name == "back_off")
                self._execute(steps[:release], check_reached=("insert",))
            except _Dropped as exc:
                outcome.reason = f"fill failed: {exc}"
                self._holding, self._held = False, None
                self._go([self._move_step("clearance_P3", self._clearance())])
                self._last_clearance = None
                return
            except _Blocked as exc:
                # Out along the axis from a blocked insertion: the cartridge starts in the hole mouth.
                back = replace(
                    self._move_step("back_out", steps[0].target, self.cell.limits.approach_speed * 2),
                    held_may_touch=True,
                )
                self._go([back])
                # A blocked insertion can push the cartridge along the grip (by 10 cm, seen in the cell): measure
                # it here, out of the hole, before anything is carried past the arm with a wrong belief.
                in_hand, outcome.in_hand = self._trusted_measure(in_hand)
                self._held = in_hand
                self._go([self._move_step("clearance_P3", self._clearance())])
                self._last_clearance = None
                if isinstance(exc, _TurnedInGrip):
                    outcome.reason = f"fill given up at the hole: {exc}"
                    self._put_back(pick)
                    return
                if attempt + 1 >= cfg.max_insert_attempts:
                    outcome.reason = f"insertion failed {cfg.max_insert_attempts} times: {exc}"
                    self._put_back(pick)
                    return
                hole = self._redetect(hole)
                self._go([self._move_step("clearance_P3", self._clearance())])
                in_hand, outcome.in_hand = self._trusted_measure(in_hand)
                self._held = in_hand
                continue
            self._execute(steps[release:after_release])
            self._holding, self._held = False, None
            take = next((i for i, s in enumerate(steps) if s.name == "close_on_rear"), len(steps) - 1)
            width = self._execute(steps[after_release : take + 1])
            rest = steps[take + 1 :]
            if steps[take].name == "close_on_rear" and width is not None and width < cfg.min_grasp_width / 2.0:
                # The fingers met where the rear end should have been. Either the cartridge sat further in the
                # hand than believed, so its rear end lies deeper (lab seed 108: held 8 mm from its rear end, the
                # in-hand view unusable, the plan's 21 mm taken), or it left the hole after the release (a 7 mm
                # cartridge held 33 mm off its middle fell to the floor, and the push went on against nothing).
                rest = self._take_further_in(hole, in_hand, steps[take - 1], steps[take + 1 :])
                if rest is None:
                    outcome.reason = "fill failed: nothing between the fingers at the hole mouth after the release"
                    retract = next(s for s in steps if s.name == "retract")
                    self._go([Step(name="open_after_miss", action="open", width=self.geometry.max_opening), retract])
                    return
                outcome.recoveries.append("rear end taken further in")
            self._execute(rest)
            outcome.fill_done = True
            event_match = Match(match.grasp, hole, match.grasp_index, match.hole_index)
            outcome.scores.update(self._hook(self.hooks.after_push, outcome, event_match, None))
            return

    def _take_further_in(
        self, hole: BaseHole, in_hand: InHand, take: Step, after_take: list[Step]
    ) -> list[Step] | None:
        """After the fingers closed on nothing behind a released cartridge: open and close again a pad's length
        further in each time, up to where the slide would take the tips (`face_clearance` short of the face); a
        rear end deeper than believed lies between the pads on one of them. Returns the steps still to run from
        the slide on (it pushes the cartridge in as far as a take where planned would have), or None: nothing
        between the fingers at any, or the moves are refused (the caller gives the fill up)."""
        slid = next((i for i, s in enumerate(after_take) if s.name == "slide_in"), None)
        if slid is None or take.T_base_tool is None:
            return None
        T_take, T_slid = np.asarray(take.target), np.asarray(after_take[slid].target)
        distance = float(np.linalg.norm(T_slid[:3, 3] - T_take[:3, 3]))
        if distance < 1e-4:  # the take was already where the slide ends: nowhere further in to look
            return None
        # Bands a little shorter than the pads so that each overlaps the one before.
        band = 0.75 * 2.0 * self.geometry.pad_reach
        fractions = [min(1.0, k * band / distance) for k in range(1, int(np.ceil(distance / band)) + 1)]
        moves = []
        for k, f in enumerate(fractions):
            T = T_take.copy()
            T[:3, 3] = T_take[:3, 3] + f * (T_slid[:3, 3] - T_take[:3, 3])
            moves.append(replace(after_take[slid], name=f"take_further_in_{k + 1}", T_base_tool=T))
        platform = self._obstacles
        try:
            # As the first take: the arm keeps off the released cartridge, the open fingers may touch it.
            self._obstacles = [released_cartridge(hole, in_hand, self.geometry, self.params), *platform][:8]
            moves = self._checked(moves, held=None, allow_joint_moves=False)
            moves, _ = self._followed(moves, self.robot.tool_pose(), self._joints(), None)
        except SafetyViolation:
            return None
        finally:
            self._obstacles = platform
        for move in moves:
            if move.action != "move":
                continue
            width = self._execute(
                [
                    Step(name="open_to_take_further_in", action="open", width=self.geometry.max_opening),
                    move,
                    Step(name="close_further_in", action="close", width=in_hand.diameter),
                ]
            )
            if width is not None and width >= self.config.min_grasp_width / 2.0:
                # The slide pushes it in from here (nothing left to slide when taken where the slide ends).
                return after_take[slid + 1 :] if move is moves[-1] else after_take[slid:]
        return None

    def _checked_push(
        self,
        push: list[Step],
        T_end: Matrix4,
        q_end: NDArray[np.float64] | None,
        released: tuple[float, float, Matrix4],
    ) -> list[Step]:
        """The push steps checked and followed from where the insertion ends. Until the hand takes the rear end
        the arm must keep off the cartridge it let go of, sticking out of the hole (seen: the forearm on it while
        the hand turned to its rear end); the fingers may touch it. From there on it moves with the hand."""
        split = next((i for i, s in enumerate(push) if s.action == "close"), len(push))
        take = next((i for i, s in enumerate(push[:split]) if s.name == "take_rear"), split)
        platform = self._obstacles
        r, h, T_released = released
        try:
            # Turning to the rear end and lining up behind it, the open fingers keep off it as well, with room
            # for its droop (seen: a fingertip swept into it at 200 N, a protective stop, field seed 107); taking
            # it, they close round it.
            self._obstacles = [(r + self.config.released_margin, h, T_released), *platform][:8]
            self._obstacles_vs_fingers = True
            turn = self._checked(push[:take], start=T_end, held=None, allow_joint_moves=True, q_start=q_end)
            turn, q_behind = self._followed(turn, T_end, q_end, None)
            self._obstacles, self._obstacles_vs_fingers = [released, *platform][:8], False
            T_behind = next((s.target for s in reversed(turn) if s.action == "move"), T_end)
            taking = self._checked(push[take:split], start=T_behind, held=None, allow_joint_moves=True,
                                   q_start=q_behind)  # fmt: skip
            taking, q_taken = self._followed(taking, T_behind, q_behind, None)
            first = [*turn, *taking]
        finally:
            self._obstacles, self._obstacles_vs_fingers = platform, False
        T_taken = next((s.target for s in reversed(first) if s.action == "move"), T_end)
        rest = self._checked(push[split:], start=T_taken, held=None, allow_joint_moves=True, q_start=q_taken)
        rest, _ = self._followed(rest, T_taken, q_taken, None)
        return [*first, *rest]

    def _approach_and_reaim(
        self, outcome: CartridgeOutcome, hole: BaseHole, in_hand: InHand, T_lift: Matrix4, steps: list[Step]
    ) -> tuple[list[Step], InHand]:
        """Go to the hole's standoff (the fill's first step), look at the cartridge in the hand again there and,
        when a trusted reading puts its front end more than `reaim_tolerance` from where it was believed to be
        (the transfer can turn it in the grip: 4-8 deg seen in the cell), plan the fill again from here with
        it. Returns the steps still to run and the in-hand pose they assume; raises _Blocked when the re-aimed
        fill cannot be planned (the caller backs out and retries)."""
        self._execute(steps[:1])
        width = float(self.gripper.state().width)
        if width < self.config.min_grasp_width:  # (seen at lab scale: a 7 mm cartridge slid out of the pads)
            raise _Dropped(f"the cartridge left the hand on the way to the hole (fingers at {width * 1000:.1f} mm)")
        rest = steps[1:]
        if not self.config.measure_in_hand:
            return rest, in_hand
        measured, info = self._trusted_measure(in_hand)
        if not info.get("measured"):
            return rest, in_hand
        turned = self._too_far_off(info)
        if turned:  # (seen: 28 deg after a detour round the base; inserted as believed, it struck the face)
            outcome.in_hand = {**info, "at": "standoff"}
            raise _TurnedInGrip(f"{turned} after the transfer")

        flange = np.eye(4)  # the front ends in the flange frame
        moved = float(np.linalg.norm(held_ends(flange, measured)[0] - held_ends(flange, in_hand)[0]))
        outcome.in_hand = {**(outcome.in_hand or {}), "front_moved_in_transfer_mm": round(moved * 1000.0, 2)}
        if moved <= self.config.reaim_tolerance:
            return rest, in_hand
        if moved > self.config.max_transfer_slide:
            outcome.in_hand["note"] = "standoff reading not used: its front end too far from P3's"
            return rest, in_hand
        outcome.in_hand = {**info, "reaimed_at": "standoff", "front_moved_in_transfer_mm": round(moved * 1000.0, 2)}
        self._held = measured
        try:
            # From the standoff itself: a joint path "to" it swung a held field cartridge into the platform
            # (seed 126, a protective stop that ended the run); the re-aimed standoff is a few mm away.
            return self._plan_fill(hole, measured, T_lift, joint_way_in=False), measured
        except (SafetyViolation, InfeasiblePlan) as exc:
            raise _Blocked(f"re-aiming at the standoff: {exc}") from None

    def _other_hole(
        self,
        in_hand: InHand,
        T_lift: Matrix4,
        others: Sequence[tuple[int, BaseHole]],
        near: np.ndarray,
        allow_detour: bool = True,
    ) -> tuple[int, BaseHole, list[Step]] | None:
        """The nearest other free hole the held cartridge fits and a safe fill can be planned for."""
        fitting = [(i, h) for i, h in others if fits(in_hand.diameter, h, self.params)]
        for i, h in sorted(fitting, key=lambda ih: float(np.linalg.norm(ih[1].point - near))):
            try:
                return i, h, self._plan_fill(h, in_hand, T_lift, allow_detour)
            except (SafetyViolation, InfeasiblePlan):
                continue
        return None

    def _from_another_p3(
        self, in_hand: InHand, T_lift: Matrix4, holes: Sequence[tuple[int, BaseHole]]
    ) -> tuple[list[Step], tuple[int, BaseHole, list[Step]]] | None:
        """Where no fill can be planned from this P3: the checked move to the other P3 (`clearance_on_arc`
        toggled: round the base at the middle azimuth instead of over the chord's midpoint, or back) and the
        first of the holes the held cartridge fits, in turn, with a fill planned from there; None when none is.
        (Seen: P3 chosen over the chord for its insertion, the push from the hole refused for every roll, field
        seed 107, three cartridges put back.)"""
        here, q_here = self.robot.tool_pose(), self._joints()
        params = replace(self.params, clearance_on_arc=not self.params.clearance_on_arc)
        hint = [self._roll_hint] if self._roll_hint is not None else []
        rolls = [*hint, *(r for r in self.params.rolls_deg if r not in hint)] or [0.0]
        for index, hole in holes:
            if not fits(in_hand.diameter, hole, self.params):
                continue
            for roll_deg in rolls:  # the first roll whose P3 the arm can go to with the cartridge
                _, planned = self._timed(
                    lambda h=hole, r=float(np.deg2rad(roll_deg)): transfer_and_fill_steps(
                        h, in_hand, T_lift, self.geometry, params, self.cell.limits, insert_roll=r
                    )
                )
                if float(np.linalg.norm(planned[0].target[:3, 3] - here[:3, 3])) < 0.02:
                    break  # the same P3 as this one
                try:
                    move = self._checked([planned[0]])
                    if any("_via" in m.name for m in move):
                        continue
                    move, q_p3 = self._followed(move, here, q_here, self._held)
                except SafetyViolation:
                    continue
                try:
                    fill = self._plan_fill(hole, in_hand, T_lift, allow_detour=False, start=(move[-1].target, q_p3))
                except (SafetyViolation, InfeasiblePlan):
                    break  # every roll is tried from there: the next hole
                return move, (index, hole, fill)
        return None

    def _plan_fill(
        self,
        hole: BaseHole,
        in_hand: InHand,
        T_lift: Matrix4,
        allow_detour: bool = True,
        joint_way_in: bool = True,
        start: tuple[Matrix4, NDArray[np.float64] | None] | None = None,
    ) -> list[Step]:
        """The checked fill steps from P3: the paper's 0.2 m standoff, or a shorter one where the arm cannot reach
        that far out in front of the hole; the first roll about the hole axis whose insertion passes the checks
        and can be followed by the arm, then the first roll whose push to depth can, from where the insertion
        ends. `joint_way_in` False: no joint path to the standoff (planning from the standoff itself). `start`:
        (flange pose, arm configuration) to plan from instead of where the arm is."""
        error: SafetyViolation | None = None
        limits = self.cell.limits
        standoffs = [self.params.standoff, *(s for s in self.params.standoff_fallbacks if s < self.params.standoff)]
        hint = [self._roll_hint] if self._roll_hint is not None else []
        rolls = [float(np.deg2rad(r)) for r in [*hint, *(r for r in self.params.rolls_deg if r not in hint)]] or [0.0]
        T_now, q_now = start if start is not None else (self.robot.tool_pose(), self._joints())
        push_failures = 0
        fallback: list[Step] | None = None
        for standoff in standoffs:
            if push_failures >= 2:
                break
            params = replace(self.params, standoff=standoff)
            for roll in rolls:
                chosen, planned = self._timed(
                    lambda r=roll, p=params: transfer_and_fill_steps(
                        hole, in_hand, T_lift, self.geometry, p, limits, insert_roll=r
                    )
                )
                n_insert = next(i for i, s in enumerate(planned) if s.name == "back_off") + 1
                insertion, q_end, exc = self._insertion_from(planned[1:n_insert], T_now, q_now, joint_way_in)
                error = error or exc
                if not insertion:
                    continue
                T_end = insertion[-1].target
                best: tuple[float, list[Step]] | None = None
                released = released_cartridge(hole, chosen, self.geometry, params)
                for push_roll in [float(np.deg2rad(r)) for r in self.params.push_rolls_deg] or [0.0]:
                    push = self._timed(
                        lambda r=push_roll, p=params, c=chosen: push_steps(hole, c, self.geometry, p, limits, roll=r)
                    )
                    try:
                        checked = self._checked_push(push, T_end, q_end, released)
                    except SafetyViolation as exc:
                        error = error or exc
                        continue
                    # The roll whose turn moves the joints least: a long joint move swings the open hand wide,
                    # near the part of the cartridge that sticks out of the hole.
                    cost = self._joint_travel(checked, q_end)
                    if best is None or cost < best[0]:
                        best = (cost, checked)
                    if cost == 0.0:
                        break
                if best is not None:
                    plan = [*insertion, *best[1]]
                    if not any("_via" in s.name for s in insertion):
                        return plan
                    # A detour round the base swings the cartridge sticking out of the hand past the arm (seen:
                    # into it): keep looking for a way in without one, this plan as the last resort.
                    fallback = fallback or plan
                    break
                push_failures += 1
                if push_failures >= 2:  # the push hardly depends on the insertion's roll: do not try them all
                    break
        if fallback is not None:
            if allow_detour and self.config.detour_with_cartridge:
                return fallback
            raise SafetyViolation("this hole is reached only through a detour round the base with the cartridge held")
        raise error or SafetyViolation("no roll about the hole axis configured (CycleParams.rolls_deg is empty)")

    def _insertion_from(
        self,
        insertion: Sequence[Step],
        T_start: Matrix4,
        q_start: NDArray[np.float64] | None,
        joint_way_in: bool = True,
    ) -> tuple[list[Step], NDArray[np.float64] | None, SafetyViolation | None]:
        """The insertion (standoff to back-off) checked and followed from `T_start`, the arm at `q_start`; where it
        needs a detour round the base or cannot be made, with a joint path to the standoff instead
        (`_joint_way_in`, unless `joint_way_in` is False). Returns the steps (empty when none passes), the arm's
        configuration at their end and the first refusal."""
        error = None
        try:
            steps = self._checked(insertion, start=T_start)
            steps, q_end = self._followed(steps, T_start, q_start, self._held)
        except SafetyViolation as exc:
            steps, q_end, error = [], q_start, exc
        if joint_way_in and (not steps or any("_via" in s.name for s in steps)):
            direct = self._joint_way_in(insertion, T_start, q_start)
            if direct is not None:
                steps, q_end = direct
        return steps, q_end, error

    def _joint_way_in(
        self, insertion: Sequence[Step], T_start: Matrix4, q_start: NDArray[np.float64] | None
    ) -> tuple[list[Step], NDArray[np.float64] | None] | None:
        """The insertion with its first move (P3 to the standoff) as a checked joint path (`_joint_paths`: with a
        cartridge held, the base turned first) where the straight move has to go round the base or cannot be
        made at all: the detour's via moves turned the cartridge in the grip (16-28 deg, session 4's field
        campaign). The rest is checked from the standoff. None when no joint path from which the rest can be
        followed passes the checks."""
        if q_start is None or joint_solver(self.robot) is None or not insertion or not insertion[0].transit:
            return None  # (without kinematics the joint move would be left to a run-time detour)
        first = replace(insertion[0], joint_move=True, joint_target=None)
        try:
            rest = self._checked(insertion[1:], start=first.target)
            return self._followed([first, *rest], T_start, q_start, self._held)
        except SafetyViolation:
            return None

    # ------------------------------------------------------------------ can the arm follow it?

    def _joints(self) -> NDArray[np.float64] | None:
        try:
            return np.asarray(self.robot.joint_positions(), dtype=float)
        except Exception:  # a robot that cannot report its joints: the kinematic follow check is skipped
            return None

    def _followed(
        self, steps: Sequence[Step], T_start: Matrix4, q_start: NDArray[np.float64] | None, held: InHand | None
    ) -> tuple[list[Step], NDArray[np.float64] | None]:
        """Check that the arm can follow the straight moves on one IK branch from `q_start` (a straight move that
        crosses a singularity is refused by the robot as it starts, which mid-fill would strand the cartridge),
        for a robot that offers `inverse_kinematics(T, seed)`; a transit that cannot be followed is turned into a
        joint move to the first arm configuration (`ik_branches`) whose joint path passes the pose checks and from
        which the rest can be followed. Returns the steps and the configuration at their end; raises
        SafetyViolation naming the step otherwise. Without IK the steps are returned unchanged."""
        ik = getattr(self.robot, "inverse_kinematics", None)
        if ik is None or q_start is None:
            return list(steps), q_start
        t0 = time.perf_counter()
        self._planned_width = None
        try:
            return self._follow_from(list(steps), np.asarray(T_start, dtype=float), q_start, held, depth=2)
        finally:
            self._planned_width = None
            self._compute += time.perf_counter() - t0

    def _follow_from(
        self, steps: list[Step], T_prev: Matrix4, q: NDArray[np.float64], held: InHand | None, depth: int
    ) -> tuple[list[Step], NDArray[np.float64]]:
        out: list[Step] = []
        for i, step in enumerate(steps):
            if step.action != "move":
                if step.action == "close":
                    self._planned_width = step.width
                elif step.action == "open":
                    self._planned_width = self.gripper.max_width if step.width is None else step.width
                out.append(step)
                continue
            if step.joint_target is not None:  # planned from elsewhere: it must be clear from here
                q_next = np.asarray(step.joint_target, dtype=float)
                if not self._within_limits(q_next):
                    raise SafetyViolation(f"step '{step.name}': no arm configuration clear of the limits reaches it")
                if not self._joint_move_ok(step, q, q_next, held):
                    raise SafetyViolation(f"step '{step.name}': the joint move there would strike the cell")
                out.append(replace(step, joint_move=True))
                q, T_prev = q_next, step.target
                continue
            if step.joint_move:
                # Fix the joint path now, and only one from whose end everything after it can be followed (seen:
                # a joint move to the standoff chosen at run time, then an insertion that drove the wrist into
                # the face, never checked from there).
                error: SafetyViolation | None = None
                width_here = self._planned_width
                for way in self._joint_paths(step, q, held):
                    try:
                        rest, q_end = self._follow_from(steps[i + 1 :], step.target, way[-1], held, depth)
                    except SafetyViolation as exc:
                        self._planned_width = width_here  # as it is here, whatever the failed way's rest set
                        error = error or exc
                        continue
                    moves = [
                        replace(step, name=f"{step.name}_base", T_base_tool=self.robot.forward_kinematics(qk),  # type: ignore[attr-defined]
                                joint_target=qk)
                        for qk in way[:-1]
                    ]  # fmt: skip
                    return [*out, *moves, replace(step, joint_target=way[-1]), *rest], q_end
                if error is not None:
                    raise error
                if held is not None:  # (seen: none at run time either, and the run stopped with it in the hand)
                    raise SafetyViolation(
                        f"step '{step.name}': no joint path there keeps the arm and the cartridge clear"
                    )
                # No joint path with the hand empty: the executor's detour round the base finds a way and checks
                # the rest from there.
                return [*out, *steps[i:]], q
            q_next = self._follow_line(T_prev, step.target, q, held=held, held_vs_cell=not step.held_may_touch)
            problem = self._problem_at(step, q_next, held)
            if step.transit and depth > 0:
                # A transit may arrive on any arm configuration: the straight move's own first, then the other
                # IK branches, each kept only if everything after it can be followed from there (a pick low at
                # the platform's far edge strikes it elbow-down but not elbow-up).
                width_here = self._planned_width
                first_error: SafetyViolation | None = SafetyViolation(problem) if problem else None
                if q_next is not None and problem is None:
                    try:
                        rest, q_end = self._follow_from(steps[i + 1 :], step.target, q_next, held, depth)
                        return [*out, step, *rest], q_end
                    except SafetyViolation as exc:
                        first_error = exc
                for q_branch in self._branches(step.target, q):
                    self._planned_width = width_here
                    if q_next is not None and float(np.abs(q_branch - q_next).max()) < 1e-3:
                        continue
                    if self._problem_at(step, q_branch, held) or not self._joint_move_ok(step, q, q_branch, held):
                        continue
                    try:
                        rest, q_end = self._follow_from(steps[i + 1 :], step.target, q_branch, held, depth - 1)
                    except SafetyViolation:
                        continue
                    return [*out, replace(step, joint_move=True, joint_target=q_branch), *rest], q_end
                self._planned_width = width_here
                assert first_error is not None
                raise first_error
            if problem:
                raise SafetyViolation(problem)
            out.append(step)
            assert q_next is not None
            q, T_prev = q_next, step.target
        return out, q

    def _problem_at(self, step: Step, q: NDArray[np.float64] | None, held: InHand | None) -> str | None:
        """Why the arm cannot end a step at configuration `q` (None when it can)."""
        if q is None:
            return (
                f"step '{step.name}': the arm cannot follow the straight move on one branch (it crosses a "
                f"singularity or leaves the reach) to {np.round(step.target[:3, 3], 3).tolist()}"
            )
        if not self._clear(q):
            return f"step '{step.name}': the arm would strike the cell at the target"
        if held is not None and not self._clear(q, held, not step.held_may_touch):
            return f"step '{step.name}': the held cartridge would strike the arm or the cell"
        if not self._within_limits(q):
            return f"step '{step.name}': a joint ends too near its limit"
        return None

    def _estimated_seconds(self, steps: Sequence[Step], T_start: Matrix4, q_start: NDArray[np.float64] | None) -> float:
        """Robot seconds of the moves among checked steps, at the rates `_execute` runs them with the hand as it
        is now: trapezoids on the leading joint of a joint move (each joint within its own speed cap) and on the
        paced length of a straight one (`limit_rotation_rate`)."""
        caps = np.asarray(getattr(self.robot, "max_joint_speed", self.cell.limits.max_joint_speed), dtype=float)
        joint_speed, joint_accel = self._joint_rates()
        seconds, T_prev, q = 0.0, np.asarray(T_start, dtype=float), q_start
        for step in steps:
            if step.action != "move":
                continue
            if step.joint_target is not None and q is not None:
                dq = np.abs(np.asarray(step.joint_target, dtype=float) - q)
                lead = float(dq.max())
                speed = min(joint_speed, float((caps * lead / np.maximum(dq, 1e-12)).min()))
                seconds += trapezoid_duration(lead, speed, joint_accel)
                q = np.asarray(step.joint_target, dtype=float)
            else:
                travel = float(np.linalg.norm(step.target[:3, 3] - T_prev[:3, 3]))
                angle = rotation_angle_between(T_prev[:3, :3], step.target[:3, :3])
                speed, accel = self._linear_rates(step)
                seconds += trapezoid_duration(max(travel, self._rotation_radius * angle), speed, accel)
                q = None  # (a straight move's end configuration is not tracked here)
            T_prev = step.target
        return seconds

    @staticmethod
    def _joint_travel(steps: Sequence[Step], q: NDArray[np.float64] | None) -> float:
        """The largest joint travel (rad) of the joint moves among the steps; 0 when all are straight moves."""
        travel = 0.0
        for step in steps:
            if step.joint_target is not None and q is not None:
                travel = max(travel, float(np.abs(np.asarray(step.joint_target) - q).max()))
                q = np.asarray(step.joint_target)
        return travel

    def _follow_line(
        self,
        T_a: Matrix4,
        T_b: Matrix4,
        q: NDArray[np.float64],
        resolution: float = 0.005,
        max_jump: float = 0.3,
        held: InHand | None = None,
        held_vs_cell: bool = True,
    ) -> NDArray[np.float64] | None:
        """The arm configuration at the end of a straight move followed from `q`, or None when IK fails or jumps
        more than `max_jump` rad between samples `resolution` apart (a branch change), or the arm (and with `held`
        the held cartridge) would strike the cell at a sample on the way (every fourth one, 2 cm apart): checked
        at its end only, an empty hand's detour to the rear end swept the housing through the cartridge just let
        go of in the hole (164 N, a protective stop, field seed 107)."""
        from graspfill.control.safety import interpolate_poses

        length = float(np.linalg.norm(np.asarray(T_b)[:3, 3] - np.asarray(T_a)[:3, 3]))
        angle = rotation_angle_between(np.asarray(T_a)[:3, :3], np.asarray(T_b)[:3, :3])
        n = max(2, int(np.ceil(length / resolution)), int(np.ceil(angle / np.deg2rad(2.0))))
        for k, T in enumerate(interpolate_poses(np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float), n)[1:]):
            q_next = self.robot.inverse_kinematics(T, q)  # type: ignore[attr-defined]
            if q_next is None or float(np.abs(np.asarray(q_next) - q).max()) > max_jump:
                return None
            q = np.asarray(q_next, dtype=float)
            if k % 4 == 3 and not self._clear(q, held, held_vs_cell):
                return None
        return q

    def _branches(self, T: Matrix4, q: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        branches = getattr(self.robot, "ik_branches", None)
        if branches is None:
            return []
        return [np.asarray(b, dtype=float) for b in branches(T, q) if self._within_limits(np.asarray(b))]

    def _within_limits(self, q: NDArray[np.float64], margin: float = 0.15) -> bool:
        """Clear of the joint limits by `margin` rad where the robot publishes them (`arm.joint_range`): the robot
        stops when a joint comes within a fraction of a degree of its limit."""
        limits = getattr(getattr(self.robot, "arm", None), "joint_range", None)
        if limits is None:
            return True
        lo, hi = np.asarray(limits, dtype=float)[:, 0], np.asarray(limits, dtype=float)[:, 1]
        return bool(np.all(q > lo + margin) and np.all(q < hi - margin))

    def _clear(self, q: NDArray[np.float64], held: InHand | None = None, held_vs_cell: bool = True) -> bool:
        """The arm at `q`, the fingers as wide as planned there, clear of the static cell, where the robot can tell
        (the simulated one can); with `held`, the cartridge as the controller believes it sits in the hand clear
        of the arm and (unless `held_vs_cell` is False) of the cell too. A robot whose check takes no
        `held_cylinder` checks the arm alone."""
        check = getattr(self.robot, "collision_free", None)
        if check is None:
            return True
        kw: dict[str, Any] = {}
        if self._planned_width is not None:
            kw["gripper_width"] = self._planned_width
        if held is not None:
            kw.update(held_cylinder=held_cylinder(held, self.config.held_margin), held_vs_cell=held_vs_cell)
        if self._obstacles:
            kw["obstacles"] = self._obstacles
            # Carrying one, the fingers have no business with the other cartridges either (seen: a fingertip
            # swept into a neighbour on the platform at 212 N on the way to P3, field seed 118). Setting it
            # down where it was picked they go, closed on it, where they went open to pick it (seen: put-backs
            # refused at the pick over a neighbour, field seeds 114, 122).
            if self._obstacles_vs_fingers or (held is not None and held_vs_cell):
                kw["obstacles_vs_fingers"] = True
        kw["upper_arm_keep_out"] = self._platform_slab()
        if held is not None and held_vs_cell:
            # Carrying one away, the hand stays above where unseen cartridges may lie (seen: a fingertip swept
            # into one on the way to P3 at 212 N, field seed 118); setting it down it goes in on purpose.
            kw["hand_keep_out"] = True
        try:
            return bool(check(q, **kw))
        except TypeError:  # a robot that checks the arm against the cell only
            return bool(check(q, **{k: v for k, v in kw.items() if k == "gripper_width"}))

    def _joint_move_ok(
        self, step: Step, q_from: NDArray[np.float64], q_to: NDArray[np.float64], held: InHand | None
    ) -> bool:
        """A joint move's flange poses pass the pose checks and the arm stays clear of the cell along it."""
        if not hasattr(self.robot, "forward_kinematics"):
            return False
        n = max(10, int(np.ceil(float(np.abs(q_to - q_from).max()) / 0.05)))
        try:
            poses = joint_path_poses(self.robot, q_from, q_to, n)
            check_poses(step, poses, self.cell, self.geometry, self.face, held, held_base_radius(self.robot))
        except SafetyViolation:
            return False
        # A sample every 0.02 rad of the largest joint travel: at 0.05 rad (the wrist swinging 2-3 cm between
        # samples) a 2 rad sweep from the face to the platform passed the check between two clips of the wrist
        # camera's housing on the platform (u = 0.44-0.45 and 0.61 of the way; 402 N, field seed 116).
        step_rad = 0.02
        samples = max(12, int(np.ceil(float(np.abs(q_to - q_from).max()) / step_rad)) + 1)
        return all(self._clear(q_from + (q_to - q_from) * u, held) for u in np.linspace(0.0, 1.0, samples))

    def _redetect(self, hole: BaseHole) -> BaseHole:
        """Look at the face again and take the detection nearest the old estimate, if close enough (the old
        estimate when P1 cannot be reached safely from here)."""
        try:
            self._route_to("face_view_P1", self.P1)
            fresh = self.holes_from_frame(self.camera.capture())
        except (SafetyViolation, InputError):
            return hole
        if not fresh:
            return hole
        nearest = min(fresh, key=lambda h: float(np.linalg.norm(h.point - hole.point)))
        if float(np.linalg.norm(nearest.point - hole.point)) <= self.config.hole_match_distance:
            return nearest
        return hole
