"""The whole job in the simulated cell: calibration against the true mount, the dry run, a short scored run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from graspfill.config import CalibrationResult, load_model, load_scenario
from graspfill.dry_run import dry_run_job
from graspfill.runner import calibrate_in_cell
from graspfill.wiring import DEFAULT_GRASP_MODEL, DEFAULT_HOLE_MODEL, simulated_devices

ROOT = Path(__file__).resolve().parents[1]
FIELD = ROOT / "scenarios" / "field.yaml"


@pytest.fixture(scope="module")
def field_calibration(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """Calibrate once in the field cell of seed 0 and keep the file for the other tests."""
    from graspfill.config import save_model

    scenario = load_scenario(FIELD)
    devices = simulated_devices(scenario, 0, calibration_board=True)
    try:
        result, info = calibrate_in_cell(devices, scenario, 0, views=12, method="park")
    finally:
        devices.close()
    path = save_model(result, tmp_path_factory.mktemp("calib") / "calib.yaml")
    return path, info


def test_calibration_in_the_cell_is_within_2mm_and_half_a_degree(field_calibration: tuple[Path, dict]) -> None:
    path, info = field_calibration
    assert info["translation_error_mm"] < 2.0
    assert info["rotation_error_deg"] < 0.5
    assert info["views"] >= 10
    loaded = load_model(path, CalibrationResult)
    assert np.asarray(loaded.T_tool_camera).shape == (4, 4)


def test_dry_run_plans_every_cycle_and_moves_nothing(field_calibration: tuple[Path, dict]) -> None:
    path, _ = field_calibration
    plan = dry_run_job(FIELD, 0, calib=path, grasp_model=DEFAULT_GRASP_MODEL, hole_model=DEFAULT_HOLE_MODEL)
    # dry_run_job raises if simulated time advanced; here we check that it saw the cell and planned for it
    assert plan.holes, "the shipped hole detector found no hole at the face viewing point"
    assert plan.grasps, "the shipped grasp network found no grasp at the platform viewing point"
    assert plan.view_steps
    # Every matched grasp's cycle is planned (or refused with its reason), with the run's own planners: the pick
    # from P2, the move to P3 and the fill.
    assert plan.cycles, plan.violations
    for cycle in plan.cycles:
        names = [s.name for s in cycle.steps]
        for a, b in [("pick", "lift"), ("lift", "clearance_P3"), ("clearance_P3", "insert"), ("insert", "retract")]:
            assert names.index(a) < names.index(b)
    text = plan.format()
    assert "face_view_P1" in text and "platform_view_P2" in text
    # The reach survey of the same views: every hole seen and every cartridge seen, each with a verdict.
    assert plan.survey is not None and len(plan.survey.holes) == len(plan.holes)
    assert len(plan.survey.cartridges) == len(plan.grasps) and "reach survey" in text
    assert all(h.chargeable or h.reason for h in plan.survey.holes)
    json.dumps(plan.to_dict())


def test_remote_perception_plans_the_same_run_as_in_process(field_calibration: tuple[Path, dict]) -> None:
    """`--remote HOST:PORT`: the controller plans the same cycles through the service as with local models."""
    from graspfill.holes.localize import HoleLocalizer
    from graspfill.service.server import InferenceServer
    from graspfill.wiring import perception

    path, _ = field_calibration
    local = perception(DEFAULT_GRASP_MODEL, DEFAULT_HOLE_MODEL)
    server = InferenceServer(local.grasp_detector, local.hole_detector, HoleLocalizer().localize, port=0)
    port = server.start()
    try:
        remote_plan = dry_run_job(FIELD, 0, calib=path, remote=f"127.0.0.1:{port}")
    finally:
        server.stop()
        local.close()
    local_plan = dry_run_job(FIELD, 0, calib=path)
    remote, local_ = remote_plan.to_dict(), local_plan.to_dict()
    for plan in (remote, local_):
        plan["survey"].pop("seconds")  # how long the survey took, not what it planned
    assert remote == local_


@pytest.mark.slow
def test_a_short_run_charges_a_hole_with_the_shipped_models(short_field_run: dict) -> None:
    """The main job, scored by the judge: at least one cartridge grasped and filled within the paper's criteria."""
    out, record = short_field_run["out"], short_field_run["record"]
    assert (out / "run.json").is_file()
    assert record["holes_detected"] > 0
    assert record["cartridges"], record["summary"]
    assert any(c["fill_ok"] for c in record["cartridges"]), record["cartridges"]
    assert list((out / "detections").glob("holes_*.png"))
    assert record["calibration"]["translation_error_mm"] < 2.0
