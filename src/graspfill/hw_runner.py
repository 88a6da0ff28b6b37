"""The job on the hardware backends (a real cell, or the simulated cell behind them): a dry run that moves
nothing, and a run. Each leaves its record in the output folder, as the simulator's `runner.run_job` does.

- Dry run: one frame captured where the arm stands (it may not move to the viewing waypoints), perception on
  it, and every cycle it allows planned and checked (`TaskController.dry_run`); written: `frame.png`,
  `detections/`, `plan.json`. No motion command is sent and no gripper register is set.
- Run: `run.json` (the controller's report), `detections/`, and `trace.jsonl`, the arm's and gripper's state at
  10 Hz from a background thread (`hardware.trace.StateTrace`), and the run log `run.mcap` (`graspfill.runlog`,
  docs/logs.md), also served live where asked. Nothing here reads a simulated cell: on the HIL path the judge's
  scores come from `runner.run_job`.
"""

from __future__ import annotations

import time
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from graspfill import __version__
from graspfill.config import CalibrationResult, Scenario
from graspfill.control.records import DryRun, Hooks
from graspfill.drawing import DetectionImages
from graspfill.jsonsafe import to_json
from graspfill.wiring import Devices, Perception, build_controller

if TYPE_CHECKING:
    from graspfill.console.session import Operator
    from graspfill.control.controller import TaskController
    from graspfill.runlog.recorder import Recorder
    from graspfill.runlog.writer import Live

TRACE_FILE = "trace.jsonl"
TRACE_HZ = 10.0
LOG_STATE_HZ = 10.0
"""How often the run log samples the arm and the gripper."""
THUMBNAILS_DIR = "thumbnails"


@dataclass(frozen=True)
class LogOptions:
    """The run log: `run.mcap` in the run folder (`file`) and a live view (`live`: where it listens)."""

    file: bool = True
    live: Live | None = None

    @property
    def enabled(self) -> bool:
        return self.file or self.live is not None


def dry_run_here(
    devices: Devices, senses: Perception, calibration: CalibrationResult, scenario: Scenario, out: Path
) -> DryRun:
    """Plan and check every cycle from one frame taken where the arm stands; write the frame, the detection
    images and the plan to `out`. Moves nothing: the frame is the only thing asked of the devices."""
    import cv2

    out.mkdir(parents=True, exist_ok=True)
    hooks = Hooks(on_detections=DetectionImages(out / "detections"))
    controller = build_controller(devices, senses, calibration, scenario, hooks)
    frame = devices.camera.capture()
    cv2.imwrite(str(out / "frame.png"), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
    # The one frame stands for both views: whatever it shows of the face and the platform is planned for.
    plan = controller.dry_run(face_frame=frame, platform_frame=frame)
    (out / "plan.json").write_text(to_json(plan.to_dict()) + "\n", encoding="utf-8")
    return plan


def state_trace(devices: Devices, path: Path, stack: ExitStack) -> Any:
    """A running state trace of `devices` into `path`, stopped when `stack` closes; None without an arm to read
    (the simulated devices)."""
    if devices.open_receive is None:
        return None
    from graspfill.hardware.trace import StateTrace

    receive = devices.open_receive()
    disconnect = getattr(receive, "disconnect", None)
    if disconnect is not None:
        stack.callback(disconnect)
    return stack.enter_context(StateTrace(receive, devices.gripper, path, hz=TRACE_HZ))


def open_run_log(
    devices: Devices, calibration: CalibrationResult, out: Path, options: LogOptions, stack: ExitStack
) -> Recorder | None:
    """The run's log (`run.mcap` in `out`, a live view, or both), finished when `stack` closes; None when off."""
    if not options.enabled:
        return None
    from graspfill.runlog.recorder import Recorder
    from graspfill.runlog.writer import LOG_FILE, RunLog

    log = RunLog(out / LOG_FILE if options.file else None, options.live)
    stack.callback(log.close)
    T_tool_tcp = devices.geometry.T_tool_tcp
    return Recorder(
        log, devices.robot, devices.gripper, calibration.matrix(), T_tool_tcp, thumbnails=out / THUMBNAILS_DIR
    )


def logged_controller(
    devices: Devices,
    senses: Perception,
    calibration: CalibrationResult,
    scenario: Scenario,
    hooks: Hooks,
    recorder: Recorder | None,
) -> TaskController:
    """The controller, with its hooks and its camera's captures also fed to `recorder` (when there is one)."""
    if recorder is None:
        return build_controller(devices, senses, calibration, scenario, hooks)
    logged = replace(devices, camera=recorder.camera(devices.camera))
    controller = build_controller(logged, senses, calibration, scenario, recorder.hooks(hooks))
    if controller.config.close_force is not None:
        recorder.close_force = controller.config.close_force
    return controller


def sample_on_a_thread(recorder: Recorder | None, stack: ExitStack) -> None:
    """Sample the arm and gripper into the log at `LOG_STATE_HZ` of wall time until `stack` closes."""
    if recorder is not None:
        from graspfill.runlog.recorder import Sampling

        stack.enter_context(Sampling(recorder.sample, 1.0 / LOG_STATE_HZ))


def log_record(recorder: Recorder | None, options: LogOptions) -> dict[str, Any] | None:
    """What run.json says of the log."""
    if recorder is None:
        return None
    from graspfill.runlog.writer import LOG_FILE

    return {"file": LOG_FILE if options.file else None, "live_port": recorder.log.live_port}


def run_here(
    devices: Devices,
    senses: Perception,
    calibration: CalibrationResult,
    scenario: Scenario,
    out: Path,
    *,
    max_cycles: int | None = None,
    about: dict[str, Any] | None = None,
    operator: Operator | None = None,
    log: LogOptions | None = None,
) -> dict[str, Any]:
    """Run the job on the devices; write and return `run.json` (with `about`: where the run came from) and the
    run log as `log` says (default: `run.mcap`, no live view). `operator`: pause, resume, stop and `--step` (and
    the console, if it has one)."""
    wall0 = time.perf_counter()
    log = log or LogOptions()
    out.mkdir(parents=True, exist_ok=True)
    hooks = Hooks(on_detections=DetectionImages(out / "detections"))
    if operator is not None:
        hooks = operator.hooks(hooks, clock=devices.robot.elapsed)
    with ExitStack() as stack:
        recorder = open_run_log(devices, calibration, out, log, stack)
        controller = logged_controller(devices, senses, calibration, scenario, hooks, recorder)
        trace = state_trace(devices, out / TRACE_FILE, stack)
        sample_on_a_thread(recorder, stack)
        report = controller.run(max_cycles=max_cycles)
        if recorder is not None:
            recorder.run_ended(report)
    if operator is not None:
        operator.finished(report)
    record: dict[str, Any] = {
        "graspfill": __version__,
        "backend": devices.backend,
        "scenario": scenario.name,
        **(about or {}),
        "report": report.to_dict(),
        "models": senses.description,
        "trace": None if trace is None else trace.summary(),
        "log": log_record(recorder, log),
        "wall_s": time.perf_counter() - wall0,
    }
    (out / "run.json").write_text(to_json(record) + "\n", encoding="utf-8")
    return record
