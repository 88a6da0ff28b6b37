"""`SimRobot`: the simulated UR3 behind the `Robot` protocol (`make_sim_robot` pairs it with a `SimGripper`).

Motions are planned completely before anything moves: `move_linear` samples the straight flange path at 100 Hz
under a trapezoidal speed profile, solves damped-least-squares IK on `mj_jacSite` for every sample (each from the
previous one, so the arm follows one continuous branch), and raises `UnreachableError` if any sample fails to
converge within the joint limits. If a sample would need a joint faster than the UR3's joint-speed limit, the
whole profile is slowed uniformly until it does not. Only then does physics run.

Over 400 lines for one reason: `SimRobot` is one class (state, safety, planning, motion, and the planning helpers
the controller finds by attribute: IK and collision queries), kept whole.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import mujoco
import numpy as np
from numpy.typing import NDArray

from graspfill.errors import HardwareError, InputError, UnreachableError
from graspfill.frames import Matrix4, check_transform, make_transform
from graspfill.motion import trapezoid_duration
from graspfill.sim.arm import (
    GRIPPER_STROKE,
    HELD_PROBE,
    OBSTACLE_PROBES,
    SLAB_PROBE,
    UPPER_ARM_BODIES,
    ArmInfo,
    obstacle_probe,
)
from graspfill.sim.gripper import SimGripper
from graspfill.sim.stepper import SimStepper
from graspfill.sim.trajectory import (
    CONTROL_DT,
    JointTrajectory,
    interp_rotation,
    piecewise_profile,
    rot_error,
    trapezoid,
)
from graspfill.sim.ur3_ik import FlangeIK

MAX_TCP_SPEED = 1.0
"""m/s, the UR3's tool-speed limit; faster requests are capped to it."""
ROTATION_RADIUS = 0.2
"""m: a linear move's rotation counts as this radius times its angle when sizing the profile, so a 1 rad turn
at 0.25 m/s takes as long as 0.2 m of travel."""
MAX_JOINT_STEP = 0.25
"""rad: between two 10 ms path samples no joint may need more; more means the path crosses a singularity
(a branch change), which a real UR refuses as well."""
CLEAR_MEMO_SIZE = 50_000
"""Answers `SimRobot.collision_free` keeps before it empties its memo (a field run asks about 60 000)."""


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
    size_of, rbound_of, aabb_of = model.geom_size, model.geom_rbound, model.geom_aabb
    geom_contype, geom_conaffinity = model.geom_contype, model.geom_conaffinity
    body_contype, body_conaffinity = model.body_contype, model.body_conaffinity
    for gid, half in probes:
        body = int(model.geom_bodyid[gid])
        size, aabb = size_of[gid].copy(), aabb_of[gid].copy()
        saved.append((gid, body, size, float(rbound_of[gid]), aabb))
        is_box = model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX
        size_of[gid] = half if is_box else [half[0], half[2], 0.0]
        rbound_of[gid] = float(np.linalg.norm(half))
        aabb_of[gid] = [0.0, 0.0, 0.0, *half]  # centre, then half extents in the geom frame
        geom_contype[gid] = geom_conaffinity[gid] = 1
        body_contype[body] = body_conaffinity[body] = 1
    try:
        yield
    finally:
        for gid, body, size, rbound, aabb in saved:
            size_of[gid], rbound_of[gid], aabb_of[gid] = size, rbound, aabb
            geom_contype[gid] = geom_conaffinity[gid] = 0
            body_contype[body] = body_conaffinity[body] = 0


