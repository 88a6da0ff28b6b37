"""`graspfill calibrate | run`: the whole job in the simulated cell (or, with --robot ur, on hardware)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import typer

from graspfill.cli.common import (
    REMOTE_HELP,
    TLS_CA_HELP,
    TLS_CERT_HELP,
    TLS_KEY_HELP,
    TOKEN_FILE_HELP,
    console,
    emit_json,
    remote_service,
)
from graspfill.console.session import TOKEN_ENV, ConsoleOptions, Operator
from graspfill.control.records import format_step
from graspfill.control.types import Step
from graspfill.errors import ConfigError

DEFAULT_SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "field.yaml"
METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")


def register(app: typer.Typer) -> None:
    app.command("run")(run)
    app.command("plan")(plan)
    app.command("calibrate")(calibrate)


def plan(
    scenario: Path = typer.Option(DEFAULT_SCENARIO, "--scenario", help="Scenario YAML of the simulated cell."),
    seed: int = typer.Option(0, "--seed", help="Seed of the cell's randomisation (same seed, same cell)."),
    out: Path | None = typer.Option(None, "--out", help="Folder to write plan.json (the survey) to."),
    calib: Path | None = typer.Option(None, "--calib", help="Use this calib.yaml instead of calibrating first."),
    grasp_model: Path | None = typer.Option(None, "--grasp-model", help="Grasp model folder or checkpoint."),
    hole_model: Path | None = typer.Option(None, "--hole-model", help="Hole detector model folder or .pt."),
    remote: str | None = typer.Option(None, "--remote", help=REMOTE_HELP),
    token_file: Path | None = typer.Option(None, "--token-file", help=TOKEN_FILE_HELP),
    tls_ca: Path | None = typer.Option(None, "--tls-ca", help=TLS_CA_HELP),
    tls_cert: Path | None = typer.Option(None, "--tls-cert", help=TLS_CERT_HELP),
    tls_key: Path | None = typer.Option(None, "--tls-key", help=TLS_KEY_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the survey as JSON."),
) -> None:
    """Before anything moves: which detected holes can be charged from the platform and which cartridges seen can
    be picked, each refusal with what to change (the reach survey, from the views at P1 and P2)."""
    from graspfill.dry_run import plan_job

    service = remote_service(remote, token_file, tls_ca, tls_cert, tls_key)
    planned = plan_job(scenario, seed, out, calib=calib, remote=service, grasp_model=grasp_model,
                       hole_model=hole_model)  # fmt: skip
    survey = planned.survey
    if json_out:
        emit_json(None if survey is None else survey.to_dict())
    elif survey is None:
        console.print("no hole seen from P1: nothing to survey", highlight=False)
    else:
        console.print(survey.format(), highlight=False, markup=False)
    if out is not None:
        console.print(f"wrote {out / 'plan.json'}", highlight=False)
    if survey is None or survey.refused:
        raise typer.Exit(1)


def run(
    scenario: Path = typer.Option(DEFAULT_SCENARIO, "--scenario", help="Scenario YAML of the simulated cell."),
    seed: int = typer.Option(0, "--seed", help="Seed of the cell's randomisation (same seed, same run)."),
    out: Path = typer.Option(Path("runs/run"), "--out", help="Folder for run.json, calib.yaml, detection images."),
    video: bool = typer.Option(False, "--video", help="Also write an MP4 of the overview camera."),
    calib: Path | None = typer.Option(None, "--calib", help="Use this calib.yaml instead of calibrating first."),
    grasp_model: Path | None = typer.Option(None, "--grasp-model", help="Grasp model folder or checkpoint."),
    hole_model: Path | None = typer.Option(None, "--hole-model", help="Hole detector model folder or .pt."),
    remote: str | None = typer.Option(None, "--remote", help=REMOTE_HELP),
    token_file: Path | None = typer.Option(None, "--token-file", help=TOKEN_FILE_HELP),
    tls_ca: Path | None = typer.Option(None, "--tls-ca", help=TLS_CA_HELP),
    tls_cert: Path | None = typer.Option(None, "--tls-cert", help=TLS_CERT_HELP),
    tls_key: Path | None = typer.Option(None, "--tls-key", help=TLS_KEY_HELP),
    max_cycles: int | None = typer.Option(None, "--max-cycles", min=1, help="Stop after this many cycles."),
    backend: str = typer.Option(
        "sim", "--backend", help="In the simulated cell: sim (its own devices) or hil (through the hardware backends)."
    ),
    robot: str = typer.Option("sim", "--robot", help="sim (default) or ur (a real UR over ur_rtde)."),
    robot_host: str | None = typer.Option(None, "--robot-host", help="IP of the UR controller (with --robot ur)."),
    camera: str = typer.Option("sim", "--camera", help="sim (default) or realsense (with --robot ur)."),
    execute: bool = typer.Option(False, "--execute", help="On hardware: really move. Without it: a dry run."),
    speed_profile: str = typer.Option(
        "commissioning", "--speed-profile", help="On hardware: commissioning (10 % of the speeds) or scenario."
    ),
    gripper_calib: Path | None = typer.Option(
        None, "--gripper-calib", help="On hardware: gripper.yaml from `graspfill gripper calibrate`."
    ),
    dry_run: bool = typer.Option(False, "--dry-run", help="Plan, safety-check and print the waypoints; move nothing."),
    console_port: int | None = typer.Option(
        None, "--console", min=0, max=65535, help="Serve the operator console on this port (docs/console.md)."
    ),
    console_host: str = typer.Option(
        "127.0.0.1", "--console-host", help="Interface the console listens on; any but loopback needs a token."
    ),
    console_token: str | None = typer.Option(
        None, "--console-token", envvar=TOKEN_ENV, help=f"Token every console request must carry (or ${TOKEN_ENV})."
    ),
    step: bool = typer.Option(
        False, "--step", help="Confirm each motion before it starts (in the console with --console, else here)."
    ),
    log: bool = typer.Option(True, "--log/--no-log", help="Write the run log run.mcap (for Foxglove; docs/logs.md)."),
    live: bool = typer.Option(False, "--live", help="Serve the run log live over the Foxglove WebSocket protocol."),
    live_port: int = typer.Option(8765, "--live-port", min=0, max=65535, help="Loopback port of --live (0: any)."),
    json_out: bool = typer.Option(False, "--json", help="Print run.json on stdout."),
) -> None:
    """Charge every detected hole: calibrate, detect holes and grasps, pick, insert, push, retract; score each."""
    from graspfill.hw_runner import LogOptions
    from graspfill.runlog.writer import Live

    service = remote_service(remote, token_file, tls_ca, tls_cert, tls_key)
    log_options = LogOptions(file=log, live=Live(port=live_port) if live else None)
    if backend not in ("sim", "hil"):
        raise ConfigError(f"--backend must be sim or hil, got {backend!r}")
    moves = not dry_run and (robot == "sim" or execute)
    if (step or console_port is not None) and not moves:
        raise ConfigError("--step and --console are for a run that moves: drop --dry-run (on hardware: --execute)")
    options = ConsoleOptions(console_port, console_host, console_token, step)
    options.check()  # before any device is connected
    if robot != "sim":
        hardware = HardwareOptions(speed_profile, gripper_calib, options, log_options)
        _run_hardware(
            robot, robot_host, camera, execute, calib, grasp_model, hole_model, service, scenario, hardware, out,
            max_cycles,
        )  # fmt: skip
        return
    from graspfill.dry_run import dry_run_job
    from graspfill.report import render_run_summary
    from graspfill.runner import run_job

    if dry_run and backend == "hil":
        from graspfill.dry_run import hil_dry_run_job

        plan, seen = hil_dry_run_job(
            scenario, seed, out, calib=calib, remote=service, grasp_model=grasp_model, hole_model=hole_model
        )
        _print_dry_run(plan, json_out, f"dry run: nothing moved ({seen['motion_commands']} motion commands, "
                       f"{seen['gripper_sets']} gripper SETs reached the stand-ins); wrote {out}")  # fmt: skip
        return
    if dry_run:
        plan = dry_run_job(
            scenario,
            seed,
            calib=calib,
            remote=service,
            grasp_model=grasp_model,
            hole_model=hole_model,
        )
        _print_dry_run(plan, json_out, "dry run: nothing moved")
        return

    with _operator(options) as operator:
        record = run_job(
            scenario,
            seed,
            out,
            calib=calib,
            remote=service,
            grasp_model=grasp_model,
            hole_model=hole_model,
            video=video,
            max_cycles=max_cycles,
            progress=lambda msg: console.print(f"[dim]·[/] {msg}", highlight=False),
            backend=backend,
            operator=operator,
            log=log_options,
        )
    if json_out:
        emit_json(record)
    else:
        console.print(render_run_summary(record))
        logged = f" and {out / record['log']['file']}" if (record.get("log") or {}).get("file") else ""
        console.print(f"wrote {out / 'run.json'}{logged}", highlight=False)


def _print_dry_run(plan: Any, json_out: bool, done: str) -> None:
    if json_out:
        emit_json(plan.to_dict())
    else:
        console.print(plan.format(), highlight=False)
        console.print(done, highlight=False)
    if not plan.ok:
        raise typer.Exit(1)


@dataclass(frozen=True)
class HardwareOptions:
    speed_profile: str = "commissioning"
    gripper_calib: Path | None = None
    operator: ConsoleOptions = field(default_factory=ConsoleOptions)
    log: Any = None
    """hw_runner.LogOptions (None: its default, run.mcap without a live view)."""


def _operator(options: ConsoleOptions) -> Operator:
    """The run's operator hold (pause, resume, stop, --step); with a console, its address is printed."""
    operator = Operator(options, ask=_ask_on_terminal)
    if operator.url is not None:
        console.print(f"operator console: {operator.url}", highlight=False)
    return operator


