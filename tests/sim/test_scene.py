"""The cell builder: both scenarios build and render, placement is sane, the same seed gives the same cell."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from graspfill.config import load_scenario
from graspfill.errors import ConfigError
from graspfill.sim.camera import CellRenderer
from graspfill.sim.scene import build_cell

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = {name: load_scenario(ROOT / "scenarios" / f"{name}.yaml") for name in ("field", "lab")}


@pytest.mark.parametrize("name", ["field", "lab"])
def test_scenario_builds_and_renders(name: str) -> None:
    scenario = SCENARIOS[name]
    cell = build_cell(scenario, seed=5)
    truth = cell.truth
    assert len(truth.cartridges) == scenario.cartridge_count
    assert len(truth.holes) == scenario.face.holes.count
    with CellRenderer(cell.model, 96, 72) as r:
        for camera in ("overview", "platform_view", "face_view"):
            out = r.render(cell.data, camera=camera)
            assert out.rgb.shape == (72, 96, 3) and out.rgb.std() > 5.0, camera
            hit = 0.5 if camera == "overview" else 0.95  # the overview also sees the sky
            assert out.depth is not None and (out.depth > 0).mean() > hit, camera

    # Cartridges lie on their side on the platform top, at least 10 mm apart.
    from shapely.geometry import Polygon

    top = scenario.cell.platform_center[2]
    shapes = []
    for k, c in enumerate(truth.cartridges):
        T = truth.T_world_cartridge(k)
        assert T[2, 3] == pytest.approx(top + c.diameter / 2, abs=1e-6)
        assert abs(T[2, 2]) < 1e-9  # axis horizontal
        a, n = T[:2, 2], np.array([-T[1, 2], T[0, 2]])
        ends = [
            T[:2, 3] + sa * a * c.length / 2 + sn * n * c.diameter / 2
            for sa, sn in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        shapes.append(Polygon(ends))
    for p, q in itertools.combinations(shapes, 2):
        assert p.distance(q) >= 0.0099

    # Holes: z into the face (away from the robot), rim centres on the face surface, grid spacing kept.
    normal_in = truth.T_world_face[:3, 2]
    assert normal_in[0] > 0 and math.degrees(math.acos(normal_in[0])) == pytest.approx(truth.face_tilt_deg, abs=1e-6)
    for h in truth.holes:
        assert np.allclose(h.axis, normal_in)
        assert abs((h.rim_center - truth.T_world_face[:3, 3]) @ normal_in) < 1e-9
        assert h.target_charge_depth + max(c.length for c in scenario.cartridges) <= h.depth
    spacing = np.linalg.norm(truth.holes[1].rim_center - truth.holes[0].rim_center)
    assert spacing == pytest.approx(scenario.face.holes.spacing_mm / 1000.0)


def test_a_turned_face_turns_its_holes_and_the_face_view() -> None:
    from graspfill.control.poses import face_view_pose
    from graspfill.frames import rot_z

    scenario = SCENARIOS["field"]
    turned = scenario.model_copy(update={"cell": scenario.cell.model_copy(update={"face_yaw_deg": 30.0})})
    straight, yawed = (build_cell(s, seed=2, with_arm=False).truth for s in (scenario, turned))
    R = rot_z(math.radians(30.0))
    centre = np.asarray(scenario.cell.face_center)
    for a, b in zip(straight.holes, yawed.holes, strict=True):
        np.testing.assert_allclose(b.axis, R @ a.axis, atol=1e-12)
        np.testing.assert_allclose(b.rim_center - centre, R @ (a.rim_center - centre), atol=1e-12)
    np.testing.assert_allclose(turned.cell.face_inward, R @ [1.0, 0.0, 0.0], atol=1e-12)
    # P1 looks into the turned face: the camera's optical axis along its inward normal before tilt.
    P1 = face_view_pose(turned.cell, np.eye(4))
    np.testing.assert_allclose(P1[:3, 2], turned.cell.face_inward, atol=1e-12)


def test_lab_hole_diameters_cycle() -> None:
    cell = build_cell(SCENARIOS["lab"], seed=1, with_arm=False)
    assert [round(h.diameter * 1000) for h in cell.truth.holes] == [12, 14, 12, 14, 12, 14]
    assert sorted({round(c.diameter * 1000) for c in cell.truth.cartridges}) == [7, 9]


def test_same_seed_same_cell_other_seed_other_cell() -> None:
    scenario = SCENARIOS["lab"]
    a, b, c = (build_cell(scenario, seed=s, with_arm=False) for s in (3, 3, 4))
    images = []
    for cell in (a, b, c):
        with CellRenderer(cell.model, 64, 48) as r:
            images.append(r.render(cell.data, camera="platform_view", depth=False).rgb)
    assert a.conditions == b.conditions
    assert np.array_equal(a.data.qpos, b.data.qpos)
    assert np.array_equal(images[0], images[1])
    assert not np.array_equal(a.data.qpos, c.data.qpos)
    assert not np.array_equal(images[0], images[2])


def test_bad_hole_spacing_is_a_config_error() -> None:
    scenario = SCENARIOS["field"]
    holes = scenario.face.holes.model_copy(update={"spacing_mm": 50.0})
    bad = scenario.model_copy(update={"face": scenario.face.model_copy(update={"holes": holes})})
    with pytest.raises(ConfigError, match="spacing_mm"):
        build_cell(bad, seed=0, with_arm=False)
    # A grid wider than the simulated face is refused before shapely builds the face.
    wide = scenario.face.holes.model_copy(update={"spacing_mm": 900.0})
    bad = scenario.model_copy(update={"face": scenario.face.model_copy(update={"holes": wide})})
    with pytest.raises(ConfigError, match="does not fit on the simulated face"):
        build_cell(bad, seed=0, with_arm=False)


def test_board_pose_matches_charuco_detection() -> None:
    """The board's true frame is OpenCV's board frame: a PnP solve on a render recovers it to a millimetre."""
    import cv2

    from graspfill.frames import invert, look_at
    from graspfill.sim.textures import charuco_board

    scenario = SCENARIOS["lab"]
    cell = build_cell(scenario, seed=2, with_arm=False, calibration_board=True)
    T_wb = cell.truth.T_world_board
    assert T_wb is not None
    center = np.asarray(scenario.cell.board_center)
    T_wc = look_at(center + np.array([-0.05, 0.03, 0.30]), center, up=(1.0, 0.0, 0.0))
    with CellRenderer(cell.model, 640, 480) as r:
        out = r.render(cell.data, T_world_camera=T_wc, fovy_deg=42.5, depth=False)
    board = charuco_board(scenario.cell.board)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(cv2.cvtColor(out.rgb, cv2.COLOR_RGB2GRAY))
    assert ids is not None and len(ids) >= 12
    obj, img = board.matchImagePoints(corners, ids)
    ok, rvec, tvec = cv2.solvePnP(obj, img, out.intrinsics.matrix, None, flags=cv2.SOLVEPNP_IPPE)
    assert ok
    T_cb = np.eye(4)
    T_cb[:3, :3] = cv2.Rodrigues(rvec)[0]
    T_cb[:3, 3] = tvec.ravel()
    T_cb_true = invert(out.T_world_camera) @ T_wb
    assert np.linalg.norm(T_cb[:3, 3] - T_cb_true[:3, 3]) < 1e-3
    assert np.degrees(np.arccos(np.clip((np.trace(T_cb[:3, :3].T @ T_cb_true[:3, :3]) - 1) / 2, -1, 1))) < 0.5


def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "graspfill.cli.main", *args], capture_output=True, text=True)


def test_sim_view_writes_pngs(tmp_path: Path) -> None:
    out = _run_cli(
        "sim", "view", "--scenario", str(ROOT / "scenarios" / "lab.yaml"), "--seed", "1", "--out", str(tmp_path),
        "--width", "96", "--height", "72",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    for name in ("overview", "platform_view", "face_view"):
        assert (tmp_path / f"{name}.png").stat().st_size > 500


def test_sim_view_bad_scenario_is_one_line_naming_the_key(tmp_path: Path) -> None:
    text = (ROOT / "scenarios" / "field.yaml").read_text().replace("tilt_deg: [0, 30]", "tilt_deg: [40, 30]")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text + "lightning: {lux: 100}\n")
    out = _run_cli("sim", "view", "--scenario", str(bad), "--out", str(tmp_path / "v"))
    assert out.returncode == 2
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in out.stderr
    assert "bad.yaml" in lines[0] and ("face.tilt_deg" in lines[0] or "lightning" in lines[0])
    assert not (tmp_path / "v").exists()


def test_a_bore_collides_as_one_seamless_wall_per_side() -> None:
    # Seams between the visible layers' boxes caught a cartridge sliding in (a jam under the pushing tips): the
    # bore's walls run from the surface to the bottom in one hidden box a side, the visible layers collide with
    # nothing.
    cell = build_cell(SCENARIOS["field"], seed=1, with_arm=False)
    m = cell.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
    walls = [g for g, n in enumerate(names) if n.startswith("hole_0_wall_")]
    rings = [g for g, n in enumerate(names) if n.startswith("hole_0_ring")]
    assert len(walls) == 16 and len(rings) == 3 * 16
    depth = SCENARIOS["field"].face.holes.depth_mm / 1000.0
    for g in walls:
        assert m.geom_contype[g] or m.geom_conaffinity[g]
        assert m.geom_group[g] >= 3  # not rendered
        assert 2 * m.geom_size[g][2] == pytest.approx(depth)
    assert all(m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 for g in rings)


def test_a_parallel_layout_lays_the_cartridges_side_by_side_a_gap_apart() -> None:
    from graspfill.config import load_scenario

    variety = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "variety.yaml")
    seed = next(s for s in range(9000, 9100) if variety.for_seed(s).cell.cartridge_layout == "parallel")
    cell = build_cell(variety, seed=seed, with_arm=False)  # drawn for the seed inside build_cell
    chosen = variety.for_seed(seed)
    assert cell.scenario == chosen and len(cell.truth.cartridges) == chosen.cartridge_count
    yaws = []
    centres = []
    for c in cell.truth.cartridges:
        body = cell.data.body(c.body)
        axis = body.xmat.reshape(3, 3)[:, 2]
        yaws.append(np.arctan2(axis[1], axis[0]) % np.pi)
        centres.append(body.xpos[:2].copy())
    assert np.ptp(yaws) < 1e-6  # one angle
    across = np.array([-np.sin(yaws[0]), np.cos(yaws[0])])
    spread = sorted(float(p @ across) for p in centres)
    gaps = np.diff(spread) - max(c.diameter for c in cell.truth.cartridges)
    assert np.all(gaps >= chosen.cell.cartridge_gap_mm / 1000.0 - 1e-6)
