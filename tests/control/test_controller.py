"""The task controller against a kinematic fake cell (see fakes.py)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conformance import assert_camera_behaves, assert_gripper_behaves, assert_robot_behaves
from fakes import (
    CELL,
    FACE_X,
    GEOMETRY,
    INTRINSICS,
    T_TOOL_CAMERA,
    FakeCamera,
    FakeGraspDetector,
    FakeGripper,
    FakeHoleDetector,
    FakeRobot,
    face_localiser,
    make_world,
)

from graspfill.config import Box
from graspfill.control import cycle
from graspfill.control.abilities import RobotAbilities
from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.controller import TaskController
from graspfill.control.execute import StepRunner
from graspfill.control.feasibility import Feasibility
from graspfill.control.perceive import covers_any, finger_pixels, in_view, shorter_than_any_kind
from graspfill.control.phases import survey, views
from graspfill.control.phases.fill_plan import plan_fill
from graspfill.control.records import CycleEvent, Hooks, RunReport
from graspfill.control.safety import interpolate_poses
from graspfill.control.settings import ControllerConfig
from graspfill.control.state import Hand
from graspfill.errors import SafetyViolation, UnreachableError
from graspfill.frames import make_transform, pose_to_transform, transform_to_pose
from graspfill.interfaces import RGBDFrame


def build(world, robot=None, fail_closes=0, hooks=None, cell=CELL, prepare=None, **config):
    """The controller on the fake cell; `prepare(robot, gripper)` gives them abilities before it is built (the
    controller resolves a device's optional abilities once)."""
    robot = robot or FakeRobot()
    gripper = FakeGripper(world, robot, fail_closes=fail_closes)
    if prepare is not None:
        prepare(robot, gripper)
    camera = FakeCamera(world, robot)
    config.setdefault("trusted_in_hand_min_points", 200)  # the fake camera's image is coarse: ~800 points
    cfg = ControllerConfig(geometry=GEOMETRY, cartridge_sizes=((0.032, 0.12),), **config)
    controller = TaskController(
        robot, gripper, camera, FakeGraspDetector(world), FakeHoleDetector(world), face_localiser,
        T_TOOL_CAMERA, cell, cfg, hooks,
    )  # fmt: skip
    return controller, robot, gripper


def test_fakes_satisfy_the_protocols() -> None:
    world = make_world(1)
    robot = FakeRobot()
    assert_robot_behaves(robot)
    assert_gripper_behaves(FakeGripper(world, robot))
    assert_camera_behaves(FakeCamera(world, robot))


def test_run_charges_every_hole_and_calls_the_hooks() -> None:
    world = make_world(2)
    events: list[tuple[str, CycleEvent]] = []

    def after_lift(e: CycleEvent) -> dict:
        events.append(("lift", e))
        return {"grasp_offset_mm": 0.5}

    def after_push(e: CycleEvent) -> dict:
        events.append(("push", e))
        return {"fill_ok": True}

    controller, robot, _ = build(world, hooks=Hooks(after_lift=after_lift, after_push=after_push))
    report = controller.run()
    assert [c.state for c in world.cartridges] == ["inserted", "inserted"]
    assert sorted(report.filled_holes) == [0, 1]
    assert report.stopped is None and not report.protective_stop
    assert [name for name, _ in events] == ["lift", "push", "lift", "push"]
    for outcome in report.outcomes:
        assert outcome.grasp_ok and outcome.fill_done and outcome.reason is None
        assert outcome.width_reached == pytest.approx(0.032)
        assert outcome.scores == {"grasp_offset_mm": 0.5, "fill_ok": True}
        assert outcome.cycle_robot_s > 1.0 and outcome.compute_s > 0.0
        assert outcome.in_hand is not None and outcome.in_hand["measured"]
    # The two grasps the detector gives on the first cartridge were not both used: one cartridge per hole.
    assert len({o.hole_index for o in report.outcomes}) == 2
    # The run ends at home, where it started.
    np.testing.assert_allclose(robot.moves[-1][1], FakeRobot().pose, atol=1e-9)


def test_in_hand_measurement_re_aims_a_tilted_cartridge() -> None:
    # Gripped 1.5 deg off and 2 mm low: without the wrist-camera measurement the tip misses the hole axis.
    errors = {}
    for measure in (True, False):
        world = make_world(1, grip_tilt_deg=1.5)
        controller, _, _ = build(world, measure_in_hand=measure)
        report = controller.run()
        assert report.outcomes[0].fill_done
        errors[measure] = world.cartridges[0].tip_error
    assert errors[True] < 0.5e-3, errors
    assert errors[False] > 2e-3, errors


def test_a_failing_grasp_is_retried_then_skipped_with_a_reason() -> None:
    world = make_world(1)
    controller, _, gripper = build(world, fail_closes=100, max_grasp_attempts=3)
    report = controller.run()
    assert len(report.outcomes) == 2  # two cycles in a row failed: the run stops
    first = report.outcomes[0]
    assert not first.grasp_ok and not first.fill_done
    assert first.grasp_retries == 2
    assert first.reason.startswith("grasp failed 3 times")
    assert "nothing was grasped" in first.reason
    assert "cycles in a row charged nothing" in report.stopped
    assert gripper.actions.count("close") == 6
    assert world.cartridges[0].state == "platform"


def test_a_grasp_that_fails_once_succeeds_on_the_retry() -> None:
    world = make_world(1)
    controller, _, _ = build(world, fail_closes=1)
    report = controller.run()
    assert report.outcomes[0].grasp_ok and report.outcomes[0].fill_done
    assert report.outcomes[0].grasp_retries == 1
    assert world.cartridges[0].state == "inserted"


def test_a_cartridge_that_falls_out_of_the_hole_is_a_recorded_failure_not_a_push_against_nothing() -> None:
    world = make_world(1)
    world.falls_out = True
    controller, _, gripper = build(world, max_cycles=1)
    report = controller.run()
    first = report.outcomes[0]
    assert first.grasp_ok and not first.fill_done
    assert first.reason == "fill failed: nothing between the fingers at the hole mouth after the release"
    # On the cartridge, on (nothing at) its rear end, then on nothing a pad's length further in each time up to
    # where the slide would end: no push.
    assert len(gripper.closes_at_face) >= 2 and np.all(np.diff(gripper.closes_at_face) < 0)
    assert gripper.actions.count("close") == 1 + len(gripper.closes_at_face)
    assert world.cartridges[0].state == "fallen"
    assert first.recoveries == []


def test_a_rear_end_deeper_than_believed_is_taken_further_in_and_pushed() -> None:
    world = make_world(1)
    world.rear_found_within = 0.0
    probe, _, probe_gripper = build(world, max_cycles=1)
    assert (
        probe.run().outcomes[0].reason == "fill failed: nothing between the fingers at the hole mouth after the release"
    )
    # The take at the believed rear end, then further in each time.
    believed, *further_in = probe_gripper.closes_at_face
    assert further_in and further_in[0] < believed - 0.005
    world = make_world(1)
    world.rear_found_within = believed - 0.005  # the rear end lies 5 mm deeper than that
    controller, _, gripper = build(world, max_cycles=1)
    first = controller.run().outcomes[0]
    assert first.fill_done and first.reason is None, first.reason
    assert first.recoveries == ["rear end taken further in"]
    # The take at the believed rear end, the take further in (then the close for the push).
    assert gripper.closes_at_face[0] == pytest.approx(believed) and gripper.closes_at_face[1] < believed - 0.005


def test_a_cartridge_dropped_on_the_way_is_found_at_the_standoff_and_nothing_goes_into_the_hole() -> None:
    world = make_world(1)
    world.drops_in_transfer = True
    controller, robot, gripper = build(world, max_cycles=1)
    report = controller.run()
    first = report.outcomes[0]
    assert first.grasp_ok and not first.fill_done
    assert first.reason.startswith("fill failed: the cartridge left the hand on the way to the hole")
    # The hand went to the standoff and no nearer the face: no insertion, release or push of nothing.
    nearest = max((T @ GEOMETRY.T_tool_tcp)[0, 3] for _, T, *_ in robot.moves)
    assert FACE_X - 0.3 < nearest < FACE_X - 0.1
    assert gripper.actions.count("close") == 1 and gripper.actions.count("open") == 1  # the pick's open only


def test_a_protective_stop_ends_the_run_cleanly() -> None:
    world = make_world(2)
    robot = FakeRobot(stop_after_moves=6)
    controller, robot, _ = build(world, robot=robot)
    report = controller.run()  # must not raise
    assert report.protective_stop
    assert report.stopped.startswith("protective stop during step")
    assert len(robot.moves) == 6  # nothing moved after the stop, not even the way home


def _follow(controller, steps, start, q):
    return controller.rig.feasibility.follow(steps, start, q, None, controller.initial_state().scene)


def _frames_from_p1_and_p2(world, controller):
    """Frames captured at P1 and P2 by another robot instance: the one under test never moves."""
    scout = FakeRobot()
    camera = FakeCamera(world, scout)
    scout.move_linear(controller.P1, 0.1, 1.0)
    face = camera.capture()
    scout.move_linear(controller.P2, 0.1, 1.0)
    return face, camera.capture()


def test_dry_run_moves_nothing_and_lists_the_cycle() -> None:
    world = make_world(2)
    controller, robot, gripper = build(world)
    plan = controller.dry_run(*_frames_from_p1_and_p2(world, controller))
    assert robot.moves == [] and gripper.actions == []
    assert plan.ok, plan.violations
    assert len(plan.cycles) == 2
    assert [s.name for s in plan.view_steps] == ["face_view_P1", "platform_view_P2"]
    names = [s.name for s in plan.cycles[0].steps]
    assert names[0] == "above_pick"  # planned from P2, as the run plans it there
    for a, b in [("pick", "lift"), ("lift", "clearance_P3"), ("in_front_of_hole", "insert"), ("push", "retract")]:
        assert names.index(a) < names.index(b)
    text = plan.format()
    assert "insert" in text and "safety: all steps pass" in text
    assert plan.to_dict()["cycles"][0]["steps"][0]["name"] == "above_pick"


def test_dry_run_plans_with_the_run_s_planners_and_agrees_with_the_run() -> None:
    # The dry run's first cycle is the pick and the move to P3 that the run then carries out for that hole.
    world = make_world(1)
    controller, _, _ = build(world)
    plan = controller.dry_run(*_frames_from_p1_and_p2(world, controller))
    assert plan.ok, plan.violations
    planned = {s.name: s.target for s in plan.cycles[0].steps if s.action == "move"}
    ran, robot, _ = build(make_world(1))
    report = ran.run()
    assert report.outcomes[0].fill_done and report.outcomes[0].hole_index == plan.cycles[0].match.hole_index
    executed = [T for _, T, *_ in robot.moves]
    for name in ("above_pick", "pick", "lift", "clearance_P3"):
        assert any(np.allclose(T, planned[name], atol=1e-9) for T in executed), name


def test_dry_run_without_frames_checks_the_viewing_points() -> None:
    world = make_world(1)
    controller, robot, _ = build(world)
    plan = controller.dry_run()
    assert plan.ok and [s.name for s in plan.view_steps] == ["face_view_P1", "platform_view_P2"]
    assert plan.cycles == [] and robot.moves == []


def test_a_view_outside_the_workspace_is_refused_before_any_motion() -> None:
    world = make_world(1)
    small = CELL.model_copy(update={"workspace": Box(min=(-0.5, -0.5, -0.05), max=(0.2, 0.5, 0.75))})
    controller, robot, gripper = build(world, cell=small)
    report = controller.run()
    assert robot.moves == [] and gripper.actions == []
    assert "face_view_P1" in report.stopped and "workspace" in report.stopped


def test_a_pick_in_a_keep_out_zone_is_refused_and_recorded() -> None:
    world = make_world(1)
    # A keep-out box over the platform where the cartridge lies (but below the platform viewing point).
    keep_out = Box(min=(-0.2, -0.45, -0.05), max=(0.2, -0.15, 0.10))
    cell = CELL.model_copy(update={"keep_out": [keep_out]})
    controller, robot, gripper = build(world, cell=cell)
    report = controller.run()
    # The reach survey finds that no cartridge can be picked for the hole and refuses it up front, saying why...
    assert report.outcomes == [] and "refused all 1 detected holes" in report.stopped
    assert "the pick" in report.refused[0] and "cell.keep_out[0]" in report.refused[0]
    (seen,) = report.survey.cartridges
    assert not seen.pickable and "cell.keep_out[0]" in seen.reason
    assert gripper.actions == []
    # ...and without the survey the pick is refused at run time, before moving.
    controller, robot, gripper = build(world, cell=cell, reach_survey=False)
    report = controller.run()
    first = report.outcomes[0]
    assert first.reason.startswith("pick refused before moving")
    assert "keep-out zone 0" in first.reason
    assert gripper.actions == []
    # Nothing went down to the platform: every TCP stayed above the keep-out box.
    assert robot.moves and all((move[1] @ GEOMETRY.T_tool_tcp)[2, 3] > 0.10 for move in robot.moves)


class ArmWithKinematics(FakeRobot):
    """Refuses straight paths through the column over its base (as a UR does) and offers IK/FK, so transits
    have to become joint moves. Its "joints" are the pose vector, which is enough to check the path."""

    def __init__(self) -> None:
        super().__init__()
        self.joint_moves = 0

    def is_reachable(self, T_base_tool) -> bool:
        return super().is_reachable(T_base_tool) and float(np.hypot(*np.asarray(T_base_tool)[:2, 3])) > 0.05

    def move_linear(self, T_base_tool, speed, acceleration) -> None:
        if not all(self.is_reachable(T) for T in interpolate_poses(self.pose, np.asarray(T_base_tool), 50)):
            raise UnreachableError("the straight path crosses the base column")
        super().move_linear(T_base_tool, speed, acceleration)

    def joint_positions(self) -> np.ndarray:
        return transform_to_pose(self.pose)

    def forward_kinematics(self, q) -> np.ndarray:
        return pose_to_transform(q)

    def inverse_kinematics(self, T, q_seed=None):
        if not self.is_reachable(T):
            return None
        q = transform_to_pose(T)
        if q_seed is not None:  # of the rotation vector's two forms near a half turn, the one nearest the seed
            angle = float(np.linalg.norm(q[3:]))
            if angle > 1e-9:
                other = np.concatenate([q[:3], q[3:] * (angle - 2 * np.pi) / angle])
                if np.abs(other - q_seed).max() < np.abs(q - q_seed).max():
                    q = other
        return q

    def move_joints(self, q, speed, acceleration) -> None:
        self.joint_moves += 1
        FakeRobot.move_linear(self, self.forward_kinematics(q), 0.25, acceleration)


def test_a_transit_across_the_base_becomes_a_checked_joint_move() -> None:
    world = make_world(1)
    robot = ArmWithKinematics()
    # Home on the far side of the base from the face, so the straight way to P1 crosses the column.
    robot.pose = make_transform(np.diag([1.0, -1.0, -1.0]), (-0.15, 0.05, 0.35))
    controller, robot, _ = build(world, robot=robot)
    report = controller.run()
    assert robot.joint_moves >= 1
    assert report.outcomes and report.outcomes[0].fill_done, report.outcomes[0].reason if report.outcomes else report


class KinematicRobot(FakeRobot):
    """A fake with 'kinematics': joint angles are the flange position (and a spare joint) except that the arm has
    to flip its spare joint by pi to get past x = 0.30, as a UR wrist does past a singularity."""

    def q_at(self, T: np.ndarray, flipped: bool) -> np.ndarray:
        p = np.asarray(T)[:3, 3]
        return np.array([p[0], p[1], p[2], np.pi if flipped else 0.0, 0.0, 0.0])

    def inverse_kinematics(self, T: np.ndarray, q_seed: np.ndarray | None = None) -> np.ndarray | None:
        return self.q_at(T, np.asarray(T)[0, 3] > 0.30) if self.is_reachable(T) else None

    def ik_branches(self, T: np.ndarray, q_seed: np.ndarray | None = None) -> list[np.ndarray]:
        q = self.inverse_kinematics(T)
        return [] if q is None else [q]

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        return make_transform(self.pose[:3, :3], q[:3])

    def joint_positions(self) -> np.ndarray:
        return self.q_at(self.pose, self.pose[0, 3] > 0.30)


def test_a_straight_move_the_arm_cannot_follow_becomes_a_joint_move_or_is_refused() -> None:

    from graspfill.control.types import Step

    robot = KinematicRobot()
    controller, _, _ = build(make_world(1), robot=robot)
    start = robot.tool_pose()
    near = start.copy()
    near[:3, 3] = (0.25, -0.15, 0.40)
    across = start.copy()
    across[:3, 3] = (0.35, -0.15, 0.40)
    step = Step(name="over", action="move", T_base_tool=near, speed=0.1, acceleration=0.5, transit=True)
    (kept,), _ = _follow(controller, [step], start, robot.joint_positions())
    assert kept.joint_target is None  # followed on one branch: stays a straight move
    steps, q_end = _follow(controller, [replace(step, T_base_tool=across)], start, robot.joint_positions())
    assert steps[0].joint_move and steps[0].joint_target is not None and q_end[3] == pytest.approx(np.pi)
    with pytest.raises(SafetyViolation, match="cannot follow the straight move"):
        _follow(controller, [replace(step, T_base_tool=across, transit=False)], start, robot.joint_positions())


def test_a_predicted_opening_becomes_a_cartridge_diameter_snapped_to_a_known_kind() -> None:
    from graspfill.control.settings import ControllerConfig

    cfg = ControllerConfig(cartridge_sizes=((0.007, 0.08), (0.009, 0.08)), grasp_opening_margin=0.012)
    assert cfg.diameter_for(0.0205) == 0.009  # 8.5 mm after the margin: the 9 mm kind
    assert cfg.diameter_for(0.0188) == 0.007
    assert abs(cfg.diameter_for(0.040) - 0.028) < 1e-9  # far from every kind: kept as estimated
    # The top's height above the platform is the diameter of a lying cylinder; it wins over the network's opening.
    assert cfg.diameter_for(0.0188, height=0.0093) == 0.009
    assert abs(cfg.diameter_for(0.0188, height=0.020) - 0.020) < 1e-9


def test_a_localised_hole_diameter_is_snapped_to_the_nearest_drilled_size() -> None:
    from graspfill.config import load_scenario
    from graspfill.control.settings import ControllerConfig

    cfg = ControllerConfig.for_scenario(load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "lab.yaml"))
    assert cfg.hole_diameters == (0.012, 0.014)
    assert cfg.hole_diameter_for(0.0109) == 0.012  # read 1.1 mm small (lab seed 114): a Ø9 mm cartridge fits again
    assert cfg.hole_diameter_for(0.0135) == 0.014
    assert cfg.hole_diameter_for(0.0185) == pytest.approx(0.0185)  # no drilled size near: kept as read
    assert cfg.hole_diameter_for(None) is None
    assert ControllerConfig().hole_diameter_for(0.0109) == pytest.approx(0.0109)  # no drilling plan given