def _ask_on_terminal(step: Step) -> bool:
    """--step without a console: a yes/no prompt for each motion (no answer, as at the end of input, is no)."""
    try:
        return bool(typer.confirm(f"next motion: {format_step(step).strip()} - run it?", default=False, err=True))
    except (typer.Abort, EOFError):
        return False


def _run_hardware(
    robot: str,
    robot_host: str | None,
    camera: str,
    execute: bool,
    calib: Path | None,
    grasp_model: Path | None,
    hole_model: Path | None,
    remote: Any,
    scenario: Path,
    hardware: HardwareOptions = HardwareOptions(),
    out: Path = Path("runs/run"),
    max_cycles: int | None = None,
) -> None:
    """The same controller on a real cell. Without --execute it captures a frame where the arm stands, plans and
    checks, writes the plan and images to `out`, and moves nothing; with it, it runs and writes run.json and a
    state trace there."""
    from graspfill.config import CalibrationResult, GripperCalibration, load_model, load_scenario
    from graspfill.hw_runner import dry_run_here, run_here
    from graspfill.wiring import cartridge_diameters, hardware_devices, perception, scenario_models

    if robot != "ur":
        raise ConfigError(f"--robot must be 'sim' or 'ur', got {robot!r}")
    if not robot_host:
        raise ConfigError("--robot ur needs --robot-host IP (the UR controller's address)")
    if camera != "realsense":
        raise ConfigError("--robot ur needs --camera realsense (the simulated camera only exists in the sim cell)")
    if calib is None:
        raise ConfigError("on hardware, pass --calib calib.yaml from a calibration of this camera mount")
    spec = load_scenario(scenario)
    if spec.variety is not None:
        raise ConfigError(f"{scenario}: a variety scenario samples simulated cells; a real cell needs one scenario")
    calibration = load_model(calib, CalibrationResult)
    if hardware.gripper_calib is None and execute:
        raise ConfigError("on hardware, pass --gripper-calib gripper.yaml from `graspfill gripper calibrate`")
    registers = load_model(hardware.gripper_calib, GripperCalibration) if hardware.gripper_calib else None
    devices = hardware_devices(
        robot_host,
        camera,
        execute=execute,
        limits=spec.cell.limits,
        speed_profile=hardware.speed_profile,
        gripper_calibration=registers,
    )
    senses = perception(
        *scenario_models(spec, grasp_model, hole_model), remote=remote, cartridge_diameters_m=cartridge_diameters(spec)
    )
    try:
        if not execute:
            plan = dry_run_here(devices, senses, calibration, spec, out)
            console.print(plan.format(), highlight=False)
            console.print(f"dry run: nothing moved (add --execute to move the robot); wrote {out}", highlight=False)
            if not plan.ok:
                raise typer.Exit(1)
            return
        about = {"robot_host": robot_host, "calibration": str(calib), "speed_profile": hardware.speed_profile}
        with _operator(hardware.operator) as operator:
            record = run_here(devices, senses, calibration, spec, out, max_cycles=max_cycles, about=about,
                              operator=operator, log=hardware.log)  # fmt: skip
        emit_json(record)
    finally:
        senses.close()
        devices.close()


