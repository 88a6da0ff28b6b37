"""Cornell and Jacquard grasp datasets: readers, image-wise and object-wise splits, training-only augmentation.

Jacquard layout (also what `graspfill data grasp` writes): `ID_RGB.png`, `ID_perfect_depth.tiff`,
`ID_stereo_depth.tiff` (float32 metres, 0 = invalid), `ID_mask.png` (unused here) and `ID_grasps.txt`, either
one folder per object (Jacquard's own `<object_id>/<n>_<object_id>_RGB.png`) or all in one folder. Every
`*_grasps.txt` under the root is one sample. The object id is the part of ID after its first `_`
(`3_1a2b3c` -> `1a2b3c`); an ID without `_` is its own object.

Each line of `ID_grasps.txt` is `x;y;theta;opening;jaw_size` in pixels and degrees. **theta is measured from the
image x-axis towards +y (image down), i.e. clockwise as displayed**, which is this project's angle convention,
so `angle = radians(theta)` wrapped into (-pi/2, pi/2]. (GG-CNN's loader negates theta because its own angle
is counter-clockwise; the resulting rectangles are the same.)

Cornell layout: `pcdXXXXr.png` (RGB), depth from `pcdXXXXd.tiff` or else from the `pcdXXXX.txt` point cloud
(the z of each point, placed at its pixel index), `pcdXXXXcpos.txt` with one `x y` corner per line, four lines
per rectangle, corner0 -> corner1 along the opening; a rectangle with any NaN coordinate is skipped. Cornell
depth values above 20 are taken to be millimetres and converted to metres. The object id of an image comes from
Cornell's `z.txt` (`<image number> <object id> ...` per line) when it is present under the root; otherwise each
image is its own object.

Scale-aware models (`px_per_diameter`, see `graspfill.grasp.preprocess`) need each image's intrinsics and its
cell's cartridge kinds. A Jacquard-format set written by `graspfill data grasp` says both in its `dataset.json`
(`intrinsics`: fx, fy, cx, cy, width, height in pixels, or else `fovy_deg` and `size`; `cartridge_diameters_mm`);
the nearest `dataset.json` at or above a sample's folder (up to the root) is the one that applies. A set without
them (Cornell, Jacquard itself, sets generated before) loads as before, and a scale-aware dataset over it is a
DatasetError saying what to add.
"""

from __future__ import annotations

import json
import math
import random
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from graspfill import _runtime
from graspfill.errors import DatasetError, InputError
from graspfill.frames import Intrinsics
from graspfill.grasp.preprocess import (
    ScaleContext,
    View,
    check_px_per_diameter,
    network_input,
    prepare_views,
    target_maps,
)
from graspfill.grasp.rectangles import GraspRectangle

DatasetFormat = Literal["jacquard", "cornell"]
DepthKind = Literal["perfect", "stereo"]
SplitMode = Literal["image", "object"]


@dataclass(frozen=True)
class SampleRecord:
    """Where one sample's files are, and which object it shows."""

    key: str
    rgb_path: Path
    depth_path: Path
    grasp_path: Path
    object_id: str


@dataclass
class GraspSample:
    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    rectangles: list[GraspRectangle]
    record: SampleRecord
    scale: ScaleContext | None = None
    """The camera and cartridge kinds of the image (from its dataset.json), when the set records them."""
    scale_problem: str = ""
    """Why `scale` is None (said when a scale-aware model needs it)."""


def read_scale_context(path: Path, shape: tuple[int, int]) -> tuple[ScaleContext | None, str]:
    """(context, "") from a `dataset.json`, or (None, why not) when it does not say both the intrinsics and the
    cartridge diameters or says them wrongly. Never raises: only a scale-aware model needs them, and it raises
    the reason (so an unreadable dataset.json changes nothing for any other model)."""
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        return None, f"{path}: not valid JSON ({exc})"
    if not isinstance(meta, dict):
        return None, f"{path}: expected a JSON object"
    diameters = meta.get("cartridge_diameters_mm")
    height, width = shape
    try:
        if isinstance(meta.get("intrinsics"), dict):
            k = meta["intrinsics"]
            intrinsics = Intrinsics(
                fx=float(k["fx"]), fy=float(k["fy"]), cx=float(k["cx"]), cy=float(k["cy"]),
                width=int(k["width"]), height=int(k["height"]),
            )  # fmt: skip
        elif "fovy_deg" in meta and meta.get("size") == width == height:
            intrinsics = Intrinsics.from_fovy(math.radians(float(meta["fovy_deg"])), width, height)
        else:
            return None, f"{path} gives no intrinsics for a {width}x{height} image (add 'intrinsics')"
        if diameters is None:
            return None, f"{path} has no 'cartridge_diameters_mm' (add the set's cartridge kinds, e.g. [7, 9])"
        context = ScaleContext(intrinsics, tuple(float(d) / 1000.0 for d in diameters))
    except (KeyError, TypeError, ValueError, InputError) as exc:
        return None, f"{path}: bad intrinsics or cartridge_diameters_mm ({exc})"
    return context, ""


