"""Whether a UR can follow a straight TCP move, asked of its own IK before the move is sent.

A UR's moveL keeps the TCP on a straight line; where that line passes a singularity the arm's configuration
would have to jump, and the controller stops the arm mid-move (a protective stop). So the line is sampled, and
the controller's IK (`getInverseKinematics`, the solution nearest a seed) is asked for each sample seeded at the
previous one: no solution, or one that moves a joint by more than `MAX_JUMP`, is a break before any motion.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from graspfill.frames import Matrix4

IK = Callable[[Matrix4, NDArray[np.float64]], NDArray[np.float64] | None]
"""Flange pose and seed to joint angles, or None (URRobot.inverse_kinematics)."""

MAX_STEP_M = 0.01
MAX_STEP_RAD = math.radians(2.5)
MAX_SAMPLES = 60
MAX_JUMP = 1.0
"""rad between neighbouring samples (1 cm or 2.5 degrees apart on an arm's-length move): more is a change of
configuration, not the fast but continuous joint motion near a singularity."""


def tcp_line(T0_tcp: Matrix4, T1_tcp: Matrix4) -> list[Matrix4]:
    """Samples of the straight TCP move from T0 to T1 (T1 last), rotation interpolated."""
    angle = float(Rotation.from_matrix(T0_tcp[:3, :3].T @ T1_tcp[:3, :3]).magnitude())
    length = float(np.linalg.norm(T1_tcp[:3, 3] - T0_tcp[:3, 3]))
    n = min(MAX_SAMPLES, max(1, math.ceil(length / MAX_STEP_M), math.ceil(angle / MAX_STEP_RAD)))
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0_tcp[:3, :3], T1_tcp[:3, :3]])))
    out = []
    for u in np.linspace(0.0, 1.0, n + 1)[1:]:
        T = np.eye(4)
        T[:3, :3] = slerp(u).as_matrix()
        T[:3, 3] = T0_tcp[:3, 3] + u * (T1_tcp[:3, 3] - T0_tcp[:3, 3])
        out.append(T)
    return out


def follow(
    ik: IK, q0: NDArray[np.float64], T0_flange: Matrix4, T1_flange: Matrix4, T_flange_tcp: Matrix4
) -> tuple[Matrix4 | None, NDArray[np.float64]]:
    """Follow the straight TCP line from T0 to T1 with the arm starting at joints `q0`: (None, the joints at
    T1) when it can be followed, else (the first flange pose with no IK solution near the previous sample, the
    joints before it)."""
    T_tcp_flange = np.linalg.inv(T_flange_tcp)
    q = np.asarray(q0, dtype=float)
    for T_tcp in tcp_line(T0_flange @ T_flange_tcp, T1_flange @ T_flange_tcp):
        T = T_tcp @ T_tcp_flange
        q_next = ik(T, q)
        if q_next is None or float(np.abs(np.asarray(q_next) - q).max()) > MAX_JUMP:
            return T, q
        q = np.asarray(q_next, dtype=float)
    return None, q
