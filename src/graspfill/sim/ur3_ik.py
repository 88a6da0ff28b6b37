"""The UR3's inverse kinematics: every closed-form branch of its DH chain, and the nearest polished on the model."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill.frames import Matrix4, make_transform
from graspfill.sim.stepper import SimStepper
from graspfill.sim.trajectory import rot_error
from graspfill.ur3 import ranked_branches, ur_ik_solutions

IK_POSITION_TOL = 2e-5
IK_ROTATION_TOL = 1e-4
MEMO_SIZE = 50_000
"""Entries kept by each of `FlangeIK`'s memos before they are emptied (a field run makes about 60 000 solves)."""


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
        # Asked again and again by the planner for the same pose and seed: the reach survey and the run plan the
        # same moves, and the safety check asks whether every sample of a move is reachable each time a sequence is
        # checked. The branches are a function of the pose and the seed alone. A solve's polish is too, but for the
        # last bits of the Jacobian: MuJoCo takes it about the centre of mass of the arm's whole subtree, fingers
        # included, whose opening in this MjData is what the last collision query set; it is part of the key.
        root = int(self.model.body_rootid[self.model.site_bodyid[self.site]])
        width = {mujoco.mjtJoint.mjJNT_FREE: 7, mujoco.mjtJoint.mjJNT_BALL: 4}
        in_subtree = [
            adr + k
            for j in range(self.model.njnt)
            if int(self.model.body_rootid[self.model.jnt_bodyid[j]]) == root
            for adr in [int(self.model.jnt_qposadr[j])]
            for k in range(width.get(self.model.jnt_type[j], 1))
        ]
        self.context = np.array([a for a in in_subtree if a not in set(self.qadr.tolist())], dtype=int)
        self._solved: dict[bytes, NDArray[np.float64] | None] = {}
        self._ranked: dict[bytes, list[NDArray[np.float64]]] = {}
        self._poses: dict[bytes, NDArray[np.float64] | None] = {}

    def fk(self, q: NDArray[np.float64]) -> Matrix4:
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        s = self.data.site(self.site)
        return make_transform(s.xmat.reshape(3, 3).copy(), s.xpos.copy())

    def branches(self, T: Matrix4, q_seed: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """Every closed-form solution within the joint limits, the seed's configuration class first
        (`graspfill.ur3.ranked_branches`)."""
        T, seed = np.asarray(T, dtype=float), np.asarray(q_seed, dtype=float)
        key = T.tobytes() + seed.tobytes()
        found = self._ranked.get(key)
        if found is None:
            found = _remembered(self._ranked, key, self._ranked_branches(T, seed))
        return [q.copy() for q in found]

    def _closed_form(self, T: Matrix4) -> NDArray[np.float64] | None:
        """The closed-form solutions of `T` as rows (None: out of reach), kept by pose: a move's samples are solved
        from several seeds (is_reachable's, the follow check's, each candidate's)."""
        key = T.tobytes()
        if key in self._poses:
            return self._poses[key]
        solutions = ur_ik_solutions(T)
        return _remembered(self._poses, key, np.asarray(solutions) if solutions else None)

    def _ranked_branches(self, T: Matrix4, seed: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        return ranked_branches(T, seed, self.lo, self.hi)

    def solve(
        self, T: Matrix4, q_seed: NDArray[np.float64], max_jump: float | None = None
    ) -> NDArray[np.float64] | None:
        """The solution nearest `q_seed` (largest joint change smallest), or None. With `max_jump`, None also when
        even the nearest solution needs a joint to move more than that (a branch change: a singularity)."""
        T, seed = np.asarray(T, dtype=float), np.asarray(q_seed, dtype=float)
        key = T.tobytes() + seed.tobytes() + self.data.qpos[self.context].tobytes() + repr(max_jump).encode()
        q = self._solved[key] if key in self._solved else _remembered(self._solved, key, self._solve(T, seed, max_jump))
        return None if q is None else q.copy()

    def _solve(self, T: Matrix4, seed: NDArray[np.float64], max_jump: float | None) -> NDArray[np.float64] | None:
        q = self._closed_form(T)
        if q is None:
            return None
        # `nearest_in_range` and the cost of every branch at once: the same arithmetic element by element.
        out = q + 2 * np.pi * np.round((seed - q) / (2 * np.pi))
        out = np.where(out > self.hi, out - 2 * np.pi, out)
        out = np.where(out < self.lo, out + 2 * np.pi, out)
        ok = ~(np.any(out > self.hi, axis=1) | np.any(out < self.lo, axis=1))
        cost = np.abs(out - seed).max(axis=1)
        ok &= cost < np.inf  # (the first branch strictly cheaper than infinity wins, as one by one)
        if not ok.any():
            return None
        i = int(np.argmin(np.where(ok, cost, np.inf)))
        if max_jump is not None and float(cost[i]) > max_jump:
            return None
        return self._polish(T, out[i])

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


def _remembered(memo: dict, key: bytes, value):  # type: ignore[no-untyped-def]
    """Keep `value` under `key` in `memo` (emptied when full) and return it."""
    if len(memo) >= MEMO_SIZE:
        memo.clear()
    memo[key] = value
    return value
