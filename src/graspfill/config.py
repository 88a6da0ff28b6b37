"""Configuration models (pydantic) and YAML in/out with one-line errors that name the file and the key.

A scenario describes one charging cell; a scalar is fixed and a `[min, max]` pair is sampled per run from the
run's seed (`sample`). This module imports nothing else of the project except the error types.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from graspfill.errors import ConfigError

Range = float | tuple[float, float]
"""A fixed value, or a `[min, max]` pair sampled uniformly per run."""
Metres = Annotated[float, Field(ge=-5.0, le=5.0)]
"""A coordinate in the robot base frame: a UR3 cell is about a metre across; 5 m catches a unit mistake (mm)."""

NAMED_COLORS: dict[str, tuple[int, int, int]] = {
    "yellow": (222, 190, 40),
    "off-white": (226, 220, 200),
    "red": (190, 45, 40),
    "orange": (220, 120, 30),
    "silver-gray": (150, 152, 156),
    "reddish-brown": (128, 68, 48),
    "dark-gray": (70, 70, 72),
}
_HEX = re.compile(r"^#[0-9a-fA-F]{6}$")


def color_rgb(name: str) -> tuple[int, int, int]:
    """RGB (0-255) of a named colour or a '#rrggbb' string."""
    if name in NAMED_COLORS:
        return NAMED_COLORS[name]
    if _HEX.match(name):
        return (int(name[1:3], 16), int(name[3:5], 16), int(name[5:7], 16))
    raise ValueError(f"unknown colour {name!r}: use one of {', '.join(NAMED_COLORS)} or '#rrggbb'")


def sample(value: Range, rng: np.random.Generator) -> float:
    """A fixed value as is; a [min, max] pair sampled uniformly with `rng`."""
    if isinstance(value, tuple):
        lo, hi = value
        return float(lo) if lo == hi else float(rng.uniform(lo, hi))
    return float(value)


def range_bounds(value: Range) -> tuple[float, float]:
    return (float(value[0]), float(value[1])) if isinstance(value, tuple) else (float(value), float(value))


class StrictModel(BaseModel):
    """Unknown keys are errors, so a typo in a YAML file is caught instead of silently ignored; every float is
    finite (`.nan` and `.inf` in YAML are refused: they pass every range check, since comparisons with NaN are
    false)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _check_range(value: Range, lo: float | None = None, hi: float | None = None) -> Range:
    a, b = range_bounds(value)
    if a > b:
        raise ValueError(f"a range must be [min, max] with min <= max, got [{a}, {b}]")
    if lo is not None and a < lo:
        raise ValueError(f"must be >= {lo}, got {a}")
    if hi is not None and b > hi:
        raise ValueError(f"must be <= {hi}, got {b}")
    return value


class CartridgeSpec(StrictModel):
    """One kind of emulsion-explosive cartridge (a cylinder)."""

    diameter_mm: Annotated[float, Field(gt=0, le=80)]
    length_mm: Annotated[float, Field(gt=0, le=600)]
    mass_g: Annotated[float, Field(gt=0, le=3000)]
    colors: list[str] = Field(default_factory=lambda: ["yellow"], min_length=1)
    count: Annotated[int, Field(ge=1, le=24)] = 1

    @field_validator("colors")
    @classmethod
    def _colors_known(cls, v: list[str]) -> list[str]:
        for name in v:
            color_rgb(name)
        return v

    @property
    def diameter(self) -> float:
        return self.diameter_mm / 1000.0

    @property
    def length(self) -> float:
        return self.length_mm / 1000.0


class HoleGrid(StrictModel):
    """Blast holes drilled in a grid on the face. A list of diameters is cycled over the holes, row by row."""

    diameter_mm: float | list[float]
    depth_mm: Annotated[float, Field(gt=0, le=2000)]
    rows: Annotated[int, Field(ge=1, le=8)] = 1
    cols: Annotated[int, Field(ge=1, le=8)] = 1
    spacing_mm: Annotated[float, Field(gt=0, le=1000)]
    charge_depth_mm: Annotated[float, Field(ge=0, le=2000)] | None = None
    """Target depth of the cartridge's rear face below the face surface; default: cartridge fully inside + 5 mm."""

    @field_validator("diameter_mm")
    @classmethod
    def _positive(cls, v: float | list[float]) -> float | list[float]:
        values = v if isinstance(v, list) else [v]
        if not values or any(d <= 0 or d > 200 for d in values):
            raise ValueError("hole diameters must be in (0, 200] mm")
        return v

    @property
    def diameters_mm(self) -> list[float]:
        return list(self.diameter_mm) if isinstance(self.diameter_mm, list) else [self.diameter_mm]

    @property
    def count(self) -> int:
        return self.rows * self.cols