def read_rgb(path: Path) -> NDArray[np.uint8]:
    """An RGB image as (H, W, 3) uint8 or a DatasetError naming the file."""
    if not path.is_file():
        raise DatasetError(f"{path}: image file is missing")
    if path.stat().st_size == 0:
        raise DatasetError(f"{path}: image file is empty")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f"{path}: not a readable image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth(path: Path, shape: tuple[int, int] | None = None) -> NDArray[np.float32]:
    """A depth image (TIFF, PNG or .npy) in metres, 0 = invalid; checked against the RGB shape."""
    if not path.is_file():
        raise DatasetError(f"{path}: depth file is missing")
    if path.stat().st_size == 0:
        raise DatasetError(f"{path}: depth file is empty")
    if path.suffix == ".npy":
        try:
            depth = np.load(path)
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{path}: not a readable .npy depth map ({exc})") from exc
    else:
        depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if depth is None:
            raise DatasetError(f"{path}: not a readable depth image")
    depth = np.asarray(depth)
    if depth.ndim == 3:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise DatasetError(f"{path}: depth must be a single-channel image, got shape {depth.shape}")
    if np.issubdtype(depth.dtype, np.integer):  # 16-bit PNG/TIFF depth is millimetres by convention
        depth = depth.astype(np.float32) / 1000.0
    depth = np.nan_to_num(depth.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    if shape is not None and depth.shape != tuple(shape):
        raise DatasetError(f"{path}: depth has shape {depth.shape} but the RGB image is {tuple(shape)}")
    if not np.any(depth > 0):
        raise DatasetError(f"{path}: depth map has no valid pixel")
    return depth


def _millimetres_to_metres(depth: NDArray[np.float32]) -> NDArray[np.float32]:
    valid = depth[depth > 0]
    return depth / 1000.0 if valid.size and float(np.median(valid)) > 20.0 else depth


def read_pcd_depth(path: Path, shape: tuple[int, int]) -> NDArray[np.float32]:
    """Cornell's ASCII point cloud (`x y z rgb index` rows after the header) -> depth image (z) in metres."""
    if not path.is_file():
        raise DatasetError(f"{path}: point-cloud file is missing")
    depth = np.zeros(shape, dtype=np.float32)
    count = 0
    with path.open(encoding="utf-8", errors="replace") as handle:
        for line in handle:
            parts = line.split()
            if len(parts) != 5 or not re.match(r"^[-+0-9.eE]+$", parts[0]):
                continue  # header line
            try:
                z, index = float(parts[2]), int(float(parts[4]))
            except ValueError:
                continue
            row, col = divmod(index, shape[1])
            if 0 <= row < shape[0] and math.isfinite(z):
                depth[row, col] = z
                count += 1
    if count == 0:
        raise DatasetError(f"{path}: point cloud has no points")
    return _millimetres_to_metres(depth)


MAX_RECTANGLE_PX = 10_000.0
"""Largest grasp-rectangle side accepted, pixels (larger than any camera image)."""


def _check_size(path: Path, line: int, width: float, height: float) -> None:
    """A rectangle with no area, a negative side or one larger than any image is a labelling error: read as
    valid it would change the metrics."""
    for name, value in (("opening", width), ("jaw size", height)):
        if not (math.isfinite(value) and 0.0 < value <= MAX_RECTANGLE_PX):
            raise DatasetError(
                f"{path}:{line}: rectangle {name} must be a positive finite size up to {MAX_RECTANGLE_PX:g} px, "
                f"got {value}"
            )


def read_jacquard_grasps(path: Path) -> list[GraspRectangle]:
    """`x;y;theta_deg;opening;jaw_size` per line (see the module docstring for the theta convention)."""
    if not path.is_file():
        raise DatasetError(f"{path}: grasp file is missing")
    rectangles = []
    for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        fields = line.strip().split(";")
        try:
            x, y, theta, opening, jaw = (float(v) for v in fields)
        except ValueError as exc:
            raise DatasetError(f"{path}:{number}: expected 'x;y;theta;opening;jaw_size', got {line.strip()!r}") from exc
        if not all(math.isfinite(v) for v in (x, y, theta, opening, jaw)):
            raise DatasetError(f"{path}:{number}: every value must be a finite number, got {line.strip()!r}")
        _check_size(path, number, opening, jaw)
        rectangles.append(GraspRectangle(center=(x, y), angle=math.radians(theta), width=opening, height=jaw))
    if not rectangles:
        raise DatasetError(f"{path}: grasp file has no rectangle")
    return rectangles


def read_cornell_grasps(path: Path) -> list[GraspRectangle]:
    """Four `x y` corner lines per rectangle; rectangles with a NaN corner are skipped."""
    if not path.is_file():
        raise DatasetError(f"{path}: grasp file is missing")
    lines = [line.strip() for line in path.read_text(encoding="utf-8", errors="replace").splitlines() if line.strip()]
    if not lines:
        raise DatasetError(f"{path}: grasp file is empty")
    if len(lines) % 4:
        raise DatasetError(f"{path}: {len(lines)} corner lines, expected a multiple of 4 (four per rectangle)")
    rectangles = []
    for start in range(0, len(lines), 4):
        try:
            corners = np.array([[float(v) for v in line.split()] for line in lines[start : start + 4]])
        except ValueError as exc:
            raise DatasetError(f"{path}:{start + 1}: corner lines must be 'x y' numbers") from exc
        if corners.shape != (4, 2):
            raise DatasetError(f"{path}:{start + 1}: each corner line must hold exactly two numbers 'x y'")
        if np.isnan(corners).any():  # the Cornell set itself has a few such rectangles
            continue
        if not np.isfinite(corners).all():
            raise DatasetError(f"{path}:{start + 1}: a corner is infinite")
        rectangle = GraspRectangle.from_corners(corners)
        _check_size(path, start + 1, rectangle.width, rectangle.height)
        rectangles.append(rectangle)
    if not rectangles:
        raise DatasetError(f"{path}: every rectangle has a NaN corner")
    return rectangles


class GraspDatasetReader:
    """A list of samples on disk; `load(i)` reads one (lazily, so large sets cost no memory up front)."""

    format: DatasetFormat

    def __init__(self, root: Path, records: list[SampleRecord]) -> None:
        self.root = root
        self.records = records
        if not records:
            raise DatasetError(f"{root}: no {self.format} samples found")

    def __len__(self) -> int:
        return len(self.records)

    def load(self, index: int) -> GraspSample:
        raise NotImplementedError


class JacquardReader(GraspDatasetReader):
    format: DatasetFormat = "jacquard"

    def __init__(self, root: Path | str, depth: DepthKind = "perfect", skip_empty: bool = True) -> None:
        """`skip_empty`: leave out samples whose grasp file holds no line (an image without a graspable object,
        which the rectangle metric cannot score; `graspfill data grasp` can write such files). Their number is
        `self.skipped`. With `skip_empty=False` loading such a sample raises DatasetError."""
        root = Path(root)
        if not root.is_dir():
            raise DatasetError(f"{root}: dataset folder does not exist")
        if depth not in ("perfect", "stereo"):
            raise DatasetError(f"depth must be 'perfect' or 'stereo', got {depth!r}")
        records = []
        self.skipped = 0
        self._scale_cache: dict[tuple[Path, tuple[int, int]], tuple[ScaleContext | None, str]] = {}
        for grasp_path in sorted(root.rglob("*_grasps.txt")):
            if skip_empty and not grasp_path.read_text(encoding="utf-8", errors="replace").strip():
                self.skipped += 1
                continue
            key = grasp_path.name[: -len("_grasps.txt")]
            folder = grasp_path.parent
            object_id = key.split("_", 1)[1] if "_" in key else key
            records.append(
                SampleRecord(
                    key=str(grasp_path.relative_to(root).parent / key),
                    rgb_path=folder / f"{key}_RGB.png",
                    depth_path=folder / f"{key}_{depth}_depth.tiff",
                    grasp_path=grasp_path,
                    object_id=object_id,
                )
            )
        super().__init__(root, records)

    def load(self, index: int) -> GraspSample:
        record = self.records[index]
        rgb = read_rgb(record.rgb_path)
        depth = read_depth(record.depth_path, rgb.shape[:2])
        scale, problem = self._scale(record.grasp_path.parent, rgb.shape[:2])
        return GraspSample(rgb, depth, read_jacquard_grasps(record.grasp_path), record, scale, problem)

    def _scale(self, folder: Path, shape: tuple[int, int]) -> tuple[ScaleContext | None, str]:
        cache = self._scale_cache
        key = (folder, shape)
        if key not in cache:
            found: tuple[ScaleContext | None, str] = (None, f"no dataset.json at or above {folder}")
            for parent in (folder, *folder.parents):
                if (parent / "dataset.json").is_file():
                    found = read_scale_context(parent / "dataset.json", shape)
                    break
                if parent == self.root:
                    break
            cache[key] = found
        return cache[key]


def _cornell_objects(root: Path) -> dict[int, str]:
    table: dict[int, str] = {}
    for z_file in root.rglob("z.txt"):
        for line in z_file.read_text(encoding="utf-8", errors="replace").splitlines():
            parts = line.split()
            if len(parts) >= 2 and parts[0].isdigit():
                table[int(parts[0])] = parts[1]
    return table


class CornellReader(GraspDatasetReader):
    format: DatasetFormat = "cornell"

    def __init__(self, root: Path | str) -> None:
        root = Path(root)
        if not root.is_dir():
            raise DatasetError(f"{root}: dataset folder does not exist")
        objects = _cornell_objects(root)
        records = []
        for grasp_path in sorted(root.rglob("pcd*cpos.txt")):
            base = grasp_path.name[: -len("cpos.txt")]
            folder = grasp_path.parent
            tiff = folder / f"{base}d.tiff"
            number = int(re.sub(r"\D", "", base) or -1)
            records.append(
                SampleRecord(
                    key=str(grasp_path.relative_to(root).parent / base),
                    rgb_path=folder / f"{base}r.png",
                    depth_path=tiff if tiff.exists() else folder / f"{base}.txt",
                    grasp_path=grasp_path,
                    object_id=objects.get(number, base),
                )
            )
        super().__init__(root, records)

    def load(self, index: int) -> GraspSample:
        record = self.records[index]
        rgb = read_rgb(record.rgb_path)
        if record.depth_path.suffix == ".txt":
            depth = read_pcd_depth(record.depth_path, rgb.shape[:2])
        else:
            depth = _millimetres_to_metres(read_depth(record.depth_path, rgb.shape[:2]))
        return GraspSample(
            rgb, depth, read_cornell_grasps(record.grasp_path), record, None, "Cornell images carry no intrinsics"
        )


def open_dataset(root: Path | str, format: DatasetFormat, depth: DepthKind = "perfect") -> GraspDatasetReader:
    if format == "jacquard":
        return JacquardReader(root, depth=depth)
    if format == "cornell":
        return CornellReader(root)
    raise DatasetError(f"unknown dataset format {format!r}; use 'jacquard' or 'cornell'")


def split_indices(
    records: Sequence[SampleRecord], mode: SplitMode = "image", val_fraction: float = 0.1, seed: int = 123
) -> tuple[list[int], list[int]]:
    """(train, validation) indices. `object` keeps every image of one object on the same side.

    The shuffle is seeded, so training and a later `grasp eval` with the same settings see the same split.
    """
    if not 0.0 < val_fraction < 1.0:
        raise DatasetError(f"validation fraction must be in (0, 1), got {val_fraction}")
    if len(records) < 2:
        raise DatasetError(f"a split needs at least 2 samples, the dataset has {len(records)}")
    rng = random.Random(seed)
    if mode == "image":
        order = list(range(len(records)))
        rng.shuffle(order)
        n_val = max(1, round(val_fraction * len(order)))
        return sorted(order[n_val:]), sorted(order[:n_val])
    if mode != "object":
        raise DatasetError(f"split mode must be 'image' or 'object', got {mode!r}")
    groups: dict[str, list[int]] = {}
    for i, record in enumerate(records):
        groups.setdefault(record.object_id, []).append(i)
    if len(groups) < 2:
        raise DatasetError(f"an object-wise split needs at least 2 objects, the dataset has {len(groups)}")
    names = sorted(groups)
    rng.shuffle(names)
    target = max(1, round(val_fraction * len(records)))
    val: list[int] = []
    for name in names[:-1]:  # leave at least one object for training
        if len(val) >= target:
            break
        val.extend(groups[name])
    val_set = set(val)
    return [i for i in range(len(records)) if i not in val_set], sorted(val)


@dataclass(frozen=True)
class Augmentation:
    """Random similarity transform of a training view: rotation, zoom (crop) and shift. Never used on val/test."""

    max_rotation_deg: float = 180.0
    min_zoom: float = 0.75
    """A zoom z in [min_zoom, 1] shows the central z-fraction of the view magnified to the full input."""
    max_shift: float = 0.1
    """Largest shift of the view as a fraction of its side."""

    def sample(self, rng: np.random.Generator, size: int) -> NDArray[np.float64]:
        angle = rng.uniform(-self.max_rotation_deg, self.max_rotation_deg)
        scale = 1.0 / rng.uniform(self.min_zoom, 1.0)
        shift = rng.uniform(-self.max_shift, self.max_shift, size=2) * size
        center = ((size - 1) / 2.0, (size - 1) / 2.0)
        affine = cv2.getRotationMatrix2D(center, angle, scale)
        affine[:, 2] += shift
        return affine


class GraspMapDataset:
    """torch-style dataset of (input (C, S, S), targets (4, S, S), index) built on a reader and a subset.

    Pass `augmentation` only for the training subset: validation and test datasets are separate objects that
    never augment (the public reference shared one augmented object between them).
    """

    def __init__(
        self,
        reader: GraspDatasetReader,
        indices: Sequence[int],
        input_size: int,
        in_channels: int = 4,
        augmentation: Augmentation | None = None,
        px_per_diameter: float | None = None,
    ) -> None:
        """`px_per_diameter`: the model's scale-aware input (None: the centred square, as every older model)."""
        try:
            check_px_per_diameter(px_per_diameter)
        except InputError as exc:
            raise DatasetError(str(exc)) from None
        self.reader = reader
        self.indices = list(indices)
        self.input_size = input_size
        self.in_channels = in_channels
        self.augmentation = augmentation
        self.px_per_diameter = px_per_diameter

    def __len__(self) -> int:
        return len(self.indices)

    def _views(self, sample: GraspSample) -> list[tuple[NDArray[np.uint8], NDArray[np.float32], View]]:
        """`preprocess.prepare_views` of a sample: the same call as evaluation and the live detector make."""
        if self.px_per_diameter is not None and sample.scale is None:
            raise DatasetError(
                f"{sample.record.grasp_path}: a scale-aware model (px_per_diameter={self.px_per_diameter:g}) needs "
                f"the image's intrinsics and cartridge kinds: {sample.scale_problem}"
            )
        try:
            return prepare_views(sample.rgb, sample.depth, self.input_size, self.px_per_diameter, sample.scale)
        except InputError as exc:
            raise DatasetError(f"{sample.record.depth_path}: {exc}") from exc

    def _input(self, sample: GraspSample, rgb: NDArray[np.uint8], depth: NDArray[np.float32]) -> NDArray[np.float32]:
        try:
            return network_input(rgb, depth, self.in_channels)
        except InputError as exc:
            raise DatasetError(f"{sample.record.depth_path}: {exc}") from exc

    def views(
        self, item: int
    ) -> tuple[list[tuple[NDArray[np.float32], list[GraspRectangle], View]], list[GraspRectangle]]:
        """Every un-augmented view of item `item` as (network input, ground truth in that view's input pixels,
        view), and the ground truth in image pixels: for evaluation, which runs all views as the detector does."""
        sample = self.reader.load(self.indices[item])
        out = [
            (self._input(sample, rgb, depth), [view.to_input(r) for r in sample.rectangles], view)
            for rgb, depth, view in self._views(sample)
        ]
        return out, sample.rectangles

    def view(self, item: int) -> tuple[NDArray[np.float32], list[GraspRectangle], View]:
        """The first un-augmented view of item `item` (the only one for a model that is not scale-aware)."""
        return self.views(item)[0][0]

    def __getitem__(self, item: int) -> tuple[object, object, int]:
        _runtime.configure()
        import torch

        sample = self.reader.load(self.indices[item])
        views = self._views(sample)
        if len(views) == 1:
            rgb, depth, view = views[0]
        elif self.augmentation is not None:  # one tile per draw; torch's generator is seeded per worker
            rgb, depth, view = views[int(torch.randint(0, len(views), ()).item())]
        else:
            rgb, depth, view = views[len(views) // 2]
        rectangles = [view.to_input(r) for r in sample.rectangles]
        if self.augmentation is not None:
            # torch's generator is seeded per DataLoader worker, so workers draw different transforms.
            rng = np.random.default_rng(int(torch.randint(0, 2**31 - 1, ()).item()))
            affine = self.augmentation.sample(rng, self.input_size)
            size = (self.input_size, self.input_size)
            rgb = cv2.warpAffine(rgb, affine, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            depth = cv2.warpAffine(
                depth, affine, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0
            )
            rectangles = [r.transformed(affine) for r in rectangles]
        x = self._input(sample, rgb, depth)
        y = target_maps(rectangles, self.input_size)
        return torch.from_numpy(x), torch.from_numpy(y), item
