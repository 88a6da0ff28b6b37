"""One full grasp-and-fill run in the simulated cell: calibrate, charge every detected hole, score, write files.

This is scoring code: it builds the cell through `graspfill.wiring`, hands the controller only the protocols,
and asks the judge (`graspfill.sim.judge`, ground truth) how each grasp and fill really went. The controller never
sees the judge's answers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from graspfill._runtime import configure

configure()

from graspfill import __version__  # noqa: E402
from graspfill.accounting import cell_accounting  # noqa: E402
from graspfill.config import CalibrationResult, Scenario, load_model, load_scenario, save_model  # noqa: E402
from graspfill.drawing import DetectionImages  # noqa: E402
from graspfill.errors import ConfigError  # noqa: E402
from graspfill.hw_runner import (  # noqa: E402
    TRACE_FILE,
    LogOptions,
    log_record,
    logged_controller,
    open_run_log,
    sample_on_a_thread,
    state_trace,
)
from graspfill.jsonsafe import jsonable, to_json  # noqa: E402
from graspfill.rates import count, is_attempt  # noqa: E402
from graspfill.wiring import (  # noqa: E402
    Devices,
    cartridge_diameters,
    hil_devices,
    perception,
    scenario_models,
    simulated_devices,
)

if TYPE_CHECKING:
    from graspfill.console.session import Operator
    from graspfill.runlog.recorder import Recorder
    from graspfill.service.client import Remote

Progress = Callable[[str], None]
LOG_OVERVIEW_HZ = 1.0
"""How often (of simulated time) the run log takes a frame of the cell's overview camera."""
OVERVIEW_SIZE = (480, 360)


def calibrate_in_cell(
    devices: Devices, scenario: Scenario, seed: int, *, views: int = 15, method: str = "park"
) -> tuple[CalibrationResult, dict[str, Any]]:
    """Eye-in-hand calibration in the simulated cell, with its error against the true mount (judge's view)."""
    from graspfill.calib.handeye import calibrate_scenario, mount_error
    from graspfill.control.guarded import CheckedMoves

    cell = devices.sim_cell
    result = calibrate_scenario(
        devices.robot,
        devices.camera,
        scenario,
        seed,
        views=views,
        method=method,
        T_tool_camera_nominal=cell.arm.T_tool_camera_nominal,
        move=CheckedMoves.for_cell(devices.robot, scenario.cell, devices.geometry, devices.gripper).move_to,
    )
    t_mm, r_deg = mount_error(result.matrix(), cell.arm.T_tool_camera_true)
    info = {
        "method": method,
        "views": result.n_views,
        "translation_error_mm": t_mm,
        "rotation_error_deg": r_deg,
        "residual_translation_mm": result.residual_translation_mm,
        "residual_rotation_deg": result.residual_rotation_deg,
    }
    return result, info