class FaceSpec(StrictModel):
    """The tunnel face seen by the camera."""

    color: str = "silver-gray"
    tilt_deg: Range = 0.0
    holes: HoleGrid
    relief_mm: Range = (0.0, 3.0)
    """Amplitude of the face's surface relief (rock texture)."""

    @field_validator("color")
    @classmethod
    def _color_known(cls, v: str) -> str:
        color_rgb(v)
        return v

    @field_validator("tilt_deg")
    @classmethod
    def _tilt(cls, v: Range) -> Range:
        return _check_range(v, 0.0, 60.0)

    @field_validator("relief_mm")
    @classmethod
    def _relief(cls, v: Range) -> Range:
        return _check_range(v, 0.0, 50.0)


class LightingSpec(StrictModel):
    lux: Range = (90.0, 120.0)

    @field_validator("lux")
    @classmethod
    def _lux(cls, v: Range) -> Range:
        return _check_range(v, 1.0, 5000.0)


class CameraSpec(StrictModel):
    """The wrist RGB-D camera (a D435i-like sensor by default)."""

    depth_noise: Literal["none", "d435i"] = "d435i"
    width: Annotated[int, Field(ge=64, le=1920)] = 640
    height: Annotated[int, Field(ge=48, le=1080)] = 480
    fovy_deg: Annotated[float, Field(gt=10, lt=120)] = 42.5
    pose_jitter_mm: Annotated[float, Field(ge=0, le=50)] = 3.0
    pose_jitter_deg: Annotated[float, Field(ge=0, le=10)] = 1.0


class ModelsSpec(StrictModel):
    """The networks a scenario is charged with by default: folder names in the project's `models/` (the run's
    `--grasp-model` / `--hole-model` still win). None: the shipped defaults (`graspfill.wiring`)."""

    grasp: Annotated[str, Field(pattern=r"^[A-Za-z0-9._-]+$")] | None = None
    holes: Annotated[str, Field(pattern=r"^[A-Za-z0-9._-]+$")] | None = None


class Box(StrictModel):
    """An axis-aligned box in the robot base frame, metres."""

    min: tuple[Metres, Metres, Metres]
    max: tuple[Metres, Metres, Metres]

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        if any(a >= b for a, b in zip(self.min, self.max, strict=True)):
            raise ValueError(f"box min {self.min} must be below max {self.max} on every axis")
        return self

    def contains(self, point: Any, margin: float = 0.0) -> bool:
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= np.asarray(self.min) - margin) and np.all(p <= np.asarray(self.max) + margin))


class MotionLimits(StrictModel):
    """Caps the controller and the safety check enforce (UR3 limits are higher)."""

    max_tcp_speed: Annotated[float, Field(gt=0, le=1.0)] = 0.25
    """m/s"""
    max_tcp_acceleration: Annotated[float, Field(gt=0, le=5.0)] = 1.2
    """m/s^2"""
    max_joint_speed: Annotated[float, Field(gt=0, le=6.3)] = 3.14
    """rad/s"""
    max_joint_acceleration: Annotated[float, Field(gt=0, le=40.0)] = 8.0
    """rad/s^2"""
    approach_speed: Annotated[float, Field(gt=0, le=0.5)] = 0.05
    """m/s for the last centimetres of a pick, an insertion or a push"""


