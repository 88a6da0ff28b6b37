"""The UR3's kinematic chain: Universal Robots' published standard DH parameters, forward kinematics and every
closed-form inverse-kinematics branch. Pure numpy: the simulated arm builds its model from this chain, and the
UR backend names the arm's configurations with it (the real controller's calibrated IK gives the angles)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from graspfill.frames import Matrix4

# --- UR3 standard DH parameters (Universal Robots' published values), metres and radians ---------------------
UR3_D = (0.1519, 0.0, 0.0, 0.11235, 0.08535, 0.0819)
UR3_A = (0.0, -0.24365, -0.21325, 0.0, 0.0, 0.0)
UR3_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
UR3_JOINT_RANGE = np.deg2rad([[-360, 360], [-360, 360], [-175, 175], [-360, 360], [-360, 360], [-360, 360]])
"""(6, 2) rad: the joints' ranges (the elbow's kept clear of the arm's own links)."""
_COS_ALPHA = np.cos(UR3_ALPHA)
_SIN_ALPHA = np.sin(UR3_ALPHA)
_COS_ALPHA_F = tuple(float(c) for c in _COS_ALPHA)
_SIN_ALPHA_F = tuple(float(s) for s in _SIN_ALPHA)


def dh_link(i: int, theta: float) -> Matrix4:
    """The UR3's link `i` (0 to 5) at joint angle `theta`: the standard DH transform Rz(theta) Tz(d) Tx(a) Rx(alpha),
    written out (it is the IK's inner loop). The one DH chain: the model, `ur3_forward_kinematics` and the IK."""
    # (Python floats: the same products as numpy's scalars, at a fraction of the cost of building the array)
    ct, st = float(np.cos(theta)), float(np.sin(theta))
    ca, sa = _COS_ALPHA_F[i], _SIN_ALPHA_F[i]
    a, d = UR3_A[i], UR3_D[i]
    return np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
    )


def ur3_forward_kinematics(q: NDArray[np.float64]) -> Matrix4:
    """T_base_tool0 from the DH chain alone (independent of MuJoCo; used to check the model)."""
    T = np.eye(4)
    for i in range(6):
        T = T @ dh_link(i, float(q[i]))
    return T


def ur_ik_solutions(T: Matrix4) -> list[NDArray[np.float64]]:
    """All closed-form UR3 IK solutions of a flange pose (see `ur_ik_branches`)."""
    return [q for q, _ in ur_ik_branches(T)]


def ur_branch_of(q: NDArray[np.float64]) -> tuple[int, int, int] | None:
    """The configuration class (shoulder, wrist, elbow) of joint angles `q`, as labelled by `ur_ik_branches`."""
    T = ur3_forward_kinematics(q)
    wrapped = np.arctan2(np.sin(q), np.cos(q))
    best, best_d = None, np.inf
    for sol, label in ur_ik_branches(T):
        d = float(np.abs(np.arctan2(np.sin(sol - wrapped), np.cos(sol - wrapped))).max())
        if d < best_d:
            best, best_d = label, d
    return best


def ur_ik_branches(T: Matrix4) -> list[tuple[NDArray[np.float64], tuple[int, int, int]]]:
    """All (up to 8) closed-form UR3 inverse-kinematics solutions for a flange pose T_base_tool0 (standard DH),
    each angle in (-pi, pi]; empty when the pose is out of reach. Derived from the DH chain: the wrist centre
    fixes the base angle (it lies d4 off the arm plane), the tool axis against the shoulder axis fixes wrist 2,
    the tool x/y axes fix wrist 3, and a planar two-link problem gives shoulder, elbow and wrist 1."""
    d4, d6 = UR3_D[3], UR3_D[5]
    a2, a3 = UR3_A[1], UR3_A[2]
    R, p = T[:3, :3], T[:3, 3]
    p05 = p - d6 * R[:, 2]
    r = float(np.hypot(p05[0], p05[1]))
    if r < abs(d4) + 1e-9:
        return []
    psi = float(np.arctan2(p05[1], p05[0]))
    phi = float(np.arcsin(d4 / r))
    out: list[tuple[NDArray[np.float64], tuple[int, int, int]]] = []
    for i1, t1 in enumerate((psi + phi, psi + np.pi - phi)):
        z1 = np.array([np.sin(t1), -np.cos(t1), 0.0])
        c5 = float(np.clip(R[:, 2] @ z1, -1.0, 1.0))
        T10_T = _rigid_inv(dh_link(0, t1)) @ T  # (the same for both wrist signs)
        for i5, t5 in enumerate((np.arccos(c5), -np.arccos(c5))):
            s5 = np.sin(t5)
            # at the wrist singularity (s5 = 0) wrist 3 is free; take 0
            t6 = 0.0 if abs(s5) < 1e-9 else float(np.arctan2(-(R[:, 1] @ z1) / s5, (R[:, 0] @ z1) / s5))
            T46 = dh_link(4, t5) @ dh_link(5, t6)
            T14 = T10_T @ _rigid_inv(T46)
            px, py = T14[0, 3], T14[1, 3]
            c3 = (px * px + py * py - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            if abs(c3) > 1.0:
                continue
            for i3, t3 in enumerate((np.arccos(c3), -np.arccos(c3))):
                t2 = np.arctan2(py, px) - np.arctan2(a3 * np.sin(t3), a2 + a3 * np.cos(t3))
                T13 = dh_link(1, t2) @ dh_link(2, t3)
                T34 = _rigid_inv(T13) @ T14
                t4 = np.arctan2(T34[1, 0], T34[0, 0])
                q = np.array([t1, t2, t3, t4, t5, t6], dtype=float)
                out.append((np.arctan2(np.sin(q), np.cos(q)), (i1, i5, i3)))
    return out


def _rigid_inv(T: Matrix4) -> Matrix4:
    out = np.empty((4, 4))
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def nearest_in_range(
    q: NDArray[np.float64], seed: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """Shift each angle by whole turns to lie nearest the seed, within the joint ranges [lo, hi]; None if not."""
    out = q + 2 * np.pi * np.round((seed - q) / (2 * np.pi))
    out = np.where(out > hi, out - 2 * np.pi, out)
    out = np.where(out < lo, out + 2 * np.pi, out)
    if np.any(out > hi) or np.any(out < lo):
        return None
    return out


def ranked_branches(
    T: Matrix4, q_seed: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> list[NDArray[np.float64]]:
    """Every closed-form solution within the joint ranges (angles shifted by whole turns toward the seed):
    those in the seed's configuration class (same shoulder, elbow and wrist sides) first, then by distance."""
    seed = np.asarray(q_seed, dtype=float)
    label = ur_branch_of(seed)
    sols = []
    for q, lab in ur_ik_branches(T):
        qn = nearest_in_range(q, seed, lo, hi)
        if qn is not None:
            sols.append((lab != label, float(np.abs(qn - seed).max()), qn))
    return [q for *_, q in sorted(sols, key=lambda t: (t[0], t[1]))]