def run_job(
    scenario_path: str | Path = "scenarios/field.yaml",
    seed: int = 0,
    out_dir: str | Path = "runs/run",
    *,
    calib: str | Path | None = None,
    remote: str | Remote | None = None,
    token: str | None = None,
    grasp_model: str | Path | None = None,
    hole_model: str | Path | None = None,
    video: bool = False,
    max_cycles: int | None = None,
    calib_views: int = 15,
    calib_method: str = "park",
    save_images: bool = True,
    progress: Progress | None = None,
    backend: str = "sim",
    hil_time_scale: float = 1.0,
    operator: Operator | None = None,
    log: LogOptions | bool = True,
) -> dict[str, Any]:
    """Run the whole job once and return (and write) the run record `run.json`.

    `backend` "sim" drives the cell through SimRobot, SimGripper and SimCamera; "hil" through the hardware
    backends (URRobot, RobotiqGripper, RealSenseCamera) on the same cell (`wiring.hil_devices`), its world running
    at `hil_time_scale` times the wall clock. `operator`: pause, resume, stop and `--step` for the charging
    (its console, if it has one, shows the run). `log`: the run log (`run.mcap`, and a live view where asked);
    False writes none."""
    from graspfill.control.records import Hooks
    from graspfill.sim import judge

    wall0 = time.perf_counter()
    say = _told(progress, operator)
    log = log if isinstance(log, LogOptions) else LogOptions(file=bool(log))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(scenario_path).for_seed(seed)  # a variety scenario: this seed's cell
    grasp_model, hole_model = scenario_models(scenario, grasp_model, hole_model)
    # Load the networks before the cell's first render: torch's lazily imported triton crashes the process
    # when its bundled LLVM loads after Mesa's (which the EGL/OSMesa renderer brings in).
    senses = perception(
        grasp_model, hole_model, remote=remote, token=token, cartridge_diameters_m=cartridge_diameters(scenario)
    )
    say(f"building the cell ({scenario.name}, seed {seed}, {backend} backends)")
    devices = _devices(backend, scenario, seed, hil_time_scale)
    cell = devices.sim_cell
    truth = devices.truth_lock
    recorder = None
    try:
        if video:
            from graspfill.sim.video import OverviewRecorder

            recorder = OverviewRecorder(cell, devices.robot)
        if calib is not None:
            calibration = load_model(calib, CalibrationResult)
            from graspfill.calib.handeye import mount_error

            t_mm, r_deg = mount_error(calibration.matrix(), cell.arm.T_tool_camera_true)
            calib_info = {
                "method": calibration.method,
                "views": calibration.n_views,
                "file": str(calib),
                "translation_error_mm": t_mm,
                "rotation_error_deg": r_deg,
            }
        else:
            say(f"calibrating the wrist camera ({calib_views} views, {calib_method})")
            calibration, calib_info = calibrate_in_cell(devices, scenario, seed, views=calib_views, method=calib_method)
            save_model(calibration, out / "calib.yaml")
        if devices.T_home is not None:
            devices.robot.move_linear(
                devices.T_home, scenario.cell.limits.max_tcp_speed, scenario.cell.limits.max_tcp_acceleration
            )

        judged: dict[int, dict[str, Any]] = {}
        in_hand: dict[int, str | None] = {}

        def after_lift(event: Any) -> dict[str, Any]:
            with truth:
                verdict = judge.judge_grasp(cell)
            in_hand[event.index] = verdict.cartridge
            return {"judge_grasp": verdict.to_dict()}

        def on_outcome(outcome: Any) -> None:
            body = in_hand.get(outcome.index)
            entry: dict[str, Any] = {"cartridge": body}
            with truth:
                if body is None:  # nothing was lifted: was anything left to lift?
                    entry["platform_empty"] = not judge.cartridges_on_platform(cell)
                elif not outcome.fill_done:  # lifted, not filled: was it put back?
                    entry["back_on_platform"] = body in judge.cartridges_on_platform(cell)
                if body is not None and outcome.hole is not None and outcome.fill_done:
                    point = np.asarray(outcome.hole["point"], dtype=float)
                    nearest = min(cell.truth.holes, key=lambda h: float(np.linalg.norm(h.rim_center - point)))
                    entry["hole"] = nearest.name
                    entry["fill"] = judge.judge_fill(cell, body, nearest.name).to_dict()
            judged[outcome.index] = entry
            say(_progress_line(outcome, entry))

        hooks = Hooks(
            after_lift=after_lift,
            on_outcome=on_outcome,
            on_survey=lambda survey: say(survey.format()),
            on_detections=DetectionImages(out / "detections") if save_images else None,
        )
        if operator is not None:
            hooks = operator.hooks(hooks, clock=devices.robot.elapsed)
        T_home = devices.robot.tool_pose() if devices.T_home is None else devices.T_home
        with ExitStack() as stack:
            run_log = open_run_log(devices, calibration, out, log, stack)
            if run_log is not None:
                run_log.log.metadata("run", {"scenario": scenario.name, "seed": str(seed), "backend": backend})
                if run_log.log.live_port is not None:
                    say(f"live view on ws://127.0.0.1:{run_log.log.live_port} (Foxglove: open a WebSocket connection)")
            controller = logged_controller(devices, senses, calibration, scenario, hooks, run_log)
            say("charging")
            trace = state_trace(devices, out / TRACE_FILE, stack)  # on the HIL path: the arm as hardware shows it
            if backend == "sim":
                _sample_in_sim_time(devices, run_log, stack)
            else:
                sample_on_a_thread(run_log, stack)
            report = controller.run(max_cycles=max_cycles)
            if run_log is not None:
                run_log.run_ended(report)
        if operator is not None:
            operator.finished(report)
        record = _record(scenario, scenario_path, seed, cell, report, judged, calib_info, senses.description)
        record["summary"]["end_from_home_mm"] = 1000.0 * float(
            np.linalg.norm(devices.robot.tool_pose()[:3, 3] - np.asarray(T_home)[:3, 3])
        )
        record["backend"] = backend
        record["log"] = log_record(run_log, log)
        for entry in record["cartridges"]:
            if run_log is not None and entry["index"] in run_log.thumbnails:
                entry["thumbnail"] = run_log.thumbnails[entry["index"]]
        if trace is not None:
            record["trace"] = trace.summary()
        if devices.stand_ins is not None:
            record["hil"] = devices.stand_ins.summary()
        record["wall_s"] = time.perf_counter() - wall0
        if recorder is not None:
            record["video"] = str(recorder.save(out / "overview.mp4"))
    finally:
        if recorder is not None:
            recorder.close()
        senses.close()
        devices.close()
    (out / "run.json").write_text(to_json(record) + "\n", encoding="utf-8")
    return record


def _told(progress: Progress | None, operator: Operator | None) -> Progress:
    """Progress for the caller and, with a console, for the operator's page."""

    def say(message: str) -> None:
        if progress is not None:
            progress(message)
        if operator is not None:
            operator.note(message)

    return say


