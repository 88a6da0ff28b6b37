"""A state trace of a run on a UR: joint positions, TCP pose, safety and robot mode, speed fraction and the
gripper's state, sampled at a fixed rate by a background thread, one JSON object a line.

It reads the arm through its own RTDE receive interface (a UR controller serves several RTDE clients), so the
trace goes on while the controller's own connection waits on a move, and keeps going after a stop: a failed read
is a line with its error, not the end of the trace.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

from graspfill.hardware import ur_state
from graspfill.interfaces import Gripper

log = logging.getLogger(__name__)


class StateTrace:
    """Sample `receive` (an ur_rtde `RTDEReceiveInterface`) and `gripper` at `hz` into `path` between `start()`
    and `stop()` (or as a context manager)."""

    def __init__(self, receive: Any, gripper: Gripper | None, path: Path, hz: float = 10.0) -> None:
        self.receive, self.gripper, self.path, self.period = receive, gripper, Path(path), 1.0 / hz
        self.samples = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0

    def __enter__(self) -> StateTrace:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="state-trace", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _run(self) -> None:
        with self.path.open("w", encoding="utf-8") as f:
            next_at = time.monotonic()
            while not self._stop.is_set():
                f.write(json.dumps(self.sample()) + "\n")
                f.flush()
                next_at += self.period
                self._stop.wait(max(0.0, next_at - time.monotonic()))

    def sample(self) -> dict[str, Any]:
        """One line of the trace: `t` seconds since the start, then what could be read."""
        line: dict[str, Any] = {"t": round(time.monotonic() - self._t0, 4)}
        try:
            r = self.receive
            line.update(
                controller_t=float(r.getTimestamp()),
                q=[round(float(x), 6) for x in r.getActualQ()],
                tcp=[round(float(x), 6) for x in r.getActualTCPPose()],
                safety_mode=ur_state.SAFETY_MODES.get(int(r.getSafetyMode()), int(r.getSafetyMode())),
                robot_mode=ur_state.ROBOT_MODES.get(int(r.getRobotMode()), int(r.getRobotMode())),
                speed_fraction=round(ur_state.speed_fraction(r), 4),
            )
        except Exception as exc:  # a dropped connection or a stopped controller: say so and keep sampling
            line["arm_error"] = str(exc)
            self.errors += 1
        if self.gripper is not None:
            try:
                state = self.gripper.state()
                line["gripper"] = {
                    "width": round(state.width, 5),
                    "object": state.object_detected,
                    "moving": state.moving,
                }
            except Exception as exc:
                line["gripper_error"] = str(exc)
                self.errors += 1
        self.samples += 1
        return line

    def summary(self) -> dict[str, Any]:
        return {"file": self.path.name, "hz": 1.0 / self.period, "samples": self.samples, "errors": self.errors}
