"""The hardware backends on the simulated cell: `URRobot`, `RobotiqGripper` and `RealSenseCamera`, unchanged,
each talking to a stand-in that the MuJoCo cell drives.

- arm: `URRobot` over the RTDE stand-in's interfaces, whose controller is `SimArmController` (the simulated
  UR3 executes the moves and answers IK; its protective stop is the UR's safety mode);
- gripper: `RobotiqGripper` over a real loopback socket to `UrcapServer`, whose fingers are `SimFingers`
  (the simulated 2F-85's registers);
- camera: `RealSenseCamera` reading `SoftwareD435`, pyrealsense2's software device fed with `SimCamera`
  renders (z16 depth in the library's depth units, rgb8 colour, the library's alignment and intrinsics).

Scoring code may read the cell (`HilCell.cell`) under `truth_lock`, the physics' lock; nothing handed to the
controller does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from threading import RLock

import numpy as np
from numpy.typing import NDArray

from graspfill.config import MotionLimits, Scenario
from graspfill.errors import HardwareError
from graspfill.hardware.realsense import RealSenseCamera
from graspfill.hardware.robotiq import RobotiqGripper
from graspfill.hardware.rs_software import SoftwareD435
from graspfill.hardware.tool import ROBOTIQ_2F85, Tool
from graspfill.hardware.ur import URRobot
from graspfill.hil.rtde_standin import RtdeControlStandIn, RtdeReceiveStandIn
from graspfill.hil.sim_fingers import SimFingers
from graspfill.hil.sim_rtde import SimArmController
from graspfill.hil.urcap_server import UrcapServer
from graspfill.sim.camera import SimCamera
from graspfill.sim.planning import CellModel
from graspfill.sim.robot import SimRobot
from graspfill.sim.scene import Cell, build_cell

HOST = "127.0.0.1"
WATCHDOG_HZ = 0.25
"""The RTDE watchdog on this path: on, but at 0.25 Hz, not URRobot's 10 Hz. The world steps, renders and plans
its moves in this process (a moveL's path is planned inside the call that starts it), so on a 2-core machine
shared with other jobs a kick was measured arriving up to 1.7 s late with nothing wrong with the backends. The
watchdog's own semantics are tested at real rates in tests/hardware/test_ur.py."""


@dataclass
class HilCell:
    """A simulated cell behind the hardware backends. `close()` shuts both sides down."""

    cell: Cell
    arm: SimArmController
    fingers: SimFingers
    server: UrcapServer
    control: RtdeControlStandIn
    receive: RtdeReceiveStandIn
    robot: URRobot
    gripper: RobotiqGripper
    camera: RealSenseCamera
    closers: list[Callable[[], None]] = field(default_factory=list)

    @property
    def truth_lock(self) -> RLock:
        """Hold it while reading the cell: the physics steps from the backends' threads."""
        return self.arm.lock  # type: ignore[no-any-return]

    def motion_calls(self) -> list[str]:
        """The motion commands that reached the RTDE controller (moveL, moveJ, speedL, ...), in order."""
        return [name for which, name, _ in self.arm.calls if which == "control" and name in MOTION_CALLS]

    def open_receive(self) -> RtdeReceiveStandIn:
        """Another RTDE receive interface to the same controller (the state trace's)."""
        return RtdeReceiveStandIn(self.arm)

    def summary(self) -> dict[str, object]:
        """What the stand-ins saw, for the run record: the commands that reached them and why the simulated arm
        stopped itself, if it did (scoring-side knowledge: the backends only saw the UR's safety mode)."""
        with self.truth_lock:
            return {
                "motion_commands": len(self.motion_calls()),
                "gripper_sets": len(self.fingers.sets),
                "safety_mode": self.arm.safety_mode,
                "sim_stop_reason": self.arm.stepper.stop_reason,
            }

    def close(self) -> None:
        for close in reversed(self.closers):
            close()
        self.closers.clear()


MOTION_CALLS = frozenset(
    {"moveL", "moveJ", "speedL", "speedJ", "servoL", "servoJ", "moveUntilContact", "stopL", "stopJ"}
)


def hil_cell(
    scenario: Scenario,
    seed: int,
    limits: MotionLimits,
    *,
    execute: bool = True,
    activate_gripper: bool = True,
    time_scale: float = 1.0,
    calibration_board: bool = True,
) -> HilCell:
    """Build the cell of `scenario` and `seed` with the arm at home, and the three backends on it. Without
    `execute`, `URRobot` checks every move and sends none; without `activate_gripper`, the gripper is left as
    it is (a dry run touches no register)."""
    cell = build_cell(scenario, seed, with_arm=True, calibration_board=calibration_board)
    sim_robot = SimRobot.from_cell(cell)
    sim_robot.set_joint_positions(sim_robot.home_q)
    arm = SimArmController(sim_robot, time_scale=time_scale)
    fingers = SimFingers(arm)
    closers: list[Callable[[], None]] = []
    sim_camera = SimCamera(cell)
    closers.append(sim_camera.close)
    server = UrcapServer(fingers)
    closers.append(server.close)
    control, receive = RtdeControlStandIn(arm), RtdeReceiveStandIn(arm)
    try:
        robot = URRobot(
            HOST,
            limits,
            tool=_tool_of(cell),
            control_factory=lambda _host: control,
            receive_factory=lambda _host: receive,
            dry_run=not execute,
            watchdog_hz=WATCHDOG_HZ,
            # The cell as commissioned: its own model, built from the scenario as the cell was (a real cell's
            # comes from its survey); the fingers as the gripper last reported them.
            collision_model=CellModel.of_scenario(
                scenario, seed, lambda: gripper.last_width(), calibration_board=calibration_board
            ),
        )
        closers.append(robot.close)
        # The simulated gripper's finger stops are known: they are what `graspfill gripper calibrate` records.
        gripper = RobotiqGripper(
            HOST,
            server.port,
            open_position=fingers.open_stop,
            closed_position=fingers.closed_stop,
            activate=activate_gripper,
        )
        closers.append(gripper.disconnect)

        def render() -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
            arm.advance()
            with arm.lock:
                frame = sim_camera.capture()
            return frame.rgb, frame.depth

        camera = RealSenseCamera(robot, source=SoftwareD435(render, sim_camera.intrinsics))
        closers.append(camera.close)
    except BaseException:
        for close in reversed(closers):
            close()
        raise
    return HilCell(cell, arm, fingers, server, control, receive, robot, gripper, camera, closers)


def _tool_of(cell: Cell) -> Tool:
    """The 2F-85 as URRobot sets it up (payload, TCP), with the simulated fingers' TCP."""
    T = np.asarray(cell.arm.T_tool_tcp, dtype=float)  # type: ignore[attr-defined]
    if not np.allclose(T[:3, :3], np.eye(3)) or not np.allclose(T[:2, 3], 0.0):
        raise HardwareError("the simulated gripper's TCP is not on the flange axis; URRobot's Tool cannot say it")
    return Tool(mass_kg=ROBOTIQ_2F85.mass_kg, cog=ROBOTIQ_2F85.cog, fingertip_z=float(T[2, 3]))