def _sample_in_sim_time(devices: Devices, recorder: Recorder | None, stack: ExitStack) -> None:
    """Feed the log from the physics ticks until `stack` closes: the arm's state at `hw_runner.LOG_STATE_HZ` and
    the overview camera at `LOG_OVERVIEW_HZ` of simulated time (from another thread the cell could change
    under a read)."""
    if recorder is None:
        return
    from graspfill.hw_runner import LOG_STATE_HZ
    from graspfill.sim.camera import CellRenderer
    from graspfill.sim.ticks import every

    cell, stepper = devices.sim_cell, devices.robot.stepper  # type: ignore[attr-defined]
    renderer = stack.enter_context(CellRenderer(cell.model, *OVERVIEW_SIZE))

    def overview() -> None:
        view = renderer.render(cell.data, camera="overview", depth=False)
        recorder.overview(view.rgb, view.intrinsics, view.T_world_camera)  # the world frame is the arm's base

    stack.enter_context(every(stepper, 1.0 / LOG_STATE_HZ, recorder.sample))
    stack.enter_context(every(stepper, 1.0 / LOG_OVERVIEW_HZ, overview))


def _devices(backend: str, scenario: Scenario, seed: int, time_scale: float = 1.0) -> Devices:
    if backend == "sim":
        return simulated_devices(scenario, seed, calibration_board=True)
    if backend == "hil":
        return hil_devices(scenario, seed, calibration_board=True, time_scale=time_scale)
    raise ConfigError(f"unknown backend {backend!r}: use sim or hil")


def _progress_line(outcome: Any, entry: dict[str, Any]) -> str:
    fill = entry.get("fill")
    verdict = "filled" if fill and fill["ok"] else ("fill failed" if fill else (outcome.reason or "not filled"))
    return f"cycle {outcome.index}: {verdict} ({outcome.cycle_robot_s:.1f} s robot time)"


def _record(
    scenario: Scenario,
    scenario_path: str | Path,
    seed: int,
    cell: Any,
    report: Any,
    judged: dict[int, dict[str, Any]],
    calib_info: dict[str, Any],
    models: dict[str, str],
) -> dict[str, Any]:
    cartridges = []
    for outcome in report.outcomes:
        entry = judged.get(outcome.index, {})
        lift = outcome.scores.get("judge_grasp") or {}
        body = entry.get("cartridge")
        truth = cell.truth.cartridge(body) if body else None
        fill = entry.get("fill") or {}
        hole_name = entry.get("hole")
        hole_truth = cell.truth.hole(hole_name) if hole_name else None
        grasp_ok = bool(lift.get("ok", False))
        cartridges.append(
            {
                "index": outcome.index,
                "color": truth.color if truth else None,
                "diameter_mm": truth.diameter * 1000.0 if truth else None,
                "length_mm": truth.length * 1000.0 if truth else None,
                "hole": hole_name,
                "hole_diameter_mm": hole_truth.diameter * 1000.0 if hole_truth else None,
                "grasp_ok": grasp_ok,
                "grasp_offset_mm": jsonable(lift.get("offset_mm")),
                "grasp_judgement": lift.get("reason"),
                "controller_grasp_ok": outcome.grasp_ok,
                "fill_ok": bool(grasp_ok and fill.get("ok", False)),
                "depth_error_mm": jsonable(fill.get("depth_error_mm")),
                "centre_error_mm": jsonable(fill.get("centre_error_mm")),
                "fill_judgement": fill.get("reason"),
                "retries": outcome.grasp_retries + outcome.insert_retries,
                "failure": None if outcome.failure is None else outcome.failure.value,
                "reason": outcome.reason,
                "recoveries": list(outcome.recoveries),
                "grasp": outcome.grasp,
                "hole_estimate": outcome.hole,
                "cycle_s": outcome.cycle_robot_s,
                "compute_s": outcome.compute_s,
                "standing_s": outcome.standing_s,
                "cycle_with_standing_s": outcome.cycle_robot_s + outcome.standing_s,
            }
        )
        if entry.get("platform_empty"):
            cartridges[-1]["platform_empty"] = True  # recorded, not counted as an attempt
        if "back_on_platform" in entry:
            cartridges[-1]["back_on_platform"] = entry["back_on_platform"]
    counted = [c for c in cartridges if is_attempt(c)]
    rates = count(counted)
    accounting = cell_accounting(cell, report, cartridges)
    return {
        "graspfill": __version__,
        "scenario": scenario.name,
        "scenario_path": str(scenario_path),
        "seed": seed,
        "conditions": {k: cell.conditions.to_dict()[k] for k in ("face_color", "tilt_deg", "lux")},
        "variant": scenario.variant,
        "holes_in_cell": len(cell.truth.holes),
        "holes_detected": len(report.holes),
        "survey": None if report.survey is None else report.survey.to_dict(),
        "accounting": accounting,
        "cartridges": cartridges,
        "summary": {
            "attempts": rates.attempts,
            "grasp_success_rate": rates.grasp_rate,
            "fill_success_rate": rates.fill_rate,
            "mean_cycle_s": float(np.mean([c["cycle_s"] for c in counted])) if counted else None,
            "robot_s": report.robot_s,
            "compute_s": report.compute_s,
            "stopped": report.stopped,
            "stop_kind": None if report.stop_kind is None else report.stop_kind.value,
            "protective_stop": report.protective_stop,
        },
        "calibration": calib_info,
        "models": models,
    }


__all__ = ["calibrate_in_cell", "run_job"]
