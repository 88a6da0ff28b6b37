"""Build the simulated charging cell from a scenario: platform with cartridges, tunnel face with holes, lights,
cameras and (optionally) the ChArUco board; the arm comes from `graspfill.sim.arm.add_arm` when it exists.

Everything random comes from one seed through independent streams (`_streams`), so adding randomness to one
part of the cell never changes another, and the same seed gives the same scene and the same images.

Layout (world == robot base frame, z up; positions from `CellSpec`):
- the platform is a table whose top surface is at `platform_center` (cartridges lie on it, on their side);
- the face is a wall whose outward normal looks back at the robot (-x), tilted about the world y-axis by the
  sampled tilt so that its top leans away from the robot (the hole axes then point slightly downwards);
- the hole grid is centred on `face_center`, row 0 on top, 16-box rings for the bore and a dark bottom cap.

Light level: lux in the scenario maps linearly to the lights' diffuse intensity, `diffuse = 0.7 * lux / 100`
(clipped to 1) for the key light and 40% of that for the fill light, with ambient `0.15 * lux / 100`; so the
paper's 90-120 lux gives 0.63-0.84 diffuse, a normally exposed image, and 10 lux a dark one.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill import cell_limits
from graspfill.config import CartridgeSpec, Scenario, color_rgb, sample
from graspfill.errors import ConfigError, SimulationError
from graspfill.frames import Matrix4, invert, look_at, make_transform, rot_y, rot_z, rotation_about
from graspfill.sim import textures
from graspfill.sim.truth import CartridgeTruth, CellTruth, HoleTruth

VIEWPOINT_CAMERA = "viewpoint"
"""A world camera that `graspfill.sim.camera` moves to any requested pose before rendering."""

PLATFORM_HALF = (0.30, 0.20)  # CellSpec.platform_half's default (the grasp data generator uses it)
"""Half size (x, y) of the platform table top, metres."""
PLACEMENT_HALF = (0.14, 0.11)
"""Half size (x, y) of the area cartridge centres are drawn from; keeps them within the UR3's reach."""
FACE_HALF = (0.70, 0.60)
"""Half size of the face wall in its own plane (x_face along world y, y_face up the face)."""
FACE_PLATE = 0.015
"""Thickness of the face plate that the bores are cut through; the bore rings continue behind it."""
RING_PIECES = 16
COLLISION_GROUP = 3
"""Geom group of collision-only geoms (MuJoCo renders groups 0-2 by default)."""
BORE_SEAT = 0.001
"""The face plate's openings are this much wider than the bores, whose walls are boxes of their own."""
SKIN_OFFSET = 0.0002
"""The face's visual skin sits this far in front of the collision surface."""
TEXTURE_TILE = 0.5
"""Metres per repeat of the rock texture."""
CARTRIDGE_FRICTION = (0.5, 0.005, 0.0001)
CONTACT_SOLREF = (0.004, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
DEFAULT_CHARGE_DEPTH = 0.005
"""Rear face of the cartridge 5 mm below the surface (fully inside) when the scenario gives no charge depth."""

_STREAMS = ("cartridges", "face", "lights", "camera", "arm", "platform")


def _streams(seed: int) -> dict[str, np.random.Generator]:
    children = np.random.SeedSequence(seed).spawn(len(_STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(_STREAMS, children, strict=True)}


def light_levels(lux: float) -> tuple[float, float]:
    """(key light diffuse, ambient) for a light level in lux (see the module docstring)."""
    return min(1.0, 0.7 * lux / 100.0), min(0.6, 0.15 * lux / 100.0)


def _rgba(rgb: tuple[int, int, int] | NDArray[np.float64], alpha: float = 1.0) -> list[float]:
    c = np.clip(np.asarray(rgb, dtype=float) / 255.0, 0.0, 1.0)
    return [float(c[0]), float(c[1]), float(c[2]), alpha]


def _quat(R: NDArray[np.float64]) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q.tolist()


def opencv_to_mujoco_camera(R_world_cv: NDArray[np.float64]) -> NDArray[np.float64]:
    """MuJoCo cameras look along -z with y up; OpenCV's look along +z with y down."""
    return R_world_cv @ np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Conditions:
    """The sampled conditions of one cell (what the seed chose)."""

    face_color: str
    face_rgb: tuple[int, int, int]
    tilt_deg: float
    lux: float
    relief_mm: float
    cartridge_colors: list[str]
    platform_rgb: tuple[int, int, int]

    def to_dict(self) -> dict[str, object]:
        return {
            "face_color": self.face_color,
            "face_rgb": list(self.face_rgb),
            "tilt_deg": self.tilt_deg,
            "lux": self.lux,
            "relief_mm": self.relief_mm,
            "cartridge_colors": list(self.cartridge_colors),
        }


@dataclass
class Cell:
    """A built cell: the MuJoCo model and data, ground truth, sampled conditions and the viewing points."""

    scenario: Scenario
    seed: int
    model: mujoco.MjModel
    data: mujoco.MjData
    truth: CellTruth
    conditions: Conditions
    T_world_view_platform: Matrix4
    """OpenCV camera pose at the platform viewing point (view_distance above it, looking down, jittered)."""
    T_world_view_face: Matrix4
    """OpenCV camera pose at the face viewing point (view_distance in front of it, jittered)."""
    has_arm: bool = False
    arm: object | None = None
    """Whatever `graspfill.sim.arm.add_arm` returned (the arm engineer's handle), None without the arm."""
    extra: dict[str, object] = field(default_factory=dict)

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)


# --------------------------------------------------------------------------------------------------- builders


def _new_spec(scenario: Scenario) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = f"graspfill_{scenario.name}"
    opt = spec.option
    opt.timestep = 0.002
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 100.0
    # multi-CCD is on by default in MuJoCo 4 (nothing to enable); a cylinder on a box needs it.
    vis = spec.visual
    vis.quality.offsamples = 0  # no multisampling: 10x faster offscreen renders
    vis.global_.offwidth = 1280
    vis.global_.offheight = 960
    vis.map.znear = 0.005
    vis.map.zfar = 20.0
    vis.headlight.active = 0
    return spec


def _add_texture(spec: mujoco.MjSpec, name: str, image: NDArray[np.uint8]) -> None:
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D)
    tex.width = int(image.shape[1])
    tex.height = int(image.shape[0])
    tex.nchannel = 3
    tex.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()


