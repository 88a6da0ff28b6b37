"""`SimRobot` and `SimGripper`: the simulated UR3 and 2F-85 behind the `Robot` and `Gripper` protocols.

Both share one `SimStepper`, which owns the physics clock: it advances MuJoCo in control ticks of 10 ms
(5 physics steps of 2 ms), holds the arm's joint reference while the gripper moves and the gripper's command while
the arm moves, and watches for a protective stop after every tick. Nothing here renders, so the cell runs far
faster than real time (see docs/sim-arm.md for the measured factor).

Motions are planned completely before anything moves: `move_linear` samples the straight flange path at 100 Hz
under a trapezoidal speed profile, solves damped-least-squares IK on `mj_jacSite` for every sample (each from the
previous one, so the arm follows one continuous branch), and raises `UnreachableError` if any sample fails to
converge within the joint limits. If a sample would need a joint faster than the UR3's joint-speed limit, the
whole profile is slowed uniformly until it does not. Only then does physics run.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill.errors import HardwareError, InputError, UnreachableError
from graspfill.frames import Matrix4, check_transform, make_transform
from graspfill.interfaces import GripperState
from graspfill.motion import trapezoid_duration
from graspfill.sim.arm import (
    GRIPPER_FORCE_RANGE,
    GRIPPER_SPEED_RANGE,
    GRIPPER_STROKE,
    HELD_PROBE,
    OBSTACLE_PROBES,
    SLAB_PROBE,
    UPPER_ARM_BODIES,
    UR3_A,
    UR3_ALPHA,
    UR3_D,
    ArmInfo,
    obstacle_probe,
)

CONTROL_DT = 0.01
"""Seconds per control tick (the IK and reference rate, 100 Hz)."""
MAX_TCP_SPEED = 1.0
"""m/s, the UR3's tool-speed limit; faster requests are capped to it."""
ROTATION_RADIUS = 0.2
"""m: a linear move's rotation counts as this radius times its angle when sizing the profile, so a 1 rad turn
at 0.25 m/s takes as long as 0.2 m of travel."""
MAX_JOINT_STEP = 0.25
"""rad: between two 10 ms path samples no joint may need more; more means the path crosses a singularity
(a branch change), which a real UR refuses as well."""
IK_POSITION_TOL = 2e-5
IK_ROTATION_TOL = 1e-4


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


def _rot_error(R_target: NDArray[np.float64], R_current: NDArray[np.float64]) -> NDArray[np.float64]:
    """World-frame rotation vector taking R_current to R_target."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R_target @ R_current.T).reshape(9))
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


def _interp_rotation(R0: NDArray[np.float64], R1: NDArray[np.float64], s: float) -> NDArray[np.float64]:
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


def _quat_of(R: NDArray[np.float64]) -> NDArray[np.float64]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
    return quat


@contextmanager
def _probes_sized(model: mujoco.MjModel, probes: list[tuple[int, NDArray[np.float64]]]) -> Iterator[None]:
    """Give probe geoms (id, half extents x, y, z: a cylinder's are its radius twice and half length) their
    sizes and let them collide, for one collision query only: the model is the physics' too, where the probes
    must stay inert. The body's contype and conaffinity (the broad phase's filter) are switched with the geom's."""
    saved = []
    for gid, half in probes:
        body = int(model.geom_bodyid[gid])
        size, aabb = model.geom_size[gid].copy(), model.geom_aabb[gid].copy()
        saved.append((gid, body, size, float(model.geom_rbound[gid]), aabb))
        is_box = model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX
        model.geom_size[gid] = half if is_box else [half[0], half[2], 0.0]
        model.geom_rbound[gid] = float(np.linalg.norm(half))
        model.geom_aabb[gid] = [0.0, 0.0, 0.0, *half]  # centre, then half extents in the geom frame
        model.geom_contype[gid] = model.geom_conaffinity[gid] = 1
        model.body_contype[body] = model.body_conaffinity[body] = 1
    try:
        yield
    finally:
        for gid, body, size, rbound, aabb in saved:
            model.geom_size[gid], model.geom_rbound[gid], model.geom_aabb[gid] = size, rbound, aabb
            model.geom_contype[gid] = model.geom_conaffinity[gid] = 0
            model.body_contype[body] = model.body_conaffinity[body] = 0


