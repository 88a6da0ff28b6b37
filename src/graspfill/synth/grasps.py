"""The synthetic cartridge grasp dataset, in the Jacquard format, rendered in the simulated cell.

Each image looks down at the charging platform from about `view_distance` (0.3 m, as in the paper) with pose
jitter and a random roll, with 1..N cartridges placed at random (non-overlapping, random yaw, lying on their
side), random colours from the scenario, light level and platform colour. Images are square (`size` x `size`)
and rendered at the live camera's *vertical* field of view, so a centre square crop of a live 640x480 frame
(480x480) resized to `size` matches the training images.

Files per sample (ID = `<index>_g<group>`; the grasp reader takes the part after the first `_` as the object
id, so an object-wise split keeps images of one built cell together):
- `ID_RGB.png`, `ID_perfect_depth.tiff` (float32 metres, 0 = nothing), `ID_stereo_depth.tiff` (the D435i noise
  model), `ID_mask.png` (255 on cartridges), `ID_grasps.txt`.
- `dataset.json` (one per call): the settings, the render's `intrinsics` and the scenario's
  `cartridge_diameters_mm` (what a scale-aware grasp model sizes its input from), and counts.
- `ID_grasps.txt`: one `x;y;theta;opening;jaw_size` line per rectangle, pixels and degrees. theta is the
  direction of the opening (the line the fingers travel along) from the image x-axis towards +y (image down,
  clockwise as displayed), in (-90, 90]: the convention of `graspfill.grasp.datasets.read_jacquard_grasps`.

Ground truth comes from each cartridge's true pose: rectangles centred on its axis, opening across it
(diameter + margin), jaw size = the gripper's finger width, every ~3 px along the whole graspable length
(the cartridge minus half a finger at each end), so that a network peak anywhere along the body matches a
rectangle. A rectangle is left out when its centre pixel does not show that cartridge (occluded or out of view),
when it does not fit in the image, or when a finger would land on another cartridge.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill.config import Scenario, color_rgb, range_bounds
from graspfill.errors import ConfigError
from graspfill.executors import Executor

GRASP_MARGIN = 0.012
"""Opening = cartridge diameter + this, metres (room for the fingers to come down beside the cartridge)."""
POINT_SPACING_PX = 3.0
DEFAULT_FINGER_WIDTH = 0.02


@dataclass(frozen=True)
class GraspJob:
    scenario: Scenario
    out: Path
    seed: int
    size: int = 320
    margin: float = GRASP_MARGIN


def finger_width(scenario: Scenario) -> float:
    """The simulated gripper's finger width (jaw size), from the arm model when it is there."""
    try:
        from graspfill.sim.arm import GripperGeometry
    except ImportError:
        return DEFAULT_FINGER_WIDTH
    return float(GripperGeometry.for_scenario(scenario).finger_width)


def _rect_corners(x: float, y: float, theta: float, opening: float, jaw: float) -> NDArray[np.float64]:
    along = np.array([math.cos(theta), math.sin(theta)]) * opening / 2.0
    across = np.array([-math.sin(theta), math.cos(theta)]) * jaw / 2.0
    c = np.array([x, y])
    return np.array([c - along - across, c + along - across, c + along + across, c - along + across])


def wrap_degrees(theta: float) -> float:
    """Into (-90, 90]."""
    t = math.remainder(theta, 180.0)
    return 90.0 if t == -90.0 else t


def cartridge_grasps(
    T_camera_cartridge: NDArray[np.float64],
    diameter: float,
    length: float,
    intrinsics: Any,
    jaw: float,
    margin: float,
) -> list[tuple[float, float, float, float, float]]:
    """Candidate rectangles (x, y, theta_deg, opening_px, jaw_px) along a cartridge's axis, before visibility."""
    c = T_camera_cartridge[:3, 3]
    a = T_camera_cartridge[:3, 2]
    if c[2] <= 0.05:
        return []
    f = intrinsics.fx
    half = length / 2.0 - jaw / 2.0 - 0.003
    if half <= 0:
        return []
    step = POINT_SPACING_PX * c[2] / f
    n = max(1, int(2 * half / step) + 1)
    out = []
    for s in np.linspace(-half, half, n):
        p = c + s * a
        if p[2] <= 0.05:
            continue
        uv, uv_a = intrinsics.project(np.array([p, p + a * 0.01]))
        d = uv_a - uv
        if np.linalg.norm(d) < 1e-6:
            continue  # axis along the line of sight: a cartridge standing up cannot be grasped from above
        theta = math.degrees(math.atan2(d[0], -d[1]))  # the opening is perpendicular to the projected axis
        opening = (diameter + margin) * f / p[2]
        out.append((float(uv[0]), float(uv[1]), wrap_degrees(theta), float(opening), float(jaw * f / p[2])))
    return out