def test_the_platform_is_surveyed_from_p2_over_its_four_quarters_and_from_p2_turned() -> None:
    controller, _, _ = build(make_world(1))
    views = controller.platform_views()
    assert len(views) == 7
    np.testing.assert_allclose(views[0], controller.P2)
    hx, hy = (v / 2.0 for v in CELL.platform_half)
    offsets = sorted(tuple(np.round(V[:2, 3] - controller.P2[:2, 3], 6)) for V in views[1:5])
    assert offsets == sorted([(-hx, -hy), (hx, -hy), (-hx, hy), (hx, hy)])
    for V in views[1:5]:
        np.testing.assert_allclose(V[:3, :3], controller.P2[:3, :3])  # same height and orientation
        assert V[2, 3] == pytest.approx(controller.P2[2, 3])
    # Last, P2's camera turned a quarter turn either way about its own axis: the same point, another roll.
    cam = controller.P2 @ T_TOOL_CAMERA
    for V, turn in zip(views[5:], (-90.0, 90.0), strict=True):
        turned = V @ T_TOOL_CAMERA
        np.testing.assert_allclose(turned[:3, 3], cam[:3, 3], atol=1e-9)
        np.testing.assert_allclose(turned[:3, 2], cam[:3, 2], atol=1e-9)
        angle = np.degrees(np.arctan2(cam[:3, 1] @ turned[:3, 0], cam[:3, 0] @ turned[:3, 0]))
        assert angle == pytest.approx(turn)