class CharucoSpec(StrictModel):
    """The ChArUco board used for hand-eye calibration (OpenCV's cv2.aruco.CharucoBoard)."""

    squares: tuple[int, int] = (7, 5)
    """Squares along x and y. Keep the row count odd: even counts trip OpenCV's legacy-pattern flag."""
    square_mm: Annotated[float, Field(gt=0, le=500)] = 30.0
    marker_mm: Annotated[float, Field(gt=0, le=500)] = 22.0
    dictionary: str = "DICT_5X5_100"

    @model_validator(mode="after")
    def _marker_fits(self) -> CharucoSpec:
        if self.marker_mm >= self.square_mm:
            raise ValueError("marker_mm must be smaller than square_mm")
        return self


class CellSpec(StrictModel):
    """Where things are in the robot base frame, and the safety envelope."""

    platform_center: tuple[Metres, Metres, Metres] = (0.0, -0.30, 0.0)
    """Centre of the platform's top surface, where the cartridges lie."""
    platform_half: tuple[Annotated[float, Field(gt=0, le=2.0)], Annotated[float, Field(gt=0, le=2.0)]] = (0.30, 0.20)
    """Half the platform top's size along base x and y, metres."""
    face_center: tuple[Metres, Metres, Metres] = (0.42, 0.0, 0.20)
    """Centre of the hole grid on the face surface; the face normal points back at the robot (-x) before tilt."""
    face_yaw_deg: Annotated[float, Field(ge=-180, le=180)] = 0.0
    """Direction the holes are drilled (the face's inward normal before tilt), degrees about base z from +x. Turned
    away from the base (the holes' axes across, not along, the line to the base axis), the push to depth of the
    holes nearest the robot keeps the flange out of the UR3's unreachable core."""
    workspace: Box | None = None
    """The box the flange and the TCP stay inside; None (the default): derived from the cell's geometry
    (`graspfill.cell_limits`: above the floor, within the arm's reach). State one for a cell with a fence."""
    keep_out: list[Box] = Field(default_factory=list)
    """Boxes the flange and the TCP stay out of, besides those derived from the cell (the platform's table, the
    robot's mount: `graspfill.cell_limits.keep_out`)."""
    floor_z: Metres | None = None
    """Height of the cell's floor in the base frame; None: 0.45 m below the lower of the platform's top and the
    face's centre (`graspfill.cell_limits.floor_z`, where the simulated cell puts it). A real cell states it."""
    limits: MotionLimits = MotionLimits()
    board: CharucoSpec = CharucoSpec()
    board_center: tuple[Metres, Metres, Metres] = (0.20, -0.25, 0.0)
    """Where the calibration board lies (face up) in the base frame."""
    view_distance: Annotated[float, Field(gt=0.1, le=1.0)] = 0.30
    """Camera distance from the platform / the face at the viewing points (the paper: about 0.3 m)."""
    cartridge_layout: Literal["scattered", "parallel"] = "scattered"
    """How the loader lays the cartridges on the platform: anywhere at any angle (`scattered`), or side by side
    at one angle, a gap apart, as from a tray (`parallel`)."""
    cartridge_gap_mm: Annotated[float, Field(ge=0, le=200)] = 10.0
    """How far apart the loader lays the cartridges on the platform (the simulated cell draws layouts with at
    least this gap). A two-finger gripper picking from above needs about 17 mm of platform beside a cartridge
    for each finger (half the open width plus the finger, less the radius), so a charging tray should leave it."""

    @property
    def face_inward(self) -> tuple[float, float, float]:
        """Unit vector into the face before tilt (`face_yaw_deg` about base z from +x)."""
        yaw = math.radians(self.face_yaw_deg)
        return (math.cos(yaw), math.sin(yaw), 0.0)


IntRange = int | tuple[int, int]
"""A fixed whole number, or a `[min, max]` pair sampled uniformly per seed, both ends included."""


def sample_int(value: IntRange, rng: np.random.Generator) -> int:
    if isinstance(value, tuple):
        lo, hi = value
        return int(lo) if lo == hi else int(rng.integers(lo, hi + 1))
    return int(value)


def _check_int_range(value: IntRange, lo: int, hi: int) -> IntRange:
    a, b = value if isinstance(value, tuple) else (value, value)
    if a > b or a < lo or b > hi:
        raise ValueError(f"must be a whole number or [min, max] within [{lo}, {hi}], got {value}")
    return value