def _visible(
    grasp: tuple[float, float, float, float, float], seg: NDArray[np.int32], own: int, others: set[int]
) -> bool:
    x, y, theta_deg, opening, jaw = grasp
    h, w = seg.shape
    corners = _rect_corners(x, y, math.radians(theta_deg), opening, jaw)
    if corners.min() < 0 or corners[:, 0].max() > w - 1 or corners[:, 1].max() > h - 1:
        return False
    if seg[round(y), round(x)] != own:
        return False
    # Each finger sweeps a jaw-wide segment at either end of the opening: it must not land on another cartridge.
    t = math.radians(theta_deg)
    along = np.array([math.cos(t), math.sin(t)])
    across = np.array([-math.sin(t), math.cos(t)])
    for side in (-1.0, 1.0):
        for k in np.linspace(-0.5, 0.5, 5):
            p = np.array([x, y]) + side * along * opening / 2.0 + across * jaw * k
            if int(seg[round(p[1]), round(p[0])]) in others:
                return False
    return True


def _place(
    rng: np.random.Generator, dims: list[tuple[float, float]], center: NDArray[np.float64], half: float
) -> list[tuple[float, float, float]] | None:
    """Non-overlapping footprints (8 mm apart) with centres within `half` of `center`: (x, y, yaw) each."""
    from shapely.geometry import Polygon

    shapes: list[Polygon] = []
    out = []
    for diameter, length in dims:
        for _ in range(200):
            x, y = center + rng.uniform(-half, half, size=2)
            yaw = rng.uniform(-math.pi, math.pi)
            c, s = math.cos(yaw), math.sin(yaw)
            hl, hr = length / 2.0, diameter / 2.0
            shape = Polygon(
                [(x + c * u - s * v, y + s * u + c * v) for u, v in ((-hl, -hr), (hl, -hr), (hl, hr), (-hl, hr))]
            )
            if all(shape.distance(o) >= 0.008 for o in shapes):
                shapes.append(shape)
                out.append((float(x), float(y), float(yaw)))
                break
        else:
            return None
    return out


def render_group(job: GraspJob, group: int, indices: range) -> list[dict[str, Any]]:
    """Build one cell for the group and render its images (runs in a worker process)."""
    from graspfill._runtime import configure

    configure()
    import cv2
    import mujoco

    from graspfill.frames import invert, look_at, rotation_about
    from graspfill.sim.camera import CellRenderer
    from graspfill.sim.noise import D435iNoise
    from graspfill.sim.scene import PLATFORM_HALF, build_cell, cartridge_rotation, light_levels

    scenario = job.scenario
    cell = build_cell(
        scenario, int(np.random.SeedSequence([job.seed, 0x6A, group]).generate_state(1)[0]), with_arm=False
    )
    model, data = cell.model, cell.data
    truth = cell.truth
    jaw = finger_width(scenario)
    noise = D435iNoise()
    fovy = scenario.camera.fovy_deg
    top = float(scenario.cell.platform_center[2])
    hidden_z = float(model.geom("floor").pos[2]) - 1.0
    geom_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom) for c in truth.cartridges]
    lights = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, n) for n in ("key_light", "fill_light")]
    platform_mat = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, "platform")
    lux_lo, lux_hi = range_bounds(scenario.lighting.lux)
    # Half the ground footprint of the square view at the viewing height: cartridges are centred within it.
    view_half = scenario.cell.view_distance * math.tan(math.radians(fovy) / 2.0)
    records = []
    with CellRenderer(model, job.size, job.size) as renderer:
        for index in indices:
            rng = np.random.default_rng([job.seed, 0x6B, index])
            n = int(rng.integers(1, len(truth.cartridges) + 1))
            chosen = sorted(rng.choice(len(truth.cartridges), size=n, replace=False).tolist())
            px, py = scenario.cell.platform_center[:2]
            limit = np.array(PLATFORM_HALF) - 0.12
            center = np.array([px, py]) + rng.uniform(-limit, limit)
            dims = [(truth.cartridges[k].diameter, truth.cartridges[k].length) for k in chosen]
            poses = None
            while poses is None and chosen:
                poses = _place(rng, dims, center, 0.75 * view_half)
                if poses is None:  # too crowded for this view: drop one and retry
                    chosen, dims = chosen[:-1], dims[:-1]
            placed = dict(zip(chosen, poses or [], strict=True))
            for k, ctruth in enumerate(truth.cartridges):
                joint = data.joint(f"{ctruth.body}_free")
                if k in placed:
                    x, y, yaw = placed[k]
                    pos = [x, y, top + ctruth.diameter / 2.0]
                    color = str(rng.choice(scenario.cartridges[ctruth.kind].colors))
                    model.geom_rgba[geom_ids[k]][:3] = np.asarray(color_rgb(color)) / 255.0 * rng.uniform(0.85, 1.05)
                else:
                    pos, yaw = [0.0, 0.0, hidden_z - k], 0.0
                q = np.zeros(4)
                mujoco.mju_mat2Quat(q, cartridge_rotation(yaw).reshape(9))
                joint.qpos[:] = np.concatenate([pos, q])
            lux = float(rng.uniform(0.75 * lux_lo, 1.3 * lux_hi))
            key, ambient = light_levels(lux)
            for lid, scale in zip(lights, (1.0, 0.4), strict=True):
                model.light_diffuse[lid] = key * scale
                model.light_ambient[lid] = ambient / 2.0
            model.mat_rgba[platform_mat][:3] = rng.integers(30, 100, size=3) / 255.0
            mujoco.mj_forward(model, data)

            height = scenario.cell.view_distance * rng.uniform(0.9, 1.1)
            target = np.array([*(center + rng.uniform(-0.01, 0.01, size=2)), top])
            T = look_at(target + np.array([0.0, 0.0, height]), target, up=(1.0, 0.0, 0.0))
            roll = rotation_about(T[:3, 2], rng.uniform(-math.pi, math.pi))
            tilt = rotation_about(rng.standard_normal(3), math.radians(rng.uniform(0.0, 4.0)))
            T[:3, :3] = tilt @ roll @ T[:3, :3]
            out = renderer.render(data, T_world_camera=T, fovy_deg=fovy, segmentation=True)
            assert out.depth is not None and out.segmentation is not None
            T_camera_world = invert(out.T_world_camera)
            own_ids = {geom_ids[k] for k in placed}
            lines = []
            per_cartridge = {}
            for k in placed:
                T_cc = T_camera_world @ truth.T_world_cartridge(k)
                c = truth.cartridges[k]
                cands = cartridge_grasps(T_cc, c.diameter, c.length, out.intrinsics, jaw, job.margin)
                kept = [g for g in cands if _visible(g, out.segmentation, geom_ids[k], own_ids - {geom_ids[k]})]
                per_cartridge[c.body] = len(kept)
                lines.extend(f"{x:.2f};{y:.2f};{t:.2f};{o:.2f};{j:.2f}" for x, y, t, o, j in kept)
            key_id = f"{index:06d}_g{group:04d}"
            base = job.out / key_id
            cv2.imwrite(f"{base}_RGB.png", cv2.cvtColor(out.rgb, cv2.COLOR_RGB2BGR))
            cv2.imwrite(f"{base}_perfect_depth.tiff", out.depth)
            stereo = noise.apply(out.depth, out.rgb, np.random.default_rng([job.seed, 0x6C, index]))
            cv2.imwrite(f"{base}_stereo_depth.tiff", stereo)
            mask = np.isin(out.segmentation, list(own_ids)).astype(np.uint8) * 255
            cv2.imwrite(f"{base}_mask.png", mask)
            Path(f"{base}_grasps.txt").write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
            records.append(
                {
                    "index": index,
                    "id": key_id,
                    "cartridges": len(placed),
                    "grasps": len(lines),
                    "grasps_per_cartridge": per_cartridge,
                    "lux": lux,
                    "camera_height": float(height),
                    "T_world_camera": out.T_world_camera.round(6).tolist(),
                }
            )
    return records


