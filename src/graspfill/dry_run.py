"""Runs that plan without moving the run's cell: the simulated dry run, the reach survey of `graspfill plan`
and the hardware dry run through the hardware backends on the simulated cell.

Calibration, where no file is given, runs in a separate copy of the cell (`runner.calibrate_in_cell`), so the
planned cell itself never moves; the dry run checks that no simulated time passed.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from graspfill._runtime import configure

configure()

from graspfill.config import CalibrationResult, Scenario, load_model, load_scenario  # noqa: E402
from graspfill.errors import SimulationError  # noqa: E402
from graspfill.jsonsafe import to_json  # noqa: E402
from graspfill.runner import calibrate_in_cell  # noqa: E402
from graspfill.wiring import (  # noqa: E402
    build_controller,
    cartridge_diameters,
    hil_devices,
    perception,
    scenario_models,
    simulated_devices,
)

if TYPE_CHECKING:
    from graspfill.service.client import Remote


def dry_run_job(
    scenario_path: str | Path = "scenarios/field.yaml",
    seed: int = 0,
    *,
    calib: str | Path | None = None,
    remote: str | Remote | None = None,
    token: str | None = None,
    grasp_model: str | Path | None = None,
    hole_model: str | Path | None = None,
    calib_views: int = 15,
    calib_method: str = "park",
) -> Any:
    """Plan and safety-check a whole run without moving the arm in the run's cell.

    The views at the face (P1) and the platform (P2) are rendered by placing the simulated arm there
    kinematically (no physics step, no simulated time) and putting it back; calibration, when no file is given,
    runs in a separate copy of the same cell, so the planned cell itself never moves.
    """
    scenario = load_scenario(scenario_path).for_seed(seed)  # a variety scenario: this seed's cell
    grasp_model, hole_model = scenario_models(scenario, grasp_model, hole_model)
    senses = perception(
        grasp_model, hole_model, remote=remote, token=token, cartridge_diameters_m=cartridge_diameters(scenario)
    )  # before any render: see runner.run_job
    calibration = _calibration_apart(scenario, seed, calib, calib_views, calib_method)
    devices = simulated_devices(scenario, seed, calibration_board=True)
    try:
        robot = devices.robot
        controller = build_controller(devices, senses, calibration, scenario)
        q0, t0 = robot.joint_positions(), robot.elapsed()
        frames = []
        for T in (controller.P1, controller.P2):
            q = robot.inverse_kinematics(T, q0)
            if q is None:
                frames.append(None)
                continue
            robot.set_joint_positions(q)
            frames.append(devices.camera.capture())
        robot.set_joint_positions(q0)
        plan = controller.dry_run(face_frame=frames[0], platform_frame=frames[1])
        if robot.elapsed() != t0:
            raise SimulationError("the dry run advanced simulated time: something moved")
        return plan
    finally:
        senses.close()
        devices.close()


def plan_job(
    scenario_path: str | Path = "scenarios/field.yaml",
    seed: int = 0,
    out_dir: str | Path | None = None,
    *,
    calib: str | Path | None = None,
    remote: str | Remote | None = None,
    token: str | None = None,
    grasp_model: str | Path | None = None,
    hole_model: str | Path | None = None,
) -> Any:
    """The reach survey of a cell before anything moves (`graspfill plan`): the dry run's views at P1 and P2, the
    holes and cartridges seen there, and for each whether it can be charged or picked, with the reason where not.
    Writes `plan.json` (the survey) to `out_dir` when given; returns the dry run (its `survey` is the table)."""
    plan = dry_run_job(
        scenario_path, seed, calib=calib, remote=remote, token=token, grasp_model=grasp_model, hole_model=hole_model
    )
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        survey = None if plan.survey is None else plan.survey.to_dict()
        body = {"scenario_path": str(scenario_path), "seed": seed, "survey": survey, "violations": plan.violations}
        (out / "plan.json").write_text(to_json(body) + "\n", encoding="utf-8")
    return plan


def _calibration_apart(
    scenario: Scenario, seed: int, calib: str | Path | None, views: int, method: str
) -> CalibrationResult:
    """The calibration file, or a calibration in a separate copy of the cell (so the planned cell never moves)."""
    if calib is not None:
        return load_model(calib, CalibrationResult)
    scratch = simulated_devices(scenario, seed, calibration_board=True)
    try:
        calibration, _info = calibrate_in_cell(scratch, scenario, seed, views=views, method=method)
    finally:
        scratch.close()
    return calibration


def hil_dry_run_job(
    scenario_path: str | Path = "scenarios/field.yaml",
    seed: int = 0,
    out_dir: str | Path = "runs/dry-run",
    *,
    calib: str | Path | None = None,
    remote: str | Remote | None = None,
    token: str | None = None,
    grasp_model: str | Path | None = None,
    hole_model: str | Path | None = None,
    calib_views: int = 15,
    calib_method: str = "park",
) -> tuple[Any, dict[str, Any]]:
    """The hardware dry run (`hw_runner.dry_run_here`) through the hardware backends on the simulated cell:
    one frame where the arm stands, perception, every cycle planned and checked, nothing moved, no gripper
    register set. Returns the plan and what the stand-ins received (`HilCell.summary`)."""
    from graspfill.hw_runner import dry_run_here

    scenario = load_scenario(scenario_path).for_seed(seed)  # a variety scenario: this seed's cell
    grasp_model, hole_model = scenario_models(scenario, grasp_model, hole_model)
    senses = perception(
        grasp_model, hole_model, remote=remote, token=token, cartridge_diameters_m=cartridge_diameters(scenario)
    )  # before any render: see runner.run_job
    calibration = _calibration_apart(scenario, seed, calib, calib_views, calib_method)
    devices = hil_devices(scenario, seed, execute=False, calibration_board=True)
    try:
        plan = dry_run_here(devices, senses, calibration, scenario, Path(out_dir))
        return plan, devices.stand_ins.summary()
    finally:
        senses.close()
        devices.close()


__all__ = ["dry_run_job", "hil_dry_run_job", "plan_job"]
