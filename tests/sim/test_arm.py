"""The UR3 model: forward kinematics from the DH parameters, the camera mount, the gripper's build."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from graspfill.config import HOME_FLANGE, load_scenario
from graspfill.frames import invert, rotation_angle_between
from graspfill.sim.arm import (
    GRIPPER_STROKE,
    UR3_HOME,
    add_arm,
    camera_pose_cv,
    flange_pose,
    nominal_T_tool_camera,
    ur3_forward_kinematics,
)

ROOT = Path(__file__).resolve().parents[2]


def _bare_arm(seed: int = 0, scenario: str = "lab") -> tuple[mujoco.MjModel, mujoco.MjData, object]:
    spec = mujoco.MjSpec()
    info = add_arm(
        spec, scenario=load_scenario(ROOT / "scenarios" / f"{scenario}.yaml"), rng=np.random.default_rng(seed)
    )
    model = spec.compile()
    return model, mujoco.MjData(model), info


def test_flange_follows_the_dh_chain_and_ur3_dimensions() -> None:
    model, data, info = _bare_arm()
    rng = np.random.default_rng(1)
    for q in [np.zeros(6), UR3_HOME, *rng.uniform(-3, 3, size=(5, 6))]:
        data.qpos[:6] = q
        mujoco.mj_forward(model, data)
        assert np.allclose(flange_pose(model, data), ur3_forward_kinematics(q), atol=1e-9)
    # Stretched out (all zero): a2 + a3 = 457 mm along -x, d4 + d6 = 194 mm to the side, d1 - d5 = 67 mm up.
    T0 = ur3_forward_kinematics(np.zeros(6))
    assert T0[:3, 3] == pytest.approx([-0.45690, -0.19425, 0.06655], abs=1e-5)
    assert info.joint_names == ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
    assert np.rad2deg(info.max_joint_speed).tolist() == [180, 180, 180, 360, 360, 360]
    assert 9.0 < model.body_mass[1:].sum() < 13.0  # UR3 11 kg + gripper about 1 kg (world body excluded)


def test_the_configuration_s_home_flange_is_the_arm_s() -> None:
    """`config.HOME_FLANGE`, which keeps a variety cell's face wall clear of the robot at home, is where the
    flange is at the arm's home joint angles."""
    assert ur3_forward_kinematics(UR3_HOME)[:3, 3] == pytest.approx(HOME_FLANGE, abs=1e-3)


def test_wrist_camera_mount_is_perturbed_and_known_only_as_truth() -> None:
    model, data, info = _bare_arm(seed=5)
    data.qpos[:6] = UR3_HOME
    mujoco.mj_forward(model, data)
    T_tool_cam = invert(flange_pose(model, data)) @ camera_pose_cv(model, data)
    assert np.allclose(T_tool_cam, info.T_tool_camera_true, atol=1e-9)
    nominal = nominal_T_tool_camera()
    shift = np.linalg.norm(info.T_tool_camera_true[:3, 3] - nominal[:3, 3])
    turn = np.rad2deg(rotation_angle_between(info.T_tool_camera_true[:3, :3], nominal[:3, :3]))
    assert 0 < shift <= 0.005 * np.sqrt(3) and 0 < turn <= 1.5
    # the camera looks along the tool axis, toed in by ~10 deg, from 7 cm beside it
    assert np.rad2deg(np.arccos(nominal[2, 2])) == pytest.approx(10.0)
    assert np.linalg.norm(nominal[:2, 3]) == pytest.approx(0.07)
    # same rng seed, same mount; another seed, another mount
    assert np.array_equal(_bare_arm(seed=5)[2].T_tool_camera_true, info.T_tool_camera_true)
    assert not np.allclose(_bare_arm(seed=6)[2].T_tool_camera_true, info.T_tool_camera_true)
    cam = model.camera("wrist_camera")
    assert cam.fovy[0] == pytest.approx(load_scenario(ROOT / "scenarios" / "lab.yaml").camera.fovy_deg)


@pytest.mark.parametrize("scenario", ["field", "lab"])
def test_gripper_is_sized_so_closed_tips_fit_the_smallest_hole(scenario: str) -> None:
    sc = load_scenario(ROOT / "scenarios" / f"{scenario}.yaml")
    model, data, info = _bare_arm(scenario=scenario)
    geo = info.gripper
    smallest = min(sc.face.holes.diameters_mm) / 1000.0
    assert np.hypot(*geo.closed_tip_size) < smallest  # the push to depth puts the closed tips into the hole
    assert info.max_width == GRIPPER_STROKE == 0.085
    pad = model.geom(info.pad_geoms[0])
    assert pad.friction.tolist() == pytest.approx([1.5, 0.05, 0.0001])
    assert int(pad.condim[0]) == 4 and pad.solref.tolist() == pytest.approx([0.004, 1.0])
    # open: the pads are 85 mm apart, and the tcp is midway between them
    mujoco.mj_forward(model, data)
    left, right = (data.geom(n).xpos for n in info.pad_geoms)
    tcp = data.site(info.tcp_site).xpos
    assert np.linalg.norm(left - right) - geo.pad_thickness == pytest.approx(GRIPPER_STROKE, abs=1e-9)
    assert np.allclose((left + right) / 2, tcp, atol=1e-9)