def _add_material(
    spec: mujoco.MjSpec,
    name: str,
    rgba: list[float],
    texture: str | None = None,
    texrepeat: tuple[float, float] = (1.0, 1.0),
    texuniform: bool = True,
    specular: float = 0.1,
    shininess: float = 0.1,
) -> None:
    mat = spec.add_material(name=name)
    mat.rgba = rgba
    mat.specular = specular
    mat.shininess = shininess
    if texture is not None:
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
        mat.texrepeat = list(texrepeat)
        mat.texuniform = texuniform


def _static_box(
    body: mujoco.MjsBody,
    name: str,
    pos: NDArray[np.float64] | list[float],
    half: NDArray[np.float64] | list[float],
    material: str,
    quat: list[float] | None = None,
    collide: bool = True,
) -> mujoco.MjsGeom:
    g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(map(float, half)), pos=list(map(float, pos)))
    if quat is not None:
        g.quat = quat
    g.material = material
    g.rgba = [0.5, 0.5, 0.5, 1.0]  # the default: MuJoCo then takes the material's colour
    g.solref = list(CONTACT_SOLREF)
    g.solimp = list(CONTACT_SOLIMP)
    if not collide:
        g.contype = 0
        g.conaffinity = 0
    return g


def _face_frame(scenario: Scenario, tilt_deg: float) -> Matrix4:
    """T_world_face: z into the face (the insertion direction), x level along the face (world y at yaw 0), origin
    at face_center; the face turned `face_yaw_deg` about world z, then tilted (top away) by `tilt_deg`."""
    yaw = rot_z(math.radians(scenario.cell.face_yaw_deg))
    z = yaw @ rot_y(math.radians(tilt_deg)) @ np.array([1.0, 0.0, 0.0])
    x = yaw @ np.array([0.0, 1.0, 0.0])
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), scenario.cell.face_center)


