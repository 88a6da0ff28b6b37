"""The job on the hardware backends (a real cell, or the simulated cell behind them): a dry run that moves
nothing, and a run. Each leaves its record in the output folder, as the simulator's `runner.run_job` does.

- Dry run: one frame captured where the arm stands (it may not move to the viewing waypoints), perception on
  it, and every cycle it allows planned and checked (`TaskController.dry_run`); written: `frame.png`,
  `detections/`, `plan.json`. No motion command is sent and no gripper register is set.
- Run: `run.json` (the controller's report), `detections/`, and `trace.jsonl`, the arm's and gripper's state at
  10 Hz from a background thread (`hardware.trace.StateTrace`). Nothing here reads a simulated cell: on the HIL
  path the judge's scores come from `runner.run_job`.
"""

from __future__ import annotations

import time
from contextlib import ExitStack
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

TRACE_FILE = "trace.jsonl"
TRACE_HZ = 10.0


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
) -> dict[str, Any]:
    """Run the job on the devices; write and return `run.json` (with `about`: where the run came from).
    `operator`: pause, resume, stop and `--step` (and the console, if it has one)."""
    wall0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    hooks = Hooks(on_detections=DetectionImages(out / "detections"))
    if operator is not None:
        hooks = operator.hooks(hooks, clock=devices.robot.elapsed)
    controller = build_controller(devices, senses, calibration, scenario, hooks)
    with ExitStack() as stack:
        trace = state_trace(devices, out / TRACE_FILE, stack)
        report = controller.run(max_cycles=max_cycles)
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
        "wall_s": time.perf_counter() - wall0,
    }
    (out / "run.json").write_text(to_json(record) + "\n", encoding="utf-8")
    return record