class SimStepper:
    """The one clock of a simulated cell: advances physics, holds arm and gripper commands, detects stops."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, arm: ArmInfo) -> None:
        self.model = model
        self.data = data
        self.arm = arm
        self.n_substeps = max(1, round(CONTROL_DT / model.opt.timestep))
        jid = [model.joint(n).id for n in arm.joint_names]
        self.qadr = np.array([model.jnt_qposadr[j] for j in jid])
        self.dadr = np.array([model.jnt_dofadr[j] for j in jid])
        self.act_pos = np.array([model.actuator(n).id for n in arm.position_actuators])
        self.act_vel = np.array([model.actuator(n).id for n in arm.velocity_actuators])
        self.act_grip = model.actuator(arm.gripper_actuator).id
        self.finger_qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in arm.finger_joints])
        self.finger_dadr = np.array([model.jnt_dofadr[model.joint(n).id] for n in arm.finger_joints])
        self.flange_site = model.site(arm.flange_site).id
        self.tcp_site = model.site(arm.tcp_site).id
        robot_body_ids = {model.body(n).id for n in arm.robot_bodies}
        self.robot_geom = np.isin(model.geom_bodyid, list(robot_body_ids))
        self.pad_geom = np.zeros(model.ngeom, dtype=bool)
        self.pad_geom[[model.geom(n).id for n in arm.pad_geoms]] = True
        finger_bodies = [int(model.jnt_bodyid[model.joint(n).id]) for n in arm.finger_joints]
        self.finger_geom = np.isin(model.geom_bodyid, finger_bodies)
        self.static_geom = model.body_weldid[model.geom_bodyid] == 0
        self.joint_range = arm.joint_range.copy()
        self.contact_force_limit = 150.0
        """N: a robot geom pressing on the static world (or a non-pad geom on an object) this hard stops the arm."""
        self.tracking_limit = 0.05
        """rad: a joint this far from its reference has been blocked by something the contacts did not show."""
        self.limit_margin = np.deg2rad(0.2)
        self.q_ref = data.qpos[self.qadr].copy()
        self.v_ref = np.zeros(6)
        self.grip_target = float(data.ctrl[self.act_grip])
        self.grip_ctrl = self.grip_target
        self.grip_speed = GRIPPER_SPEED_RANGE[1]
        self.stop_reason: str | None = None
        self.t0 = float(data.time)
        self._fc = np.zeros(6)

    # --- state ----------------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time) - self.t0

    def q(self) -> NDArray[np.float64]:
        return self.data.qpos[self.qadr].copy()

    def closing(self) -> float:
        """How far the gripper has closed (summed finger travel), metres."""
        return float(self.data.qpos[self.finger_qadr].sum())

    def closing_speed(self) -> float:
        return float(self.data.qvel[self.finger_dadr].sum())

    def set_arm(self, q: NDArray[np.float64]) -> None:
        """Teleport the arm (no physics) and hold it there."""
        self.data.qpos[self.qadr] = q
        self.data.qvel[self.dadr] = 0.0
        self.q_ref = np.asarray(q, dtype=float).copy()
        self.v_ref = np.zeros(6)
        self._write_ctrl(self.q_ref, self.v_ref)
        mujoco.mj_forward(self.model, self.data)

    def set_gripper(self, closing: float) -> None:
        """Teleport the fingers (no physics) and hold them there."""
        half = closing / 2.0
        self.data.qpos[self.finger_qadr] = half
        self.data.qvel[self.finger_dadr] = 0.0
        self.grip_target = self.grip_ctrl = float(closing)
        self.data.ctrl[self.act_grip] = closing
        mujoco.mj_forward(self.model, self.data)

    # --- stepping -------------------------------------------------------------------------------------------
    def _write_ctrl(self, q: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        self.data.ctrl[self.act_pos] = q
        self.data.ctrl[self.act_vel] = v

    def tick(self, q_next: NDArray[np.float64] | None = None, v_next: NDArray[np.float64] | None = None) -> bool:
        """Advance one control tick toward the arm reference `q_next` (held if None), moving the gripper command
        toward its target at its speed. Returns False when a protective stop happened during the tick."""
        if self.stop_reason is not None:
            q_next, v_next = None, None
        q0 = self.q_ref
        q1 = q0 if q_next is None else np.asarray(q_next, dtype=float)
        v1 = np.zeros(6) if v_next is None else np.asarray(v_next, dtype=float)
        n = self.n_substeps
        dg = self.grip_speed * self.model.opt.timestep
        for k in range(1, n + 1):
            self._write_ctrl(q0 + (q1 - q0) * (k / n), v1)
            self.grip_ctrl += float(np.clip(self.grip_target - self.grip_ctrl, -dg, dg))
            self.data.ctrl[self.act_grip] = self.grip_ctrl
            mujoco.mj_step(self.model, self.data)
        self.q_ref, self.v_ref = q1, v1
        if self.stop_reason is None:
            reason = self._check_stop()
            if reason is not None:
                self.protective_stop(reason)
                return False
        return self.stop_reason is None

    def protective_stop(self, reason: str) -> None:
        """Halt where the arm is and latch the stop until `reset`."""
        self.stop_reason = reason
        self.q_ref = self.q()
        self.v_ref = np.zeros(6)
        self._write_ctrl(self.q_ref, self.v_ref)

    def _check_stop(self) -> str | None:
        d, m = self.data, self.model
        q = d.qpos[self.qadr]
        lo, hi = self.joint_range[:, 0], self.joint_range[:, 1]
        hit = (q <= lo + self.limit_margin) | (q >= hi - self.limit_margin)
        if hit.any():
            return f"joint limit: {self.arm.joint_names[int(np.argmax(hit))]}"
        dev = np.abs(q - self.q_ref)
        if dev.max() > self.tracking_limit:
            return f"joint deviation {np.rad2deg(dev.max()):.1f} deg on {self.arm.joint_names[int(np.argmax(dev))]}"
        if d.ncon == 0:
            return None
        g = d.contact.geom[: d.ncon]
        r1, r2 = self.robot_geom[g[:, 0]], self.robot_geom[g[:, 1]]
        # Sum the normal forces the robot exerts on the static world, and with its non-pad geoms on loose
        # objects (the grip itself is the drive's own, force-limited business); one press makes many contacts.
        totals = {"static": 0.0, "object": 0.0}
        worst: dict[str, tuple[float, int, int]] = {}
        for i in np.nonzero(r1 ^ r2)[0]:
            rg, og = (g[i, 0], g[i, 1]) if r1[i] else (g[i, 1], g[i, 0])
            kind = "static" if self.static_geom[og] else "object"
            if kind == "object" and self.pad_geom[rg]:
                continue
            mujoco.mj_contactForce(m, d, int(i), self._fc)
            f = abs(float(self._fc[0]))
            totals[kind] += f
            if f > worst.get(kind, (0.0, 0, 0))[0]:
                worst[kind] = (f, int(rg), int(og))
        for kind, total in totals.items():
            if total > self.contact_force_limit:
                _, rg, og = worst[kind]
                other = m.geom(og).name or f"geom {og}"
                return f"contact force {total:.0f} N, mostly between {m.geom(rg).name} and {other}"
        return None

    def settle(self, max_ticks: int = 30, tol: float = 2e-4) -> None:
        """Hold the reference until the arm has caught up (a real controller's 'in position')."""
        for _ in range(max_ticks):
            if np.abs(self.q() - self.q_ref).max() < tol and np.abs(self.data.qvel[self.dadr]).max() < 0.01:
                return
            if not self.tick():
                return


def ur_ik_solutions(T: Matrix4) -> list[NDArray[np.float64]]:
    """All closed-form UR3 IK solutions of a flange pose (see `ur_ik_branches`)."""
    return [q for q, _ in ur_ik_branches(T)]


def ur_branch_of(q: NDArray[np.float64]) -> tuple[int, int, int] | None:
    """The configuration class (shoulder, wrist, elbow) of joint angles `q`, as labelled by `ur_ik_branches`."""
    T = _fk(q)
    wrapped = np.arctan2(np.sin(q), np.cos(q))
    best, best_d = None, np.inf
    for sol, label in ur_ik_branches(T):
        d = float(np.abs(np.arctan2(np.sin(sol - wrapped), np.cos(sol - wrapped))).max())
        if d < best_d:
            best, best_d = label, d
    return best


def _fk(q: NDArray[np.float64]) -> Matrix4:
    T = np.eye(4)
    for i in range(6):
        T = T @ _dh(i, float(q[i]))
    return T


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
            T01 = _dh(0, t1)
            T46 = _dh(4, t5) @ _dh(5, t6)
            T14 = _rigid_inv(T01) @ T @ _rigid_inv(T46)
            px, py = T14[0, 3], T14[1, 3]
            c3 = (px * px + py * py - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            if abs(c3) > 1.0:
                continue
            for i3, t3 in enumerate((np.arccos(c3), -np.arccos(c3))):
                t2 = np.arctan2(py, px) - np.arctan2(a3 * np.sin(t3), a2 + a3 * np.cos(t3))
                T13 = _dh(1, t2) @ _dh(2, t3)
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


def _dh(i: int, theta: float) -> Matrix4:
    """Standard DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha), written out (this is the IK's inner loop)."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = _COS_ALPHA[i], _SIN_ALPHA[i]
    a, d = UR3_A[i], UR3_D[i]
    return np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
    )


_COS_ALPHA = np.cos(UR3_ALPHA)
_SIN_ALPHA = np.sin(UR3_ALPHA)


class _IK:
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
            e = np.concatenate([p_t - s.xpos, _rot_error(R_t, s.xmat.reshape(3, 3))])
            if np.linalg.norm(e[:3]) < IK_POSITION_TOL and np.linalg.norm(e[3:]) < IK_ROTATION_TOL:
                return q
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self.jacp, self.jacr, self.site)
            J = np.vstack([self.jacp[:, self.dadr], self.jacr[:, self.dadr]])
            q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e), self.lo, self.hi)
        return None


class SimRobot:
    """The simulated UR3 (the `Robot` protocol). Poses are T_base_tool0 (flange), metres."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, arm: ArmInfo, stepper: SimStepper | None = None):
        self.stepper = stepper or SimStepper(model, data, arm)
        self.arm = arm
        self._ik = _IK(self.stepper)
        self.joint_names: tuple[str, ...] = arm.joint_names
        self.home_q: NDArray[np.float64] = arm.home_q.copy()
        self.max_joint_speed: NDArray[np.float64] = arm.max_joint_speed.copy()
        self.rotation_radius: float = ROTATION_RADIUS
        """A straight move's speed holds along the longer of the flange's travel and this times its turn (rad)."""
        self.last_trajectory: JointTrajectory | None = None

    @classmethod
    def from_cell(cls, cell: object) -> SimRobot:
        """From a `graspfill.sim.scene.Cell` (its `model`, `data` and `arm`)."""
        return cls(cell.model, cell.data, cell.arm)  # type: ignore[attr-defined]

    # --- state ----------------------------------------------------------------------------------------------
    def tool_pose(self) -> Matrix4:
        s = self.stepper.data.site(self.stepper.flange_site)
        return make_transform(s.xmat.reshape(3, 3).copy(), s.xpos.copy())

    def tcp_pose(self) -> Matrix4:
        """T_base_tcp: the point between the pads."""
        s = self.stepper.data.site(self.stepper.tcp_site)
        return make_transform(s.xmat.reshape(3, 3).copy(), s.xpos.copy())

    def joint_positions(self) -> NDArray[np.float64]:
        return self.stepper.q()

    def elapsed(self) -> float:
        return self.stepper.time

    def forward_kinematics(self, q: NDArray[np.float64]) -> Matrix4:
        """T_base_tool0 at joint angles `q` (no motion)."""
        return self._ik.fk(np.asarray(q, dtype=float))

    def inverse_kinematics(
        self, T_base_tool: Matrix4, q_seed: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64] | None:
        """Joint angles that put the flange at `T_base_tool`: of the (up to 8) closed-form solutions within the
        joint limits the one nearest `q_seed` (default: the current reference), or None when there is none
        (like ur_rtde's getInverseKinematics)."""
        T = check_transform(T_base_tool, "T_base_tool")
        seed = self.stepper.q_ref if q_seed is None else np.asarray(q_seed, dtype=float)
        return self._ik.solve(T, seed)

    def ik_branches(self, T_base_tool: Matrix4, q_seed: NDArray[np.float64] | None = None) -> list[NDArray[np.float64]]:
        """All IK solutions (up to 8 arm configurations: shoulder left/right, elbow up/down, wrist flip) within
        the joint limits: those in the configuration class of `q_seed` (default: the current reference) first,
        nearest first."""
        T = check_transform(T_base_tool, "T_base_tool")
        return self._ik.branches(T, self.stepper.q_ref if q_seed is None else q_seed)

    def collision_free(
        self,
        q: NDArray[np.float64],
        *,
        gripper_width: float | None = None,
        held: tuple[str, Matrix4] | None = None,
        held_cylinder: tuple[float, float, Matrix4] | None = None,
        held_vs_cell: bool = True,
        obstacles: Sequence[tuple[float, float, Matrix4]] = (),
        obstacles_vs_fingers: bool = False,
        upper_arm_keep_out: tuple[NDArray[np.float64], Matrix4] | None = None,
        hand_keep_out: bool = False,
    ) -> bool:
        """Whether the arm at `q` stays clear of the static world (face, platform, floor); no motion.

        `gripper_width` checks the fingers at that opening instead of the present one. `held_cylinder` =
        (radius, half length, T_tool_cylinder with z along its axis) is what a controller believes it holds: that
        cylinder must stay clear of the arm other than the fingers holding it (what a transfer can strike) and,
        unless `held_vs_cell` is False (going into a hole, setting it down), of the static cell. `held`
        = (body name, T_tool_body) places a simulated body rigidly in the hand instead and checks it against the
        arm and the static world: ground truth, for tests. `obstacles` = (radius, half length, T_base_cylinder)
        each are things the controller has seen (cartridges lying on the platform): the arm other than the fingers
        (the fingers too with `obstacles_vs_fingers`) must stay clear of them. Loose objects themselves are
        ignored: the controller cannot know them but by seeing them, and touching them with the fingers is what a
        grasp does. `upper_arm_keep_out` = (half extents, T_base_box) is a box the upper arm and forearm must stay
        out of (over the platform, up to its loads' top: where cartridges out of the camera's view may lie); with
        `hand_keep_out` the wrist, gripper and fingers too (carrying a cartridge away)."""
        st = self.stepper
        m, d = st.model, self._ik.data
        d.qpos[:] = st.data.qpos
        d.qpos[st.qadr] = q
        if gripper_width is not None:
            d.qpos[st.finger_qadr] = (GRIPPER_STROKE - float(np.clip(gripper_width, 0.0, GRIPPER_STROKE))) / 2.0
        T_tool = self._ik.fk(q)
        held_body = -1
        if held is not None:
            body = m.body(held[0])
            jnt = m.body_jntadr[body.id]
            if jnt < 0 or m.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
                raise InputError(f"held body {held[0]!r} has no free joint")
            T = T_tool @ held[1]
            adr = m.jnt_qposadr[jnt]
            d.qpos[adr : adr + 3] = T[:3, 3]
            d.qpos[adr + 3 : adr + 7] = _quat_of(T[:3, :3])
            held_body = body.id
        # Probes: (geom id, half extents, base-frame pose, what they must not touch).
        robot = st.robot_geom
        arm = robot & ~st.finger_geom  # the arm other than the fingers
        upper = np.isin(m.geom_bodyid, [m.body(n).id for n in UPPER_ARM_BODIES])
        probes: list[tuple[int, NDArray[np.float64], Matrix4, NDArray[np.bool_]]] = []

        def cylinder(r: float, h: float) -> NDArray[np.float64]:
            if not (r > 0 and h > 0):
                raise InputError(f"a probe cylinder needs a positive radius and half length, not {r}, {h}")
            return np.array([r, r, h])

        if held_cylinder is not None:
            r, h, T_tool_cyl = held_cylinder
            against = arm | st.static_geom if held_vs_cell else arm
            probes.append((self._probe_id(HELD_PROBE), cylinder(r, h), T_tool @ np.asarray(T_tool_cyl, float), against))
        seen = list(obstacles or ())
        if len(seen) > OBSTACLE_PROBES:
            raise InputError(f"at most {OBSTACLE_PROBES} obstacles per collision query, got {len(seen)}")
        for k, (r, h, T_base_cyl) in enumerate(seen):
            against_seen = robot if obstacles_vs_fingers else arm
            T_seen = np.asarray(T_base_cyl, float)
            probes.append((self._probe_id(obstacle_probe(k)), cylinder(r, h), T_seen, against_seen))
        if upper_arm_keep_out is not None:
            half, T_base_box = upper_arm_keep_out
            keep_out = robot if hand_keep_out else upper
            T_box = np.asarray(T_base_box, float)
            probes.append((self._probe_id(SLAB_PROBE), np.asarray(half, float), T_box, keep_out))
        for gid, _half, T, _against in probes:
            mocap = m.body_mocapid[m.geom_bodyid[gid]]
            d.mocap_pos[mocap] = T[:3, 3]
            d.mocap_quat[mocap] = _quat_of(T[:3, :3])
        mujoco.mj_kinematics(m, d)
        with _probes_sized(m, [(gid, half) for gid, half, _T, _against in probes]):
            mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return True
        g = d.contact.geom[: d.ncon]
        robot, static = st.robot_geom, st.static_geom
        hit = (robot[g[:, 0]] & static[g[:, 1]]) | (robot[g[:, 1]] & static[g[:, 0]])
        if held_body >= 0:
            is_held = m.geom_bodyid[g] == held_body
            hit |= (is_held[:, 0] & (arm[g[:, 1]] | static[g[:, 1]])) | (
                is_held[:, 1] & (arm[g[:, 0]] | static[g[:, 0]])
            )
        if probes:
            ids = np.array([gid for gid, *_rest in probes])
            hit &= ~np.isin(g, ids).any(axis=1)  # probes are no part of the static world
            for gid, _half, _T, against in probes:
                hit |= ((g[:, 0] == gid) & against[g[:, 1]]) | ((g[:, 1] == gid) & against[g[:, 0]])
        return not bool(hit.any())

    def _probe_id(self, name: str) -> int:
        gid = mujoco.mj_name2id(self.stepper.model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            raise InputError(f"this cell has no probe {name!r} (built by an older graspfill.sim.arm)")
        return int(gid)

    def joint_path_clear(
        self, q_from: NDArray[np.float64], q_to: NDArray[np.float64], *, samples: int = 20, **kw: object
    ) -> bool:
        """`collision_free` at evenly spaced points of the straight joint-space path (what `move_joints` does)."""
        q0, q1 = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
        return all(self.collision_free(q0 + (q1 - q0) * u, **kw) for u in np.linspace(0.0, 1.0, samples))  # type: ignore[arg-type]

    def set_joint_positions(self, q: NDArray[np.float64]) -> None:
        """Place the arm at `q` instantly, without physics (initial pose of a run)."""
        q = self._check_q(q)
        self.stepper.set_arm(q)

    # --- safety ---------------------------------------------------------------------------------------------
    def is_protective_stopped(self) -> bool:
        return self.stepper.stop_reason is not None

    @property
    def protective_stop_reason(self) -> str | None:
        return self.stepper.stop_reason

    def reset_protective_stop(self) -> None:
        self.stepper.stop_reason = None
        self.stepper.q_ref = self.stepper.q()

    def stop(self) -> None:
        """Halt at the current position (motions are synchronous, so this only cancels any residual motion)."""
        self.stepper.q_ref = self.stepper.q()
        self.stepper.v_ref = np.zeros(6)
        self.stepper.settle(max_ticks=5)

    def _ensure_ready(self) -> None:
        if self.stepper.stop_reason is not None:
            raise HardwareError(
                f"robot is in a protective stop ({self.stepper.stop_reason}); call reset_protective_stop() first"
            )

    def _check_q(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise InputError(f"joint target must be 6 finite angles in radians, got {q.tolist()}")
        lo, hi = self.arm.joint_range[:, 0], self.arm.joint_range[:, 1]
        bad = np.nonzero((q < lo) | (q > hi))[0]
        if bad.size:
            i = int(bad[0])
            raise UnreachableError(
                f"joint target {self.joint_names[i]}={np.rad2deg(q[i]):.1f} deg is outside its range "
                f"[{np.rad2deg(lo[i]):.0f}, {np.rad2deg(hi[i]):.0f}] deg"
            )
        return q

    @staticmethod
    def _check_motion(speed: float, acceleration: float) -> None:
        if not (np.isfinite(speed) and speed > 0 and np.isfinite(acceleration) and acceleration > 0):
            raise InputError(f"speed and acceleration must be positive, got speed={speed}, acceleration={acceleration}")

    # --- planning -------------------------------------------------------------------------------------------
    def is_reachable(self, T_base_tool: Matrix4) -> bool:
        """Whether some IK solution within the joint limits reaches the pose (a straight path there may still
        cross a singularity: `plan_linear` checks the path)."""
        return self.inverse_kinematics(T_base_tool) is not None

    def plan_linear(self, T_base_tool: Matrix4, speed: float, acceleration: float) -> JointTrajectory:
        """The joint trajectory `move_linear` would execute; raises UnreachableError if any part fails."""
        try:
            T1 = check_transform(T_base_tool, "T_base_tool")
        except ValueError as exc:
            raise InputError(str(exc)) from None
        self._check_motion(speed, acceleration)
        speed = min(speed, MAX_TCP_SPEED)
        q0 = self.stepper.q_ref.copy()
        T0 = self._ik.fk(q0)
        dp = T1[:3, 3] - T0[:3, 3]
        angle = float(np.linalg.norm(_rot_error(T1[:3, :3], T0[:3, :3])))
        length = max(float(np.linalg.norm(dp)), ROTATION_RADIUS * angle)
        if length < 1e-7:
            return JointTrajectory(np.zeros(1), q0[None, :])
        duration = trapezoid_duration(length, speed, acceleration)
        n = max(1, int(np.ceil(duration / CONTROL_DT)))
        times = np.arange(1, n + 1) * CONTROL_DT
        s = trapezoid(length, speed, acceleration, times * (duration / times[-1])) / length
        s[-1] = 1.0
        qs = np.empty((n, 6))
        q = q0
        for k, sk in enumerate(s):
            T = make_transform(_interp_rotation(T0[:3, :3], T1[:3, :3], float(sk)), T0[:3, 3] + sk * dp)
            sol = self._ik.solve(T, q, max_jump=MAX_JOINT_STEP)
            if sol is None:
                p = T[:3, 3]
                why = "crosses a singularity" if self._ik.solve(T, q) is not None else "has no IK solution"
                raise UnreachableError(
                    f"flange pose at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, {sk:.0%} of the way along the straight "
                    f"path, {why} within the joint limits"
                )
            qs[k] = q = sol
        return self._respect_joint_speed(np.concatenate([[0.0], s]), np.vstack([q0, qs]))

    def plan_linear_path(self, targets: list[Matrix4], speeds: list[float], acceleration: float) -> JointTrajectory:
        """The joint trajectory `move_linear_path` would execute; raises UnreachableError if any part fails."""
        if not targets or len(targets) != len(speeds):
            raise InputError(f"a path needs one speed per target, got {len(targets)} targets, {len(speeds)} speeds")
        try:
            poses = [check_transform(T, "T_base_tool") for T in targets]
        except ValueError as exc:
            raise InputError(str(exc)) from None
        for v in speeds:
            self._check_motion(v, acceleration)
        q0 = self.stepper.q_ref.copy()
        T0 = self._ik.fk(q0)
        starts = [T0, *poses[:-1]]
        lengths = np.array(
            [max(float(np.linalg.norm(b[:3, 3] - a[:3, 3])), ROTATION_RADIUS * float(np.linalg.norm(
                _rot_error(b[:3, :3], a[:3, :3])))) for a, b in zip(starts, poses, strict=True)]
        )  # fmt: skip
        if float(lengths.sum()) < 1e-7:
            return JointTrajectory(np.zeros(1), q0[None, :])
        keep = lengths > 1e-7
        starts = [a for a, k in zip(starts, keep, strict=True) if k]
        poses = [b for b, k in zip(poses, keep, strict=True) if k]
        lengths = lengths[keep]
        capped = np.minimum(np.asarray(speeds, dtype=float)[keep], MAX_TCP_SPEED)
        dist = piecewise_profile(lengths, capped, acceleration)
        dist[-1] = float(lengths.sum())
        ends = np.cumsum(lengths)
        qs = np.empty((len(dist), 6))
        q = q0
        for k, d in enumerate(dist):
            j = min(int(np.searchsorted(ends, d - 1e-12)), len(lengths) - 1)
            u = float(np.clip((d - (ends[j] - lengths[j])) / lengths[j], 0.0, 1.0))
            a, b = starts[j], poses[j]
            T = make_transform(_interp_rotation(a[:3, :3], b[:3, :3], u), a[:3, 3] + u * (b[:3, 3] - a[:3, 3]))
            sol = self._ik.solve(T, q, max_jump=MAX_JOINT_STEP)
            if sol is None:
                p = T[:3, 3]
                raise UnreachableError(
                    f"flange pose at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m on segment {j + 1} of a straight path "
                    f"has no IK solution on the arm's branch within the joint limits"
                )
            qs[k] = q = sol
        return self._respect_joint_speed(np.concatenate([[0.0], dist / dist[-1]]), np.vstack([q0, qs]))

    def _respect_joint_speed(self, s: NDArray[np.float64], qs: NDArray[np.float64]) -> JointTrajectory:
        """Slow the whole profile uniformly if any joint would exceed its speed limit (keeps the path)."""
        vel = np.abs(np.diff(qs, axis=0)) / CONTROL_DT
        ratio = float((vel / self.max_joint_speed).max())
        n = len(qs) - 1
        if ratio <= 0.98:
            return JointTrajectory(np.arange(1, n + 1) * CONTROL_DT, qs[1:])
        stretch = ratio / 0.95
        m = int(np.ceil(n * stretch))
        # the sample index in the original timing that corresponds to each new tick
        u = np.arange(1, m + 1) * (n / m)
        s_new = np.interp(u, np.arange(n + 1), s)
        q_new = np.column_stack([np.interp(s_new, s, qs[:, j]) for j in range(6)])
        return JointTrajectory(np.arange(1, m + 1) * CONTROL_DT, q_new)

    def plan_joints(self, q: NDArray[np.float64], speed: float, acceleration: float) -> JointTrajectory:
        """Synchronised trapezoidal joint move: the joint that travels furthest moves at `speed` rad/s at most."""
        q1 = self._check_q(q)
        self._check_motion(speed, acceleration)
        q0 = self.stepper.q_ref.copy()
        dq = q1 - q0
        lead = float(np.abs(dq).max())
        if lead < 1e-9:
            return JointTrajectory(np.zeros(1), q0[None, :])
        # no joint may exceed its own limit: cap the lead speed by the tightest ratio
        caps = self.max_joint_speed * lead / np.maximum(np.abs(dq), 1e-12)
        speed = min(speed, float(caps.min()) * 0.98)
        duration = trapezoid_duration(lead, speed, acceleration)
        n = max(1, int(np.ceil(duration / CONTROL_DT)))
        times = np.arange(1, n + 1) * CONTROL_DT
        s = trapezoid(lead, speed, acceleration, times * (duration / times[-1])) / lead
        s[-1] = 1.0
        return JointTrajectory(times, q0 + np.outer(s, dq))

    # --- motion ---------------------------------------------------------------------------------------------
    def move_linear(self, T_base_tool: Matrix4, speed: float, acceleration: float) -> None:
        """Straight-line flange move; the whole path is checked before anything moves."""
        self._ensure_ready()
        self.execute(self.plan_linear(T_base_tool, speed, acceleration))

    def move_linear_path(self, targets: list[Matrix4], speeds: list[float], acceleration: float) -> None:
        """Straight flange moves to each target in turn, each at most at its own speed, without stopping between
        them (a UR's moveL path with blends); the whole path is checked before anything moves."""
        self._ensure_ready()
        self.execute(self.plan_linear_path(targets, speeds, acceleration))

    def move_joints(self, q: NDArray[np.float64], speed: float, acceleration: float) -> None:
        self._ensure_ready()
        self.execute(self.plan_joints(q, speed, acceleration))

    def execute(self, traj: JointTrajectory) -> bool:
        """Run a planned trajectory; returns False if a protective stop ended it early."""
        self._ensure_ready()
        self.last_trajectory = traj
        vel = traj.velocities()
        if len(traj.q) > 1 or np.abs(traj.q[-1] - self.stepper.q_ref).max() > 0:
            vel[0] = (traj.q[0] - self.stepper.q_ref) / CONTROL_DT
        for k in range(len(traj.q)):
            if not self.stepper.tick(traj.q[k], vel[k]):
                return False
        self.stepper.settle()
        return self.stepper.stop_reason is None


class SimGripper:
    """The simulated 2F-85 (the `Gripper` protocol), sharing the robot's stepper and clock."""

    def __init__(self, stepper: SimStepper) -> None:
        self.stepper = stepper
        self.max_width: float = stepper.arm.max_width
        self.default_force = 100.0
        self.default_speed = GRIPPER_SPEED_RANGE[1]
        self._object_detected = False

    def width(self) -> float:
        """Opening between the pads, metres, measured from the finger joints."""
        return GRIPPER_STROKE - self.stepper.closing()

    def state(self) -> GripperState:
        moving = abs(self.stepper.closing_speed()) > 1e-3
        return GripperState(width=self.width(), object_detected=self._object_detected, moving=moving)

    def _speed(self, speed: float | None) -> float:
        v = self.default_speed if speed is None else float(speed)
        if not np.isfinite(v) or v <= 0:
            raise InputError(f"gripper speed must be positive m/s, got {speed}")
        return float(np.clip(v, *GRIPPER_SPEED_RANGE))

    def _set_force(self, force: float | None) -> None:
        f = self.default_force if force is None else float(force)
        if not np.isfinite(f) or f <= 0:
            raise InputError(f"gripper force must be positive newtons, got {force}")
        f = float(np.clip(f, *GRIPPER_FORCE_RANGE))
        self.stepper.model.actuator_forcerange[self.stepper.act_grip] = [-f, f]

    def _run(self, target_closing: float, timeout: float = 2.0) -> None:
        st = self.stepper
        st.grip_target = target_closing
        still = 0
        for _ in range(int(timeout / CONTROL_DT)):
            st.tick()
            reached_cmd = abs(st.grip_ctrl - st.grip_target) < 1e-9
            if reached_cmd and abs(st.closing_speed()) < 2e-3:
                still += 1
                if still >= 3:
                    return
            else:
                still = 0

    def open(self, width: float | None = None, speed: float | None = None) -> float:
        self.start_open(width, speed)
        return self.wait()

    def start_open(self, width: float | None = None, speed: float | None = None) -> None:
        """Command the opening and return at once: the fingers move while the arm does (each control tick steps
        both); `wait` then finishes it."""
        w = self.max_width if width is None else float(width)
        if not np.isfinite(w) or w < 0 or w > self.max_width + 1e-9:
            raise InputError(f"gripper width must be in [0, {self.max_width}] m, got {width}")
        self.stepper.grip_speed = self._speed(speed)
        self.stepper.model.actuator_forcerange[self.stepper.act_grip] = [-GRIPPER_FORCE_RANGE[1],
                                                                          GRIPPER_FORCE_RANGE[1]]  # fmt: skip
        # Open from where the fingers are, as a Robotiq does: after a close on a cartridge the command sits at
        # "fully closed", and ramping back from there would hold the squeeze for most of the opening time.
        self.stepper.grip_ctrl = min(self.stepper.grip_ctrl, self.stepper.closing())
        self.stepper.grip_target = GRIPPER_STROKE - w
        self._object_detected = False

    def wait(self) -> float:
        """Until the fingers stop at the last command; returns the width reached."""
        self._run(self.stepper.grip_target)
        return self.width()

    def close(self, force: float | None = None, speed: float | None = None) -> float:
        self.stepper.grip_speed = self._speed(speed)
        self._set_force(force)
        self._run(GRIPPER_STROKE)
        w = self.width()
        self._object_detected = w > 0.001  # stopped before the pads met: something is between them
        return w


def make_sim_robot(model: mujoco.MjModel, data: mujoco.MjData, arm: ArmInfo) -> tuple[SimRobot, SimGripper]:
    """A robot and a gripper on one shared stepper (one clock)."""
    robot = SimRobot(model, data, arm)
    return robot, SimGripper(robot.stepper)
