"""What a run records: each cycle's outcome with its failure kind, the run's report, the dry run's plan."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any

from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.operator import MotionGate
from graspfill.control.types import CyclePlan, Step
from graspfill.frames import Matrix4
from graspfill.interfaces import RGBDFrame


class FailureKind(StrEnum):
    """Why a cycle did not charge its hole. The value is what run.json and the campaign summary record."""

    PLATFORM_EMPTY = "platform_empty"
    """From P2 nothing pickable for a free hole: no grasp detected, none fitting a free hole, or no room for the
    fingers beside any."""
    NO_PICK = "no_pick"
    """No view of the platform gave a pick that passed the checks (views refused, blinded, ends not seen)."""
    GRASP_FAILED = "grasp_failed"
    """Every grasp attempt closed on the wrong width or slipped in the lift; the cartridge was put back."""
    FILL_REFUSED = "fill_refused"
    """No fill of any fitting hole could be planned and followed; the cartridge was put back before moving."""
    DROPPED = "dropped"
    """The cartridge left the hand on the way to the hole."""
    TURNED_IN_GRIP = "turned_in_grip"
    """A trusted reading at the hole found the cartridge too far off in the hand to insert; put back."""
    INSERTION_BLOCKED = "insertion_blocked"
    """Every insertion attempt stopped short of its target; put back."""
    LOST_AT_HOLE = "lost_at_hole"
    """After the release nothing was between the fingers where the rear end should be."""
    MOVE_REFUSED = "move_refused"
    """A safety check refused a move found at run time (a recovery, the way home); nothing moved."""
    UNREACHABLE = "unreachable"
    """The robot refused a move before starting it and no other way was found."""
    BLOCKED = "blocked"
    """A way found at run time could not be followed from where the arm arrived."""
    PROTECTIVE_STOP = "protective_stop"
    """The robot stopped itself (contact force, limits)."""
    HARDWARE_FAULT = "hardware_fault"
    """A driver or device reported an error."""
    INTERNAL_ERROR = "internal_error"
    """A bug: recorded, the run ends with the cell still."""
    OPERATOR_STOP = "operator_stop"
    """The operator stopped the run (the console's Stop, a motion refused with --step): a held cartridge is put
    back where it was picked where it can be, and the arm goes home."""
    OPERATOR_HALT = "operator_halt"
    """The operator refused a motion at the hole, or while the run was stopping: the arm is left where it is."""
    REFUSED_UP_FRONT = "refused_up_front"
    """A hole the reach survey found no fill of that can be planned and followed from the platform: never tried,
    its reason in the survey (a hole's entry in `RunReport.uncharged`, not a cycle's failure)."""
    NOT_ATTEMPTED = "not_attempted"
    """A hole no cycle tried before the run ended for another reason than an empty platform (a hole left when the
    platform is empty is `platform_empty`); why the run ended is in its reason (a hole's entry in
    `RunReport.uncharged`, not a cycle's failure)."""


class Stopping(StrEnum):
    """What a failure of a kind ends."""

    CYCLE = "cycle"
    """Only this cycle: the next one starts (the run's limit on failed cycles in a row still applies)."""
    RUN = "run"
    """The run, after going home."""
    RUN_IN_PLACE = "run_in_place"
    """The run at once, the arm left where it is (a person must look at it)."""


STOPPING: dict[FailureKind, Stopping] = {
    FailureKind.PLATFORM_EMPTY: Stopping.RUN,
    FailureKind.NO_PICK: Stopping.CYCLE,
    FailureKind.GRASP_FAILED: Stopping.CYCLE,
    FailureKind.FILL_REFUSED: Stopping.CYCLE,
    FailureKind.DROPPED: Stopping.CYCLE,
    FailureKind.TURNED_IN_GRIP: Stopping.CYCLE,
    FailureKind.INSERTION_BLOCKED: Stopping.CYCLE,
    FailureKind.LOST_AT_HOLE: Stopping.CYCLE,
    # Refused before moving: nothing happened to the cell. With the hand empty the next cycle starts from a
    # fresh look (`stops_with_cartridge` below makes it end the run when the cartridge is still held).
    FailureKind.MOVE_REFUSED: Stopping.CYCLE,
    FailureKind.UNREACHABLE: Stopping.CYCLE,
    FailureKind.BLOCKED: Stopping.RUN,
    FailureKind.PROTECTIVE_STOP: Stopping.RUN_IN_PLACE,
    FailureKind.HARDWARE_FAULT: Stopping.RUN,
    FailureKind.INTERNAL_ERROR: Stopping.RUN,
    FailureKind.OPERATOR_STOP: Stopping.RUN,
    FailureKind.OPERATOR_HALT: Stopping.RUN_IN_PLACE,
    # A hole's, never a cycle's: nothing ran for them.
    FailureKind.REFUSED_UP_FRONT: Stopping.CYCLE,
    FailureKind.NOT_ATTEMPTED: Stopping.CYCLE,
}
"""The stopping rule, decided once per kind (docs/control.md, "Failures and the stopping rule")."""


def stopping_for(kind: FailureKind, holding: bool) -> Stopping:
    """What a failure of `kind` ends; a failure that leaves a cartridge in the hand always ends the run."""
    rule = STOPPING[kind]
    if holding and rule is Stopping.CYCLE:
        return Stopping.RUN
    return rule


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
    on_holes: Callable[[list[BaseHole]], None] | None = None
    """Called once with the holes the face survey found, in the order outcomes' `hole_index` counts."""
    gate: MotionGate | None = None
    """Asked before each motion starts (pause, resume, stop, `--step`; `control.operator`)."""
    on_event: Callable[[str, dict[str, Any]], None] | None = None
    """Called with (kind, data) as the run goes, for logs and displays; the kinds and their data are `EVENTS`."""
    on_survey: Callable[[Any], None] | None = None
    """Called with the run's reach survey (`control.reach.ReachSurvey`) when it is made, before the first pick."""

    def emit(self, kind: str, **data: Any) -> None:
        if self.on_event is not None:
            self.on_event(kind, data)

    @contextmanager
    def phase(self, name: str, cycle: int | None = None) -> Iterator[None]:
        """Emit phase_started, then phase_ended (with the error that ended it, if one did)."""
        self.emit("phase_started", phase=name, cycle=cycle)
        try:
            yield
        except BaseException as exc:
            self.emit("phase_ended", phase=name, cycle=cycle, error=f"{type(exc).__name__}: {exc}")
            raise
        self.emit("phase_ended", phase=name, cycle=cycle, error=None)


EVENTS: dict[str, str] = {
    "phase_started": "phase (face, reach, survey, pick, transfer, fill, put_back, home), cycle (None outside a cycle)",
    "phase_ended": "phase, cycle, error (None when the phase ran to its end)",
    "holes_placed": "holes: the BaseHoles seen from P1, in the order cycles refer to them by hole_index",
    "grasps_placed": "grasps: the BaseGrasps of one platform view, best first",
    "pick_chosen": "cycle, hole_index, hole (BaseHole), grasp (BaseGrasp)",
    "motion_planned": "steps: the checked Steps about to run",
    "motion_started": "step: the Step starting (a run of straight moves starts with its first)",
    "motion_ended": "step: the Step that ended (the last of a run of straight moves), width (last gripper width)",
}
"""What `Hooks.on_event` is told: each kind with its data's keys."""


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
    failure: FailureKind | None = None
    """Why the cycle did not complete, as a kind; None when it did."""
    reason: str | None = None
    """The failure's detail, for a person."""
    cycle_robot_s: float = 0.0
    compute_s: float = 0.0
    overlapped_s: float = 0.0
    """Of `compute_s`, what ran while the arm moved (none yet: planning and perception wait for the arm)."""
    width_reached: float | None = None
    expected_diameter: float | None = None
    grasp: dict[str, Any] | None = None
    hole: dict[str, Any] | None = None
    in_hand: dict[str, Any] | None = None
    scores: dict[str, Any] = field(default_factory=dict)
    recoveries: list[str] = field(default_factory=list)
    """The recoveries this cycle needed and that worked, in order (e.g. "rear end taken further in")."""

    @property
    def standing_s(self) -> float:
        """Compute the arm stood still for: what a real cell adds to the robot's time for this cycle."""
        return max(0.0, self.compute_s - self.overlapped_s)

    def fail(self, kind: FailureKind, detail: str) -> None:
        self.failure, self.reason = kind, detail

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["failure"] = None if self.failure is None else self.failure.value
        out["standing_s"] = self.standing_s
        return out


@dataclass(frozen=True)
class UnchargedHole:
    """A detected hole the run left uncharged, with the kind of what left it so and the detail."""

    hole_index: int
    kind: FailureKind
    reason: str
    attempted: bool
    """Whether a cycle tried it (a cartridge was matched to it)."""

    def to_dict(self) -> dict[str, Any]:
        return {"hole_index": self.hole_index, "kind": self.kind.value, "reason": self.reason,
                "attempted": self.attempted}  # fmt: skip


@dataclass
class RunReport:
    outcomes: list[CartridgeOutcome] = field(default_factory=list)
    holes: list[BaseHole] = field(default_factory=list)
    filled_holes: list[int] = field(default_factory=list)
    stopped: str | None = None
    """Why the run ended before every hole was charged (None when all were)."""
    stop_kind: FailureKind | None = None
    """The failure kind that ended the run, when one did."""
    protective_stop: bool = False
    robot_s: float = 0.0
    compute_s: float = 0.0
    survey: Any = None
    """The reach survey (`control.reach.ReachSurvey`), when the run made one."""
    refused: dict[int, str] = field(default_factory=dict)
    """The holes the survey refused, each with its reason: never tried."""

    @property
    def uncharged(self) -> list[UnchargedHole]:
        """Every detected hole the run did not charge: refused up front by the survey, tried and failed (the last
        cycle's kind for it), or never tried before the run ended (`not_attempted`, with why it ended)."""
        out = []
        charged = set(self.filled_holes)
        for i in range(len(self.holes)):
            if i in charged:
                continue
            if i in self.refused:
                out.append(UnchargedHole(i, FailureKind.REFUSED_UP_FRONT, self.refused[i], False))
                continue
            tried = [o for o in self.outcomes if o.hole_index == i and o.failure is not None]
            if tried:
                last = tried[-1]
                assert last.failure is not None
                out.append(UnchargedHole(i, last.failure, last.reason or last.failure.value, True))
                continue
            why = self.stopped or "the run ended"
            if self.stop_kind is FailureKind.PLATFORM_EMPTY:  # no cartridge left for it: the kit's count
                out.append(UnchargedHole(i, FailureKind.PLATFORM_EMPTY, f"never tried: {why}", False))
                continue
            kind = f" ({self.stop_kind.value})" if self.stop_kind is not None else ""
            out.append(UnchargedHole(i, FailureKind.NOT_ATTEMPTED, f"never tried: {why}{kind}", False))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "outcomes": [o.to_dict() for o in self.outcomes],
            "holes": [h.to_dict() for h in self.holes],
            "filled_holes": self.filled_holes,
            "stopped": self.stopped,
            "stop_kind": None if self.stop_kind is None else self.stop_kind.value,
            "protective_stop": self.protective_stop,
            "robot_s": self.robot_s,
            "compute_s": self.compute_s,
            "survey": None if self.survey is None else self.survey.to_dict(),
            "uncharged": [u.to_dict() for u in self.uncharged],
        }


@dataclass
class DryRun:
    """What would run: the viewing waypoints, the planned cycles, and every safety problem found."""

    view_steps: list[Step]
    cycles: list[CyclePlan]
    violations: list[str]
    holes: list[BaseHole] = field(default_factory=list)
    grasps: list[BaseGrasp] = field(default_factory=list)
    survey: Any = None
    """The reach survey (`control.reach.ReachSurvey`) of the holes and cartridges seen, when both frames were."""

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
            "survey": None if self.survey is None else self.survey.to_dict(),
        }

    def format(self) -> str:
        """A plain-text listing of every step, for a person to read, then the reach survey's table."""
        lines = ["views:"] + [format_step(s) for s in self.view_steps]
        for i, c in enumerate(self.cycles):
            lines.append(f"cycle {i}: hole {c.match.hole_index}, grasp q={c.match.grasp.quality:.2f}")
            lines += [format_step(s) for s in c.steps]
        lines += [f"VIOLATION: {v}" for v in self.violations] or ["safety: all steps pass"]
        if self.survey is not None:
            lines.append(self.survey.format())
        return "\n".join(lines)


def format_step(step: Step) -> str:
    """One line for a person: the step's name and its target (and speed), or the gripper's action."""
    if step.action == "move" and step.T_base_tool is not None:
        p = step.T_base_tool[:3, 3]
        return f"  {step.name:<18} move to ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m at {step.speed:.3f} m/s"
    width = f" to {step.width * 1000:.1f} mm" if step.width is not None else ""
    return f"  {step.name:<18} gripper {step.action}{width}"