def test_a_closer_look_puts_the_camera_axis_over_the_cartridge() -> None:
    controller, _, _ = build(make_world(1))
    point = np.array([0.08, -0.37, 0.016])
    V = survey.view_over(controller.rig, point)
    T_cam = V @ T_TOOL_CAMERA
    ray = T_cam[:3, 2]
    hit = T_cam[:3, 3] + ray * (point[2] - T_cam[2, 3]) / ray[2]
    np.testing.assert_allclose(hit[:2], point[:2], atol=1e-9)
    np.testing.assert_allclose(V[:3, :3], controller.P2[:3, :3])  # level with P2, same orientation
    assert V[2, 3] == pytest.approx(controller.P2[2, 3])


def test_a_closer_look_the_arm_cannot_reach_moves_out_from_the_base() -> None:
    controller, robot, _ = build(make_world(1))
    point = np.array([0.0, -0.37, 0.016])
    along = np.array([1.0, 0.0, 0.0])
    wanted = survey.view_over(controller.rig, point, along)
    reach_y = wanted[1, 3] - 0.04  # only views at least 4 cm further out than that are reachable
    robot.is_reachable = lambda T: bool(np.asarray(T)[1, 3] <= reach_y)
    V = survey.view_over(controller.rig, point, along)
    assert V[1, 3] == pytest.approx(wanted[1, 3] - 0.06)  # the first step (3 cm) that reaches: out, square to it
    np.testing.assert_allclose(V[[0, 2], 3], wanted[[0, 2], 3])
    np.testing.assert_allclose(V[:3, :3], wanted[:3, :3])
    np.testing.assert_allclose(wanted[:3, :3], controller.P2[:3, :3])  # level with P2, same orientation


