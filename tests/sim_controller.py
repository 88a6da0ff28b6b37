"""A task controller on a simulated cell's devices, without perception: for tests of its planners and checks."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from graspfill.config import Scenario
from graspfill.control.controller import TaskController
from graspfill.control.settings import ControllerConfig
from graspfill.wiring import simulated_devices


@contextmanager
def sim_controller(scenario: Scenario, seed: int) -> Iterator[tuple[TaskController, Any]]:
    """The controller on the simulated cell of `scenario` at `seed` (the true hand-eye transform, no detectors),
    and the devices; closed on leaving."""
    devices = simulated_devices(scenario, seed, calibration_board=False)
    try:
        cell = devices.sim_cell
        ctrl = TaskController(
            devices.robot, devices.gripper, devices.camera, None, None, None, cell.arm.T_tool_camera_true,  # type: ignore[arg-type]
            scenario.cell, ControllerConfig.for_scenario(scenario, geometry=cell.arm),
        )  # fmt: skip
        yield ctrl, devices
    finally:
        devices.close()
