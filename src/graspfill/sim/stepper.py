"""`SimStepper`: the one clock of a simulated cell, shared by `SimRobot` and `SimGripper`.

Both share one `SimStepper`, which owns the physics clock: it advances MuJoCo in control ticks of 10 ms
(5 physics steps of 2 ms), holds the arm's joint reference while the gripper moves and the gripper's command while
the arm moves, and watches for a protective stop after every tick. Nothing here renders, so the cell runs far
faster than real time (see docs/sim-arm.md for the measured factor).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill.sim.arm import GRIPPER_SPEED_RANGE, ArmInfo
from graspfill.sim.trajectory import CONTROL_DT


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
