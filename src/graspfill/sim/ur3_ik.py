"""The UR3's inverse kinematics: every closed-form branch of its DH chain, and the nearest polished on the model."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill.frames import Matrix4, make_transform
from graspfill.sim.stepper import SimStepper
from graspfill.sim.trajectory import rot_error
from graspfill.ur3 import nearest_in_range, ranked_branches, ur_ik_solutions

IK_POSITION_TOL = 2e-5
IK_ROTATION_TOL = 1e-4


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
        return nearest_in_range(q, seed, self.lo, self.hi)

    def branches(self, T: Matrix4, q_seed: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """Every closed-form solution within the joint limits, the seed's configuration class first
        (`graspfill.ur3.ranked_branches`)."""
        return ranked_branches(T, q_seed, self.lo, self.hi)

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