class KitCartridge(CartridgeSpec):
    """A cartridge kind of a kit; its count may be a range, sampled per seed."""

    count: IntRange = 1  # type: ignore[assignment]

    @field_validator("count")
    @classmethod
    def _count(cls, v: IntRange) -> IntRange:
        return _check_int_range(v, 1, 24)


class KitHoles(StrictModel):
    """A kit's drilling plan: the bits and the depth fixed, the grid's rows, columns and spacing sampled."""

    diameter_mm: float | list[float]
    depth_mm: Annotated[float, Field(gt=0, le=2000)]
    charge_depth_mm: Annotated[float, Field(ge=0, le=2000)] | None = None
    rows: IntRange = 2
    cols: IntRange = 3
    spacing_mm: Range

    @field_validator("rows", "cols")
    @classmethod
    def _grid(cls, v: IntRange) -> IntRange:
        return _check_int_range(v, 1, 8)

    @field_validator("spacing_mm")
    @classmethod
    def _spacing(cls, v: Range) -> Range:
        return _check_range(v, 1.0, 1000.0)

    @field_validator("diameter_mm")
    @classmethod
    def _positive(cls, v: float | list[float]) -> float | list[float]:
        values = v if isinstance(v, list) else [v]
        if not values or any(d <= 0 or d > 200 for d in values):
            raise ValueError("hole diameters must be in (0, 200] mm")
        return v

    @model_validator(mode="after")
    def _rock_between(self) -> KitHoles:
        widest = max(self.diameter_mm if isinstance(self.diameter_mm, list) else [self.diameter_mm])
        if range_bounds(self.spacing_mm)[0] <= widest + 10.0:
            raise ValueError(
                f"spacing_mm from {range_bounds(self.spacing_mm)[0]} mm leaves less than 10 mm of rock between "
                f"holes of {widest} mm"
            )
        return self


class Kit(StrictModel):
    """One scale of charging job a variety cell may be: its cartridges, its holes, and the networks for them."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9._-]+$")]
    weight: Annotated[float, Field(gt=0)] = 1.0
    """How often this kit is drawn, relative to the others."""
    cartridges: list[KitCartridge] = Field(min_length=1)
    holes: KitHoles
    relief_mm: Range | None = None
    """The face's relief for this kit (None: the scenario's)."""
    models: ModelsSpec = ModelsSpec()

    @field_validator("cartridges", mode="before")
    @classmethod
    def _one_or_many(cls, v: Any) -> Any:
        return [v] if isinstance(v, dict) else v


class Envelope(StrictModel):
    """Where the face's centre may be, metres in the robot base frame, each coordinate fixed or a range."""

    x: Range
    y: Range
    z: Range

    @field_validator("x", "y", "z")
    @classmethod
    def _metres(cls, v: Range) -> Range:
        return _check_range(v, -5.0, 5.0)


class VarietySpec(StrictModel):
    """What a variety scenario samples per seed, on top of what every scenario samples (tilt, relief, light):
    the kit (cartridge and hole scale), the hole grid, the face's centre within an envelope in front of the
    robot and its turn about the vertical, its colour, the cartridges' number and how they are laid out. The
    sampled cell is task data the controller is given (as a user's cell layout and drilling plan are); the face's
    tilt stays the cell's hidden condition."""

    kits: list[Kit] = Field(min_length=1)
    face_center: Envelope
    face_yaw_deg: Range = 0.0
    face_colors: list[str] | None = None
    cartridge_layouts: list[Literal["scattered", "parallel"]] = Field(default_factory=lambda: ["scattered"])
    cartridge_gap_mm: Range | None = None

    @field_validator("face_colors")
    @classmethod
    def _colors(cls, v: list[str] | None) -> list[str] | None:
        for name in v or []:
            color_rgb(name)
        return v

    @field_validator("face_yaw_deg")
    @classmethod
    def _yaw(cls, v: Range) -> Range:
        return _check_range(v, -180.0, 180.0)

    @field_validator("cartridge_gap_mm")
    @classmethod
    def _gap(cls, v: Range | None) -> Range | None:
        return None if v is None else _check_range(v, 0.0, 200.0)


