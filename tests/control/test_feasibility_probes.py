"""How densely a straight move's arm is probed for collisions (`Feasibility.trace_line`)."""

from __future__ import annotations

import numpy as np

from graspfill.config import CellSpec
from graspfill.control.abilities import RobotAbilities
from graspfill.control.feasibility import Feasibility, Scene
from graspfill.control.pacing import Clock, Pacing
from graspfill.control.settings import ControllerConfig
from graspfill.frames import make_transform


class Probe:
    """A collision check that records where it was asked and finds everything clear."""

    def __init__(self) -> None:
        self.probed: list[np.ndarray] = []

    def __call__(self, q, **_kw) -> bool:
        self.probed.append(np.asarray(q, dtype=float).copy())
        return True


def _feasibility(ik, probe: Probe) -> Feasibility:
    abilities = RobotAbilities(
        inverse_kinematics=ik, joint_ik=None, forward_kinematics=None, ik_branches=None, collision_free=probe,
        collision_keywords=None, move_linear_path=None, rotation_radius=0.0, joint_range=None, max_joint_speed=None,
        held_base_radius=0.0,
    )  # fmt: skip
    cell, config = CellSpec(), ControllerConfig()
    return Feasibility(None, abilities, cell, config, Pacing(cell, config), Clock(), 0.085)  # type: ignore[arg-type]


def test_the_arm_is_probed_by_its_joint_travel_not_only_by_the_tool_s() -> None:
    """4 cm of straight move is 8-9 samples of 5 mm: every fourth is probed where the arm moves little, every one
    where a joint swings 0.2 rad a sample (near a singularity the upper arm sweeps far between two probes)."""
    T_a = make_transform(translation=(0.30, 0.0, 0.2))
    T_b = make_transform(translation=(0.34, 0.0, 0.2))

    def ik_gain(gain: float):
        return lambda T, _q: np.array([gain * float(np.asarray(T)[0, 3]), 0.0, 0.0, 0.0, 0.0, 0.0])

    counts = {}
    for gain in (1.0, 40.0):
        ik, probe = ik_gain(gain), Probe()
        q_end, why = _feasibility(ik, probe).trace_line(T_a, T_b, ik(T_a, None), None, True, Scene(face=None))
        assert why is None and q_end is not None
        counts[gain] = len(probe.probed)
    assert counts[1.0] == 2 and counts[40.0] >= 8