def calibrate(
    scenario: Path = typer.Option(DEFAULT_SCENARIO, "--scenario", help="Scenario YAML of the simulated cell."),
    seed: int = typer.Option(0, "--seed", help="Seed of the cell (it also perturbs the true camera mount)."),
    poses: int = typer.Option(15, "--poses", min=3, max=200, help="Number of views over the ChArUco board."),
    method: str = typer.Option("park", "--method", help="tsai | park | horaud | andreff | daniilidis | all."),
    out: Path = typer.Option(Path("calib.yaml"), "--out", help="Where to write the calibration (YAML)."),
    backend: str = typer.Option(
        "sim", "--backend", help="In the simulated cell: sim (its own devices) or hil (through the hardware backends)."
    ),
    robot: str = typer.Option("sim", "--robot", help="sim (default) or ur (a real UR over ur_rtde)."),
    robot_host: str | None = typer.Option(None, "--robot-host", help="IP of the UR controller (with --robot ur)."),
    camera: str = typer.Option("sim", "--camera", help="sim (default) or realsense (with --robot ur)."),
    execute: bool = typer.Option(False, "--execute", help="On hardware: really move (calibration must)."),
    speed_profile: str = typer.Option(
        "commissioning", "--speed-profile", help="On hardware: commissioning (10 % of the speeds) or scenario."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the result and its error as JSON."),
) -> None:
    """Eye-in-hand calibration: visit poses over the board, detect it, solve cv2.calibrateHandEye, write the mount.

    In the simulated cell (either backend) it also reports the error against the true mount for each method asked
    for. The file carries the project's fields and easy_handeye's (frames, translation, quaternion).
    """
    from graspfill.config import load_scenario, save_model
    from graspfill.runner import calibrate_in_cell
    from graspfill.wiring import hil_devices, simulated_devices

    methods = METHODS if method == "all" else (method,)
    for m in methods:
        if m not in METHODS:
            raise ConfigError(f"--method must be one of {', '.join(METHODS)} or all, got {m!r}")
    if backend not in ("sim", "hil"):
        raise ConfigError(f"--backend must be sim or hil, got {backend!r}")
    spec = load_scenario(scenario)
    if robot != "sim" and spec.variety is not None:
        raise ConfigError(f"{scenario}: a variety scenario samples simulated cells; a real cell needs one scenario")
    spec = spec.for_seed(seed)
    if robot != "sim":
        if method == "all":
            raise ConfigError("on hardware, --method all is not offered: pick one method (no true mount to rank by)")
        _calibrate_hardware(robot, robot_host, camera, execute, speed_profile, spec, seed, poses, method, out,
                            json_out)  # fmt: skip
        return
    results = {}
    best = None
    for m in methods:
        devices = (
            hil_devices(spec, seed, calibration_board=True)
            if backend == "hil"
            else simulated_devices(spec, seed, calibration_board=True)
        )
        try:
            result, info = calibrate_in_cell(devices, spec, seed, views=poses, method=m)
        finally:
            devices.close()
        results[m] = info
        # The written mount never depends on the true one: with `all`, park (the default) is kept.
        if best is None or m == "park":
            best = (m, result)
        console.print(
            f"{m:>10}: {info['translation_error_mm']:.2f} mm, {info['rotation_error_deg']:.3f} deg "
            f"from the true mount ({info['views']} views)",
            highlight=False,
        )
    assert best is not None
    save_model(best[1], out)
    if json_out:
        emit_json({"out": str(out), "chosen": best[0], "backend": backend, "methods": results})
    else:
        console.print(f"wrote {out} ({best[0]})", highlight=False)


def _calibrate_hardware(
    robot: str,
    robot_host: str | None,
    camera: str,
    execute: bool,
    speed_profile: str,
    spec: Any,
    seed: int,
    poses: int,
    method: str,
    out: Path,
    json_out: bool,
) -> None:
    """The same calibration on a real UR and RealSense: each view is checked reachable (controller IK and safety
    limits) before the arm moves to it, the board is detected at each, and the mount is solved from those seen."""
    from graspfill.calib.handeye import calibrate_scenario
    from graspfill.config import save_model
    from graspfill.control.guarded import CheckedMoves
    from graspfill.wiring import hardware_devices

    if robot != "ur":
        raise ConfigError(f"--robot must be 'sim' or 'ur', got {robot!r}")
    if not robot_host:
        raise ConfigError("--robot ur needs --robot-host IP (the UR controller's address)")
    if camera != "realsense":
        raise ConfigError("--robot ur needs --camera realsense (the simulated camera only exists in the sim cell)")
    if not execute:
        raise ConfigError("calibration on hardware moves the arm over the board: add --execute (clear the cell first)")
    devices = hardware_devices(robot_host, camera, execute=True, limits=spec.cell.limits, speed_profile=speed_profile)
    try:
        moves = CheckedMoves.for_cell(devices.robot, spec.cell, devices.geometry, devices.gripper)
        result = calibrate_scenario(devices.robot, devices.camera, spec, seed, views=poses, method=method,
                                    move=moves.move_to)  # fmt: skip
    finally:
        devices.close()
    save_model(result, out)
    summary = {
        "out": str(out),
        "method": method,
        "views": result.n_views,
        "planned": poses,
        "residual_translation_mm": result.residual_translation_mm,
        "residual_rotation_deg": result.residual_rotation_deg,
    }
    if json_out:
        emit_json(summary)
    else:
        console.print(
            f"wrote {out} ({method}, board seen in {result.n_views} of {poses} views; the board placed from each "
            f"view agrees to {result.residual_translation_mm:.2f} mm, {result.residual_rotation_deg:.3f} deg)",
            highlight=False,
        )
