"""Can the arm do it: the safety check of planned steps, IK follow checks and collision queries.

One `Feasibility` serves planning and run time alike: the same checks decide whether a plan is made and whether
a way found while moving is taken. What the arm must keep clear of besides the static cell (the face as seen,
the cartridges seen on the platform) comes in an explicit `Scene`; the hand's finger opening along a plan is
tracked from the plan's own gripper steps.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspfill.config import CellSpec
from graspfill.control.abilities import Joints, RobotAbilities
from graspfill.control.pacing import Clock, Pacing
from graspfill.control.poses import held_cylinder
from graspfill.control.routing import joint_path_poses, route
from graspfill.control.safety import FacePlane, check_poses, interpolate_poses
from graspfill.control.settings import ControllerConfig
from graspfill.control.types import InHand, Step
from graspfill.errors import Cause, SafetyViolation
from graspfill.frames import Matrix4, make_transform, rotation_angle_between
from graspfill.interfaces import Robot
from graspfill.motion import trapezoid_duration

Obstacle = tuple[float, float, Matrix4]
"""A cylinder (radius, length, pose) the arm keeps off: a cartridge seen on the platform, or one let go of."""


@dataclass(frozen=True)
class Scene:
    """What the arm keeps clear of besides the static cell, as the controller believes it now."""

    face: FacePlane | None
    obstacles: tuple[Obstacle, ...] = ()
    obstacles_vs_fingers: bool = False
    """The fingers too keep off the obstacles (turning to a released cartridge's rear end)."""

    def with_obstacles(self, obstacles: Sequence[Obstacle], vs_fingers: bool = False) -> Scene:
        return replace(self, obstacles=tuple(obstacles)[:8], obstacles_vs_fingers=vs_fingers)


PROBE_JOINT_TRAVEL = 0.05
"""rad: a straight move's arm is probed for collisions at least every this much joint travel (a joint move's
poses are checked every 0.05 rad too, its arm every 0.02)."""


@dataclass(frozen=True)
class Feasibility:
    robot: Robot
    abilities: RobotAbilities
    cell: CellSpec
    config: ControllerConfig
    pacing: Pacing
    clock: Clock
    gripper_max_width: float
    """The opening a plan's "open" step without a width gives."""

    # ------------------------------------------------------------------ the safety check of planned steps

    def check(
        self,
        steps: Sequence[Step],
        start: Matrix4,
        held: InHand | None,
        scene: Scene,
        allow_joint_moves: bool = True,
        q_start: Joints | None = None,
    ) -> list[Step]:
        """Slow rotation-heavy moves and safety-check the steps from `start`, with `held` in the hand, before any
        motion (`routing.route`: a refused transit may become a joint move or a detour)."""
        with self.clock.timing():
            return route(
                steps,
                start,
                self.cell,
                self.config.geometry,
                self.robot,
                self.pacing.rotation_rate(held is not None),
                face=scene.face,
                held=held,
                allow_joint_moves=allow_joint_moves,
                q_start=q_start,
                rotation_radius=self.abilities.rotation_radius,
            )

    def plan(self, steps: Sequence[Step], start: Matrix4, q_start: Joints | None, held: InHand | None,
             scene: Scene) -> tuple[list[Step], Joints | None]:  # fmt: skip
        """`check` then `follow`: the steps as the arm will run them from `start` at `q_start`."""
        checked = self.check(steps, start, held, scene)
        return self.follow(checked, start, q_start, held, scene)

    # ------------------------------------------------------------------ can the arm follow it?

    def follow(
        self, steps: Sequence[Step], T_start: Matrix4, q_start: Joints | None, held: InHand | None, scene: Scene
    ) -> tuple[list[Step], Joints | None]:
        """Check that the arm can follow the straight moves on one IK branch from `q_start` (a straight move that
        crosses a singularity is refused by the robot as it starts, which mid-fill would strand the cartridge),
        for a robot that offers `inverse_kinematics(T, seed)`; a transit that cannot be followed is turned into a
        joint move to the first arm configuration (`ik_branches`) whose joint path passes the pose checks and from
        which the rest can be followed. Returns the steps and the configuration at their end; raises
        SafetyViolation naming the step otherwise. Without IK the steps are returned unchanged."""
        if self.abilities.inverse_kinematics is None or q_start is None:
            return list(steps), q_start
        with self.clock.timing():
            return self._follow_from(list(steps), np.asarray(T_start, dtype=float), q_start, held, scene, 2, None)

    def _follow_from(
        self,
        steps: list[Step],
        T_prev: Matrix4,
        q: Joints,
        held: InHand | None,
        scene: Scene,
        depth: int,
        width: float | None,
    ) -> tuple[list[Step], Joints]:
        """`follow` from step 0 of `steps`; `width` is the finger opening the plan has at that point."""
        out: list[Step] = []
        for i, step in enumerate(steps):
            if step.action != "move":
                if step.action == "close":
                    width = step.width
                elif step.action == "open":
                    width = self.gripper_max_width if step.width is None else step.width
                out.append(step)
                continue
            if step.joint_target is not None:  # planned from elsewhere: it must be clear from here
                q_next = np.asarray(step.joint_target, dtype=float)
                if not self.within_limits(q_next):
                    raise SafetyViolation(
                        f"step '{step.name}': no arm configuration clear of the limits reaches it",
                        cause=Cause.FOLLOW,
                        step=step.name,
                    )
                if not self.joint_move_ok(step, q, q_next, held, scene, width):
                    raise SafetyViolation(
                        f"step '{step.name}': the joint move there would strike the cell",
                        cause=Cause.COLLISION,
                        step=step.name,
                    )
                out.append(replace(step, joint_move=True))
                q, T_prev = q_next, step.target
                continue
            if step.joint_move:
                # Fix the joint path now, and only one from whose end everything after it can be followed (seen:
                # a joint move to the standoff chosen at run time, then an insertion that drove the wrist into
                # the face, never checked from there).
                error: SafetyViolation | None = None
                for way in self.joint_paths(step, q, held, scene, width):
                    try:
                        rest, q_end = self._follow_from(steps[i + 1 :], step.target, way[-1], held, scene, depth, width)
                    except SafetyViolation as exc:
                        error = error or exc
                        continue
                    fk = self.abilities.forward_kinematics
                    assert fk is not None  # joint_paths yields only where there is one
                    moves = [
                        replace(step, name=f"{step.name}_base", T_base_tool=fk(qk), joint_target=qk) for qk in way[:-1]
                    ]
                    return [*out, *moves, replace(step, joint_target=way[-1]), *rest], q_end
                if error is not None:
                    raise error
                if held is not None:  # (seen: none at run time either, and the run stopped with it in the hand)
                    raise SafetyViolation(
                        f"step '{step.name}': no joint path there keeps the arm and the cartridge clear",
                        cause=Cause.COLLISION,
                        step=step.name,
                    )
                # No joint path with the hand empty: the step runner's detour round the base finds a way and
                # checks the rest from there.
                return [*out, *steps[i:]], q
            q_next, why = self.trace_line(
                T_prev, step.target, q, held, not step.held_may_touch, scene, width, name=step.name,
                hand_out=step.transit,
            )  # fmt: skip
            problem = self.problem_at(step, q_next, held, scene, width) if why is None else why
            if step.transit and depth > 0:
                # A transit may arrive on any arm configuration: the straight move's own first, then the other
                # IK branches, each kept only if everything after it can be followed from there (a pick low at
                # the platform's far edge strikes it elbow-down but not elbow-up).
                first_error: SafetyViolation | None = problem
                if q_next is not None and problem is None:
                    try:
                        rest, q_end = self._follow_from(steps[i + 1 :], step.target, q_next, held, scene, depth, width)
                        return [*out, step, *rest], q_end
                    except SafetyViolation as exc:
                        first_error = exc
                for q_branch in self.branches(step.target, q):
                    if q_next is not None and float(np.abs(q_branch - q_next).max()) < 1e-3:
                        continue
                    if self.problem_at(step, q_branch, held, scene, width) or not self.joint_move_ok(
                        step, q, q_branch, held, scene, width
                    ):
                        continue
                    try:
                        rest, q_end = self._follow_from(
                            steps[i + 1 :], step.target, q_branch, held, scene, depth - 1, width
                        )
                    except SafetyViolation:
                        continue
                    return [*out, replace(step, joint_move=True, joint_target=q_branch), *rest], q_end
                assert first_error is not None
                raise first_error
            if problem is not None:
                raise problem
            out.append(step)
            assert q_next is not None
            q, T_prev = q_next, step.target
        return out, q

    def follow_line(
        self,
        T_a: Matrix4,
        T_b: Matrix4,
        q: Joints,
        held: InHand | None,
        held_vs_cell: bool,
        scene: Scene,
        width: float | None = None,
        resolution: float = 0.005,
        max_jump: float = 0.3,
    ) -> Joints | None:
        """The arm configuration at the end of a straight move followed from `q`, or None when IK fails or jumps
        more than `max_jump` rad between samples `resolution` apart (a branch change), or the arm (and with `held`
        the held cartridge) would strike the cell at a sample on the way (every fourth one, 2 cm apart): checked
        at its end only, an empty hand's detour to the rear end swept the housing through the cartridge just let
        go of in the hole (164 N, a protective stop)."""
        return self.trace_line(T_a, T_b, q, held, held_vs_cell, scene, width, resolution, max_jump)[0]

    def trace_line(
        self,
        T_a: Matrix4,
        T_b: Matrix4,
        q: Joints,
        held: InHand | None,
        held_vs_cell: bool,
        scene: Scene,
        width: float | None = None,
        resolution: float = 0.005,
        max_jump: float = 0.3,
        name: str = "move",
        hand_out: bool = False,
    ) -> tuple[Joints | None, SafetyViolation | None]:
        """`follow_line`, with why the move cannot be followed where it cannot (None: it can, or it failed only at
        its end, which `problem_at` tells); `hand_out`: the hand too keeps off the platform's loads (`clear`)."""
        ik = self.abilities.inverse_kinematics
        assert ik is not None
        length = float(np.linalg.norm(np.asarray(T_b)[:3, 3] - np.asarray(T_a)[:3, 3]))
        angle = rotation_angle_between(np.asarray(T_a)[:3, :3], np.asarray(T_b)[:3, :3])
        n = max(2, int(np.ceil(length / resolution)), int(np.ceil(angle / np.deg2rad(2.0))))
        poses = interpolate_poses(np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float), n)[1:]
        swept = 0.0  # the largest joint travel since the last collision probe
        for k, T in enumerate(poses):
            q_next = ik(T, q)
            if q_next is None or float(np.abs(np.asarray(q_next) - q).max()) > max_jump:
                if k == len(poses) - 1 and q_next is None:
                    return None, None  # (at the target itself: `problem_at` says so)
                return None, SafetyViolation(
                    f"step '{name}': the arm cannot follow the straight move on one branch (it crosses a "
                    f"singularity or leaves the reach) at {np.round(T[:3, 3], 3).tolist()}, "
                    f"{(k + 1) / len(poses):.0%} of the way",
                    cause=Cause.FOLLOW,
                    step=name,
                    point=T[:3, 3],
                )
            swept += float(np.abs(np.asarray(q_next) - q).max())
            q = np.asarray(q_next, dtype=float)
            # A probe every fourth sample of the tool's path, and sooner where the arm moves much for little tool
            # travel (near a singularity): seen, a turn near the base axis swinging the upper arm into the face
            # wall between two probes (691 N, variety seed 9304).
            probe = k % 4 == 3 or swept > PROBE_JOINT_TRAVEL
            if probe:
                swept = 0.0
            if probe and not self.clear(q, scene, held, held_vs_cell, width, hand_out):
                what = "the arm or the held cartridge" if held is not None else "the arm"
                return None, SafetyViolation(
                    f"step '{name}': {what} would strike the cell at {np.round(T[:3, 3], 3).tolist()}, "
                    f"{(k + 1) / len(poses):.0%} of the way",
                    cause=Cause.COLLISION,
                    step=name,
                    point=T[:3, 3],
                )
        return q, None

    def problem_at(
        self, step: Step, q: Joints | None, held: InHand | None, scene: Scene, width: float | None = None
    ) -> SafetyViolation | None:
        """Why the arm cannot end a step at configuration `q`, as the refusal to raise (None when it can)."""
        name, target = step.name, step.target[:3, 3]
        if q is None:
            return SafetyViolation(
                f"step '{name}': the arm cannot follow the straight move on one branch (it crosses a "
                f"singularity or leaves the reach) to {np.round(target, 3).tolist()}",
                cause=Cause.FOLLOW,
                step=name,
                point=target,
            )
        if not self.clear(q, scene, width=width, hand_out=step.transit):
            return SafetyViolation(
                f"step '{name}': the arm would strike the cell at the target", cause=Cause.COLLISION, step=name,
                point=target,
            )  # fmt: skip
        if held is not None and not self.clear(q, scene, held, not step.held_may_touch, width, step.transit):
            return SafetyViolation(
                f"step '{name}': the held cartridge would strike the arm or the cell", cause=Cause.COLLISION,
                step=name, point=target,
            )  # fmt: skip
        if not self.within_limits(q):
            return SafetyViolation(
                f"step '{name}': a joint ends too near its limit ({self.nearest_limit(q)})",
                cause=Cause.FOLLOW,
                step=name,
                point=target,
            )
        return None

    # ------------------------------------------------------------------ joint moves

    def joint_paths(
        self, step: Step, q0: Joints, held: InHand | None, scene: Scene, width: float | None = None
    ) -> Iterator[list[Joints]]:
        """Joint paths (lists of configurations) to a transit's target whose moves pass the pose checks and keep
        the arm clear, for a robot with inverse and forward kinematics: the nearest configuration first, then the
        robot's other IK branches; to each straight in joint space or the base first with the arm's shape frozen
        (out of the face view the straight joint path swings the wrist into the face). Holding a cartridge, the
        base turn comes first (what the paper's clearance waypoint does: the cartridge sticking out of the hand
        is not swept past the arm)."""
        ik = self.abilities.joint_ik
        if ik is None:
            return
        q1 = ik(step.target, q0)
        targets = [np.asarray(q1, dtype=float)] if q1 is not None and self.within_limits(np.asarray(q1)) else []
        targets += [b for b in self.branches(step.target, q0) if not targets or np.abs(b - targets[0]).max() > 1e-3]
        if held is None and self.config.base_centre is not None:
            targets = [self.base_unwound(t) for t in targets]
        for target in targets:
            q_turn = q0.copy()
            q_turn[0] = target[0]
            ways = [[target], [q_turn, target]] if abs(target[0] - q0[0]) > 0.05 else [[target]]
            if held is not None:
                ways.reverse()
            for way in ways:
                starts = [q0, *way[:-1]]
                if all(self.joint_move_ok(step, a, b, held, scene, width) for a, b in zip(starts, way, strict=True)):
                    yield way

    def joint_move_ok(
        self, step: Step, q_from: Joints, q_to: Joints, held: InHand | None, scene: Scene, width: float | None = None
    ) -> bool:
        """A joint move's flange poses pass the pose checks and the arm stays clear of the cell along it."""
        if self.abilities.forward_kinematics is None:
            return False
        n = max(10, int(np.ceil(float(np.abs(q_to - q_from).max()) / 0.05)))
        try:
            poses = joint_path_poses(self.robot, q_from, q_to, n)
            check_poses(step, poses, self.cell, self.config.geometry, scene.face, held, self.abilities.held_base_radius)
        except SafetyViolation:
            return False
        # A sample every 0.02 rad of the largest joint travel: at 0.05 rad (the wrist swinging 2-3 cm between
        # samples) a 2 rad sweep from the face to the platform passed the check between two clips of the wrist
        # camera's housing on the platform (u = 0.44-0.45 and 0.61 of the way; 402 N).
        samples = max(12, int(np.ceil(float(np.abs(q_to - q_from).max()) / 0.02)) + 1)
        return all(
            self.clear(q_from + (q_to - q_from) * u, scene, held, True, width, step.transit)
            for u in np.linspace(0, 1, samples)
        )

    def base_unwound(self, q: Joints) -> Joints:
        """`q` with the base turned by whole turns to within half a turn of `ControllerConfig.base_centre`, where
        the joint limits allow; else `q`."""
        centre = float(self.config.base_centre or 0.0)
        out = np.array(q, dtype=float)
        out[0] = centre + (out[0] - centre + np.pi) % (2.0 * np.pi) - np.pi
        return out if self.within_limits(out) else np.asarray(q, dtype=float)

    def branches(self, T: Matrix4, q: Joints) -> list[Joints]:
        """The robot's IK solutions for `T` clear of the joint limits ([] for a robot without branches)."""
        branches = self.abilities.ik_branches
        if branches is None:
            return []
        return [np.asarray(b, dtype=float) for b in branches(T, q) if self.within_limits(np.asarray(b))]

    def within_limits(self, q: Joints, margin: float = 0.15) -> bool:
        """Clear of the joint limits by `margin` rad where the robot publishes them: the robot stops when a joint
        comes within a fraction of a degree of its limit."""
        limits = self.abilities.joint_range
        if limits is None:
            return True
        return bool(np.all(q > limits[:, 0] + margin) and np.all(q < limits[:, 1] - margin))

    def nearest_limit(self, q: Joints) -> str:
        """Which joint is nearest its limit at `q`, in words (joint k counted from the base, 1-based)."""
        limits = self.abilities.joint_range
        if limits is None:
            return "no limits published"
        room = np.minimum(q - limits[:, 0], limits[:, 1] - q)
        k = int(np.argmin(room))
        lo, hi = np.rad2deg(limits[k])
        return f"joint {k + 1} at {np.rad2deg(q[k]):.0f} deg, its range {lo:.0f} to {hi:.0f}"

    # ------------------------------------------------------------------ collision queries

    def clear(
        self,
        q: Joints,
        scene: Scene,
        held: InHand | None = None,
        held_vs_cell: bool = True,
        width: float | None = None,
        hand_out: bool = False,
    ) -> bool:
        """The arm at `q`, the fingers `width` apart (as planned there), clear of the static cell and the scene's
        obstacles, where the robot can tell (the simulated one can); with `held`, the cartridge as the
        controller believes it sits in the hand clear of the arm and (unless `held_vs_cell` is False) of the
        cell too. The upper arm and forearm keep out of the space over the platform (`platform_slab`); with
        `hand_out` (a transit), or carrying a cartridge away, the wrist, camera and hand too."""
        if self.abilities.collision_free is None:
            return True
        kw: dict[str, Any] = {}
        if width is not None:
            kw["gripper_width"] = width
        if held is not None:
            kw.update(held_cylinder=held_cylinder(held, self.config.held_margin), held_vs_cell=held_vs_cell)
        if scene.obstacles:
            kw["obstacles"] = list(scene.obstacles)
            # Carrying one, the fingers have no business with the other cartridges either (seen: a fingertip
            # swept into a neighbour on the platform at 212 N on the way to P3). Setting it down where it was
            # picked they go, closed on it, where they went open to pick it (put-backs were refused at the pick
            # over a neighbour).
            if scene.obstacles_vs_fingers or (held is not None and held_vs_cell):
                kw["obstacles_vs_fingers"] = True
        kw["upper_arm_keep_out"] = self.platform_slab()
        if hand_out or (held is not None and held_vs_cell):
            # Carrying one away, or on a transit, the hand stays above where cartridges may lie that the last
            # view does not show where they are now (seen: a fingertip swept into one on the way to P3 at 212 N;
            # a base-first turn back to P2 swept the empty hand's camera housing into one a pick had moved,
            # 638 N, field seed 107); picking or setting one down it goes in on purpose.
            kw["hand_keep_out"] = True
        return self.abilities.check_collisions(q, **kw)

    def platform_slab(self) -> tuple[NDArray[np.float64], Matrix4]:
        """The space over the platform up to its loads' top (plus 3 cm), with 2 cm round it: the upper arm and
        forearm keep out of it, since cartridges the camera has not seen may lie anywhere there."""
        thickest = max((s[0] for s in self.config.cartridge_sizes), default=0.05)
        hz = (thickest + 0.03) / 2.0
        hx, hy = self.cell.platform_half
        centre = np.asarray(self.cell.platform_center, dtype=float) + np.array([0.0, 0.0, hz])
        return np.array([hx + 0.02, hy + 0.02, hz]), make_transform(None, centre)

    # ------------------------------------------------------------------ how long it takes

    def estimated_seconds(
        self, steps: Sequence[Step], T_start: Matrix4, q_start: Joints | None, holding: bool
    ) -> float:
        """Robot seconds of the moves among checked steps, at the rates the step runner uses with the hand as
        given: trapezoids on the leading joint of a joint move (each joint within its own speed cap) and on the
        paced length of a straight one (`limit_rotation_rate`)."""
        cap = self.abilities.max_joint_speed
        caps = np.asarray(self.cell.limits.max_joint_speed if cap is None else cap, dtype=float)
        joint_speed, joint_accel = self.pacing.joint_rates(holding)
        seconds, T_prev, q = 0.0, np.asarray(T_start, dtype=float), q_start
        for step in steps:
            if step.action != "move":
                continue
            if step.joint_target is not None and q is not None:
                dq = np.abs(np.asarray(step.joint_target, dtype=float) - q)
                lead = float(dq.max())
                speed = min(joint_speed, float((caps * lead / np.maximum(dq, 1e-12)).min()))
                seconds += trapezoid_duration(lead, speed, joint_accel)
                q = np.asarray(step.joint_target, dtype=float)
            else:
                travel = float(np.linalg.norm(step.target[:3, 3] - T_prev[:3, 3]))
                angle = rotation_angle_between(T_prev[:3, :3], step.target[:3, :3])
                speed, accel = self.pacing.linear_rates(step, holding)
                seconds += trapezoid_duration(max(travel, self.abilities.rotation_radius * angle), speed, accel)
                q = None  # (a straight move's end configuration is not tracked here)
            T_prev = step.target
        return seconds


def joint_travel(steps: Sequence[Step], q: Joints | None) -> float:
    """The largest joint travel (rad) of the joint moves among the steps; 0 when all are straight moves."""
    travel = 0.0
    for step in steps:
        if step.joint_target is not None and q is not None:
            travel = max(travel, float(np.abs(np.asarray(step.joint_target) - q).max()))
            q = np.asarray(step.joint_target)
    return travel