def _hole_layout(scenario: Scenario) -> list[tuple[int, int, float, float, float]]:
    """(row, col, x_face, y_face, diameter) of each hole, row 0 on top; diameters cycle over the holes."""
    grid = scenario.face.holes
    spacing = grid.spacing_mm / 1000.0
    diameters = grid.diameters_mm
    if spacing <= max(diameters) / 1000.0 + 0.01:
        raise ConfigError(
            f"face.holes.spacing_mm: {grid.spacing_mm} mm leaves less than 10 mm of rock between holes of "
            f"{max(diameters)} mm; increase the spacing"
        )
    out = []
    for r in range(grid.rows):
        for c in range(grid.cols):
            k = r * grid.cols + c
            x = (c - (grid.cols - 1) / 2.0) * spacing
            y = ((grid.rows - 1) / 2.0 - r) * spacing
            out.append((r, c, x, y, diameters[k % len(diameters)] / 1000.0))
    W, H = FACE_HALF
    if any(abs(x) + d / 2 > W - 0.02 or abs(y) + d / 2 > H - 0.02 for _, _, x, y, d in out):
        raise ConfigError(
            f"face.holes: a {grid.rows}x{grid.cols} grid at {grid.spacing_mm} mm spacing does not fit on the "
            f"simulated face ({2 * W * 1000:.0f} x {2 * H * 1000:.0f} mm, 20 mm border); reduce spacing_mm or the grid"
        )
    return out


def _add_face_skin(spec: mujoco.MjSpec, face: mujoco.MjsBody, holes: list[tuple[float, float, float]]) -> None:
    """One visual mesh over the whole face with 16-gon openings matching the bore rings: a tiled texture
    crosses the plate boxes' borders without a seam (each box would restart the texture)."""
    import shapely
    from shapely.geometry import Polygon, box

    W, H = FACE_HALF
    k = np.arange(RING_PIECES) + 0.5  # polygon vertices between the ring boxes' tangent points
    openings = []
    for x, y, r in holes:
        rc = r / math.cos(math.pi / RING_PIECES)
        a = 2.0 * math.pi * k / RING_PIECES
        openings.append(Polygon(np.column_stack([x + rc * np.cos(a), y + rc * np.sin(a)])))
    sheet = box(-W, -H, W, H).difference(shapely.union_all(openings))
    triangles = shapely.constrained_delaunay_triangles(sheet)
    verts: list[list[float]] = []
    faces: list[int] = []
    index: dict[tuple[float, float], int] = {}
    for tri in triangles.geoms:
        pts = list(tri.exterior.coords)[:3]
        (x0, y0), (x1, y1), (x2, y2) = pts
        if (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) > 0:
            pts = [pts[0], pts[2], pts[1]]  # clockwise in (x, y) so the normal is -z: towards the robot
        for px, py in pts:
            key = (round(px, 7), round(py, 7))
            if key not in index:
                index[key] = len(verts)
                verts.append([px, py])
            faces.append(index[key])
    v = np.asarray(verts)
    mesh = spec.add_mesh(name="face_skin")
    mesh.uservert = np.column_stack([v, np.full(len(v), -SKIN_OFFSET)]).reshape(-1).tolist()
    mesh.usertexcoord = (v / TEXTURE_TILE).reshape(-1).tolist()
    mesh.userface = faces
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    g = face.add_geom(name="face_skin", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="face_skin")
    g.material = "face_skin"
    g.contype = 0
    g.conaffinity = 0
    g.mass = 0.0


