"""Hand-made detections and a gripper for the matching, poses and steps tests."""

from __future__ import annotations

import numpy as np

from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.types import CycleParams, GripperGeometry
from graspfill.frames import make_transform

GEOMETRY = GripperGeometry(
    T_tool_tcp=make_transform(translation=(0.0, 0.0, 0.16)),
    pad_half_length=0.01,
    hand_ahead=0.03,
    fingertip_below_tcp=0.01,
)
PARAMS = CycleParams()


def grasp(x: float, y: float, quality: float, opening: float = 0.032, yaw: float = 0.0) -> BaseGrasp:
    return BaseGrasp(position=np.array([x, y, opening]), yaw=yaw, opening=opening, quality=quality, depth=0.3)


def hole(y: float, diameter: float | None = 0.045, axis=(1.0, 0.0, 0.0)) -> BaseHole:
    return BaseHole(point=np.array([0.42, y, 0.2]), axis=np.asarray(axis, dtype=float), diameter=diameter)
