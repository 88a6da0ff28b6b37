"""The step runner: runs checked steps on the robot and the gripper, paced by what the hand holds.

It stops at a protective stop (`ProtectiveStop`), checks arrival where asked (`Blocked`), runs straight moves along
one line as one path where the robot can, overlaps an opening with the next move where the gripper can, and
finds a way at run time for a transit the robot refuses (a checked joint path, else a detour round the base),
checking the rest of the sequence again from where that way arrives.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from graspfill.control.abilities import GripperAbilities, RobotAbilities
from graspfill.control.feasibility import Feasibility, Scene
from graspfill.control.operator import MotionGate
from graspfill.control.pacing import Pacing
from graspfill.control.records import Hooks
from graspfill.control.routing import detour_candidates
from graspfill.control.safety import check_steps
from graspfill.control.settings import ControllerConfig
from graspfill.control.state import Hand
from graspfill.control.steps import limit_rotation_rate
from graspfill.control.types import Step
from graspfill.errors import SafetyViolation, UnreachableError
from graspfill.frames import Matrix4, rotation_angle_between
from graspfill.interfaces import Gripper, Robot


class ProtectiveStop(Exception):
    def __init__(self, step: str, why: str | None = None) -> None:
        super().__init__(f"protective stop during step '{step}'" + (f" ({why})" if why else ""))
        self.step = step


class Blocked(Exception):
    """A move ended short of its target, or a way found at run time cannot be followed from where it arrived."""


@dataclass(frozen=True)
class StepRunner:
    robot: Robot
    gripper: Gripper
    robot_abilities: RobotAbilities
    gripper_abilities: GripperAbilities
    feasibility: Feasibility
    pacing: Pacing
    config: ControllerConfig
    hooks: Hooks = field(default_factory=Hooks)
    """Told of each motion (`records.EVENTS`)."""

    @property
    def gate(self) -> MotionGate | None:
        """Asked before each motion starts, after its checks (pause, stop, `--step`: `control.operator`)."""
        return self.hooks.gate

    def go(self, steps: Sequence[Step], hand: Hand, scene: Scene, check_reached: Sequence[str] = ()) -> float | None:
        """Check, follow and run steps from where the arm is now; returns the last width a gripper action reached."""
        planned, _ = self.feasibility.plan(
            steps, self.robot.tool_pose(), self.robot_abilities.joints(), hand.in_hand, scene
        )
        return self.run(planned, hand, scene, check_reached)

    def run(self, steps: Sequence[Step], hand: Hand, scene: Scene, check_reached: Sequence[str] = ()) -> float | None:
        """Run checked steps; returns the last width a gripper action reached."""
        width = None
        steps = list(steps)
        self.hooks.emit("motion_planned", steps=steps)
        opening = False  # an overlapped opening is under way
        gripper = self.gripper_abilities
        i = 0
        while i < len(steps):
            step = steps[i]
            self.hooks.emit("motion_started", step=step)
            if opening and step.action != "move":
                width, opening = self._wait(), False
            self._before(step, opening)
            if step.action == "move" and step.joint_target is not None:
                self.robot.move_joints(step.joint_target, *self.pacing.joint_rates(hand.gripping))
            elif step.action == "move" and step.joint_move:
                if not self.joint_transit(step, hand, scene):
                    self.detour(step, hand, scene, depth=2)
                steps[i + 1 :] = self._followed_from_here(step, steps[i + 1 :], hand, scene)
            elif step.action == "move" and (run := self._straight_run(steps, i, check_reached)) > 1:
                chain = steps[i : i + run]
                for later in chain[1:]:  # one path: each of its moves is let through before it starts
                    self._before(later, opening)
                rates = [self.pacing.linear_rates(s, hand.gripping) for s in chain]
                assert self.robot_abilities.move_linear_path is not None
                self.robot_abilities.move_linear_path(
                    [s.target for s in chain], [v for v, _ in rates], min(a for _, a in rates)
                )
                i += run - 1
                step = steps[i]
            elif step.action == "move":
                try:
                    self.robot.move_linear(step.target, *self.pacing.linear_rates(step, hand.gripping))
                except UnreachableError:
                    # The robot refuses, before moving, a path its controller cannot follow (a singularity
                    # between the sampled checks). A transit then finds another way to the end of its chain.
                    if not step.transit:
                        raise
                    leads_to = step.via_of or step.name
                    i = next((j for j in range(i, len(steps)) if steps[j].name == leads_to), -1)
                    if i < 0:
                        raise
                    step = steps[i]
                    if not self.joint_transit(step, hand, scene):
                        self.detour(step, hand, scene, depth=2)
                    steps[i + 1 :] = self._followed_from_here(step, steps[i + 1 :], hand, scene)
            elif step.action == "open" and step.overlap and gripper.overlaps and i + 1 < len(steps):
                assert gripper.start_open is not None
                gripper.start_open(step.width, speed=step.speed or None)
                opening = True
            elif step.action == "open":
                width = self.gripper.open(step.width, speed=step.speed or None)
            else:
                width = self.gripper.close(self.config.close_force, speed=step.speed or None)
            if self.robot.is_protective_stopped():
                raise ProtectiveStop(step.name, self.robot_abilities.stop_reason())
            if step.action == "move" and step.name in check_reached:
                miss = float(np.linalg.norm(self.robot.tool_pose()[:3, 3] - step.target[:3, 3]))
                if miss > self.config.reach_tolerance:
                    raise Blocked(f"step '{step.name}' stopped {miss * 1000:.1f} mm short of its target")
            if opening and step.action == "move":
                width, opening = self._wait(), False
            self.hooks.emit("motion_ended", step=step, width=width)
            i += 1
        if opening:
            width = self._wait()
        return width

    def carry(self, mass_kg: float) -> None:
        """Tell a robot that takes a payload what the hand now holds (at a grasp, 0 after a release)."""
        if self.robot_abilities.set_payload is not None:
            self.robot_abilities.set_payload(mass_kg)

    def _before(self, step: Step, opening: bool) -> None:
        """Ask the gate; an overlapped opening under way is waited for when it ends the run here."""
        if self.gate is None:
            return
        try:
            self.gate.before_motion(step)
        except BaseException:
            if opening:
                self._wait()
            raise

    def _wait(self) -> float:
        assert self.gripper_abilities.wait is not None
        return self.gripper_abilities.wait()

    def _straight_run(self, steps: Sequence[Step], i: int, check_reached: Sequence[str]) -> int:
        """How many steps from `i` on are straight moves along one line without turning the tool (planned to
        stop in between only because their speeds differ: the pick's last 3 cm, the insertion after the
        approach to the hole, taking the rear end after lining up behind it), for a robot that runs such a path
        without stopping (`move_linear_path`). The path is the same as step by step; the speed changes at a
        segment's start instead of falling to zero there (0.2-0.3 s each). A transit (its way may change at
        run time) or a step whose arrival is checked ends a run."""
        if self.robot_abilities.move_linear_path is None:
            return 1
        T_prev = self.robot.tool_pose()
        direction: NDArray[np.float64] | None = None
        n = 0
        for step in steps[i:]:
            if step.action != "move" or step.joint_move or step.joint_target is not None or step.transit:
                break
            d = step.target[:3, 3] - T_prev[:3, 3]
            length = float(np.linalg.norm(d))
            if length < 1e-6 or rotation_angle_between(T_prev[:3, :3], step.target[:3, :3]) > 1e-3:
                break
            # Along the line within 0.8 deg (the arm stands a fraction of a millimetre off the planned pose): the
            # speed kept through the bend jumps sideways by 4 mm/s at most.
            if direction is not None and float(d @ direction) / length < 1.0 - 1e-4:
                break
            direction, T_prev, n = d / length, step.target, n + 1
            if step.name in check_reached:
                break
        return max(n, 1)

    def _followed_from_here(self, step: Step, rest: list[Step], hand: Hand, scene: Scene) -> list[Step]:
        """The steps after a way found at run time (a joint move or a detour), checked again from the arm
        configuration it arrived in: they were planned from another, or not followed at all."""
        if not any(s.action == "move" for s in rest):
            return rest
        try:
            followed, _ = self.feasibility.follow(
                rest, self.robot.tool_pose(), self.robot_abilities.joints(), hand.in_hand, scene
            )
        except SafetyViolation as exc:
            raise Blocked(f"after the way round to '{step.name}': {exc}") from None
        return followed

    def joint_transit(self, step: Step, hand: Hand, scene: Scene) -> bool:
        """Go to a transit's target with the first of `Feasibility.joint_paths`. Returns False when there is none
        (no IK, no solution, or every path is refused)."""
        q0 = np.asarray(self.robot.joint_positions(), dtype=float)
        path = next(iter(self.feasibility.joint_paths(step, q0, hand.in_hand, scene)), None)
        if path is None:
            return False
        try:
            for q in path:
                self.robot.move_joints(q, *self.pacing.joint_rates(hand.gripping))
        except UnreachableError:
            return False
        return True

    def detour(self, step: Step, hand: Hand, scene: Scene, depth: int) -> None:
        """Reach a transit's target through via poses (`detour_candidates`), each way safety-checked first."""
        geometry = self.config.geometry
        for vias in detour_candidates(self.robot.tool_pose(), step.target):
            moves = [
                replace(step, name=f"{step.name}_via{k + 1}", T_base_tool=V, via_of=step.name)
                for k, V in enumerate(vias)
            ]
            start = self.robot.tool_pose()
            try:
                planned = limit_rotation_rate(
                    [*moves, step], start, self.config.params.max_rotation_rate, self.robot_abilities.rotation_radius
                )
                cell = self.feasibility.cell
                check_steps(planned, start, cell, geometry, self.robot, face=scene.face, held=hand.in_hand)
                # Followable on one branch, the arm and a held cartridge clear of the cell, where the robot tells.
                followed, _ = self.feasibility.follow(
                    [replace(m, transit=False) for m in planned],
                    start,
                    self.robot_abilities.joints(),
                    hand.in_hand,
                    scene,
                )
            except SafetyViolation:
                continue
            if any(m.joint_move for m in followed):
                continue
            for k, move in enumerate(planned):
                if move.via_of is not None:
                    self._before(move, False)
                try:
                    self.robot.move_linear(move.target, *self.pacing.linear_rates(move, hand.gripping))
                except UnreachableError:
                    if k == 0:
                        break  # nothing moved: try the next way
                    if depth > 0:  # part of the way is done: look for a way on from here
                        self.detour(step, hand, scene, depth - 1)
                        return
                    raise
                if self.robot.is_protective_stopped():
                    raise ProtectiveStop(move.name, self.robot_abilities.stop_reason())
            else:
                return
        raise UnreachableError(f"step '{step.name}': no straight path there, nor round the base")

    def move_step(self, name: str, T: Matrix4, speed: float | None = None) -> Step:
        """A straight move at the cell's speed caps (a transit, whose way may change at run time, when no speed
        is asked for)."""
        limits = self.feasibility.cell.limits
        return Step(
            name=name,
            action="move",
            T_base_tool=np.asarray(T, dtype=float),
            speed=min(speed or limits.max_tcp_speed, limits.max_tcp_speed),
            acceleration=limits.max_tcp_acceleration,
            transit=speed is None,
        )


def is_detour(steps: Sequence[Step]) -> bool:
    """Whether checked steps go through a detour round the base (`routing.route`'s via moves)."""
    return any(s.via_of is not None for s in steps)