class PolarArm(FakeRobot):
    """A fake whose base joint turns the arm about the base axis: joints (azimuth, radius, z, rotation vector), so
    a joint move swings round the base while a straight move between the same ends crosses the column over it,
    which the arm cannot reach (as a UR)."""

    def is_reachable(self, T_base_tool) -> bool:
        return super().is_reachable(T_base_tool) and float(np.hypot(*np.asarray(T_base_tool)[:2, 3])) > 0.05

    def move_linear(self, T_base_tool, speed, acceleration) -> None:
        if not all(self.is_reachable(T) for T in interpolate_poses(self.pose, np.asarray(T_base_tool), 50)):
            raise UnreachableError("the straight path crosses the base column")
        super().move_linear(T_base_tool, speed, acceleration)

    def forward_kinematics(self, q) -> np.ndarray:
        phi, r, z = q[:3]
        return pose_to_transform([r * np.cos(phi), r * np.sin(phi), z, *q[3:]])

    def inverse_kinematics(self, T, q_seed=None):
        if not self.is_reachable(T):
            return None
        p = transform_to_pose(T)
        q = np.array([np.arctan2(p[1], p[0]), np.hypot(p[0], p[1]), p[2], *p[3:]])
        if q_seed is not None:  # the azimuth and rotation vector nearest the seed
            q[0] += 2 * np.pi * np.round((q_seed[0] - q[0]) / (2 * np.pi))
            angle = float(np.linalg.norm(q[3:]))
            if angle > 1e-9:
                other = q[3:] * (angle - 2 * np.pi) / angle
                if np.abs(other - q_seed[3:]).max() < np.abs(q[3:] - q_seed[3:]).max():
                    q[3:] = other
        return q

    def joint_positions(self) -> np.ndarray:
        return self.inverse_kinematics(self.pose, None)

    def move_joints(self, q, speed, acceleration) -> None:
        FakeRobot.move_linear(self, self.forward_kinematics(q), 0.25, acceleration)