VARIETY_STREAM = 0x7A71E7
"""Spawn key of the random stream a variety scenario samples its cell from (apart from the simulated cell's)."""
HOME_FLANGE = (0.162, -0.154, 0.249)
"""Where the UR3's flange is at its home joint angles (`sim.arm.UR3_HOME`), base frame, metres."""
HOME_WALL_CLEARANCE = 0.10
"""How far in front of the face wall (as a plane, before its tilt) a variety cell keeps the flange at home: the
wrist camera's housing reaches about 0.085 m from it (seen: a wall 0.083 m from the flange touched the housing at
home, 843 N at the first move; one 0.086 m off did not)."""
MAX_FACE_REDRAWS = 50


def wall_clearance_at_home(face_center: Sequence[float], face_yaw_deg: float) -> float:
    """How far the home flange stands in front of the face wall's plane through `face_center`, turned
    `face_yaw_deg` about base z (the wall spans the cell's side, so its plane is what the arm meets)."""
    yaw = math.radians(face_yaw_deg)
    inward = (math.cos(yaw), math.sin(yaw))
    return -sum((HOME_FLANGE[i] - float(face_center[i])) * inward[i] for i in range(2))


class Scenario(StrictModel):
    """One charging cell: what is on the platform, what the face looks like, light and camera."""

    name: str = "scenario"
    cartridges: list[CartridgeSpec]
    face: FaceSpec
    lighting: LightingSpec = LightingSpec()
    camera: CameraSpec = CameraSpec()
    cell: CellSpec = CellSpec()
    models: ModelsSpec = ModelsSpec()
    variety: VarietySpec | None = None
    """A family of cells, one per seed (`for_seed`); None: this one cell."""
    variant: dict[str, Any] | None = None
    """What `for_seed` drew for this cell (the kit, the grid, the face's place), for the run's record."""

    @field_validator("cartridges", mode="before")
    @classmethod
    def _one_or_many(cls, v: Any) -> Any:
        return [v] if isinstance(v, dict) else v

    @property
    def cartridge_count(self) -> int:
        return sum(c.count for c in self.cartridges)

    def for_seed(self, seed: int) -> Scenario:
        """The cell of `seed`: this scenario itself unless it is a variety (then one cell drawn from it, with the
        kit's cartridges, holes and networks, the grid, the face's place and turn, the cartridges' layout)."""
        v = self.variety
        if v is None:
            return self
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(VARIETY_STREAM,)))
        weights = np.array([k.weight for k in v.kits], dtype=float)
        kit = v.kits[int(rng.choice(len(v.kits), p=weights / weights.sum()))]
        holes = kit.holes
        grid = HoleGrid(
            diameter_mm=holes.diameter_mm,
            depth_mm=holes.depth_mm,
            charge_depth_mm=holes.charge_depth_mm,
            rows=sample_int(holes.rows, rng),
            cols=sample_int(holes.cols, rng),
            spacing_mm=round(sample(holes.spacing_mm, rng), 1),
        )
        cartridges = [
            CartridgeSpec(**{**c.model_dump(exclude={"count"}), "count": sample_int(c.count, rng)})
            for c in kit.cartridges
        ]
        centre = tuple(round(sample(getattr(v.face_center, k), rng), 4) for k in ("x", "y", "z"))
        yaw = round(sample(v.face_yaw_deg, rng), 2)
        # A cell a person could build: the face wall clear of the robot at home. Where the draw puts the wall
        # nearer, the face's place and turn are drawn again from their own stream (the other draws stay).
        again = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(VARIETY_STREAM, 1)))
        for _ in range(MAX_FACE_REDRAWS):
            if wall_clearance_at_home(centre, yaw) >= HOME_WALL_CLEARANCE:
                break
            centre = tuple(round(sample(getattr(v.face_center, k), again), 4) for k in ("x", "y", "z"))
            yaw = round(sample(v.face_yaw_deg, again), 2)
        else:
            raise ConfigError(
                f"variety seed {seed}: no face place and turn in the envelope keeps the face wall "
                f"{HOME_WALL_CLEARANCE} m clear of the robot's home pose (face_center, face_yaw_deg)"
            )
        color = str(rng.choice(v.face_colors)) if v.face_colors else self.face.color
        layout = str(rng.choice(v.cartridge_layouts))
        gap = self.cell.cartridge_gap_mm if v.cartridge_gap_mm is None else round(sample(v.cartridge_gap_mm, rng), 1)
        face = self.face.model_copy(
            update={"holes": grid, "color": color, **({} if kit.relief_mm is None else {"relief_mm": kit.relief_mm})}
        )
        cell = self.cell.model_copy(
            update={"face_center": centre, "face_yaw_deg": yaw, "cartridge_layout": layout, "cartridge_gap_mm": gap}
        )
        models = kit.models if (kit.models.grasp or kit.models.holes) else self.models
        variant = {
            "kit": kit.name,
            "rows": grid.rows,
            "cols": grid.cols,
            "spacing_mm": grid.spacing_mm,
            "face_center": list(centre),
            "face_yaw_deg": yaw,
            "face_color": color,
            "cartridge_layout": layout,
            "cartridge_gap_mm": gap,
            "cartridges": sum(c.count for c in cartridges),
        }
        data = self.model_dump(exclude={"variety", "variant", "cartridges", "face", "cell", "models"})
        return Scenario(**data, cartridges=cartridges, face=face, cell=cell, models=models, variant=variant)

    def fixed(self) -> list[Scenario]:
        """Every kit's cell at the variety's first draw of the rest (for what does not depend on the layout, such
        as which networks a campaign runs); [self] for a scenario that is one cell."""
        if self.variety is None:
            return [self]
        out = []
        for kit in self.variety.kits:
            one = self.model_copy(update={"variety": self.variety.model_copy(update={"kits": [kit]})})
            out.append(one.for_seed(0))
        return out


