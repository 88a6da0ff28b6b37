"""The cell's safety envelope derived from its geometry: the workspace box and the keep-out zones.

A scenario says where things are (the robot's mount at the base frame's origin, the platform, the face and its
holes, the floor), not where the arm may go: the limits follow from those with the margins below, so a cell laid
out another way (a face lower down, a third row of holes) gets limits that fit it, where fixed numbers fitted the
shipped layouts only (a box floor at z = -0.05 m refused the push of every bottom-row hole of a three-row face).

- *Workspace box*, which the flange and the TCP stay inside (`control.safety.check_poses`):
  - its floor `FLOOR_MARGIN` above the cell's floor (`floor_z`);
  - its sides and ceiling where the arm can reach from its mount, `ARM_REACH` round the base axis and
    `ARM_HEIGHT` over the base, each plus `HAND_REACH` for the TCP ahead of the flange: nothing in the cell is
    out there, and a pose beyond them is refused by the reach check anyway. A cell with a fence or walls
    nearer than that states its own `cell.workspace`, which is then used as given.
- *Keep-out zones*, which the flange and the TCP stay out of (the TCP may enter one on a step that enters a hole):
  - the platform's table: its top's footprint `PLATFORM_MARGIN` wider all round, from the floor up to the top
    surface (a pick's TCP stays level with a lying cartridge's axis, above it);
  - the robot's mount: a column `MOUNT_HALF` either side of the base axis, from the floor up to the base;
  - and the scenario's own `cell.keep_out` boxes (numbered first, as the scenario lists them).
- *The face* is not a box: a tilted, turned wall with holes drilled into it is the plane check of
  `control.safety.FacePlane` (flange, TCP and fingertips `FacePlane.margin` in front of it, only the TCP and the
  fingertips into a hole on the push): the cell's nominal face before the holes are seen, the plane fitted through
  the detected holes after. The holes' depths bound how far a push takes the TCP into the rock; inside the arm's
  reach the box contains them.

The figures are the UR3's (its DH chain, `graspfill.ur3`) and a 2F-85 hand's; `tests/test_cell_limits.py` checks
the reach against the chain. Import nothing of the project here but the configuration.
"""

from __future__ import annotations

from graspfill.config import Box, CellSpec

FLOOR_BELOW = 0.45
"""Where the floor is when the cell does not say (`CellSpec.floor_z`): this far below the lower of the platform's
top and the face's centre, as the simulated cell builds it (a UR3 on a pedestal level with the platform)."""
FLOOR_MARGIN = 0.05
"""The flange and the TCP stay this far above the floor, metres."""
ARM_REACH = 0.59
"""How far the UR3's flange reaches from its base axis (0.587 m, from its DH chain)."""
ARM_HEIGHT = 0.73
"""How high the UR3's flange reaches over its base (0.722 m, from its DH chain)."""
HAND_REACH = 0.20
"""How far the TCP can be from the flange in any direction (a 2F-85 on its coupling: 0.15-0.18 m to the TCP)."""
PLATFORM_MARGIN = 0.02
"""The platform's keep-out reaches this far beyond its top's edges, metres."""
MOUNT_HALF = 0.10
"""Half the width of the robot mount's keep-out column (a UR3's base is 0.128 m across), metres."""


def floor_z(cell: CellSpec) -> float:
    """The cell's floor height in the base frame: `cell.floor_z`, else `FLOOR_BELOW` under the lower of the
    platform's top and the face's centre."""
    if cell.floor_z is not None:
        return float(cell.floor_z)
    return min(float(cell.platform_center[2]), float(cell.face_center[2])) - FLOOR_BELOW


def derived_workspace(cell: CellSpec) -> Box:
    """The workspace box that the cell's geometry gives (whatever `cell.workspace` says)."""
    side = ARM_REACH + HAND_REACH
    return Box(min=(-side, -side, floor_z(cell) + FLOOR_MARGIN), max=(side, side, ARM_HEIGHT + HAND_REACH))


def workspace(cell: CellSpec) -> Box:
    """The box the flange and the TCP stay inside: the cell's own `workspace` where it states one, else derived."""
    return cell.workspace if cell.workspace is not None else derived_workspace(cell)


def platform_zone(cell: CellSpec) -> Box:
    """The platform's table as a keep-out box: the top's footprint `PLATFORM_MARGIN` wider, floor to top."""
    (px, py, top), (hx, hy) = cell.platform_center, cell.platform_half
    low = min(floor_z(cell), top - 0.01)
    return Box(
        min=(px - hx - PLATFORM_MARGIN, py - hy - PLATFORM_MARGIN, low),
        max=(px + hx + PLATFORM_MARGIN, py + hy + PLATFORM_MARGIN, top),
    )


def mount_zone(cell: CellSpec) -> Box:
    """The robot's mount (its pedestal) as a keep-out box: `MOUNT_HALF` round the base axis, floor to base."""
    low = min(floor_z(cell), -0.01)
    return Box(min=(-MOUNT_HALF, -MOUNT_HALF, low), max=(MOUNT_HALF, MOUNT_HALF, 0.0))


def keep_out(cell: CellSpec) -> list[Box]:
    """The keep-out boxes: the cell's own (`cell.keep_out`, numbered as there), then the platform's table and the
    robot's mount."""
    return [*cell.keep_out, platform_zone(cell), mount_zone(cell)]


DERIVED_ZONES = ("the platform's table", "the robot's mount")
"""What the derived keep-out zones are, in the order `keep_out` puts them after the cell's own."""


def keep_out_name(cell: CellSpec, k: int) -> str:
    """A person's name for keep-out zone `k` of `keep_out(cell)`."""
    own = len(cell.keep_out)
    return f"cell.keep_out[{k}]" if k < own else DERIVED_ZONES[k - own]


def describe(cell: CellSpec) -> dict[str, object]:
    """The limits as a record (run.json, the survey's header)."""

    def box(b: Box) -> dict[str, list[float]]:
        return {"min": [round(v, 4) for v in b.min], "max": [round(v, 4) for v in b.max]}

    return {
        "floor_z": round(floor_z(cell), 4),
        "workspace": box(workspace(cell)),
        "workspace_from": "cell.workspace" if cell.workspace is not None else "derived",
        "keep_out": [{"name": keep_out_name(cell, k), **box(b)} for k, b in enumerate(keep_out(cell))],
    }
