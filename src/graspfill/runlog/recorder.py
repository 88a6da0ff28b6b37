"""What feeds a run log: the controller's hooks and events, the frames it captures, and the state of the arm and
the gripper sampled at a fixed rate. The same recorder serves the simulated cell, the HIL path and hardware; it
sees only the protocols of `graspfill.interfaces`.

- Frames: only those the controller captured (`Recorder.camera` wraps the camera): colour, depth, calibration,
  and the flange pose at the capture; their detections as annotations with the same stamp.
- State (`Recorder.sample`): joints, flange pose, gripper, safety mode; the caller decides when (every tick of
  simulated time in the cell, a thread on hardware: `Sampling`).
- Events: each phase, motion and pick as a line of `/events`, motion targets and placed holes and grasps as
  frames of `/tf`, each cycle's end with its failure kind.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill.control.records import CartridgeOutcome, Hooks, RunReport
from graspfill.frames import Intrinsics, Matrix4
from graspfill.interfaces import Camera, Gripper, RGBDFrame, Robot
from graspfill.runlog import convert
from graspfill.runlog.writer import RunLog

THUMBNAIL_WIDTH = 320


class Recorder:
    """Feeds `log` from one run. `T_tool_camera` is the calibrated mount, `T_tool_tcp` the gripper's TCP;
    `thumbnails` a folder for one small image at each cycle's end (None: none)."""

    def __init__(
        self,
        log: RunLog,
        robot: Robot,
        gripper: Gripper,
        T_tool_camera: Matrix4,
        T_tool_tcp: Matrix4,
        *,
        close_force: float | None = None,
        thumbnails: Path | None = None,
    ) -> None:
        self.log, self.robot, self.gripper = log, robot, gripper
        self.static = [("flange", "camera", np.asarray(T_tool_camera)), ("flange", "tcp", np.asarray(T_tool_tcp))]
        self.close_force = close_force if close_force is not None else getattr(gripper, "default_force", None)
        self.thumbnails_dir = thumbnails
        self.thumbnails: dict[int, str] = {}
        """Cycle index -> thumbnail path relative to the run folder."""
        self._frames: deque[tuple[RGBDFrame, float]] = deque(maxlen=8)
        self._last_view: tuple[str, NDArray[np.uint8]] | None = None
        self._force = 0.0
        # Held from reading the clock to logging, so that each channel's stamps increase when the samples come from
        # another thread than the controller's (hardware, HIL).
        self._lock = threading.RLock()

    def now(self) -> float:
        return float(self.robot.elapsed())

    # ----- frames -----
    def camera(self, camera: Camera) -> Camera:
        """`camera`, with every capture logged."""
        return LoggedCamera(camera, self)

    def captured(self, frame: RGBDFrame) -> None:
        with self._lock:
            t = self.now()
            self._frames.append((frame, t))
            self._last_view = ("wrist", frame.rgb)
            self.log.image("wrist", frame.rgb, frame.intrinsics, t)
            self.log.depth(frame.depth, t)
            self.log.transforms([("base", "flange", frame.T_base_tool), *self.static], t)

    def overview(self, rgb: NDArray[np.uint8], intrinsics: Intrinsics, T_base_camera: Matrix4) -> None:
        """A frame of a fixed camera watching the cell (the simulated cell's overview)."""
        with self._lock:
            t = self.now()
            self._last_view = ("overview", rgb)
            self.log.image("overview", rgb, intrinsics, t)
            self.log.transforms([("base", "overview", T_base_camera)], t)

    def _captured_at(self, frame: RGBDFrame) -> float:
        return next((t for f, t in reversed(self._frames) if f is frame), self.now())

    # ----- state -----
    def sample(self) -> None:
        """Joints, flange pose, gripper and safety mode, now. Read before the lock (a driver may take a while to
        answer), stamped after the reads."""
        robot = self.robot
        q = np.asarray(robot.joint_positions(), dtype=float)
        T_base_flange = robot.tool_pose()
        g = self.gripper.state()
        stopped = bool(robot.is_protective_stopped())
        mode = getattr(robot, "safety_mode", None)
        safety = str(mode()) if callable(mode) else ("PROTECTIVE_STOP" if stopped else "NORMAL")
        with self._lock:
            t = self.now()
            self.log.joints(q, t)
            self.log.transforms([("base", "flange", T_base_flange), *self.static], t)
            self.log.gripper(float(g.width), bool(g.object_detected), bool(g.moving), self._force, t)
            self.log.safety(safety, stopped, t)

    # ----- hooks -----
    def hooks(self, base: Hooks | None = None) -> Hooks:
        """`base` (the caller's hooks), with the log fed as well."""
        base = base or Hooks()
        return replace(
            base,
            on_detections=_both(self.on_detections, base.on_detections),
            on_outcome=_both(self.on_outcome, base.on_outcome),
            on_event=_both(self.on_event, base.on_event),
        )

    def on_detections(self, kind: str, frame: RGBDFrame, detections: list[Any]) -> None:
        with self._lock:
            t = self._captured_at(frame)
            self.log.annotations(kind, detections, t)
            self.log.event(f"{len(detections)} {kind} detected", t, name="perception")

    def on_event(self, kind: str, data: dict[str, Any]) -> None:
        with self._lock:
            self._event(kind, data, self.now())

    def _event(self, kind: str, data: dict[str, Any], t: float) -> None:
        if kind in ("phase_started", "phase_ended"):
            cycle = "" if data.get("cycle") is None else f"cycle {data['cycle']}: "
            verb = "started" if kind == "phase_started" else ("ended" if not data.get("error") else "stopped")
            why = f" ({data['error']})" if data.get("error") else ""
            level = "warning" if why else "info"
            self.log.event(f"{cycle}{data['phase']} {verb}{why}", t, name="phase", level=level)
        elif kind == "holes_placed":
            holes = data["holes"]
            self.log.transforms(
                [("base", f"hole_{i}", convert.hole_pose(h.point, h.axis)) for i, h in enumerate(holes)], t
            )
            self.log.event(f"{len(holes)} holes placed on the face", t, name="perception")
        elif kind == "grasps_placed":
            grasps = data["grasps"]
            poses = [("base", f"seen_grasp_{k}", convert.grasp_pose(g.position, g.yaw)) for k, g in enumerate(grasps)]
            if poses:
                self.log.transforms(poses, t)
            self.log.event(f"{len(grasps)} grasps placed on the platform", t, name="perception")
        elif kind == "pick_chosen":
            g, cycle = data["grasp"], data["cycle"]
            self.log.transforms([("base", f"grasp_{cycle}", convert.grasp_pose(g.position, g.yaw))], t)
            p = g.position
            self.log.event(
                f"cycle {cycle}: pick at ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m for hole {data['hole_index']}",
                t,
                name="plan",
            )
        elif kind == "motion_planned":
            moves = sum(1 for s in data["steps"] if s.action == "move")
            self.log.event(f"planned {len(data['steps'])} steps ({moves} moves)", t, name="motion", level="debug")
        elif kind == "motion_started":
            self._motion_started(data["step"], t)
        elif kind == "motion_ended":
            step = data["step"]
            self.log.event(f"{step.name} ended", t, name="motion", level="debug")

    def _motion_started(self, step: Any, t: float) -> None:
        if step.action == "move" and step.T_base_tool is not None:
            self.log.transforms([("base", "target", step.target)], t)
            x, y, z = step.target[:3, 3]
            self.log.event(f"{step.name}: move to ({x:+.3f}, {y:+.3f}, {z:+.3f}) m", t, name="motion", level="debug")
            return
        if step.action == "close":
            self._force = self.close_force
        elif step.action == "open":
            self._force = 0.0
        width = "" if step.width is None else f" to {step.width * 1000:.1f} mm"
        self.log.event(f"{step.name}: gripper {step.action}{width}", t, name="motion", level="debug")

    def on_outcome(self, outcome: CartridgeOutcome) -> None:
        with self._lock:
            self._outcome(outcome, self.now())

    def _outcome(self, outcome: CartridgeOutcome, t: float) -> None:
        self._thumbnail(outcome.index)
        if outcome.failure is None:
            verdict = "pushed to depth" if outcome.fill_done else "done"
            self.log.event(f"cycle {outcome.index}: {verdict} ({outcome.cycle_robot_s:.1f} s)", t, name="cycle")
            return
        message = f"cycle {outcome.index} failed: {outcome.failure.value}: {outcome.reason}"
        self.log.event(message, t, name="cycle", level="error")

    def _thumbnail(self, cycle: int) -> None:
        """The last view of the cell at a cycle's end (the overview where there is one) as a small JPEG: the
        campaign report shows one for each kind of failure."""
        view = self._last_view
        if self.thumbnails_dir is None or view is None:
            return
        import cv2

        rgb = view[1]
        h, w = rgb.shape[:2]
        small = cv2.resize(rgb, (THUMBNAIL_WIDTH, max(1, round(h * THUMBNAIL_WIDTH / w))), interpolation=cv2.INTER_AREA)
        self.thumbnails_dir.mkdir(parents=True, exist_ok=True)
        path = self.thumbnails_dir / f"cycle_{cycle:02d}.jpg"
        cv2.imwrite(str(path), cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 80])
        self.thumbnails[cycle] = f"{self.thumbnails_dir.name}/{path.name}"

    def run_ended(self, report: RunReport) -> None:
        kind = "" if report.stop_kind is None else f" [{report.stop_kind.value}]"
        done = f"run ended: {len(report.filled_holes)} of {len(report.holes)} holes charged"
        with self._lock:
            self.log.event(f"{done}; {report.stopped or 'all charged'}{kind}", self.now(), name="run")


