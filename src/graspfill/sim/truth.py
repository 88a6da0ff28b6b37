"""Ground truth of a simulated cell: where the cartridges, holes, face and board really are.

Only `graspfill.sim.scene`, the dataset generators (`graspfill.synth`) and the judge (`graspfill.sim.judge`) may
read it; perception and control never do (they see the `Camera`, `Robot` and `Gripper` interfaces only).

Frames (all 4x4, world == robot base frame, z up):
- cartridge: origin at the cylinder's centre, z along its axis.
- hole: origin at the rim centre on the face surface, z pointing INTO the hole (the insertion direction).
- face: origin at `CellSpec.face_center` on the face surface, z into the face (so -z is the face normal that
  looks back at the robot), x along world +y before tilt, y = z x x.
- board: origin at the top-left corner of the ChArUco board (as OpenCV's board object points), x along the
  board's columns, y along its rows, z into the board (OpenCV's board frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from graspfill.frames import Matrix4, make_transform


def body_pose(model: mujoco.MjModel, data: mujoco.MjData, body: str) -> Matrix4:
    """T_world_body of a named body, read live from `data` (after mj_forward or a step)."""
    b = data.body(body)
    return make_transform(b.xmat.reshape(3, 3), b.xpos)


@dataclass(frozen=True)
class CartridgeTruth:
    body: str
    geom: str
    diameter: float
    length: float
    mass: float
    color: str
    kind: int
    """Index of the scenario's cartridge kind (scenario.cartridges[kind])."""


@dataclass(frozen=True)
class HoleTruth:
    name: str
    T_world_hole: Matrix4
    diameter: float
    depth: float
    target_charge_depth: float
    """Where the cartridge's rear face should end, metres below the face surface along the hole axis."""
    row: int
    col: int

    @property
    def rim_center(self) -> np.ndarray:
        return self.T_world_hole[:3, 3].copy()

    @property
    def axis(self) -> np.ndarray:
        """Unit vector pointing into the hole."""
        return self.T_world_hole[:3, 2].copy()

    def rim_points(self, n: int = 64) -> np.ndarray:
        """(n, 3) world points on the rim circle."""
        a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        r = self.diameter / 2.0
        local = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(n)])
        return local @ self.T_world_hole[:3, :3].T + self.T_world_hole[:3, 3]


@dataclass
class CellTruth:
    """What the simulator knows and perception must find out. Cartridge poses are live (read from `data`)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    cartridges: list[CartridgeTruth]
    holes: list[HoleTruth]
    T_world_face: Matrix4
    face_tilt_deg: float
    T_world_board: Matrix4 | None = None
    extra: dict[str, object] = field(default_factory=dict)

    def T_world_cartridge(self, index_or_body: int | str) -> Matrix4:
        """Live pose of a cartridge (origin at its centre, z along its axis)."""
        body = self.cartridges[index_or_body].body if isinstance(index_or_body, int) else index_or_body
        return body_pose(self.model, self.data, body)

    def cartridge(self, body: str) -> CartridgeTruth:
        for c in self.cartridges:
            if c.body == body:
                return c
        raise KeyError(f"no cartridge body named {body!r}")

    def hole(self, name: str) -> HoleTruth:
        for h in self.holes:
            if h.name == name:
                return h
        raise KeyError(f"no hole named {name!r}")

    def charge_depth(self, cartridge: int | str, hole: int | str) -> float:
        """How deep the cartridge's rear face (the end nearer the mouth) is below the face surface, metres."""
        c = self.cartridges[cartridge] if isinstance(cartridge, int) else self.cartridge(cartridge)
        h = self.holes[hole] if isinstance(hole, int) else self.hole(hole)
        T = self.T_world_cartridge(c.body)
        ends = T[:3, 3] + np.outer([-0.5, 0.5], T[:3, 2] * c.length)
        depths = (ends - h.rim_center) @ h.axis
        return float(depths.min())