class SimRobot:
    """The simulated UR3 (the `Robot` protocol). Poses are T_base_tool0 (flange), metres."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, arm: ArmInfo, stepper: SimStepper | None = None):
        self.stepper = stepper or SimStepper(model, data, arm)
        self.arm = arm
        self._ik = FlangeIK(self.stepper)
        self.joint_names: tuple[str, ...] = arm.joint_names
        self.home_q: NDArray[np.float64] = arm.home_q.copy()
        self.max_joint_speed: NDArray[np.float64] = arm.max_joint_speed.copy()
        self.rotation_radius: float = ROTATION_RADIUS
        """A straight move's speed holds along the longer of the flange's travel and this times its turn (rad)."""
        self.last_trajectory: JointTrajectory | None = None
        m = self.stepper.model
        self._upper_geom = np.isin(m.geom_bodyid, [m.body(n).id for n in UPPER_ARM_BODIES])
        self._probe_ids: dict[str, int] = {}
        self._probe_mocap: dict[int, int] = {}
        self._clear: dict[tuple[object, ...], bool] = {}
        """`collision_free`'s answers by what decides them (`_clear_key`): the planner asks the same again and
        again (the reach survey and the run plan the same moves; a straight move's samples are checked for each
        candidate plan that contains it)."""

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
        st, d = self.stepper, self._ik.data
        d.qpos[:] = st.data.qpos
        d.qpos[st.qadr] = q
        if gripper_width is not None:
            d.qpos[st.finger_qadr] = (GRIPPER_STROKE - float(np.clip(gripper_width, 0.0, GRIPPER_STROKE))) / 2.0
        key = None
        if held is None:
            key = self._clear_key(
                d, held_cylinder, held_vs_cell, obstacles, obstacles_vs_fingers, upper_arm_keep_out, hand_keep_out
            )
            known = self._clear.get(key)
            if known is not None:
                return known
        clear = self._query(
            q, held, held_cylinder, held_vs_cell, obstacles, obstacles_vs_fingers, upper_arm_keep_out, hand_keep_out
        )
        if key is not None:
            if len(self._clear) >= CLEAR_MEMO_SIZE:
                self._clear.clear()
            self._clear[key] = clear
        return clear

    def _query(
        self,
        q: NDArray[np.float64],
        held: tuple[str, Matrix4] | None,
        held_cylinder: tuple[float, float, Matrix4] | None,
        held_vs_cell: bool,
        obstacles: Sequence[tuple[float, float, Matrix4]],
        obstacles_vs_fingers: bool,
        upper_arm_keep_out: tuple[NDArray[np.float64], Matrix4] | None,
        hand_keep_out: bool,
    ) -> bool:
        """`collision_free` with the arm and the fingers already placed in the planning MjData."""
        st = self.stepper
        m, d = st.model, self._ik.data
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
        upper = self._upper_geom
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
        mocap_pos, mocap_quat = d.mocap_pos, d.mocap_quat
        for gid, _half, T, _against in probes:
            mocap = self._probe_mocap[gid]
            mocap_pos[mocap] = T[:3, 3]
            mocap_quat[mocap] = _quat_of(T[:3, :3])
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
            hit &= ~(g[:, :, None] == ids).any(axis=(1, 2))  # probes are no part of the static world
            for gid, _half, _T, against in probes:
                hit |= ((g[:, 0] == gid) & against[g[:, 1]]) | ((g[:, 1] == gid) & against[g[:, 0]])
        return not bool(hit.any())

    def _clear_key(
        self,
        d: mujoco.MjData,
        held_cylinder: tuple[float, float, Matrix4] | None,
        held_vs_cell: bool,
        obstacles: Sequence[tuple[float, float, Matrix4]],
        obstacles_vs_fingers: bool,
        upper_arm_keep_out: tuple[NDArray[np.float64], Matrix4] | None,
        hand_keep_out: bool,
    ) -> tuple[object, ...]:
        """What decides a collision query without a ground-truth `held` body: the arm's and the fingers' joints as
        placed in `d` (the loose objects' poses count for nothing in the answer) and the probes."""

        def pose(T: object) -> bytes:
            return np.asarray(T, dtype=float).tobytes()

        st = self.stepper
        return (
            d.qpos[st.qadr].tobytes(),
            d.qpos[self._ik.context].tobytes(),
            None
            if held_cylinder is None
            else (float(held_cylinder[0]), float(held_cylinder[1]), pose(held_cylinder[2])),
            bool(held_vs_cell),
            tuple((float(r), float(h), pose(T)) for r, h, T in (obstacles or ())),
            bool(obstacles_vs_fingers),
            None if upper_arm_keep_out is None else (pose(upper_arm_keep_out[0]), pose(upper_arm_keep_out[1])),
            bool(hand_keep_out),
        )

    def _probe_id(self, name: str) -> int:
        gid = self._probe_ids.get(name)
        if gid is not None:
            return gid
        gid = mujoco.mj_name2id(self.stepper.model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            raise InputError(f"this cell has no probe {name!r} (built by an older graspfill.sim.arm)")
        self._probe_ids[name] = int(gid)
        self._probe_mocap[int(gid)] = int(self.stepper.model.body_mocapid[self.stepper.model.geom_bodyid[gid]])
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
        angle = float(np.linalg.norm(rot_error(T1[:3, :3], T0[:3, :3])))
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
            T = make_transform(interp_rotation(T0[:3, :3], T1[:3, :3], float(sk)), T0[:3, 3] + sk * dp)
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
                rot_error(b[:3, :3], a[:3, :3])))) for a, b in zip(starts, poses, strict=True)]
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
            T = make_transform(interp_rotation(a[:3, :3], b[:3, :3], u), a[:3, 3] + u * (b[:3, 3] - a[:3, 3]))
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


def make_sim_robot(model: mujoco.MjModel, data: mujoco.MjData, arm: ArmInfo) -> tuple[SimRobot, SimGripper]:
    """A robot and a gripper on one shared stepper (one clock)."""
    robot = SimRobot(model, data, arm)
    return robot, SimGripper(robot.stepper)