class LoggedCamera:
    """A camera whose every capture goes to a recorder as well."""

    def __init__(self, camera: Camera, recorder: Recorder) -> None:
        self._camera, self._recorder = camera, recorder

    @property
    def intrinsics(self) -> Intrinsics:
        return self._camera.intrinsics

    def capture(self) -> RGBDFrame:
        frame = self._camera.capture()
        self._recorder.captured(frame)
        return frame

    def __getattr__(self, name: str) -> Any:  # whatever else the camera offers (e.g. close)
        return getattr(self._camera, name)


class Sampling:
    """Calls `sample` every `period` seconds of wall time on a thread, between `start` and `stop` (hardware and
    HIL, where the robot's state is read over its own connection; simulated time is sampled by the cell)."""

    def __init__(self, sample: Callable[[], None], period: float) -> None:
        self.sample, self.period = sample, period
        self.errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="run-log-sampling", daemon=True)

    def __enter__(self) -> Sampling:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                self.sample()
            except Exception:  # a dropped connection is the controller's to report; the log keeps going
                self.errors += 1


def _both(first: Callable[..., None], second: Callable[..., None] | None) -> Callable[..., None]:
    if second is None:
        return first

    def call(*args: Any) -> None:
        second(*args)  # the caller's own first: scoring and progress do not wait on the log
        first(*args)

    return call
