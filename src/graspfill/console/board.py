"""What the operator console shows, kept up to date from the run's hooks and gate: the face map with each hole's
state, the latest wrist-camera image with its detections, the phase, the cycle timer and the running totals.

The run's thread writes (through `Hooks` and `OperatorGate.observe`), the console's server reads `snapshot()`;
one lock keeps them apart. Only what the controller knows is shown (in the simulator too: no ground truth).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from graspfill.control.chain import BaseHole
from graspfill.control.operator import GateView
from graspfill.control.records import CartridgeOutcome, CycleEvent, FailureKind, RunReport, format_step
from graspfill.control.types import Step, StepName
from graspfill.interfaces import RGBDFrame

PHASES: dict[str, str] = {
    StepName.FACE_VIEW_P1: "survey the face",
    StepName.PLATFORM_VIEW_P2: "look at the platform",
    StepName.OPEN_FOR_PICK: "pick",
    StepName.ABOVE_PICK: "pick",
    StepName.NEAR_PICK: "pick",
    StepName.PICK: "pick",
    StepName.CLOSE_ON_CARTRIDGE: "pick",
    StepName.LIFT: "pick",
    StepName.CLEARANCE_P3: "transfer",
    StepName.IN_FRONT_OF_HOLE: "approach the hole",
    StepName.NEAR_HOLE: "approach the hole",
    StepName.INSERT: "insert",
    StepName.RELEASE: "insert",
    StepName.LET_GO: "insert",
    StepName.BACK_OUT: "back out",
    StepName.OPEN_TO_PUT_BACK: "put back",
    StepName.HOME: "go home",
}
"""The phase a motion belongs to, by its step's name; the fill's other steps (from the back-off on) are the push."""

HOLE_STATES = ("pending", "charging", "charged", "failed")


@dataclass
class HoleView:
    index: int
    x_mm: float
    """Across the face, to the right as seen from the robot."""
    y_mm: float
    """Up the face."""
    diameter_mm: float | None
    state: str = "pending"
    reason: str | None = None


def face_map(holes: list[BaseHole]) -> list[HoleView]:
    """The holes laid out on the face as seen from the robot (millimetres from their centroid)."""
    if not holes:
        return []
    points = np.array([h.point for h in holes], dtype=float)
    normal = np.mean([h.axis for h in holes], axis=0)
    normal /= np.linalg.norm(normal)
    right = np.cross(normal, [0.0, 0.0, 1.0])
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-6 else np.array([0.0, -1.0, 0.0])
    up = np.cross(right, normal)
    rel = points - points.mean(axis=0)
    return [
        HoleView(i, float(rel[i] @ right) * 1000.0, float(rel[i] @ up) * 1000.0,
                 None if h.diameter is None else float(h.diameter) * 1000.0)
        for i, h in enumerate(holes)
    ]  # fmt: skip


def phase_of(step: Step) -> str:
    return PHASES.get(step.via_of or step.name, "push")


class Board:
    """The console's picture of the run."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._holes: list[HoleView] = []
        self._phase = "starting"
        self._motion: dict[str, Any] | None = None
        self._robot_s: float | None = None
        self._cycle = 0
        self._cycle_t0: float | None = None
        self._in_hand = False
        self._outcomes: list[dict[str, Any]] = []
        self._image: bytes | None = None
        self._image_kind: str | None = None
        self._image_number = 0
        self._notes: deque[str] = deque(maxlen=12)
        self._finished: str | None = None
        self._wall0 = time.monotonic()

    def note(self, message: str) -> None:
        """A line of the run's progress."""
        with self._lock:
            self._notes.append(message)

    # --- the run's hooks (the run's thread) ---

    def on_holes(self, holes: list[BaseHole]) -> None:
        with self._lock:
            self._holes = face_map(holes)

    def on_detections(self, kind: str, frame: RGBDFrame, detections: list[Any]) -> None:
        import cv2

        from graspfill.drawing import drawn

        ok, jpeg = cv2.imencode(".jpg", drawn(kind, frame, detections), [cv2.IMWRITE_JPEG_QUALITY, 85])
        if ok:
            with self._lock:
                self._image, self._image_kind = jpeg.tobytes(), f"{kind}: {len(detections)} detected"
                self._image_number += 1

    def after_lift(self, event: CycleEvent) -> None:
        with self._lock:
            self._in_hand = True
            self._set_hole(event.hole_index, "charging")

    def on_outcome(self, outcome: CartridgeOutcome) -> None:
        stopped = outcome.failure in (FailureKind.OPERATOR_STOP, FailureKind.OPERATOR_HALT)
        with self._lock:
            self._in_hand = False
            if outcome.hole_index is not None and outcome.fill_done:
                self._set_hole(outcome.hole_index, "charged")
            elif outcome.hole_index is not None and outcome.grasp_ok and not stopped:  # not tried again
                self._set_hole(outcome.hole_index, "failed", outcome.reason)
            elif outcome.hole_index is not None:  # the cartridge failed, or the operator stopped: not the hole
                self._set_hole(outcome.hole_index, "pending", only_from="charging")
            self._outcomes.append(
                {"index": outcome.index, "hole": outcome.hole_index, "charged": outcome.fill_done,
                 "failure": None if outcome.failure is None else outcome.failure.value, "reason": outcome.reason}
            )  # fmt: skip
            self._cycle = outcome.index + 1
            self._cycle_t0 = self._robot_s

    def on_motion(self, step: Step, robot_s: float) -> None:
        """A motion is about to start (after its checks, let through by the gate)."""
        with self._lock:
            if self._cycle_t0 is None:
                self._cycle_t0 = robot_s
            self._robot_s = robot_s
            self._phase = phase_of(step)
            self._motion = _motion(step)
            if step.name in (StepName.RELEASE, StepName.OPEN_TO_PUT_BACK):
                self._in_hand = False

    def on_wait(self, robot_s: float) -> None:
        """The run waits in the gate (paused, or for a confirmation): the robot's clock as it stands."""
        with self._lock:
            self._robot_s = robot_s

    def finished(self, report: RunReport) -> None:
        with self._lock:
            self._finished = report.stopped or "every hole charged"
            self._phase = "finished"

    # --- the server's side ---

    def image(self) -> tuple[bytes | None, int]:
        with self._lock:
            return self._image, self._image_number

    def snapshot(self, gate: GateView | None) -> dict[str, Any]:
        """Everything the page shows, as JSON-able values."""
        with self._lock:
            states = [h.state for h in self._holes]
            waiting = None
            if gate is not None and gate.next_step is not None and gate.held:
                waiting = {**_motion(gate.next_step), "awaiting": gate.awaiting}
            return {
                "status": _status(gate, self._finished),
                "phase": self._phase,
                "stopping": bool(gate and gate.stopping),
                "step_mode": bool(gate and gate.step_mode),
                "finished": self._finished,
                "robot_s": self._robot_s,
                "wall_s": time.monotonic() - self._wall0,
                "cycle": self._cycle,
                "cycle_s": None if self._robot_s is None or self._cycle_t0 is None else self._robot_s - self._cycle_t0,
                "in_hand": self._in_hand,
                "holes": [asdict(h) for h in self._holes],
                "totals": {
                    "holes": len(states),
                    **{s: states.count(s) for s in HOLE_STATES},
                    "cycles": len(self._outcomes),
                },
                "motion": self._motion,
                "waiting": waiting,
                "image": {"number": self._image_number, "caption": self._image_kind},
                "outcomes": self._outcomes[-8:],
                "notes": list(self._notes),
            }

    def _set_hole(self, index: int, state: str, reason: str | None = None, only_from: str | None = None) -> None:
        if 0 <= index < len(self._holes) and (only_from is None or self._holes[index].state == only_from):
            self._holes[index].state, self._holes[index].reason = state, reason


def _motion(step: Step) -> dict[str, Any]:
    out: dict[str, Any] = {"name": step.name, "action": step.action, "text": format_step(step).strip()}
    if step.T_base_tool is not None:
        out["target_mm"] = [round(float(v) * 1000.0, 1) for v in step.target[:3, 3]]
    return out


def _status(gate: GateView | None, finished: str | None) -> str:
    if finished is not None:
        return "finished"
    if gate is None:
        return "running"
    if gate.stopping or gate.stop_requested:
        return "stopping"
    if gate.paused:
        return "paused"
    if gate.awaiting is not None:
        return "awaiting confirmation"
    return "running"
