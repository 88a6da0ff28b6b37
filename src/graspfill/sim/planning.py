"""A collision model of the arm, its gripper and the static cell, for a robot that has none of its own.

The simulated arm answers `collision_free` from the world it moves in. A real UR (and `URRobot` on the
simulated cell) cannot: its controller knows its joint limits and safety planes, not the face or the
platform. Planning without the cell's geometry lets the controller choose IK branches and paths that sweep a
forearm through the face, which the real arm then meets as a protective stop.

`CellModel` is the planning model: a MuJoCo model of the cell built from the scenario, as commissioned (the
same geometry the cell was built with, which on a real cell is what the commissioning survey measures), with
its own data, never stepped. Queries place the arm at the asked configuration and the fingers at the asked
opening (or the gripper's last reading), and probe as the simulated arm does. Loose objects are not part of
it: the controller knows them only from what it has seen, and passes those as obstacles.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from graspfill.config import Scenario
from graspfill.frames import Matrix4
from graspfill.sim.robot import SimRobot
from graspfill.sim.scene import Cell, build_cell

Joints = NDArray[np.float64]


class CellModel:
    """`collision_free` (and `joint_path_clear`) of the arm at a configuration against the static cell.

    `opening()` gives the fingers' present opening in metres, used where a query does not say (a robot's
    gripper; the planning model cannot see it)."""

    def __init__(self, cell: Cell, opening: Callable[[], float]) -> None:
        self.cell = cell
        self._robot = SimRobot.from_cell(cell)
        self._opening = opening

    @classmethod
    def of_scenario(
        cls, scenario: Scenario, seed: int, opening: Callable[[], float], *, calibration_board: bool = True
    ) -> CellModel:
        """The planning model of the cell that `graspfill.sim.scene.build_cell(scenario, seed)` builds."""
        return cls(build_cell(scenario, seed, with_arm=True, calibration_board=calibration_board), opening)

    def collision_free(
        self,
        q: Joints,
        *,
        gripper_width: float | None = None,
        held_cylinder: tuple[float, float, Matrix4] | None = None,
        held_vs_cell: bool = True,
        obstacles: Sequence[tuple[float, float, Matrix4]] = (),
        obstacles_vs_fingers: bool = False,
        upper_arm_keep_out: tuple[NDArray[np.float64], Matrix4] | None = None,
        hand_keep_out: bool = False,
    ) -> bool:
        """As `SimRobot.collision_free`, on the planning model (no ground-truth `held` body: a real cell has
        none)."""
        width = self._opening() if gripper_width is None else gripper_width
        return self._robot.collision_free(
            np.asarray(q, dtype=float),
            gripper_width=float(width),
            held_cylinder=held_cylinder,
            held_vs_cell=held_vs_cell,
            obstacles=obstacles,
            obstacles_vs_fingers=obstacles_vs_fingers,
            upper_arm_keep_out=upper_arm_keep_out,
            hand_keep_out=hand_keep_out,
        )

    def joint_path_clear(self, q_from: Joints, q_to: Joints, *, samples: int = 20) -> bool:
        """`collision_free` at evenly spaced points of the straight joint-space path (what moveJ does)."""
        q0, q1 = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
        return all(self.collision_free(q0 + (q1 - q0) * u) for u in np.linspace(0.0, 1.0, samples))
