"""What hangs on the UR flange: a Robotiq 2F-85 on its coupling, and the cartridge it may hold.

The controller's payload (mass and centre of gravity) shapes its dynamics and protective-stop thresholds, so it
is set for the empty gripper and again for gripper + cartridge at every grasp and release. The controller's TCP
is the centre between the fingertips, so that its own checks (`isPoseWithinSafetyLimits`, inverse kinematics,
tool speed) see the point that meets the world, not the flange.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspfill.errors import SafetyViolation
from graspfill.frames import Matrix4, make_transform

UR3_MAX_PAYLOAD_KG = 3.0


@dataclass(frozen=True)
class Tool:
    """A gripper on the flange. Lengths in metres in the flange frame (z out of the flange)."""

    mass_kg: float = 0.925
    """2F-85 with its UR coupling, about this much: weigh yours and pass a Tool with its mass."""
    cog: tuple[float, float, float] = (0.0, 0.0, 0.058)
    """Centre of gravity of the empty gripper (an estimate for gripper + coupling: set your own)."""
    fingertip_z: float = 0.163
    """Centre between the fingertips along flange z (the TCP)."""
    max_payload_kg: float = UR3_MAX_PAYLOAD_KG

    @property
    def T_flange_tcp(self) -> Matrix4:
        return make_transform(translation=[0.0, 0.0, self.fingertip_z])

    @property
    def tcp_pose(self) -> list[float]:
        """The TCP offset as ur_rtde's `setTcp` takes it: [x, y, z, rx, ry, rz]."""
        return [0.0, 0.0, self.fingertip_z, 0.0, 0.0, 0.0]

    def payload(self, held_mass_kg: float = 0.0, held_cog: tuple[float, float, float] | None = None) -> Payload:
        """Mass and combined centre of gravity with `held_mass_kg` in the fingers (its centre at `held_cog`,
        by default the fingertip centre)."""
        if not np.isfinite(held_mass_kg) or held_mass_kg < 0:
            raise SafetyViolation(f"held mass must be a non-negative number of kg, got {held_mass_kg}")
        held_at = np.asarray(held_cog if held_cog is not None else (0.0, 0.0, self.fingertip_z), dtype=float)
        mass = self.mass_kg + held_mass_kg
        if mass > self.max_payload_kg:
            raise SafetyViolation(
                f"payload {mass:.3f} kg (gripper {self.mass_kg} + held {held_mass_kg:.3f}) exceeds the arm's "
                f"{self.max_payload_kg} kg"
            )
        cog: NDArray[np.float64] = (self.mass_kg * np.asarray(self.cog) + held_mass_kg * held_at) / mass
        return Payload(mass_kg=float(mass), cog=(float(cog[0]), float(cog[1]), float(cog[2])))


@dataclass(frozen=True)
class Payload:
    mass_kg: float
    cog: tuple[float, float, float]
    """metres from the flange"""


ROBOTIQ_2F85 = Tool()
