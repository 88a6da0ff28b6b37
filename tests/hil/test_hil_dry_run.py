"""`run --dry-run` on the hardware path: a frame where the arm stands, perception, every cycle planned and
checked, the plan and images written; no motion command reaches the RTDE controller, no SET the gripper."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyrealsense2", reason="pyrealsense2 does not load here (needs libusb-1.0: scripts/setup.sh)")

from graspfill.config import CalibrationResult, load_scenario
from graspfill.hw_runner import dry_run_here
from graspfill.wiring import DEFAULT_GRASP_MODEL, DEFAULT_HOLE_MODEL, hil_devices, perception

FIELD = Path(__file__).resolve().parents[2] / "scenarios" / "field.yaml"


def test_the_hardware_dry_run_moves_nothing_and_sets_no_gripper_register(tmp_path: Path) -> None:
    scenario = load_scenario(FIELD)
    senses = perception(DEFAULT_GRASP_MODEL, DEFAULT_HOLE_MODEL)  # before the first render (see runner.run_job)
    devices = hil_devices(scenario, 0, execute=False)
    hil = devices.stand_ins
    try:
        # The mount as designed: the dry run needs a calibration, not a good one.
        mount = CalibrationResult(
            T_tool_camera=hil.cell.arm.T_tool_camera_nominal.tolist(), method="nominal", n_views=0
        )
        q0 = hil.arm.stepper.q()
        plan = dry_run_here(devices, senses, mount, scenario, tmp_path)
        # The robot was asked (safety limits, IK): the checks ran on the controller...
        asked = {name for which, name, _ in hil.arm.calls if which == "control"}
        assert {"isPoseWithinSafetyLimits", "getInverseKinematicsHasSolution"} <= asked
        # ...and nothing moved: no motion command, no gripper SET (not even the activation), the arm where it was.
        assert hil.motion_calls() == []
        assert hil.fingers.sets == [] and not [c for c in hil.server.commands if c.startswith("SET")]
        assert hil.fingers.regs["STA"] == 0  # never activated
        assert np.abs(hil.arm.stepper.q() - q0).max() < 1e-4
        assert devices.robot.dry_run_moves == []
    finally:
        devices.close()
        senses.close()
    assert plan.view_steps
    written = json.loads((tmp_path / "plan.json").read_text())
    assert written["view_steps"] and "violations" in written
    assert (tmp_path / "frame.png").is_file()
    assert list((tmp_path / "detections").glob("*.png"))
