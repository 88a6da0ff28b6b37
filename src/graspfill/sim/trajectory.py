"""Trajectory profiles of the simulated arm: the control tick, speed profiles, rotation along a path."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

CONTROL_DT = 0.01
"""Seconds per control tick (the IK and reference rate, 100 Hz)."""


@dataclass(frozen=True)
class JointTrajectory:
    """A planned motion: joint references at `times` (seconds from the start, CONTROL_DT apart)."""

    times: NDArray[np.float64]
    q: NDArray[np.float64]
    """(N, 6) joint positions, the last one the target."""

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if len(self.times) else 0.0

    def velocities(self) -> NDArray[np.float64]:
        """(N, 6) finite-difference joint velocities, the first from the start configuration `q0`."""
        return np.diff(self.q, axis=0, prepend=self.q[:1]) / CONTROL_DT


def trapezoid(length: float, speed: float, acceleration: float, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance travelled at times `t` along a trapezoidal (or triangular, when too short) speed profile."""
    t_acc = speed / acceleration
    if acceleration * t_acc**2 > length:  # never reaches `speed`
        t_acc = np.sqrt(length / acceleration)
        speed = acceleration * t_acc
    t_total = 2 * t_acc + (length - acceleration * t_acc**2) / speed
    t = np.clip(t, 0.0, t_total)
    s_acc = 0.5 * acceleration * np.minimum(t, t_acc) ** 2
    s_cruise = speed * np.clip(t - t_acc, 0.0, t_total - 2 * t_acc)
    t_dec = np.clip(t - (t_total - t_acc), 0.0, t_acc)
    s_dec = speed * t_dec - 0.5 * acceleration * t_dec**2
    return s_acc + s_cruise + s_dec


def piecewise_profile(
    lengths: NDArray[np.float64], speeds: NDArray[np.float64], acceleration: float, dt: float = CONTROL_DT
) -> NDArray[np.float64]:
    """Distance travelled at each tick (dt apart, the last at the end) along segments run one after another,
    each at most at its own speed, from rest to rest: the speed changes at a segment's start without stopping
    there (accelerating after it, braking before it where the next is slower) and never exceeds `acceleration`."""
    total = float(np.sum(lengths))
    n = max(2, int(np.ceil(total / 2e-4)) + 1)
    s = np.linspace(0.0, total, n)
    ends, last = np.cumsum(lengths), len(lengths) - 1
    caps = np.asarray(speeds, dtype=float)
    # a point on a boundary belongs to both segments: the slower one's speed
    v = np.minimum(
        caps[np.minimum(np.searchsorted(ends, s, side="left"), last)],
        caps[np.minimum(np.searchsorted(ends, s, side="right"), last)],
    )
    ds = total / (n - 1)
    v[0] = 0.0
    for i in range(1, n):  # accelerating
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2.0 * acceleration * ds))
    v[-1] = 0.0
    for i in range(n - 2, -1, -1):  # braking
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2.0 * acceleration * ds))
    t = np.concatenate([[0.0], np.cumsum(2.0 * ds / np.maximum(v[1:] + v[:-1], 1e-9))])
    ticks = max(1, int(np.ceil(t[-1] / dt)))
    return np.interp(np.arange(1, ticks + 1) * (t[-1] / ticks), t, s)


def rot_error(R_target: NDArray[np.float64], R_current: NDArray[np.float64]) -> NDArray[np.float64]:
    """World-frame rotation vector taking R_current to R_target."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R_target @ R_current.T).reshape(9))
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


def interp_rotation(R0: NDArray[np.float64], R1: NDArray[np.float64], s: float) -> NDArray[np.float64]:
    """Geodesic interpolation R0 exp(s log(R0^T R1))."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R0.T @ R1).reshape(9))
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    dq = np.zeros(4)
    mujoco.mju_axisAngle2Quat(dq, v / (np.linalg.norm(v) or 1.0), float(np.linalg.norm(v) * s))
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, dq)
    return R0 @ R.reshape(3, 3)
