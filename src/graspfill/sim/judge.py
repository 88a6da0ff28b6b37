"""Ground-truth scoring of grasps and fills: the only reader of the simulator's true poses.

Imported only by the code that scores runs and campaigns, never by perception or control (an import-linter
contract in pyproject.toml enforces it).

The criteria are the paper's (its Tables 7-9):

- **Grasp**: after the lift, the cartridge's centre line lies within +-5 mm of the gripper's central axis. Here
  the gripper's central axis is the line through the tcp (between the pads) along the tool z-axis (the approach
  direction, midway between the fingers); the offset is the shortest distance between that line and the
  cartridge's axis, which for a cartridge across the fingers is how far off-centre it sits between the pads.
  It counts only if the cartridge is actually held: touching both pads and nothing static (it came up with the
  hand), and the gripper axis passes through its length.
- **Fill**: the cartridge ends within +-2 mm of the target depth (the depth of its rear face, the end nearer the
  mouth, below the face surface along the hole axis) and its axis within +-5 mm of the hole centre (the distance
  of the cartridge's centre from the hole axis). A cartridge resting on the bore of a horizontal hole sits
  (D_hole - d_cartridge) / 2 off the axis. On the paper's bench (9 mm into 14 mm, 7 mm into 12 mm) that free
  play is 2.5 mm, so its +-5 mm bound amounts to "inside the hole, resting in line". A field hole (32 mm
  cartridges in 45 mm holes) has 6.5 mm of free play, more than the bound, and no cartridge could pass. We keep
  the paper's meaning: the centre tolerance is max(5 mm, free play + 0.5 mm), and `centre_error_mm` is always
  the raw distance, so the number in run.json is what a ruler would give.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import mujoco
import numpy as np

from graspfill.errors import InputError
from graspfill.frames import Matrix4, make_transform

GRASP_TOLERANCE_MM = 5.0
FILL_DEPTH_TOLERANCE_MM = 2.0
FILL_CENTRE_TOLERANCE_MM = 5.0
FREE_PLAY_MARGIN_MM = 0.5


def free_play_tolerance_mm(hole_diameter: float, cartridge_diameter: float) -> float:
    """How far off the hole axis a cartridge lying on the bore sits, plus a margin (metres in, mm out)."""
    return (hole_diameter - cartridge_diameter) / 2.0 * 1000.0 + FREE_PLAY_MARGIN_MM


@dataclass(frozen=True)
class GraspJudgement:
    ok: bool
    cartridge: str | None
    """Body name of the cartridge in the hand (None when nothing is held)."""
    offset_mm: float
    """Distance of the cartridge's axis from the gripper's central axis (nan when nothing is held)."""
    held: bool
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class FillJudgement:
    ok: bool
    cartridge: str
    hole: str
    depth_mm: float
    """Depth of the cartridge's rear face below the face surface (negative: still outside)."""
    depth_error_mm: float
    centre_error_mm: float
    inside: bool
    """Wholly inside the bore: rear face below the surface and axis within the bore radius."""
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _site_pose(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> Matrix4:
    s = data.site(name)
    return make_transform(s.xmat.reshape(3, 3).copy(), s.xpos.copy())


def _line_distance(p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray) -> float:
    """Shortest distance between two infinite lines (point, unit direction)."""
    n = np.cross(d1, d2)
    nn = float(np.linalg.norm(n))
    w = p2 - p1
    if nn < 1e-9:  # parallel: distance from a point to the other line
        return float(np.linalg.norm(w - (w @ d1) * d1))
    return float(abs(w @ n) / nn)


def _touching(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> set[int]:
    """Ids of the geoms in contact with `geom`."""
    out: set[int] = set()
    for i in range(data.ncon):
        g1, g2 = int(data.contact.geom[i, 0]), int(data.contact.geom[i, 1])
        if g1 == geom:
            out.add(g2)
        elif g2 == geom:
            out.add(g1)
    return out


def judge_grasp(cell: Any, tolerance_mm: float = GRASP_TOLERANCE_MM) -> GraspJudgement:
    """Score the grasp the hand holds now (call after the lift). `cell` is a `graspfill.sim.scene.Cell` with the
    arm (its `model`, `data`, `truth` and `arm` are read)."""
    model, data, truth, arm = cell.model, cell.data, cell.truth, cell.arm
    if arm is None:
        raise InputError("judge_grasp needs a cell built with the arm (build_cell(..., with_arm=True))")
    mujoco.mj_forward(model, data)
    pads = {model.geom(n).id for n in arm.pad_geoms}
    static = model.body_weldid[model.geom_bodyid] == 0
    T_tcp = _site_pose(model, data, arm.tcp_site)
    candidates = []
    for c in truth.cartridges:
        g = model.geom(c.geom).id
        touching = _touching(model, data, g)
        if not pads <= touching:
            continue
        T = truth.T_world_cartridge(c.body)
        offset = _line_distance(T_tcp[:3, 3], T_tcp[:3, 2], T[:3, 3], T[:3, 2])
        along = float((T_tcp[:3, 3] - T[:3, 3]) @ T[:3, 2])
        on_static = any(static[o] for o in touching)
        candidates.append((offset, c.body, along, c.length, on_static))
    if not candidates:
        return GraspJudgement(False, None, float("nan"), False, "no cartridge between both pads")
    offset, body, along, length, on_static = min(candidates)
    offset_mm = offset * 1000.0
    if on_static:
        return GraspJudgement(False, body, offset_mm, False, "the cartridge still touches the platform or the face")
    if abs(along) > length / 2:
        return GraspJudgement(False, body, offset_mm, True, "the gripper axis misses the cartridge's length")
    if offset_mm > tolerance_mm:
        return GraspJudgement(False, body, offset_mm, True, f"axis {offset_mm:.1f} mm off the gripper centre")
    return GraspJudgement(True, body, offset_mm, True, "held, centred")


def judge_fill(
    cell: Any,
    cartridge: int | str,
    hole: int | str,
    depth_tolerance_mm: float = FILL_DEPTH_TOLERANCE_MM,
    centre_tolerance_mm: float | None = None,
) -> FillJudgement:
    """Score where a cartridge ended up in a hole (call after the retract).

    `centre_tolerance_mm` None: the paper's 5 mm, widened to the hole's free play (see the module docstring).
    """
    truth = cell.truth
    mujoco.mj_forward(cell.model, cell.data)
    try:
        c = truth.cartridges[cartridge] if isinstance(cartridge, int) else truth.cartridge(cartridge)
        h = truth.holes[hole] if isinstance(hole, int) else truth.hole(hole)
    except (IndexError, KeyError) as exc:
        raise InputError(f"judge_fill: no such cartridge or hole ({exc})") from None
    depth = truth.charge_depth(c.body, h.name)
    T = truth.T_world_cartridge(c.body)
    rel = T[:3, 3] - h.rim_center
    radial = float(np.linalg.norm(rel - (rel @ h.axis) * h.axis))
    depth_err_mm = (depth - h.target_charge_depth) * 1000.0
    centre_mm = radial * 1000.0
    inside = depth >= 0.0 and radial + c.diameter / 2 <= h.diameter / 2 + 0.001
    if not inside:
        reason = "not inside the hole"
    elif abs(depth_err_mm) > depth_tolerance_mm:
        reason = f"depth off by {depth_err_mm:+.1f} mm"
    elif centre_mm > (
        max(FILL_CENTRE_TOLERANCE_MM, free_play_tolerance_mm(h.diameter, c.diameter))
        if centre_tolerance_mm is None
        else centre_tolerance_mm
    ):
        reason = f"axis {centre_mm:.1f} mm off the hole centre"
    else:
        reason = "at depth, centred"
    ok = reason == "at depth, centred"
    return FillJudgement(ok, c.body, h.name, depth * 1000.0, depth_err_mm, centre_mm, inside, reason)


def cartridges_on_platform(cell: Any) -> list[str]:
    """Bodies of the cartridges still lying on the platform (centre over its top, at most a diameter above it):
    a cycle that finds none left is not an attempt at a cartridge. The loader may lay fewer cartridges than the
    scenario asks when the calibration board takes platform space."""
    spec = cell.scenario.cell
    cx, cy, top = spec.platform_center
    hx, hy = spec.platform_half
    out = []
    for c in cell.truth.cartridges:
        x, y, z = cell.truth.T_world_cartridge(c.body)[:3, 3]
        if abs(x - cx) <= hx and abs(y - cy) <= hy and top <= z <= top + 1.5 * c.diameter:
            out.append(c.body)
    return out
