"""Rendering: depth of a known plane, the pinhole model, the D435i noise model and SimCamera."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from graspfill.config import load_scenario
from graspfill.frames import Intrinsics, invert, look_at, rotation_about, transform_points
from graspfill.interfaces import Camera, RGBDFrame
from graspfill.sim.camera import CellRenderer, SimCamera, flange_pose
from graspfill.sim.noise import D435iNoise
from graspfill.sim.scene import build_cell

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def flat_cell():
    """The field cell with no relief, so the face is an exact plane (between the holes)."""
    scenario = load_scenario(ROOT / "scenarios" / "field.yaml")
    scenario = scenario.model_copy(update={"face": scenario.face.model_copy(update={"relief_mm": 0.0})})
    return build_cell(scenario, seed=11, with_arm=False)


@pytest.mark.parametrize("incline_deg", [0.0, 35.0])
def test_depth_of_a_known_plane_within_1mm(flat_cell, incline_deg: float) -> None:
    truth = flat_cell.truth
    T_wf = truth.T_world_face
    # Aim between the two rows of holes, tilted about the face's x axis: every pixel sees the face plane or a hole.
    target = T_wf[:3, 3] + T_wf[:3, 0] * 0.055
    direction = rotation_about(T_wf[:3, 0], math.radians(incline_deg)) @ T_wf[:3, 2]
    T_wc = look_at(target - direction * 0.3, target, up=T_wf[:3, 1])
    with CellRenderer(flat_cell.model, 160, 120) as r:
        out = r.render(flat_cell.data, T_world_camera=T_wc, fovy_deg=42.5, segmentation=True)
    assert out.depth is not None and out.segmentation is not None
    skin = flat_cell.model.geom("face_skin").id
    on_plane = out.segmentation == skin
    assert on_plane.mean() > 0.7
    v, u = np.nonzero(on_plane)
    points = transform_points(
        invert(T_wf) @ out.T_world_camera, out.intrinsics.deproject(np.column_stack([u, v]), out.depth[v, u])
    )
    # The visible skin is 0.2 mm in front of the face surface.
    assert np.abs(points[:, 2] + 0.0002).max() < 0.001
    # Along the optical axis, the centre ray meets the plane at 0.3 m (depth is z, not the ray length).
    assert out.depth[60, 80] == pytest.approx(0.3 - 0.0002 / math.cos(math.radians(incline_deg)), abs=0.001)


def test_principal_point_and_focal_length() -> None:
    intr = Intrinsics.from_fovy(math.radians(42.5), 640, 480)
    assert (intr.cx, intr.cy) == (319.5, 239.5)
    assert intr.fy == pytest.approx(240 / math.tan(math.radians(21.25)))


def test_hole_rim_projects_onto_the_hole(flat_cell) -> None:
    """A hole's true rim centre, projected with the render's intrinsics, lands inside that hole's pixels."""
    T_wc = flat_cell.T_world_view_face
    with CellRenderer(flat_cell.model, 320, 240) as r:
        out = r.render(flat_cell.data, T_world_camera=T_wc, fovy_deg=42.5, segmentation=True)
    assert out.segmentation is not None
    names = {i: flat_cell.model.geom(i).name for i in range(flat_cell.model.ngeom)}
    T_cw = invert(out.T_world_camera)
    for hole in flat_cell.truth.holes:
        u, v = out.intrinsics.project(transform_points(T_cw, hole.rim_center))
        seen = names.get(int(out.segmentation[round(v), round(u)]), "")
        assert seen.startswith(f"{hole.name}_"), (hole.name, seen)


def test_d435i_noise_grows_with_distance_squared_and_is_quantised() -> None:
    noise = D435iNoise()
    rgb = np.full((120, 160, 3), 150, np.uint8)
    stds = []
    for z in (0.3, 0.9):
        depth = np.full((120, 160), z, np.float32)
        noisy = noise.apply(depth, rgb, np.random.default_rng(0))
        valid = noisy > 0
        assert valid.mean() > 0.95
        assert np.allclose(noisy[valid] * 1000, np.round(noisy[valid] * 1000), atol=1e-3)
        stds.append(float((noisy[valid] - z).std()))
    assert stds[1] / stds[0] == pytest.approx(9.0, rel=0.35)
    # Dark surfaces and depth edges return nothing.
    depth = np.full((120, 160), 0.4, np.float32)
    depth[:, 80:] = 0.6
    rgb[:40] = 5
    noisy = noise.apply(depth, rgb, np.random.default_rng(1))
    assert (noisy[:40] == 0).mean() > 0.7
    assert (noisy[50:, 79:81] == 0).mean() > 0.8
    assert (noisy[50:, 10:70] > 0).mean() > 0.95


def test_sim_camera_captures_a_frame_with_the_flange_pose() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "lab.yaml")
    cell = build_cell(scenario, seed=4)
    assert flange_pose(cell.model, cell.data) is not None, "the cell has no arm"
    with SimCamera(cell, width=96, height=72) as camera:
        assert isinstance(camera, Camera)
        frame = camera.capture()
        again = camera.capture()
    assert isinstance(frame, RGBDFrame)
    assert frame.rgb.shape == (72, 96, 3) and frame.depth.dtype == np.float32
    assert np.allclose(frame.T_base_tool, flange_pose(cell.model, cell.data))
    assert frame.intrinsics.fy == pytest.approx(
        36 / math.tan(math.radians(cell.model.camera("wrist_camera").fovy[0] / 2))
    )
    assert not np.array_equal(frame.depth, again.depth)  # fresh noise per capture
    assert np.array_equal(frame.rgb, again.rgb)
