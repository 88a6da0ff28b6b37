"""Hand-made test data for the hole stack: a tiny drawn YOLO dataset (the layout `graspfill data holes` writes)
and exact depth images of a tilted face with a bored hole."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from graspfill.frames import Intrinsics

FACE_COLORS = {"silver-gray": (150, 150, 145), "yellow": (60, 170, 200), "reddish-brown": (40, 60, 130)}  # BGR
INTRINSICS = {"fx": 110.0, "fy": 110.0, "cx": 63.5, "cy": 63.5, "width": 128, "height": 128}


def draw_face(rng: np.random.Generator, size: int, color: tuple[int, int, int]) -> np.ndarray:
    """A rock-like textured background: the face colour with blurred noise and a brightness gradient."""
    noise = rng.normal(0.0, 1.0, (size // 4, size // 4, 1)).astype(np.float32)
    noise = cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC)[..., None]
    fine = rng.normal(0.0, 6.0, (size, size, 1)).astype(np.float32)
    gradient = np.linspace(0.8, 1.15, size, dtype=np.float32)[None, :, None]
    image = np.asarray(color, np.float32)[None, None, :] * gradient + 18.0 * noise + fine
    return np.clip(image, 0, 255).astype(np.uint8)


def draw_hole(image: np.ndarray, center: tuple[int, int], axes: tuple[int, int], angle: float) -> None:
    """A dark ellipse (the bore) with a lighter rim around it."""
    cx, cy = center
    a, b = axes
    cv2.ellipse(image, (cx, cy), (a + 2, b + 2), angle, 0, 360, (200, 200, 200), -1, cv2.LINE_AA)
    cv2.ellipse(image, (cx, cy), (a, b), angle, 0, 360, (20, 18, 15), -1, cv2.LINE_AA)


def ellipse_box(center: tuple[int, int], axes: tuple[int, int], angle_deg: float) -> tuple[float, ...]:
    """Axis-aligned bounding box (x1, y1, x2, y2) of a rotated ellipse including its rim."""
    a, b = axes[0] + 2, axes[1] + 2
    t = np.deg2rad(angle_deg)
    half_w = np.hypot(a * np.cos(t), b * np.sin(t))
    half_h = np.hypot(a * np.sin(t), b * np.cos(t))
    return (center[0] - half_w, center[1] - half_h, center[0] + half_w, center[1] + half_h)


def make_hole_dataset(root: Path, n_images: int = 16, size: int = 128, seed: int = 0) -> Path:
    """Write `n_images` images (3 of 4 train, the rest val) with 1-3 holes each, labels, data.yaml, meta, depth."""
    rng = np.random.default_rng(seed)
    colors = list(FACE_COLORS)
    tilts = [0.0, 15.0, 30.0, 45.0]
    meta = []
    for i in range(n_images):
        split = "val" if i % 4 == 3 else "train"
        color = colors[i % len(colors)]
        tilt = tilts[(i // 3) % len(tilts)]
        image = draw_face(rng, size, FACE_COLORS[color])
        labels, boxes = [], []
        for _ in range(int(rng.integers(1, 4))):
            for _attempt in range(20):
                a = int(rng.integers(7, 13))
                b = max(4, round(a * np.cos(np.deg2rad(tilt))))
                center = (int(rng.integers(a + 6, size - a - 6)), int(rng.integers(a + 6, size - a - 6)))
                box = ellipse_box(center, (a, b), 0.0)
                if all(box[2] < o[0] - 3 or box[0] > o[2] + 3 or box[3] < o[1] - 3 or box[1] > o[3] + 3 for o in boxes):
                    break
            else:
                continue
            draw_hole(image, center, (a, b), 0.0)
            boxes.append(box)
            x1, y1, x2, y2 = box
            cx, cy, bw, bh = (x1 + x2) / 2 / size, (y1 + y2) / 2 / size, (x2 - x1) / size, (y2 - y1) / size
            labels.append(f"0 {cx:.6f} {cy:.6f} {bw:.6f} {bh:.6f}")
        stem = f"img_{i:03d}"
        for sub in ("images", "labels", "depth"):
            (root / sub / split).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / "images" / split / f"{stem}.png"), image)
        (root / "labels" / split / f"{stem}.txt").write_text("\n".join(labels) + "\n")
        depth = np.full((size, size), 0.3, np.float32)
        cv2.imwrite(str(root / "depth" / split / f"{stem}.tiff"), depth)
        meta.append(
            {
                "image": f"images/{split}/{stem}.png",
                "split": split,
                "face_color": color,
                "tilt_deg": tilt,
                "lux": 500.0,
                "distance_m": 0.3,
                "intrinsics": INTRINSICS,
                "holes": [],
            }
        )
    (root / "data.yaml").write_text(f"path: {root}\ntrain: images/train\nval: images/val\nnames:\n  0: hole\n")
    (root / "meta.jsonl").write_text("".join(json.dumps(m) + "\n" for m in meta))
    return root


def tilted_normal(tilt_deg: float, azimuth_deg: float = 0.0) -> np.ndarray:
    """Unit normal into a face tilted by `tilt_deg` from square-on, tilting towards `azimuth_deg` in the image."""
    t, a = np.radians(tilt_deg), np.radians(azimuth_deg)
    return np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)])


def render_face_with_hole(
    intrinsics: Intrinsics,
    center: np.ndarray,
    normal: np.ndarray,
    diameter: float,
    hole_depth: float = 0.1,
) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Exact depth (metres along z) of a plane through `center` with unit `normal` (into the face), with a bore
    of `diameter` along the normal; inside the bore the depth is its bottom. Returns depth and the hole's box."""
    h, w = intrinsics.height, intrinsics.width
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    rays = np.stack([(uu - intrinsics.cx) / intrinsics.fx, (vv - intrinsics.cy) / intrinsics.fy, np.ones_like(uu)], -1)
    t_face = (center @ normal) / (rays @ normal)
    hit = rays * t_face[..., None]
    offset = hit - center
    radial = offset - (offset @ normal)[..., None] * normal
    inside = np.linalg.norm(radial, axis=-1) < diameter / 2
    t_bottom = ((center + hole_depth * normal) @ normal) / (rays @ normal)
    depth = np.where(inside, t_bottom, t_face).astype(np.float32)
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    s = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    rim = center + diameter / 2 * (np.outer(np.cos(s), e1) + np.outer(np.sin(s), e2))
    uv = intrinsics.project(rim)
    box = (float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()))
    return depth, box