class RosTransformation(StrictModel):
    """A transform as `easy_handeye` writes it: translation in metres, unit quaternion (x, y, z, w)."""

    x: float
    y: float
    z: float
    qx: float
    qy: float
    qz: float
    qw: float

    @classmethod
    def from_matrix(cls, T: Any) -> RosTransformation:
        M = np.asarray(T, dtype=float)
        qx, qy, qz, qw = _quaternion(M[:3, :3])
        return cls(x=M[0, 3], y=M[1, 3], z=M[2, 3], qx=qx, qy=qy, qz=qz, qw=qw)

    def matrix(self) -> np.ndarray:
        q = np.array([self.qx, self.qy, self.qz, self.qw])
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-6:
            raise ValueError(f"quaternion norm is {norm:.6f}, not 1")
        x, y, z, w = q / norm
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, (self.x, self.y, self.z)
        return T


def _quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(qx, qy, qz, qw) of a rotation matrix, qw >= 0 (Shepperd's method)."""
    t = float(np.trace(R))
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        v = [0.0, 0.0, 0.0]
        v[i], v[j], v[k] = s / 4, (R[j, i] + R[i, j]) / s, (R[k, i] + R[i, k]) / s
        q = (v[0], v[1], v[2], (R[k, j] - R[j, k]) / s)
    qa = np.asarray(q, dtype=float)
    qa = qa / np.linalg.norm(qa)
    if qa[3] < 0:
        qa = -qa
    return float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3])


class CalibrationResult(StrictModel):
    """What `graspfill calibrate` writes: the camera mount on the tool flange, and how it was found.

    The same file carries the mount as `easy_handeye` writes an eye-in-hand result (`eye_on_hand`, the four frame
    names and `transformation`: robot_effector_frame -> tracking_base_frame). Files without the ROS keys (written
    before they existed) load with the defaults and `transformation` derived from `T_tool_camera`; a file with
    both must have them agree."""

    T_tool_camera: list[list[float]]
    method: str
    n_views: Annotated[int, Field(ge=0)]
    """The views the mount was solved from; 0 for a mount taken from its drawing (`method` "nominal")."""
    residual_translation_mm: Annotated[float, Field(ge=0)] | None = None
    residual_rotation_deg: Annotated[float, Field(ge=0, le=180)] | None = None
    eye_on_hand: Literal[True] = True
    """The camera rides on the wrist (only that kind of calibration is solved here)."""
    robot_base_frame: str = "base"
    """UR's `base` frame (ur_description), the frame of the controller's TCP poses."""
    robot_effector_frame: str = "tool0"
    """The tool flange (ur_description's `tool0`), the parent of the camera."""
    tracking_base_frame: str = "camera_color_optical_frame"
    """The camera's optical frame (realsense2_camera's name; x right, y down, z along the view)."""
    tracking_marker_frame: str = "charuco_board"
    transformation: RosTransformation | None = None
    """`T_tool_camera` as translation and quaternion; derived from it when absent."""

    @model_validator(mode="before")
    @classmethod
    def _derive_transformation(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("transformation") is None and "T_tool_camera" in data:
            M = np.asarray(data["T_tool_camera"], dtype=float)
            if M.shape == (4, 4) and np.all(np.isfinite(M)):
                data = {**data, "transformation": RosTransformation.from_matrix(M)}
        return data

    @model_validator(mode="after")
    def _transformation_agrees(self) -> CalibrationResult:
        if self.transformation is None:
            return self
        M = self.matrix()
        R = M[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("T_tool_camera's rotation is not a rotation matrix")
        T = self.transformation.matrix()
        dt = float(np.linalg.norm(T[:3, 3] - M[:3, 3]))
        cos = (float(np.trace(T[:3, :3].T @ R)) - 1.0) / 2.0
        dr = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
        if dt > 1e-6 or dr > 1e-4:
            raise ValueError(
                f"transformation disagrees with T_tool_camera by {dt * 1000:.3f} mm and {dr:.4f} deg: "
                "edit one, or delete transformation to derive it"
            )
        return self

    @field_validator("T_tool_camera")
    @classmethod
    def _is_4x4(cls, v: list[list[float]]) -> list[list[float]]:
        M = np.asarray(v, dtype=float)
        if M.shape != (4, 4) or not np.all(np.isfinite(M)):
            raise ValueError("must be a 4x4 matrix of finite numbers")
        return v

    def matrix(self) -> np.ndarray:
        return np.asarray(self.T_tool_camera, dtype=float)


class GripperCalibration(StrictModel):
    """What `graspfill gripper calibrate` writes beside the cell's other files: the Robotiq position registers at
    which this gripper's fingers stop fully open and closed on nothing; widths map linearly between them."""

    open_position: Annotated[int, Field(ge=0, le=255)]
    closed_position: Annotated[int, Field(ge=0, le=255)]
    stroke_mm: Annotated[float, Field(gt=0)] = 85.0
    host: str | None = None
    """The controller it was measured on."""

    @model_validator(mode="after")
    def _ordered(self) -> GripperCalibration:
        if self.open_position >= self.closed_position:
            raise ValueError("open_position must be below closed_position")
        return self


ModelT = TypeVar("ModelT", bound=BaseModel)


def _format_validation_error(path: Path, err: ValidationError) -> str:
    first = err.errors()[0]
    key = ".".join(str(p) for p in first["loc"] if p not in ("function-after", "tagged-union")) or "(top level)"
    msg = first["msg"]
    got = first.get("input")
    got_txt = "" if isinstance(got, dict | list) or got is None else f" (got {got!r})"
    more = len(err.errors()) - 1
    tail = f"; {more} more problem(s)" if more > 0 else ""
    return f"{path}: {key}: {msg}{got_txt}{tail}"


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing file or bad syntax is a ConfigError naming the file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: file not found")
    try:
        return yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{p}: {problem}{where}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a UTF-8 text file") from None


def load_model(path: str | Path, model: type[ModelT]) -> ModelT:
    """Load a YAML file into a pydantic model; errors name the file, the key and the problem in one line."""
    data = load_yaml(path)
    if data is None:
        raise ConfigError(f"{path}: file is empty")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top level, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(Path(path), err)) from None


def save_model(obj: BaseModel, path: str | Path) -> Path:
    """Write a model as YAML (tuples as lists), creating parent folders."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(yaml.safe_dump(obj.model_dump(mode="json"), sort_keys=False), encoding="utf-8")
    return p


def load_scenario(path: str | Path) -> Scenario:
    """A scenario YAML file (see scenarios/field.yaml)."""
    return load_model(path, Scenario)
