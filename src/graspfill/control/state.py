"""The cycle's state: what the controller believes about the hand and the cell, passed from phase to phase.

Every phase takes a `CycleState` and returns it changed (`dataclasses.replace`); nothing about the cycle is kept
anywhere else. What does not change during a run (devices, settings, the planner) is in `control.rig.Rig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from graspfill.control.chain import BaseGrasp
from graspfill.control.feasibility import Obstacle, Scene
from graspfill.control.types import InHand
from graspfill.frames import Matrix4
from graspfill.interfaces import RGBDFrame


@dataclass(frozen=True)
class Hand:
    """What the hand holds: nothing, a cartridge whose pose in the hand is not known yet (between closing on it
    and the transfer), or a cartridge sitting as `in_hand` says."""

    gripping: bool = False
    in_hand: InHand | None = None

    @classmethod
    def empty(cls) -> Hand:
        return cls()

    @classmethod
    def holding(cls, in_hand: InHand | None = None) -> Hand:
        return cls(gripping=True, in_hand=in_hand)


@dataclass(frozen=True)
class PlatformView:
    """The last look at the platform: the frame and the grasps kept from it (one per cartridge)."""

    frame: RGBDFrame | None = None
    grasps: tuple[BaseGrasp, ...] = ()

    def without(self, grasp: BaseGrasp) -> PlatformView:
        """The view with a grasp left out: its cartridge was taken from the platform since."""
        return replace(self, grasps=tuple(g for g in self.grasps if g is not grasp))


@dataclass(frozen=True)
class CycleState:
    scene: Scene
    """The face as seen and the obstacles the arm keeps off (the cartridges beside the one being picked)."""
    hand: Hand = field(default_factory=Hand)
    platform: PlatformView = field(default_factory=PlatformView)
    p3: Matrix4 | None = None
    """This cycle's clearance waypoint, once planned."""
    roll_hint: float | None = None
    """The roll about the hole axis (degrees) P3 was planned with: tried first for the fill."""
    back_via: Matrix4 | None = None
    """A clearance waypoint the way back from the face may go through (the arm is at the face)."""

    def with_hand(self, hand: Hand) -> CycleState:
        return replace(self, hand=hand)

    def with_obstacles(self, obstacles: list[Obstacle]) -> CycleState:
        return replace(self, scene=replace(self.scene, obstacles=tuple(obstacles)))


class Interrupted(Exception):
    """A phase ended the cycle with an error it does not recover from (`cause`); `state` is the cycle's state
    as that phase last knew it, so the stopping rule knows whether a cartridge is still in the hand."""

    def __init__(self, state: CycleState, cause: BaseException) -> None:
        super().__init__(str(cause))
        self.state = state
        self.cause = cause
