"""The UR3's inverse kinematics: every closed-form branch of its DH chain, and the nearest polished on the model."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill.frames import Matrix4, make_transform
from graspfill.sim.arm import UR3_A, UR3_D, dh_link, ur3_forward_kinematics
from graspfill.sim.stepper import SimStepper
from graspfill.sim.trajectory import rot_error

IK_POSITION_TOL = 2e-5
IK_ROTATION_TOL = 1e-4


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
        for i5, t5 in enumerate((np.arccos(c5), -np.arccos(c5))):
            s5 = np.sin(t5)
            # at the wrist singularity (s5 = 0) wrist 3 is free; take 0
            t6 = 0.0 if abs(s5) < 1e-9 else float(np.arctan2(-(R[:, 1] @ z1) / s5, (R[:, 0] @ z1) / s5))
            T01 = dh_link(0, t1)
            T46 = dh_link(4, t5) @ dh_link(5, t6)
            T14 = _rigid_inv(T01) @ T @ _rigid_inv(T46)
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


class FlangeIK:
    """Inverse kinematics of the flange: closed form (every branch), the branch nearest a seed, polished by
    damped least squares on the MuJoCo model's own `mj_jacSite` (a private MjData: physics is not touched)."""

    def __init__(self, stepper: SimStepper) -> None:
        self.model = stepper.model
        self.data = mujoco.MjData(stepper.model)
        self.qadr = stepper.qadr
        self.dadr = stepper.dadr
        self.site = stepper.flange_site
        self.lo = stepper.joint_range[:, 0]
        self.hi = stepper.joint_range[:, 1]
        self.jacp = np.zeros((3, self.model.nv))
        self.jacr = np.zeros((3, self.model.nv))

    def fk(self, q: NDArray[np.float64]) -> Matrix4:
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        s = self.data.site(self.site)
        return make_transform(s.xmat.reshape(3, 3).copy(), s.xpos.copy())

    def _nearest_in_range(self, q: NDArray[np.float64], seed: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Shift each angle by whole turns to lie nearest the seed, within the joint ranges."""
        out = q + 2 * np.pi * np.round((seed - q) / (2 * np.pi))
        out = np.where(out > self.hi, out - 2 * np.pi, out)
        out = np.where(out < self.lo, out + 2 * np.pi, out)
        if np.any(out > self.hi) or np.any(out < self.lo):
            return None
        return out

    def branches(self, T: Matrix4, q_seed: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """Every closed-form solution within the joint limits (angles shifted by whole turns toward the seed):
        those in the seed's configuration class (same shoulder, elbow and wrist sides) first, then by distance."""
        seed = np.asarray(q_seed, dtype=float)
        label = ur_branch_of(seed)
        sols = []
        for q, lab in ur_ik_branches(T):
            qn = self._nearest_in_range(q, seed)
            if qn is not None:
                sols.append((lab != label, float(np.abs(qn - seed).max()), qn))
        return [q for *_, q in sorted(sols, key=lambda t: (t[0], t[1]))]

    def solve(
        self, T: Matrix4, q_seed: NDArray[np.float64], max_jump: float | None = None
    ) -> NDArray[np.float64] | None:
        """The solution nearest `q_seed` (largest joint change smallest), or None. With `max_jump`, None also when
        even the nearest solution needs a joint to move more than that (a branch change: a singularity)."""
        seed = np.asarray(q_seed, dtype=float)
        best, best_cost = None, np.inf
        for q in ur_ik_solutions(T):
            qn = self._nearest_in_range(q, seed)
            if qn is None:
                continue
            cost = float(np.abs(qn - seed).max())
            if cost < best_cost:
                best, best_cost = qn, cost
        if best is None or (max_jump is not None and best_cost > max_jump):
            return None
        return self._polish(T, best)

    def _polish(self, T: Matrix4, q: NDArray[np.float64], iters: int = 3) -> NDArray[np.float64] | None:
        p_t, R_t = T[:3, 3], T[:3, :3]
        for _ in range(iters + 1):
            self.data.qpos[self.qadr] = q
            mujoco.mj_kinematics(self.model, self.data)
            s = self.data.site(self.site)
            e = np.concatenate([p_t - s.xpos, rot_error(R_t, s.xmat.reshape(3, 3))])
            if np.linalg.norm(e[:3]) < IK_POSITION_TOL and np.linalg.norm(e[3:]) < IK_ROTATION_TOL:
                return q
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self.jacp, self.jacr, self.site)
            J = np.vstack([self.jacp[:, self.dadr], self.jacr[:, self.dadr]])
            q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e), self.lo, self.hi)
        return None