def _add_face(
    spec: mujoco.MjSpec, scenario: Scenario, T_world_face: Matrix4, relief: float, rng: np.random.Generator
) -> list[HoleTruth]:
    """The face plate with square openings, a 16-box bore ring per hole and surface relief (visual bumps)."""
    grid = scenario.face.holes
    depth = grid.depth_mm / 1000.0
    face = spec.worldbody.add_body(name="face", pos=T_world_face[:3, 3].tolist(), quat=_quat(T_world_face[:3, :3]))
    layout = _hole_layout(scenario)
    target = DEFAULT_CHARGE_DEPTH if grid.charge_depth_mm is None else grid.charge_depth_mm / 1000.0
    longest = max(c.length for c in scenario.cartridges)
    if target + longest > depth + 1e-9:
        raise ConfigError(
            f"face.holes.depth_mm: {grid.depth_mm} mm is too shallow for a {longest * 1000:.0f} mm cartridge "
            f"charged {target * 1000:.0f} mm below the surface"
        )

    # Plate: horizontal bands between hole rows, and in each hole row the pieces between the openings.
    W, H = FACE_HALF
    t = FACE_PLATE
    rows: dict[int, list[tuple[float, float, float]]] = {}
    for r, _c, x, y, d in layout:
        # The openings a little wider than the bores: the bore's own boxes are its wall (see below).
        rows.setdefault(r, []).append((x, y, d / 2.0 + BORE_SEAT))
    edges = [H]
    bands: list[tuple[float, float, list[tuple[float, float]] | None]] = []
    for r in sorted(rows):
        y = rows[r][0][1]
        half = max(rad for _x, _y, rad in rows[r])
        bands.append((edges[-1], y + half, None))
        bands.append((y + half, y - half, [(x - rad, x + rad) for x, _y, rad in rows[r]]))
        edges.append(y - half)
    bands.append((edges[-1], -H, None))
    n = 0
    for top, bottom, gaps in bands:
        if top - bottom < 1e-6:
            continue
        cy, hy = (top + bottom) / 2.0, (top - bottom) / 2.0
        cuts = [-W] + [v for gap in sorted(gaps or []) for v in gap] + [W]
        for left, right in zip(cuts[::2], cuts[1::2], strict=True):
            if right - left > 1e-6:
                box = _static_box(
                    face, f"face_plate_{n}", [(left + right) / 2, cy, t / 2], [(right - left) / 2, hy, t / 2], "face"
                )
                box.group = COLLISION_GROUP  # the skin below is what the camera sees: no seams between boxes
                n += 1
    _add_face_skin(spec, face, [(x, y, d / 2.0) for _r, _c, x, y, d in layout])

    holes = []
    for k, (r, c, x, y, d) in enumerate(layout):
        R = d / 2.0
        # The rim ring (face material) fills the square opening's corners (at R*sqrt(2)) inside the plate; it
        # starts 0.5 mm behind the surface so it never z-fights with the plate. Behind it a shadowed band
        # (hole_rim) and the dark bore: the rim reads as an edge, the interior as a dark disc.
        w_rim = 0.45 * R + 0.002
        layers = (
            (0.0005, t, w_rim, "face"),
            (t, t + 0.4 * R, 0.006, "hole_rim"),
            (t + 0.4 * R, depth, 0.006, "hole_dark"),
        )
        # What collides is one box per side of the 16-gon from the surface to the bottom (hidden): a cartridge
        # slid along the seams between the visible layers' boxes caught on their ends, jamming under the
        # pushing fingertips at 157-159 N (field seeds 104 and 123).
        for layer, (z0, z1, w, mat) in enumerate(layers):
            tangential = (R + w) * math.tan(math.pi / RING_PIECES) * 1.05
            for i in range(RING_PIECES):
                a = 2.0 * math.pi * i / RING_PIECES
                pos = [x + (R + w / 2) * math.cos(a), y + (R + w / 2) * math.sin(a), (z0 + z1) / 2]
                half = [w / 2, tangential, (z1 - z0) / 2]
                _static_box(face, f"hole_{k}_ring{layer}_{i}", pos, half, mat, _quat(rot_z(a)), collide=False)
        tangential = (R + w_rim) * math.tan(math.pi / RING_PIECES) * 1.05
        for i in range(RING_PIECES):
            a = 2.0 * math.pi * i / RING_PIECES
            pos = [x + (R + w_rim / 2) * math.cos(a), y + (R + w_rim / 2) * math.sin(a), depth / 2]
            wall = _static_box(
                face, f"hole_{k}_wall_{i}", pos, [w_rim / 2, tangential, depth / 2], "face", _quat(rot_z(a))
            )
            wall.group = COLLISION_GROUP
        _static_box(face, f"hole_{k}_bottom", [x, y, depth + 0.003], [R + 0.006, R + 0.006, 0.003], "hole_dark")
        T_face_hole = make_transform(None, [x, y, 0.0])
        holes.append(
            HoleTruth(
                name=f"hole_{k}",
                T_world_hole=T_world_face @ T_face_hole,
                diameter=d,
                depth=depth,
                target_charge_depth=target,
                row=r,
                col=c,
            )
        )

    # Relief: flattened ellipsoids half sunk into the surface, kept clear of the rims (visual only, so they
    # never catch a cartridge; their protrusion is at most `relief`).
    if relief > 0.0:
        centers = np.array([[x, y] for _r, _c, x, y, _d in layout])
        radii = np.array([d / 2.0 for *_rest, d in layout])
        reach = max(0.35, float(np.abs(centers).max()) + 0.25)
        placed = 0
        for _ in range(600):
            if placed >= 60:
                break
            p = rng.uniform([-reach, -reach], [reach, reach])
            a, b = rng.uniform(0.005, 0.022, size=2)
            if np.any(np.linalg.norm(centers - p, axis=1) < radii + max(a, b) + 0.004):
                continue
            height = float(rng.uniform(0.3, 1.0) * relief)
            g = face.add_geom(
                name=f"face_relief_{placed}",
                type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                size=[float(a), float(b), height],
                pos=[float(p[0]), float(p[1]), 0.0],
                quat=_quat(rot_z(float(rng.uniform(0, math.pi)))),
            )
            g.material = "face"
            g.contype = 0
            g.conaffinity = 0
            placed += 1
    return holes