def test_a_held_cartridge_goes_round_the_base_to_the_standoff_by_a_joint_path_not_a_detour() -> None:
    from graspfill.control.chain import BaseHole
    from graspfill.control.poses import nominal_in_hand

    robot = PolarArm()
    # Something over the base's left, halfway up: a joint move straight from P3 (high, behind the base) down to
    # the standoff passes through it, one that turns the base first, up there, and then comes down does not.
    in_the_way = Box(min=(-0.10, 0.13, 0.27), max=(0.10, 0.35, 0.38))
    controller, _, _ = build(make_world(1), robot=robot, cell=CELL.model_copy(update={"keep_out": [in_the_way]}))
    hole = BaseHole(point=np.array([0.42, 0.0, 0.20]), axis=np.array([1.0, 0.0, 0.0]), diameter=0.045)
    in_hand = nominal_in_hand(0.032, 0.12, GEOMETRY, shift=0.02)
    # Held behind the base from the face, the cartridge along the hole axis: the straight way to the standoff
    # (TCP 0.2 m in front of the hole) runs through the column over the base.
    T_tcp = make_transform(np.column_stack([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), (-0.25, 0.0, 0.45))
    robot.pose = T_tcp @ np.linalg.inv(GEOMETRY.T_tool_tcp)
    state = controller.initial_state().with_hand(Hand.holding(in_hand))
    T_lift = make_transform(np.diag([1.0, -1.0, -1.0]), (0.0, -0.30, 0.30))
    steps = plan_fill(controller.rig, state, hole, in_hand, T_lift)
    assert not any("_via" in s.name for s in steps)
    moves = [s for s in steps if s.action == "move"]
    assert [m.name for m in moves[:2]] == ["in_front_of_hole_base", "in_front_of_hole"]
    q0, q_turned, q_standoff = robot.joint_positions(), moves[0].joint_target, moves[1].joint_target
    np.testing.assert_allclose(q_turned[1:], q0[1:])  # the base alone turns first
    assert q_standoff[0] == pytest.approx(q_turned[0])
    # Planned from the standoff itself (a re-aim there, `joint_way_in=False`): never a joint swing "to" it.
    robot.pose = moves[1].target.copy()
    again = plan_fill(controller.rig, state, hole, in_hand, T_lift, joint_way_in=False)
    names = [s.name for s in again]
    assert "insert" in names and not any(s.joint_target is not None for s in again[: names.index("insert")])


def test_the_empty_hand_goes_back_to_the_platform_view_straight_not_through_p3(monkeypatch) -> None:
    world = make_world(2)
    controller, _, _ = build(world)
    ways: list[list[str]] = []
    go = StepRunner.go

    def recording_go(self, steps, *args, **kwargs):
        ways.append([s.name for s in steps])
        return go(self, steps, *args, **kwargs)

    monkeypatch.setattr(StepRunner, "go", recording_go)
    report = controller.run()
    assert sorted(report.filled_holes) == [0, 1]
    # After the first fill the hand is empty: the way back to P2 is the view alone (the arm checks it as any move).
    assert ways.count(["platform_view_P2"]) >= 2
    assert ["clearance_P3", "platform_view_P2"] not in ways


def test_move_time_estimates_follow_the_trapezoid_the_robot_runs() -> None:
    from graspfill.control.types import Step
    from graspfill.motion import trapezoid_duration as _trapezoid_seconds

    assert _trapezoid_seconds(1.0, 0.5, 1.0) == pytest.approx(2.5)  # reaches 0.5 m/s: 2 s cruising, 0.5 s ramps
    assert _trapezoid_seconds(0.1, 1.0, 1.0) == pytest.approx(2.0 * np.sqrt(0.1))  # too short: a triangle
    assert _trapezoid_seconds(0.0, 1.0, 1.0) == 0.0
    world = make_world(1)
    controller, robot, _ = build(world)
    start = robot.tool_pose()
    end = start.copy()
    end[0, 3] += 0.3
    steps = [Step(name="there", action="move", T_base_tool=end, speed=0.2, acceleration=1.0)]
    estimate = controller.rig.feasibility.estimated_seconds(steps, start, None, holding=False)
    assert estimate == pytest.approx(0.3 / 0.2 + 0.2 / 1.0)


def test_the_fingers_open_for_the_pick_on_the_way_down_where_the_gripper_can() -> None:
    world = make_world(1)
    log: list[str] = []

    def prepare(robot, gripper):
        move_linear = robot.move_linear

        def logged_move(T, speed, acceleration):
            log.append("move")
            move_linear(T, speed, acceleration)

        def start_open(width=None, speed=None):
            log.append("start_open")
            gripper.pending = width

        def wait():
            log.append("wait")
            width = gripper.pending
            gripper.pending = None
            return gripper.open(width)

        robot.move_linear = logged_move
        gripper.start_open, gripper.wait = start_open, wait

    controller, _robot, _gripper = build(world, prepare=prepare)
    report = controller.run()
    assert report.outcomes[0].fill_done
    # The openings before the pick and on the turn to the rear end are started, one move runs, then each is
    # waited for; the other openings block.
    starts = [i for i, entry in enumerate(log) if entry == "start_open"]
    assert len(starts) == 2
    for i in starts:
        assert log[i + 1] == "move" and log[i + 2] == "wait"


def test_straight_moves_along_one_line_run_as_one_path_where_the_robot_can() -> None:
    world = make_world(1)
    paths: list[int] = []

    def prepare(robot, gripper):
        def move_linear_path(targets, speeds, acceleration):
            assert len(targets) == len(speeds) >= 2
            line = targets[0][:3, 3] - robot.tool_pose()[:3, 3]
            line /= np.linalg.norm(line)
            for T, v in zip(targets, speeds, strict=True):  # each segment on the line of the first
                d = T[:3, 3] - robot.tool_pose()[:3, 3]
                assert float(d @ line) / float(np.linalg.norm(d)) > 1.0 - 1e-4
                robot.move_linear(T, v, acceleration)
            paths.append(len(targets))

        robot.move_linear_path = move_linear_path

    controller, _robot, _ = build(world, prepare=prepare)
    report = controller.run()
    assert report.outcomes[0].fill_done
    # The pick's approach and its slow last 3 cm, the insertion after the approach to the hole, taking the rear
    # end after lining up behind it, and the push's two speeds.
    assert len(paths) >= 4 and all(n == 2 for n in paths)


def test_the_empty_hand_keeps_the_base_within_half_a_turn_of_its_centre() -> None:
    # A base wound to 5.17 rad by the views sent each transfer from the platform the long way round (4.2 rad at
    # the held joint rate instead of 2.1): the empty hand's joint moves take the equivalent nearest the centre.
    controller, _, _ = build(make_world(1), base_centre=0.0)
    q = np.array([5.17, -2.0, 1.0, -1.0, -1.57, 0.0])
    unwound = controller.rig.feasibility.base_unwound(q)
    assert unwound[0] == pytest.approx(5.17 - 2 * np.pi)
    np.testing.assert_array_equal(unwound[1:], q[1:])
    assert controller.rig.feasibility.base_unwound(np.array([-1.11, 0, 0, 0, 0, 0]))[0] == pytest.approx(-1.11)
    off_centre, _, _ = build(make_world(1), base_centre=3.0)
    turned = off_centre.rig.feasibility.base_unwound(np.array([-1.11, 0, 0, 0, 0, 0]))
    assert turned[0] == pytest.approx(-1.11 + 2 * np.pi)


def test_a_grasp_across_a_cartridge_measures_too_short_for_any_kind() -> None:
    field = ((0.032, 0.20),)
    assert shorter_than_any_kind((0.008, 0.012), field)  # about a diameter end to end: across, not along
    assert not shorter_than_any_kind((0.146, 0.05), field)
    assert not shorter_than_any_kind((0.06, 0.05), field)  # 110 mm: a cartridge partly hidden still counts
    assert not shorter_than_any_kind(None, field) and not shorter_than_any_kind((0.008, 0.012), ())
    assert shorter_than_any_kind((0.01, 0.02), ((0.007, 0.08), (0.009, 0.08)))  # lab: 30 mm of an 80 mm kind


def test_a_hole_box_on_the_hand_s_own_fingers_is_not_a_hole() -> None:
    # The fake camera looks past the fingers (image column 79.5); opened to 32 mm, one fingertip projects to
    # about (79.5, 75) px. The lab detector took the fingers at the bottom of the face view for holes.
    frame = RGBDFrame(np.zeros((120, 160, 3), np.uint8), np.full((120, 160), 0.3, np.float32), INTRINSICS, np.eye(4))
    fingers = finger_pixels(frame, T_TOOL_CAMERA, GEOMETRY, 0.032)
    assert covers_any((72.0, 68.0, 88.0, 84.0), fingers)
    assert not covers_any((5.0, 5.0, 25.0, 25.0), fingers)


def test_one_end_seen_from_p2_is_picked_when_no_closer_look_finds_the_cartridge(monkeypatch) -> None:
    # Lab cells' last cartridges: P2 saw one end of it, the look straight over it and every other view found no
    # grasp at all; the pick goes ahead from P2's frame with the kind's length rather than giving up.
    from graspfill.control.state import PlatformView

    controller, _, _ = build(make_world(1))
    hole = BaseHole(point=np.array([0.42, 0.0, 0.20]), axis=np.array([1.0, 0.0, 0.0]), diameter=0.045)
    grasp = BaseGrasp(np.array([0.1, -0.3, 0.032]), 0.0, 0.032, 0.9, 0.3)
    p2_frame = object()
    seen: list[object] = []

    def look(rig, state, view):
        seen.append(view)
        frame, grasps = (p2_frame, (grasp,)) if len(seen) == 1 else (None, ())
        return replace(state, platform=PlatformView(frame, grasps)), list(grasps)

    def choose(rig, state, matches, start=None, transfer=False):
        assert state.platform.frame is p2_frame  # planned on what P2 saw
        extent = matches[0].grasp.extent
        pick = survey.Pick(matches[0], [], None) if extent is not None else None
        return state, survey._Choice(pick, None if pick else "no end", None)

    monkeypatch.setattr(survey, "look_at_platform", look)
    monkeypatch.setattr(survey, "view_over", lambda rig, point, along=None: controller.P2)
    monkeypatch.setattr(survey, "one_end_extent", lambda rig, g, frame: (0.02, 0.10) if frame is p2_frame else None)
    monkeypatch.setattr(survey, "choose_pick", choose)
    _, found = survey.find_pick(controller.rig, controller.initial_state(), [hole], set())
    assert isinstance(found, survey.Pick) and found.match.grasp.extent == (0.02, 0.10)
    assert len(seen) == 8  # P2, the look over it (which found nothing), the four quarters, P2 turned either way


def test_a_point_is_in_view_only_inside_the_frame_s_edges_and_in_front_of_the_camera() -> None:
    frame = RGBDFrame(np.zeros((120, 160, 3), np.uint8), np.full((120, 160), 0.3, np.float32), INTRINSICS, np.eye(4))
    T_base_camera = T_TOOL_CAMERA  # the flange at the base origin
    ahead = T_base_camera[:3, 3] + 0.3 * T_base_camera[:3, 2]
    assert in_view(frame, T_TOOL_CAMERA, ahead)
    assert not in_view(frame, T_TOOL_CAMERA, T_base_camera[:3, 3] - 0.3 * T_base_camera[:3, 2])  # behind
    aside = ahead + 1.0 * T_base_camera[:3, 0]  # far off to the side at 0.3 m
    assert not in_view(frame, T_TOOL_CAMERA, aside)


def test_home_is_reached_by_a_checked_joint_move_when_both_straight_ways_are_refused(monkeypatch) -> None:
    controller, robot, _ = build(make_world(1))
    q_home = np.array([0.1, -1.2, 1.1, -1.5, -1.6, 0.0])

    def refused(rig, state, name, T):
        raise SafetyViolation("step 'clearance_P3': not reachable")

    ran = []
    monkeypatch.setattr(views, "route_to", refused)
    monkeypatch.setattr(Feasibility, "problem_at", lambda self, step, q, held, scene, width=None: None)
    monkeypatch.setattr(Feasibility, "branches", lambda self, T, q: [])
    monkeypatch.setattr(StepRunner, "run", lambda self, steps, hand, scene, check_reached=(): ran.extend(steps))
    monkeypatch.setattr(RobotAbilities, "joints", lambda self: np.zeros(6))
    monkeypatch.setattr(Feasibility, "joint_move_ok", lambda self, step, q_a, q_b, held, scene, width=None: True)
    home = cycle.Home(robot.tool_pose(), q_home)
    report = cycle.finish(controller.rig, controller.initial_state(), RunReport(), 0.0, home)
    assert report.stopped is None
    (step,) = ran
    assert step.joint_move and np.allclose(step.joint_target, q_home)
    # No joint path clear either: recorded, without a stray separator when nothing else stopped the run.
    ran.clear()
    monkeypatch.setattr(Feasibility, "joint_move_ok", lambda self, step, q_a, q_b, held, scene, width=None: False)
    report = cycle.finish(controller.rig, controller.initial_state(), RunReport(), 0.0, home)
    assert not ran and report.stopped == "could not return home: step 'clearance_P3': not reachable"


def test_a_robot_that_takes_a_payload_is_told_the_cartridge_at_the_grasp_and_nothing_after_the_release() -> None:
    payloads: list[float] = []

    def prepare(robot, gripper):
        robot.set_payload_for = payloads.append

    controller, _, _ = build(make_world(1), prepare=prepare, cartridge_masses=((0.032, 0.2),), max_cycles=1)
    assert controller.run().outcomes[0].fill_done
    assert payloads == [0.2, 0.0]


def test_a_grasp_put_back_clears_the_payload_again() -> None:
    payloads: list[float] = []

    def prepare(robot, gripper):
        robot.set_payload_for = payloads.append

    world = make_world(1)
    world.turns_in_transfer_deg = 15.0  # turned in the grip: put back from the standoff
    controller, _, _ = build(world, prepare=prepare, cartridge_masses=((0.032, 0.2),), max_cycles=1,
                             sure_in_hand_points=100)  # fmt: skip
    controller.run()
    assert payloads == [0.2, 0.0]
