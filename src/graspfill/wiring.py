"""The one place that chooses the simulated cell or real hardware, and in-process models or the remote service.

Used by the CLI, the runner and the service. It is the only module that imports both `graspfill.sim` and
`graspfill.hardware`; everything downstream sees only the protocols of `graspfill.interfaces`.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from graspfill.config import CalibrationResult, Scenario
from graspfill.control.rig import Localiser
from graspfill.control.types import GripperGeometry
from graspfill.errors import ConfigError, HardwareError
from graspfill.interfaces import (
    Camera,
    GraspDetector,
    Gripper,
    HoleDetector,
    Robot,
)

if TYPE_CHECKING:
    from graspfill.control.controller import TaskController
    from graspfill.control.records import Hooks
    from graspfill.service.client import Remote

REPO_ROOT = Path(__file__).resolve().parents[2]
MODELS_DIR = REPO_ROOT / "models"
DEFAULT_GRASP_MODEL = MODELS_DIR / "explosive-simam-grcnn"
DEFAULT_HOLE_MODEL = MODELS_DIR / "holes-yolov8n"


ROBOTIQ_2F85_ON_UR = GripperGeometry.with_opening_along("y", 0.163)
"""A 2F-85 on the UR flange through its coupling: fingers open along tool y, pads ~163 mm out along tool z."""


@dataclass
class Devices:
    """The camera, robot and gripper of one cell, and whatever must be closed at the end."""

    robot: Robot
    gripper: Gripper
    camera: Camera
    geometry: GripperGeometry = field(default_factory=GripperGeometry)
    """The gripper's fingers as the controller plans with them."""
    T_home: Any = None
    """A flange pose to start and end at (None: wherever the robot is)."""
    sim_cell: Any = None
    """The simulated cell (graspfill.sim.scene.Cell) when simulated; None on hardware. Only scoring code reads it."""
    truth_lock: AbstractContextManager[Any] = field(default_factory=nullcontext)
    """Held while scoring code reads `sim_cell` (on the HIL path the physics steps from the backends' threads)."""
    backend: str = "sim"
    """sim, hil or hardware: which objects were built."""
    stand_ins: Any = None
    """On the HIL path, the stand-ins behind the backends (graspfill.hil.cell.HilCell): for tests and records."""
    open_receive: Callable[[], Any] | None = None
    """Opens another RTDE receive interface to the arm, for the state trace (hardware and HIL; None simulated)."""
    closers: list[Callable[[], None]] = field(default_factory=list)

    def close(self) -> None:
        for close in reversed(self.closers):
            close()
        self.closers.clear()


@dataclass
class Perception:
    grasp_detector: GraspDetector
    hole_detector: HoleDetector
    localiser: Localiser
    description: dict[str, str] = field(default_factory=dict)
    closers: list[Callable[[], None]] = field(default_factory=list)

    def close(self) -> None:
        for close in reversed(self.closers):
            close()
        self.closers.clear()


def simulated_devices(scenario: Scenario, seed: int, *, calibration_board: bool = True) -> Devices:
    """A simulated cell for `scenario` and `seed`, with its wrist camera, UR3 and gripper, the arm at home."""
    from graspfill.sim.camera import SimCamera
    from graspfill.sim.gripper import SimGripper
    from graspfill.sim.robot import SimRobot
    from graspfill.sim.scene import build_cell

    cell = build_cell(scenario, seed, with_arm=True, calibration_board=calibration_board)
    robot = SimRobot.from_cell(cell)
    robot.set_joint_positions(robot.home_q)
    gripper = SimGripper(robot.stepper)
    camera = SimCamera(cell, robot=robot)
    devices = Devices(
        robot=robot,
        gripper=gripper,
        camera=camera,
        geometry=GripperGeometry.from_arm(cell.arm),
        T_home=robot.tool_pose(),
        sim_cell=cell,
    )
    devices.closers.append(camera.close)
    return devices


def hil_devices(
    scenario: Scenario, seed: int, *, execute: bool = True, time_scale: float = 1.0, calibration_board: bool = True
) -> Devices:
    """The hardware backends (URRobot, RobotiqGripper, RealSenseCamera) on the simulated cell of `scenario` and
    `seed` (graspfill.hil.cell). Without `execute` nothing moves and the gripper is not activated.

    Speeds: the arm runs at the scenario's own limits (the `scenario` speed profile), not at the commissioning
    profile a real cell starts with: this path tests the backends and the job, not a new cell, and at 10 % a run
    would take ten times as long."""
    from graspfill.hardware.limits import SpeedProfile, profile_limits
    from graspfill.hil.cell import hil_cell

    limits = profile_limits(scenario.cell.limits, SpeedProfile.SCENARIO)
    hil = hil_cell(
        scenario,
        seed,
        limits,
        execute=execute,
        activate_gripper=execute,
        time_scale=time_scale,
        calibration_board=calibration_board,
    )
    devices = Devices(
        robot=hil.robot,
        gripper=hil.gripper,
        camera=hil.camera,
        geometry=GripperGeometry.from_arm(hil.cell.arm),
        T_home=hil.robot.tool_pose(),
        sim_cell=hil.cell,
        truth_lock=hil.truth_lock,
        backend="hil",
        stand_ins=hil,
        open_receive=hil.open_receive,
    )
    devices.closers.append(hil.close)
    return devices