def _place_cartridges(
    scenario: Scenario,
    rng: np.random.Generator,
    keep_out: list[tuple[float, float, float, float]],
    allow_fewer: bool = False,
) -> list[tuple[CartridgeSpec, int, float, float, float]]:
    """(kind spec, kind index, x, y, yaw) per cartridge: non-overlapping footprints (`cell.cartridge_gap_mm`
    apart) on the platform, centres in the placement area, none on a keep-out rectangle (x0, y0, x1, y1). With
    `allow_fewer`, the best attempt is returned when not all of them fit (the board takes platform space)."""
    from shapely.geometry import Polygon, box

    px, py = scenario.cell.platform_center[:2]
    hx, hy = scenario.cell.platform_half
    platform = box(px - hx + 0.01, py - hy + 0.01, px + hx - 0.01, py + hy - 0.01)
    blocked = [box(*k).buffer(0.01) for k in keep_out]
    gap = scenario.cell.cartridge_gap_mm / 1000.0
    kinds = [(spec, k) for k, spec in enumerate(scenario.cartridges) for _ in range(spec.count)]
    best: list[tuple[CartridgeSpec, int, float, float, float]] = []
    # Without `allow_fewer` every cartridge must be there (the grasp data generator re-places them anyway): a
    # layout that cannot keep the configured gap falls back to narrower ones, down to 10 mm.
    gaps = [gap] if allow_fewer else [gap, *(g for g in (0.02, 0.015, 0.01) if g < gap)]
    if scenario.cell.cartridge_layout == "parallel":
        row = _parallel_row(kinds, gaps[0], rng, (px, py), platform, blocked)
        if row is not None:
            return row
    attempts = [g for g in gaps for _ in range(50)]
    for gap in attempts:
        placed: list[tuple[CartridgeSpec, int, float, float, float]] = []
        shapes: list[Polygon] = []
        for spec, k in kinds:
            for _try in range(300):
                x = px + rng.uniform(-PLACEMENT_HALF[0], PLACEMENT_HALF[0])
                y = py + rng.uniform(-PLACEMENT_HALF[1], PLACEMENT_HALF[1])
                yaw = rng.uniform(-math.pi, math.pi)
                c, s = math.cos(yaw), math.sin(yaw)
                hl, hr = spec.length / 2.0, spec.diameter / 2.0
                corners = [
                    (x + c * u - s * v, y + s * u + c * v) for u, v in ((-hl, -hr), (hl, -hr), (hl, hr), (-hl, hr))
                ]
                shape = Polygon(corners)
                if not platform.contains(shape):
                    continue
                if any(shape.intersects(b) for b in blocked):
                    continue
                if any(shape.distance(other) < gap for other in shapes):
                    continue
                placed.append((spec, k, x, y, yaw))
                shapes.append(shape)
                break
            else:
                continue  # this one does not fit; later (smaller) kinds may
        if len(placed) == len(kinds):
            return placed
        best = max(best, placed, key=len)
    if allow_fewer and best:
        return best
    raise SimulationError(
        f"could not place {len(kinds)} cartridges without overlap on the {2 * PLACEMENT_HALF[0]:.2f} x "
        f"{2 * PLACEMENT_HALF[1]:.2f} m placement area: reduce cartridges[].count or their size"
    )


ROW_REACH = 0.04
"""A parallel row's cartridge centres may lie this much beyond the placement area (a tray is wider than it)."""


def _parallel_row(
    kinds: list[tuple[CartridgeSpec, int]],
    gap: float,
    rng: np.random.Generator,
    centre: tuple[float, float],
    platform: object,
    blocked: list[object],
    tries: int = 200,
) -> list[tuple[CartridgeSpec, int, float, float, float]] | None:
    """The cartridges side by side at one angle, `gap` (plus up to 5 mm) apart, their ends staggered by up to
    1 cm, the row anywhere on the placement area (its centres up to `ROW_REACH` beyond it) and clear of the
    keep-out rectangles; None when no row fits in `tries` draws (the caller scatters them instead)."""
    from shapely.geometry import Polygon

    px, py = centre
    for _ in range(tries):
        yaw = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        across = np.array([-s, c])
        widths = [spec.diameter for spec, _ in kinds]
        steps = [0.0] + [
            (widths[i - 1] + widths[i]) / 2.0 + gap + rng.uniform(0.0, 0.005) for i in range(1, len(kinds))
        ]
        offsets = np.cumsum(steps)
        offsets -= offsets[-1] / 2.0
        x0 = px + rng.uniform(-PLACEMENT_HALF[0], PLACEMENT_HALF[0])
        y0 = py + rng.uniform(-PLACEMENT_HALF[1], PLACEMENT_HALF[1])
        placed, ok = [], True
        for (spec, k), off in zip(kinds, offsets, strict=True):
            along = rng.uniform(-0.01, 0.01)
            x, y = x0 + off * across[0] + along * c, y0 + off * across[1] + along * s
            if abs(x - px) > PLACEMENT_HALF[0] + ROW_REACH or abs(y - py) > PLACEMENT_HALF[1] + ROW_REACH:
                ok = False
                break
            hl, hr = spec.length / 2.0, spec.diameter / 2.0
            shape = Polygon(
                [(x + c * u - s * v, y + s * u + c * v) for u, v in ((-hl, -hr), (hl, -hr), (hl, hr), (-hl, hr))]
            )
            if not platform.contains(shape) or any(shape.intersects(b) for b in blocked):  # type: ignore[attr-defined]
                ok = False
                break
            placed.append((spec, k, x, y, yaw))
        if ok:
            return placed
    return None


def cartridge_rotation(yaw: float) -> NDArray[np.float64]:
    """Rotation of a cartridge lying on its side: its axis (body z) horizontal at `yaw` from world x."""
    return rot_z(yaw) @ rot_y(math.pi / 2.0)


def _jitter(T: Matrix4, rng: np.random.Generator, mm: float, deg: float) -> Matrix4:
    """Perturb a pose by up to `mm` in position and `deg` in orientation (uniform in a ball / about a random axis)."""
    out = T.copy()
    direction = rng.standard_normal(3)
    out[:3, 3] += direction / np.linalg.norm(direction) * rng.uniform(0, mm / 1000.0)
    axis = rng.standard_normal(3)
    out[:3, :3] = rotation_about(axis, math.radians(rng.uniform(0, deg))) @ out[:3, :3]
    return out


def viewing_points(scenario: Scenario, T_world_face: Matrix4) -> tuple[Matrix4, Matrix4]:
    """Nominal OpenCV camera poses at the platform and face viewing points (no jitter)."""
    cell = scenario.cell
    p = np.asarray(cell.platform_center, dtype=float)
    # Looking straight down, image up (-y) towards the face (+x): the view the wrist camera has at P2.
    T_platform = look_at(p + np.array([0.0, 0.0, cell.view_distance]), p, up=(1.0, 0.0, 0.0))
    f = T_world_face[:3, 3]
    T_face = look_at(f - T_world_face[:3, 2] * cell.view_distance, f, up=(0.0, 0.0, 1.0))
    return T_platform, T_face


def _add_board(spec: mujoco.MjSpec, scenario: Scenario) -> tuple[Matrix4, tuple[float, float, float, float]]:
    """A thin box with the ChArUco image mapped once onto its top face; returns T_world_board and its footprint."""
    board = scenario.cell.board
    cols, rows = board.squares
    sx, sy, sz = cols * board.square_mm / 2000.0, rows * board.square_mm / 2000.0, 0.001
    image = textures.charuco_image(board)
    _add_texture(spec, "charuco", image)
    _add_material(spec, "charuco", [1, 1, 1, 1], texture="charuco", texrepeat=(1, 1), texuniform=False, specular=0.0)
    c = np.asarray(scenario.cell.board_center, dtype=float)
    center = c + np.array([0.0, 0.0, sz])
    body = spec.worldbody.add_body(name="charuco_board", pos=center.tolist())
    _static_box(body, "charuco_board_geom", [0, 0, 0], [sx, sy, sz], "charuco")
    # The PNG's top-left lands at geom (-sx, +sy, +sz), columns along +x, rows along -y (measured; see
    # ENVIRONMENT.md). OpenCV's board frame has x along columns, y along rows, z into the board.
    R = np.column_stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    T_world_board = make_transform(R, center + np.array([-sx, sy, sz]))
    return T_world_board, (c[0] - sx, c[1] - sy, c[0] + sx, c[1] + sy)