def _intrinsics(fovy_deg: float, size: int) -> dict[str, float | int]:
    from graspfill.frames import Intrinsics

    k = Intrinsics.from_fovy(math.radians(fovy_deg), size, size)
    return {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height}


def generate(
    scenario: Scenario,
    out: Path,
    count: int,
    seed: int = 0,
    size: int = 320,
    workers: int = 1,
    show_progress: bool = True,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Write `count` samples to `out`; returns a summary with the measured images per second."""
    from graspfill.synth.runner import run_groups

    if count < 1:
        raise ConfigError(f"--count must be at least 1, got {count}")
    if not 32 <= size <= 1024:
        raise ConfigError(f"--size must be in [32, 1024] pixels, got {size}")
    out.mkdir(parents=True, exist_ok=True)
    job = GraspJob(scenario=scenario, out=out, seed=seed, size=size)
    records, stats = run_groups(render_group, job, count, workers, "grasp set", show_progress, executor)
    with (out / "meta.jsonl").open("w", encoding="utf-8") as handle:
        for r in records:
            handle.write(json.dumps(r) + "\n")
    summary = {
        "format": "jacquard",
        "out": str(out),
        "scenario": scenario.name,
        "seed": seed,
        "images": stats.images,
        "size": size,
        "fovy_deg": scenario.camera.fovy_deg,
        # What a scale-aware grasp model (graspfill.grasp.preprocess) sizes its input from: the render's camera
        # and the cell's cartridge kinds (all of them, not those an image happens to show, as a live cell knows).
        "intrinsics": _intrinsics(scenario.camera.fovy_deg, size),
        "cartridge_diameters_mm": sorted({float(c.diameter_mm) for c in scenario.cartridges}),
        "theta_convention": "degrees from image x towards +y (image down), opening direction, (-90, 90]",
        "finger_width_m": finger_width(scenario),
        "opening_margin_m": job.margin,
        "images_without_grasps": sum(1 for r in records if r["grasps"] == 0),
        "grasps": sum(r["grasps"] for r in records),
        "workers": stats.workers,
        "executor": stats.executor,
        "seconds": round(stats.seconds, 2),
        "images_per_second": round(stats.images_per_second, 2),
    }
    (out / "dataset.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary
