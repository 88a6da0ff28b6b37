"""Filling-point and hole-axis error of the two hole localisers against a generated holes dataset's truth.

Reads a dataset folder in the layout `graspfill data holes` writes (meta.jsonl with the truth of every hole in the
camera frame, depth/<split>/<stem>.tiff in metres), places every hole with the paper's estimate and with the
plane fit, and prints JSON: median and 95th-percentile point error (mm), axis error (deg) and diameter error (mm)
per method and inclination.

Boxes come from the truth (the record's `box`, else the rim circle projected into the image; optionally jittered:
this isolates the localiser) or, with --weights, from the detector (matched to the truth by IoU; unmatched holes
count as misses). Holes whose record `box` is null (outside the image or hidden) are left out, and so are images
with a geometric augmentation (their pixels no longer match the record's intrinsics).
Depth noise: `graspfill data holes` stores depth with the D435i noise model already applied, so `auto` (default)
uses the depth as stored unless a record says `depth_noise: none`; `d435i` always adds
graspfill.sim.noise.D435iNoise (for exact-depth sets), `none` never does.

    .venv/bin/python benchmarks/hole_localization.py DATASET [--tilts 0,15,30,45 | --bins] [--split val]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from graspfill.errors import DatasetError, LocalizationError
from graspfill.frames import Intrinsics
from graspfill.holes.evaluate import box_iou, read_meta, tilt_bin
from graspfill.holes.localize import LocalizerOptions, circle_image_box, localize
from graspfill.interfaces import HoleDetection

METHODS = ("paper", "plane")


def record_intrinsics(record: dict[str, Any], shape: tuple[int, int]) -> Intrinsics:
    """Intrinsics of a meta record: a dict with fx, fy, cx, cy (width/height default to the depth size) or a 3x3 K."""
    raw = record.get("intrinsics")
    if raw is None:
        raise DatasetError(f"record of {record.get('image')} has no intrinsics")
    if isinstance(raw, dict):
        values = {"width": shape[1], "height": shape[0], **raw}
        return Intrinsics(**{k: values[k] for k in ("fx", "fy", "cx", "cy", "width", "height")})
    K = np.asarray(raw, dtype=float)
    if K.shape != (3, 3):
        raise DatasetError(f"intrinsics of {record.get('image')} must be a dict or a 3x3 matrix")
    return Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], shape[1], shape[0])


def depth_path(root: Path, record: dict[str, Any]) -> Path:
    if "depth" in record:
        return root / record["depth"]
    return root / "depth" / str(record.get("split", "val")) / (Path(record["image"]).stem + ".tiff")


def load_depth(path: Path) -> np.ndarray:
    import cv2

    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if depth is None or depth.ndim != 2:
        raise DatasetError(f"cannot read a single-channel depth image from {path}")
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)


def load_rgb(path: Path, shape: tuple[int, int]) -> np.ndarray:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:  # the noise model only needs it for dark-surface dropout
        return np.full((*shape, 3), 128, np.uint8)
    return np.ascontiguousarray(bgr[..., ::-1])


def group_key(tilt: float, tilts: list[float] | None, tolerance: float) -> str | None:
    """The nearest listed tilt (within `tolerance`), or the tilt bin when no list is given."""
    if tilts is None:
        return tilt_bin(tilt)
    nearest = min(tilts, key=lambda t: abs(t - abs(tilt)))
    return f"{nearest:g}" if abs(nearest - abs(tilt)) <= tolerance else None


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p95": None, "mean": None}
    a = np.asarray(values)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "mean": float(a.mean())}


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between axes, sign-agnostic (the generator's axis convention is checked separately)."""
    c = abs(float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(min(1.0, c))))


def run(args: argparse.Namespace) -> dict[str, Any]:
    root = Path(args.dataset)
    meta = read_meta(root)
    if not meta:
        raise DatasetError(f"{root} has no meta.jsonl (or it is empty): nothing to compare against")
    tilts = None if args.bins else [float(t) for t in args.tilts.split(",")]
    rng = np.random.default_rng(args.seed)
    detector = None
    if args.weights:
        from graspfill.holes.detector import YoloHoleDetector

        detector = YoloHoleDetector.from_path(args.weights, conf=args.conf)
    noise_model = None
    if args.noise != "none":
        from graspfill.sim.noise import D435iNoise

        noise_model = D435iNoise()

    errors: dict[str, dict[str, dict[str, list[float]]]] = {m: defaultdict(lambda: defaultdict(list)) for m in METHODS}
    counts: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    axis_sign = []
    n_images = 0
    skipped_augmented = 0
    for image_path, record in sorted(meta.items()):
        if args.split and record.get("split") != args.split:
            continue
        key = group_key(float(record.get("tilt_deg", 0.0)), tilts, args.tolerance)
        if key is None or not record.get("holes"):
            continue
        if (record.get("augment") or {}).get("affine") is not None:
            skipped_augmented += 1
            continue
        if args.max_images and n_images >= args.max_images:
            break
        n_images += 1
        depth = load_depth(depth_path(root, record))
        intrinsics = record_intrinsics(record, depth.shape)
        rgb = load_rgb(image_path, depth.shape)
        add_noise = args.noise == "d435i" or (args.noise == "auto" and record.get("depth_noise") == "none")
        if noise_model is not None and add_noise:
            depth = noise_model.apply(depth, rgb, rng)
        detections = detector.detect(rgb) if detector is not None else []
        for hole in record["holes"]:
            center = np.asarray(hole["center_cam"], dtype=float)
            axis = np.asarray(hole["axis_cam"], dtype=float)
            diameter = float(hole["diameter_m"] if "diameter_m" in hole else hole["diameter"])
            if center[2] <= 0 or ("box" in hole and hole["box"] is None):
                continue
            truth_box = tuple(hole["box"]) if hole.get("box") else circle_image_box(center, axis, diameter, intrinsics)
            if truth_box[2] < 0 or truth_box[3] < 0 or truth_box[0] >= depth.shape[1] or truth_box[1] >= depth.shape[0]:
                continue
            counts[key]["holes"] += 1
            axis_sign.append(float(np.sign(axis[2])))
            if detector is None:
                jitter = rng.normal(0.0, args.box_jitter_px, 4) if args.box_jitter_px > 0 else np.zeros(4)
                detection = HoleDetection(box=tuple(float(v) for v in np.add(truth_box, jitter)), confidence=1.0)
            else:
                ious = [box_iou(d.box, truth_box) for d in detections]
                if not ious or max(ious) < args.match_iou:
                    counts[key]["missed"] += 1
                    continue
                detection = detections[int(np.argmax(ious))]
            for method in METHODS:
                options = LocalizerOptions(method="paper" if method == "paper" else "plane")
                try:
                    estimate = localize(detection, depth, intrinsics, options)
                except LocalizationError:
                    counts[key][f"{method}_failures"] += 1
                    continue
                for group in (key, "all"):
                    errors[method][group]["point_error_mm"].append(1e3 * float(np.linalg.norm(estimate.point - center)))
                    errors[method][group]["axis_error_deg"].append(_angle_deg(estimate.axis, axis))
                    if estimate.diameter is not None:
                        errors[method][group]["diameter_error_mm"].append(1e3 * abs(estimate.diameter - diameter))

    if n_images == 0:
        raise DatasetError(f"no image of {root} matched the filters (tilts {args.tilts}, split {args.split})")
    groups = sorted({g for m in METHODS for g in errors[m]}, key=lambda g: (g == "all", g))
    result: dict[str, Any] = {
        "dataset": str(root),
        "n_images": n_images,
        "n_holes": sum(c["holes"] for c in counts.values()),
        "skipped_augmented_images": skipped_augmented,
        "noise": args.noise,
        "boxes": "detector" if detector else f"truth (jitter {args.box_jitter_px} px)",
        "grouping": "tilt bins (closed above)" if tilts is None else f"nearest of {tilts} within {args.tolerance} deg",
        "truth_axis_points_into_face": float(np.mean(np.asarray(axis_sign) > 0)) if axis_sign else None,
        "counts": {k: dict(v) for k, v in counts.items()},
        "methods": {
            m: {g: {name: _stats(vals) | {"n": len(vals)} for name, vals in errors[m][g].items()} for g in groups}
            for m in METHODS
        },
    }
    return result


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", help="holes dataset folder with meta.jsonl and depth/")
    parser.add_argument("--tilts", default="0,15,30,45", help="tilts (deg) to keep and group by")
    parser.add_argument("--tolerance", type=float, default=2.5, help="deg around each listed tilt")
    parser.add_argument("--bins", action="store_true", help="group by 0-15, 15-30, 30-45 deg bins instead")
    parser.add_argument("--split", default=None, help="only this split (default: all)")
    parser.add_argument("--noise", choices=("auto", "d435i", "none"), default="auto")
    parser.add_argument("--box-jitter-px", type=float, default=0.5, help="sigma of truth-box corner jitter")
    parser.add_argument("--weights", default=None, help="use the detector's boxes instead of the truth's")
    parser.add_argument("--conf", type=float, default=None, help="detector confidence threshold")
    parser.add_argument("--match-iou", type=float, default=0.45)
    parser.add_argument("--max-images", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0)
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from graspfill._runtime import configure

    configure()
    try:
        result = run(parse_args(argv))
    except DatasetError as exc:
        print(f"error: DatasetError: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
