"""The judge scores from ground truth: fills of cartridges placed at known depths and offsets, and grasps."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from graspfill.config import load_scenario
from graspfill.errors import InputError
from graspfill.frames import make_transform
from graspfill.sim.judge import cartridges_on_platform, judge_fill, judge_grasp
from graspfill.sim.robot import make_sim_robot
from graspfill.sim.scene import build_cell

ROOT = Path(__file__).resolve().parents[2]


def _place(cell: object, body: str, T: np.ndarray) -> None:
    """Teleport a free cartridge (no physics)."""
    model, data = cell.model, cell.data  # type: ignore[attr-defined]
    adr = model.jnt_qposadr[model.body_jntadr[model.body(body).id]]
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3]).reshape(9))
    data.qpos[adr : adr + 3] = T[:3, 3]
    data.qpos[adr + 3 : adr + 7] = q
    mujoco.mj_forward(model, data)


@pytest.fixture(scope="module")
def lab_cell() -> object:
    return build_cell(load_scenario(ROOT / "scenarios" / "lab.yaml"), seed=11)


def _in_hole(cell: object, hole: int, depth: float, radial: float) -> tuple[str, object]:
    """Cartridge 0 on the hole's axis (shifted `radial` across it), its rear face `depth` below the surface."""
    truth = cell.truth  # type: ignore[attr-defined]
    c, h = truth.cartridges[0], truth.holes[hole]
    T_hole = h.T_world_hole
    centre = T_hole @ np.array([radial, 0.0, depth + c.length / 2, 1.0])
    _place(cell, c.body, make_transform(T_hole[:3, :3], centre[:3]))
    return c.body, h


@pytest.mark.parametrize(
    ("depth_mm", "radial_mm", "ok", "why"),
    [
        (5.0, 0.0, True, "at depth"),
        (6.5, 2.0, True, "at depth"),
        (2.6, 0.0, False, "depth off by -2.4"),
        (9.0, 0.0, False, "depth off by +4.0"),
        (3.2, 2.4, True, "at depth"),
    ],
)
def test_fill_criteria_are_the_papers(lab_cell: object, depth_mm: float, radial_mm: float, ok: bool, why: str) -> None:
    # lab holes: target 5 mm below the surface; 7 mm cartridge in a 12 mm hole leaves 2.5 mm of radial play
    body, hole = _in_hole(lab_cell, 0, depth_mm / 1000, radial_mm / 1000)
    j = judge_fill(lab_cell, body, hole.name)
    assert j.depth_mm == pytest.approx(depth_mm, abs=1e-6)
    assert j.depth_error_mm == pytest.approx(depth_mm - hole.target_charge_depth * 1000, abs=1e-6)
    assert j.centre_error_mm == pytest.approx(radial_mm, abs=1e-6)
    assert j.ok is ok and j.inside and why in j.reason


def test_fill_outside_the_hole_and_off_centre(lab_cell: object) -> None:
    body, hole = _in_hole(lab_cell, 0, -0.010, 0.0)  # rear end still 10 mm out
    j = judge_fill(lab_cell, body, hole.name)
    assert not j.ok and not j.inside and j.depth_mm == pytest.approx(-10.0)
    j = judge_fill(lab_cell, body, hole.name, centre_tolerance_mm=0.0)
    assert not j.ok
    body, hole = _in_hole(lab_cell, 0, 0.005, 0.0)
    assert not judge_fill(lab_cell, body, hole.name, centre_tolerance_mm=-1.0).ok  # centre criterion is applied
    with pytest.raises(InputError):
        judge_fill(lab_cell, body, "hole_99")


def test_grasp_needs_a_cartridge_between_both_pads_lifted(lab_cell: object) -> None:
    cell = build_cell(load_scenario(ROOT / "scenarios" / "lab.yaml"), seed=11)
    robot, gripper = make_sim_robot(cell.model, cell.data, cell.arm)
    robot.set_joint_positions(cell.arm.home_q)
    j = judge_grasp(cell)
    assert not j.ok and j.cartridge is None and not j.held
    # pick cartridge 0 from above at its centre with the true pose (the judge is scored, not tested for skill)
    truth, geo = cell.truth, cell.arm.gripper
    T_c = truth.T_world_cartridge(0)
    x = T_c[:3, 2] * np.array([1, 1, 0])
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, -1.0])
    tcp = T_c[:3, 3] + np.array([0, 0, max(0.0, geo.pad_half_length + 0.0025 - truth.cartridges[0].diameter / 2)])
    T_tcp = make_transform(np.column_stack([x, np.cross(z, x), z]), tcp)
    T_grasp = T_tcp @ np.linalg.inv(cell.arm.T_tool_tcp)
    T_above = T_grasp.copy()
    T_above[2, 3] += 0.15
    gripper.open(0.03)
    robot.move_joints(robot.inverse_kinematics(T_above), 2.0, 4.0)
    robot.move_linear(T_grasp, 0.05, 1.0)
    gripper.close(force=20.0)
    j = judge_grasp(cell)
    assert not j.ok and j.cartridge == truth.cartridges[0].body and "platform" in j.reason  # not lifted yet
    robot.move_linear(T_above, 0.1, 1.0)
    j = judge_grasp(cell)
    assert j.ok and j.held and j.cartridge == truth.cartridges[0].body and j.offset_mm < 1.0
    assert judge_grasp(cell, tolerance_mm=j.offset_mm / 2).ok is (j.offset_mm == 0.0)


def test_centre_tolerance_widens_to_the_free_play_of_a_wide_hole() -> None:
    from graspfill.sim.judge import FILL_CENTRE_TOLERANCE_MM, free_play_tolerance_mm

    # field: 32 mm cartridge in a 45 mm hole rests 6.5 mm off the axis; the paper's bench 2.5 mm
    assert free_play_tolerance_mm(0.045, 0.032) == pytest.approx(7.0)
    assert max(FILL_CENTRE_TOLERANCE_MM, free_play_tolerance_mm(0.014, 0.009)) == FILL_CENTRE_TOLERANCE_MM


def test_cartridges_on_the_platform_are_the_ones_not_moved_off_it() -> None:
    cell = build_cell(load_scenario(ROOT / "scenarios" / "lab.yaml"), seed=12)
    bodies = [c.body for c in cell.truth.cartridges]
    assert cartridges_on_platform(cell) == bodies  # as laid out
    body, _ = _in_hole(cell, 1, 0.005, 0.0)  # cartridge 0 charged
    assert cartridges_on_platform(cell) == bodies[1:] and body == bodies[0]
