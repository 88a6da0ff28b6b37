"""Feasibility's own checks: how densely a straight move's arm is probed for collisions (`trace_line`), and how a
joint limit is told."""

from __future__ import annotations

import time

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


def _feasibility(ik, probe: Probe, joint_range: np.ndarray | None = None) -> Feasibility:
    abilities = RobotAbilities(
        inverse_kinematics=ik, joint_ik=None, forward_kinematics=None, ik_branches=None, collision_free=probe,
        collision_keywords=None, move_linear_path=None, rotation_radius=0.0, joint_range=joint_range,
        max_joint_speed=None, held_base_radius=0.0,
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


def test_a_joint_limit_refusal_names_the_joint_and_its_angle() -> None:
    limits = np.tile([-2 * np.pi, 2 * np.pi], (6, 1))
    feasibility = _feasibility(None, Probe(), limits)
    q = np.deg2rad([10.0, -90.0, 80.0, -90.0, -90.0, 355.0])
    assert not feasibility.within_limits(q)
    assert feasibility.nearest_limit(q) == "joint 6 at 355 deg, its range -360 to 360"


def test_the_compute_clock_counts_nested_timings_once() -> None:
    clock = Clock()
    t0 = time.perf_counter()
    with clock.timing():
        time.sleep(0.02)
        clock.timed(lambda: time.sleep(0.02))  # a check timing itself inside a timed survey
    outer = time.perf_counter() - t0
    assert 0.039 < clock.total <= outer  # counted twice it would be about outer + 0.02
    before = clock.total
    clock.timed(lambda: time.sleep(0.01))
    assert clock.total >= before + 0.009