def hardware_devices(
    robot_host: str,
    camera: str = "realsense",
    *,
    execute: bool = False,
    limits: Any = None,
    speed_profile: str = "commissioning",
    gripper_calibration: Any = None,
) -> Devices:
    """A real UR (ur_rtde), Robotiq 2F-85 (URCap socket) and RealSense. Without `execute` nothing moves.

    The arm runs at `speed_profile` of `limits` (the scenario's): `commissioning` (10 %) unless `scenario` is
    asked for. `gripper_calibration` (config.GripperCalibration) gives the finger stops for the width check."""
    from graspfill.config import MotionLimits
    from graspfill.hardware.limits import profile_limits
    from graspfill.hardware.realsense import RealSenseCamera
    from graspfill.hardware.robotiq import RobotiqGripper
    from graspfill.hardware.ur import URRobot, default_receive_factory

    if camera != "realsense":
        raise ConfigError(f"unknown camera {camera!r}: the hardware backends support 'realsense'")
    if speed_profile not in ("commissioning", "scenario"):
        raise ConfigError(f"unknown speed profile {speed_profile!r}: use commissioning or scenario")
    robot = URRobot(robot_host, profile_limits(limits or MotionLimits(), speed_profile), dry_run=not execute)
    registers = {}
    if gripper_calibration is not None:
        registers = {
            "open_position": gripper_calibration.open_position,
            "closed_position": gripper_calibration.closed_position,
        }
    try:
        gripper = RobotiqGripper(robot_host, activate=execute, **registers)  # a dry run touches no register
        cam = RealSenseCamera(robot)
    except HardwareError:
        robot.close()
        raise
    devices = Devices(
        robot=robot,
        gripper=gripper,
        camera=cam,
        geometry=ROBOTIQ_2F85_ON_UR,
        T_home=robot.tool_pose(),
        backend="hardware",
        open_receive=lambda: default_receive_factory(robot_host),
    )
    for thing in (robot, gripper, cam):
        close = getattr(thing, "close", None)
        if close is not None:
            devices.closers.append(close)
    return devices


def scenario_models(
    scenario: Scenario, grasp_model: Path | str | None = None, hole_model: Path | str | None = None
) -> tuple[Path | str, Path | str]:
    """The grasp and hole model to charge `scenario` with: those given, else the scenario's `models`, else the
    shipped defaults."""
    named = scenario.models
    grasp = grasp_model or (MODELS_DIR / named.grasp if named.grasp else DEFAULT_GRASP_MODEL)
    holes = hole_model or (MODELS_DIR / named.holes if named.holes else DEFAULT_HOLE_MODEL)
    return grasp, holes


def cartridge_diameters(scenario: Scenario) -> tuple[float, ...]:
    """The diameters (metres) of a scenario's cartridge kinds: what a scale-aware grasp model needs to know."""
    return tuple(c.diameter for c in scenario.cartridges)


def perception(
    grasp_model: Path | str = DEFAULT_GRASP_MODEL,
    hole_model: Path | str = DEFAULT_HOLE_MODEL,
    *,
    remote: str | Remote | None = None,
    token: str | None = None,
    inclined: bool = False,
    cartridge_diameters_m: tuple[float, ...] = (),
) -> Perception:
    """The grasp and hole detectors, in process from model folders or through the inference service at `remote`
    (an address with `token`, or a `Remote` with its token file and TLS settings). `cartridge_diameters_m`: the
    cell's cartridge kinds, which a scale-aware grasp model sizes its input from (`cartridge_diameters(scenario)`;
    a remote service is given them when it starts)."""
    from graspfill.holes.localize import HoleLocalizer

    localiser = HoleLocalizer().localize
    if remote:
        from graspfill.service.client import RemoteGraspDetector, RemoteHoleDetector

        grasp = RemoteGraspDetector(remote, token=token)
        holes = RemoteHoleDetector(remote, token=token)
        where = remote if isinstance(remote, str) else remote.address
        p = Perception(grasp, holes, localiser, {"grasp": f"remote {where}", "holes": f"remote {where}"})
        for thing in (grasp, holes):
            close = getattr(thing, "close", None)
            if close is not None:
                p.closers.append(close)
        return p
    from graspfill.grasp.detector import GrcnnGraspDetector
    from graspfill.holes.detector import YoloHoleDetector

    grasp_detector = GrcnnGraspDetector.from_path(grasp_model, cartridge_diameters_m=cartridge_diameters_m)
    hole_detector = YoloHoleDetector.from_path(hole_model)
    if inclined:
        hole_detector = hole_detector.with_options(conf=hole_detector.options.inclined_conf)
    return Perception(grasp_detector, hole_detector, localiser, {"grasp": str(grasp_model), "holes": str(hole_model)})


def build_controller(
    devices: Devices,
    senses: Perception,
    calibration: CalibrationResult,
    scenario: Scenario,
    hooks: Hooks | None = None,
) -> TaskController:
    """The task controller on a cell's devices with the calibrated (never the true) camera mount."""
    from graspfill.control.controller import TaskController
    from graspfill.control.settings import ControllerConfig
    from graspfill.synth.grasps import GRASP_MARGIN  # the shipped grasp models learned openings with this margin

    config = ControllerConfig.for_scenario(scenario, geometry=devices.geometry, grasp_opening_margin=GRASP_MARGIN)
    return TaskController(
        devices.robot,
        devices.gripper,
        devices.camera,
        senses.grasp_detector,
        senses.hole_detector,
        senses.localiser,
        calibration.matrix(),
        scenario.cell,
        config,
        hooks,
        T_home=devices.T_home,
    )