def build_cell(scenario: Scenario, seed: int, *, with_arm: bool = True, calibration_board: bool = False) -> Cell:
    """Build the cell of `scenario` with everything random drawn from `seed` (same seed, same cell); a variety
    scenario is first drawn for the seed (`Scenario.for_seed`)."""
    scenario = scenario.for_seed(seed)
    rng = _streams(int(seed))
    spec = _new_spec(scenario)

    # Conditions.
    face_color = scenario.face.color
    face_rgb = color_rgb(face_color)
    tilt = sample(scenario.face.tilt_deg, rng["face"])
    relief = sample(scenario.face.relief_mm, rng["face"]) / 1000.0
    lux = sample(scenario.lighting.lux, rng["lights"])
    platform_rgb = tuple(int(v) for v in rng["platform"].integers(40, 90, size=3))

    # Materials and textures (textures are grey; the material colour tints them).
    _add_texture(spec, "rock", textures.rock_texture(rng["face"]))
    _add_texture(spec, "mat", textures.mat_texture(rng["platform"]))
    _add_material(spec, "face", _rgba(face_rgb), texture="rock", texrepeat=(1 / TEXTURE_TILE, 1 / TEXTURE_TILE))
    _add_material(spec, "face_skin", _rgba(face_rgb), texture="rock", texuniform=False)
    _add_material(spec, "hole_rim", _rgba(np.asarray(face_rgb) * 0.35), texture="rock", texrepeat=(2.0, 2.0))
    _add_material(spec, "hole_dark", [0.035, 0.033, 0.03, 1.0], specular=0.0)
    _add_material(spec, "platform", _rgba(platform_rgb), texture="mat", texrepeat=(4.0, 4.0))
    _add_material(spec, "floor", [0.25, 0.24, 0.22, 1.0], specular=0.0)

    world = spec.worldbody
    cell = scenario.cell
    top = float(cell.platform_center[2])
    floor_z = cell_limits.floor_z(cell)
    floor = world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3.0, 3.0, 0.1], pos=[0, 0, floor_z])
    floor.material = "floor"
    px, py = cell.platform_center[:2]
    table_h = (top - floor_z) / 2.0
    platform = world.add_body(name="platform", pos=[px, py, top - table_h])
    half = cell.platform_half
    _static_box(platform, "platform_top", [0, 0, 0], [half[0], half[1], table_h], "platform")

    # Face and holes.
    T_world_face = _face_frame(scenario, tilt)
    holes = _add_face(spec, scenario, T_world_face, relief, rng["face"])

    # Calibration board.
    T_world_board = None
    keep_out: list[tuple[float, float, float, float]] = []
    if calibration_board:
        T_world_board, footprint = _add_board(spec, scenario)
        keep_out.append(footprint)

    # Cartridges: free cylinders lying on their side.
    placements = _place_cartridges(scenario, rng["cartridges"], keep_out, allow_fewer=calibration_board)
    truths = []
    colors = []
    for i, (cspec, kind, x, y, yaw) in enumerate(placements):
        color = str(rng["cartridges"].choice(cspec.colors))
        shade = rng["cartridges"].uniform(0.9, 1.05)
        colors.append(color)
        body = world.add_body(
            name=f"cartridge_{i}", pos=[x, y, top + cspec.diameter / 2.0], quat=_quat(cartridge_rotation(yaw))
        )
        body.add_freejoint(name=f"cartridge_{i}_free")
        g = body.add_geom(
            name=f"cartridge_{i}_geom",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[cspec.diameter / 2.0, cspec.length / 2.0, 0.0],
            rgba=_rgba(np.asarray(color_rgb(color)) * shade),
        )
        g.mass = cspec.mass_g / 1000.0
        g.condim = 4
        g.friction = list(CARTRIDGE_FRICTION)
        g.solref = list(CONTACT_SOLREF)
        g.solimp = list(CONTACT_SOLIMP)
        truths.append(
            CartridgeTruth(
                body=f"cartridge_{i}",
                geom=f"cartridge_{i}_geom",
                diameter=cspec.diameter,
                length=cspec.length,
                mass=cspec.mass_g / 1000.0,
                color=color,
                kind=kind,
            )
        )

    # Lights (no shadows: 10x faster renders, and shadows on the board spoil calibration).
    key, ambient = light_levels(lux)
    mid = (np.asarray(cell.platform_center) + np.asarray(cell.face_center)) / 2.0
    for name, pos, diffuse in (
        ("key_light", mid + np.array([-1.0, 0.4, 0.9]), key),
        ("fill_light", mid + np.array([-0.7, -0.8, 0.5]), 0.4 * key),
    ):
        light = world.add_light(name=name, pos=pos.tolist())
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        d = mid - pos
        light.dir = (d / np.linalg.norm(d)).tolist()
        light.diffuse = [diffuse] * 3
        light.ambient = [ambient / 2.0] * 3
        light.specular = [0.15] * 3
        light.castshadow = False

    # Cameras: an overview, the two viewing points (jittered) and the movable viewpoint camera.
    T_platform, T_face = viewing_points(scenario, T_world_face)
    jit = scenario.camera
    T_platform = _jitter(T_platform, rng["camera"], jit.pose_jitter_mm, jit.pose_jitter_deg)
    T_face = _jitter(T_face, rng["camera"], jit.pose_jitter_mm, jit.pose_jitter_deg)
    overview = look_at(np.array([-0.9, -1.1, 0.9]), mid + np.array([0.0, 0.0, -0.1]))
    for name, T in (
        ("overview", overview),
        ("platform_view", T_platform),
        ("face_view", T_face),
        (VIEWPOINT_CAMERA, T_platform),
    ):
        cam = world.add_camera(name=name, pos=T[:3, 3].tolist(), quat=_quat(opencv_to_mujoco_camera(T[:3, :3])))
        cam.fovy = scenario.camera.fovy_deg if name != "overview" else 50.0

    arm = None
    has_arm = False
    if with_arm and importlib.util.find_spec("graspfill.sim.arm") is not None:
        from graspfill.sim import arm as arm_module

        arm = arm_module.add_arm(spec, scenario=scenario, rng=rng["arm"])
        has_arm = True

    try:
        model = spec.compile()
    except Exception as exc:  # MuJoCo raises ValueError with its compiler message
        raise SimulationError(f"the cell of scenario {scenario.name!r} does not compile: {exc}") from exc
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    truth = CellTruth(
        model=model,
        data=data,
        cartridges=truths,
        holes=holes,
        T_world_face=T_world_face,
        face_tilt_deg=tilt,
        T_world_board=T_world_board,
    )
    conditions = Conditions(
        face_color=face_color,
        face_rgb=face_rgb,
        tilt_deg=tilt,
        lux=lux,
        relief_mm=relief * 1000.0,
        cartridge_colors=colors,
        platform_rgb=platform_rgb,  # type: ignore[arg-type]
    )
    return Cell(
        scenario=scenario,
        seed=int(seed),
        model=model,
        data=data,
        truth=truth,
        conditions=conditions,
        T_world_view_platform=T_platform,
        T_world_view_face=T_face,
        has_arm=has_arm,
        arm=arm,
        extra={"spec": spec, "T_face_world": invert(T_world_face)},
    )
