"""The synthetic blast-hole dataset, in YOLO format, rendered in the simulated cell.

Each image looks at the face from `distance` (0.22-0.42 m around the paper's 0.3 m) along a direction inclined
0-45 deg from the face normal (about a random in-plane axis), aimed at a random point of the hole grid, with a
random roll of up to 15 deg. Face colours are drawn from yellow | reddish-brown | silver-gray (the paper's three
surfaces) with `vary_color`, else the scenario's; each group of images shares one built face (its texture and
relief), and light level varies per image. Augmentation as the paper names it (rotation, brightness, crop):
with probability `augment_prob` an image is rotated (90 deg counter-clockwise, as in the paper's Fig. 5, or by
up to +-15 deg), cropped (70-100% of its side, resized back) and/or has its brightness scaled (0.6-1.4).

Layout (`data.yaml` has relative paths only; ultralytics resolves them against the yaml file's folder):
  images/{train,val}/<stem>.png  labels/{train,val}/<stem>.txt  depth/{train,val}/<stem>.tiff  meta.jsonl
Split 8:2 (every fifth image goes to val), as in the paper.

Labels: one `0 cx cy w h` line (normalised) per hole whose rim circle, projected into the image, is at least
35% inside it (by box area) and not mostly hidden behind relief; the box bounds the projected rim circle.
`meta.jsonl` has one line per image: conditions (face colour, tilt = angle between the optical axis and the face
normal, lux, distance), the intrinsics of the render, any augmentation (with the 2x3 pixel affine that maps
render pixels to image pixels), and per hole its true rim centre, axis (into the hole) and diameter in the
render's camera frame. Perception never reads these; a benchmark of hole localisation does.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill.config import Scenario, range_bounds
from graspfill.errors import ConfigError
from graspfill.executors import Executor

FACE_COLORS = ("yellow", "reddish-brown", "silver-gray")
MAX_INCLINATION_DEG = 45.0
DISTANCE_RANGE = (0.22, 0.42)
VAL_EVERY = 5


@dataclass(frozen=True)
class HoleJob:
    scenario: Scenario
    out: Path
    seed: int
    vary_color: bool = True
    augment_prob: float = 0.5


def _split(index: int) -> str:
    return "val" if index % VAL_EVERY == VAL_EVERY - 1 else "train"


def _augment(
    rng: np.random.Generator, rgb: NDArray[np.uint8], depth: NDArray[np.float32], prob: float
) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.float64] | None, dict[str, Any] | None]:
    """Rotation / crop / brightness. Returns the images, the 2x3 affine (render px -> image px) or None, and a
    description (None when nothing was done)."""
    import cv2

    if rng.random() >= prob:
        return rgb, depth, None, None
    h, w = rgb.shape[:2]
    info: dict[str, Any] = {}
    A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    out_w, out_h = w, h
    kind = rng.choice(["rot90", "small", "none"], p=[0.3, 0.4, 0.3])
    if kind == "rot90":  # counter-clockwise as displayed: (u, v) -> (v, w - 1 - u)
        A = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, w - 1.0]])
        out_w, out_h = h, w
        info["rotate_deg"] = 90.0
    elif kind == "small":
        angle = float(rng.uniform(-15.0, 15.0))
        A = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), angle, 1.0)
        info["rotate_deg"] = angle
    if rng.random() < 0.5:
        scale = float(rng.uniform(0.7, 1.0))
        cw, ch = out_w * scale, out_h * scale
        x0, y0 = rng.uniform(0, out_w - cw), rng.uniform(0, out_h - ch)
        C = np.array([[1.0 / scale, 0.0, -x0 / scale], [0.0, 1.0 / scale, -y0 / scale], [0.0, 0.0, 1.0]])
        A = (C @ np.vstack([A, [0.0, 0.0, 1.0]]))[:2]
        info["crop"] = [float(x0), float(y0), float(cw), float(ch)]
    if not np.allclose(A, [[1, 0, 0], [0, 1, 0]]):
        rgb = cv2.warpAffine(rgb, A, (out_w, out_h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        depth = cv2.warpAffine(depth, A, (out_w, out_h), flags=cv2.INTER_NEAREST, borderValue=0.0)
    else:
        A = None  # type: ignore[assignment]
    if rng.random() < 0.6:
        gain = float(rng.uniform(0.6, 1.4))
        rgb = np.clip(rgb.astype(np.float32) * gain, 0, 255).astype(np.uint8)
        info["brightness"] = gain
    if not info:
        return rgb, depth, None, None
    if A is not None:
        info["affine"] = np.round(A, 6).tolist()
    return rgb, depth, A, info


def hole_box(
    rim_px: NDArray[np.float64], width: int, height: int, min_inside: float = 0.35
) -> tuple[float, float, float, float] | None:
    """Bounding box of a projected rim, clipped to the image; None if less than `min_inside` of it is inside."""
    x1, y1 = rim_px.min(axis=0)
    x2, y2 = rim_px.max(axis=0)
    full = max(x2 - x1, 1e-9) * max(y2 - y1, 1e-9)
    cx1, cy1 = max(x1, -0.5), max(y1, -0.5)
    cx2, cy2 = min(x2, width - 0.5), min(y2, height - 0.5)
    if cx2 - cx1 < 3 or cy2 - cy1 < 3:
        return None
    if (cx2 - cx1) * (cy2 - cy1) < min_inside * full:
        return None
    return (float(cx1), float(cy1), float(cx2), float(cy2))


def _view(rng: np.random.Generator, T_world_face: NDArray[np.float64], grid_half: NDArray[np.float64]) -> tuple:
    from graspfill.frames import look_at, rotation_about

    R = T_world_face[:3, :3]
    for _ in range(100):
        offset = rng.uniform(-grid_half - 0.03, grid_half + 0.03)
        target = T_world_face[:3, 3] + R[:, 0] * offset[0] + R[:, 1] * offset[1]
        incl = float(rng.uniform(0.0, MAX_INCLINATION_DEG))
        az = rng.uniform(0, 2 * math.pi)
        axis = R[:, 0] * math.cos(az) + R[:, 1] * math.sin(az)
        direction = rotation_about(axis, math.radians(incl)) @ R[:, 2]  # camera -> face
        distance = float(rng.uniform(*DISTANCE_RANGE))
        eye = target - direction * distance
        if eye[2] < 0.03:  # keep the camera above the platform and floor
            continue
        T = look_at(eye, target, up=R[:, 1])
        T[:3, :3] = rotation_about(T[:3, 2], math.radians(rng.uniform(-15, 15))) @ T[:3, :3]
        return T, incl, distance
    raise RuntimeError("no camera pose above the floor found")  # cannot happen with the default cell


def render_group(job: HoleJob, group: int, indices: range) -> list[dict[str, Any]]:
    from graspfill._runtime import configure

    configure()
    import cv2
    import mujoco

    from graspfill.frames import invert, transform_points, transform_vectors
    from graspfill.sim.camera import CellRenderer
    from graspfill.sim.noise import D435iNoise
    from graspfill.sim.scene import build_cell, light_levels

    base = job.scenario
    group_rng = np.random.default_rng([job.seed, 0x40, group])
    color = str(group_rng.choice(FACE_COLORS)) if job.vary_color else base.face.color
    scenario = base.model_copy(update={"face": base.face.model_copy(update={"color": color, "tilt_deg": 0.0})})
    cell = build_cell(scenario, int(group_rng.integers(2**31)), with_arm=False)
    model, data = cell.model, cell.data
    holes = cell.truth.holes
    T_world_face = cell.truth.T_world_face
    cam = scenario.camera
    grid = scenario.face.holes
    grid_half = np.array([(grid.cols - 1) / 2.0, (grid.rows - 1) / 2.0]) * grid.spacing_mm / 1000.0
    lux_lo, lux_hi = range_bounds(scenario.lighting.lux)
    lights = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, n) for n in ("key_light", "fill_light")]
    hole_geoms = [{i for i in range(model.ngeom) if (model.geom(i).name or "").startswith(f"{h.name}_")} for h in holes]
    noise = D435iNoise()
    records = []
    with CellRenderer(model, cam.width, cam.height) as renderer:
        for index in indices:
            rng = np.random.default_rng([job.seed, 0x41, index])
            lux = float(rng.uniform(0.7 * lux_lo, 1.4 * lux_hi))
            key, ambient = light_levels(lux)
            for lid, scale in zip(lights, (1.0, 0.4), strict=True):
                model.light_diffuse[lid] = key * scale
                model.light_ambient[lid] = ambient / 2.0
            T, incl, distance = _view(rng, T_world_face, grid_half)
            out = renderer.render(data, T_world_camera=T, fovy_deg=cam.fovy_deg, segmentation=True)
            assert out.depth is not None and out.segmentation is not None
            T_cw = invert(out.T_world_camera)
            depth = noise.apply(out.depth, out.rgb, np.random.default_rng([job.seed, 0x42, index]))
            rgb, depth, A, aug = _augment(rng, out.rgb, depth, job.augment_prob)
            h_img, w_img = rgb.shape[:2]
            labels, hole_meta = [], []
            for h, geoms in zip(holes, hole_geoms, strict=True):
                center_cam = transform_points(T_cw, h.rim_center)
                axis_cam = transform_vectors(T_cw, h.axis)
                entry: dict[str, Any] = {
                    "name": h.name,
                    "center_cam": np.round(center_cam, 6).tolist(),
                    "axis_cam": np.round(axis_cam, 6).tolist(),
                    "diameter": h.diameter,
                    "box": None,
                }
                hole_meta.append(entry)
                rim = transform_points(T_cw, h.rim_points(64))
                if np.any(rim[:, 2] <= 0.01):
                    continue
                rim_px = out.intrinsics.project(rim)
                # Mostly hidden behind relief (or outside the render)? Look at what the rim's inside shows.
                poly = np.zeros(out.segmentation.shape, np.uint8)
                cv2.fillPoly(poly, [np.round(rim_px).astype(np.int32)], 1)
                inside = out.segmentation[poly > 0]
                if inside.size == 0 or np.isin(inside, list(geoms)).mean() < 0.3:
                    continue
                if A is not None:
                    rim_px = rim_px @ A[:, :2].T + A[:, 2]
                box = hole_box(rim_px, w_img, h_img)
                if box is None:
                    continue
                entry["box"] = [round(v, 2) for v in box]
                x1, y1, x2, y2 = box
                labels.append(
                    f"0 {(x1 + x2) / 2 / w_img:.6f} {(y1 + y2) / 2 / h_img:.6f} "
                    f"{(x2 - x1) / w_img:.6f} {(y2 - y1) / h_img:.6f}"
                )
            split = _split(index)
            stem = f"{index:06d}"
            for sub in ("images", "labels", "depth"):  # (a Ray worker's folder starts empty)
                (job.out / sub / split).mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(job.out / "images" / split / f"{stem}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            (job.out / "labels" / split / f"{stem}.txt").write_text(
                "\n".join(labels) + ("\n" if labels else ""), encoding="utf-8"
            )
            cv2.imwrite(str(job.out / "depth" / split / f"{stem}.tiff"), depth.astype(np.float32))
            records.append(
                {
                    "index": index,
                    "image": f"images/{split}/{stem}.png",
                    "depth": f"depth/{split}/{stem}.tiff",
                    "split": split,
                    "face_color": color,
                    "tilt_deg": round(incl, 3),
                    "lux": round(lux, 2),
                    "distance": round(distance, 4),
                    "intrinsics": out.intrinsics.to_dict(),
                    "augment": aug,
                    "holes": hole_meta,
                    "labels": len(labels),
                }
            )
    return records


def generate(
    scenario: Scenario,
    out: Path,
    count: int,
    seed: int = 0,
    workers: int = 1,
    vary_color: bool = True,
    augment_prob: float = 0.5,
    show_progress: bool = True,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Write `count` images to `out` in YOLO layout; returns a summary with the measured images per second."""
    from graspfill.synth.runner import run_groups

    if count < 1:
        raise ConfigError(f"--count must be at least 1, got {count}")
    if not 0.0 <= augment_prob <= 1.0:
        raise ConfigError(f"--augment-prob must be in [0, 1], got {augment_prob}")
    for sub in ("images", "labels", "depth"):
        for split in ("train", "val"):
            (out / sub / split).mkdir(parents=True, exist_ok=True)
    job = HoleJob(scenario=scenario, out=out, seed=seed, vary_color=vary_color, augment_prob=augment_prob)
    records, stats = run_groups(render_group, job, count, workers, "hole set", show_progress, executor)
    with (out / "meta.jsonl").open("w", encoding="utf-8") as handle:
        for r in records:
            handle.write(json.dumps(r) + "\n")
    (out / "data.yaml").write_text(
        "# YOLO dataset written by `graspfill data holes`; paths are relative to this file's folder.\n"
        "train: images/train\nval: images/val\nnc: 1\nnames: [hole]\n",
        encoding="utf-8",
    )
    summary = {
        "format": "yolo",
        "out": str(out),
        "scenario": scenario.name,
        "seed": seed,
        "images": stats.images,
        "train": sum(1 for r in records if r["split"] == "train"),
        "val": sum(1 for r in records if r["split"] == "val"),
        "boxes": sum(r["labels"] for r in records),
        "images_without_boxes": sum(1 for r in records if r["labels"] == 0),
        "augmented": sum(1 for r in records if r["augment"]),
        "workers": stats.workers,
        "executor": stats.executor,
        "seconds": round(stats.seconds, 2),
        "images_per_second": round(stats.images_per_second, 2),
    }
    (out / "dataset.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary
