"""The safety check refuses bad waypoints and segments before anything moves."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graspfill.config import Box, CellSpec, MotionLimits
from graspfill.control.routing import route
from graspfill.control.safety import FacePlane, check_steps
from graspfill.control.types import GripperGeometry, InHand, Step
from graspfill.errors import SafetyViolation
from graspfill.frames import make_transform, rot_z

GEOMETRY = GripperGeometry(T_tool_tcp=make_transform(translation=(0.0, 0.0, 0.15)))
DOWN = np.diag([1.0, -1.0, -1.0])
START = make_transform(DOWN, (0.1, -0.2, 0.4))
ASIDE = make_transform(DOWN, (0.4, 0.1, 0.3))  # beside the platform, not over it


def move(name: str, xyz, speed: float = 0.1, R=DOWN, **kw) -> Step:
    return Step(name=name, action="move", T_base_tool=make_transform(R, xyz), speed=speed, acceleration=1.0, **kw)


class Reach:
    """is_reachable only; records any motion so a test can prove nothing moved."""

    def __init__(self, radius: float = 0.6) -> None:
        self.radius = radius
        self.moves = 0
        self.queries = 0

    def is_reachable(self, T) -> bool:
        self.queries += 1
        return bool(np.linalg.norm(np.asarray(T)[:3, 3]) < self.radius)

    def move_linear(self, *args) -> None:
        self.moves += 1


def test_a_good_sequence_passes() -> None:
    robot = Reach()
    steps = [move("a", (0.2, -0.2, 0.3)), Step("open", "open", width=0.05), move("b", (0.2, 0.1, 0.3))]
    assert check_steps(steps, START, CellSpec(), GEOMETRY, robot) is None  # no violation raised
    assert robot.queries > 0 and robot.moves == 0  # reach was asked along the moves; nothing moved
    # The same sequence on an arm of shorter reach is refused: the check above could have failed.
    robot.radius = 0.3
    with pytest.raises(SafetyViolation, match="is not reachable"):
        check_steps(steps, START, CellSpec(), GEOMETRY, robot)


def test_a_waypoint_outside_the_box_is_refused_naming_the_step() -> None:
    robot = Reach(radius=5.0)  # an arm that reaches it: the box refuses it (0.79 m out, the UR3's reach and hand)
    steps = [move("above_pick", (0.2, -0.2, 0.3)), move("far_away", (0.85, 0.0, 0.3))]
    with pytest.raises(SafetyViolation, match=r"step 'far_away': the (flange|TCP) .* leaves the workspace box"):
        check_steps(steps, START, CellSpec(), GEOMETRY, robot)
    assert robot.moves == 0


def test_the_tcp_below_the_floor_is_refused_though_the_flange_is_inside() -> None:
    # The default cell's floor is 0.45 m below its platform (z = -0.45), the box's 5 cm above it. Flange at
    # z = -0.26, beside the platform, the TCP 0.15 m below it at -0.41.
    below = r"step 'low': the TCP .* leaves the workspace box .*below its floor"
    with pytest.raises(SafetyViolation, match=below) as e:
        check_steps([move("low", (0.4, 0.1, -0.26))], ASIDE, CellSpec(), GEOMETRY)
    assert e.value.cause == "workspace"
    check_steps([move("low", (0.4, 0.1, -0.24))], ASIDE, CellSpec(), GEOMETRY)  # 1 cm above it: inside


def test_the_platform_table_is_a_keep_out_zone_below_its_top() -> None:
    # Over the platform (0, -0.3), the TCP 1 cm below its top; 1 cm above it passes.
    table = r"step 'pick': the TCP .* enters keep-out zone 0 \(the platform's table\)"
    with pytest.raises(SafetyViolation, match=table):
        check_steps([move("pick", (0.2, -0.2, 0.14))], START, CellSpec(), GEOMETRY)
    check_steps([move("pick", (0.2, -0.2, 0.16))], START, CellSpec(), GEOMETRY)


def test_a_segment_crossing_a_keep_out_box_is_refused_though_both_ends_are_clear() -> None:
    pillar = Box(min=(0.15, -0.05, 0.0), max=(0.25, 0.05, 0.7))
    cell = CellSpec(keep_out=[pillar])
    steps = [move("a", (0.2, -0.2, 0.4)), move("across", (0.2, 0.2, 0.4))]
    with pytest.raises(SafetyViolation, match=r"step 'across': the .* enters keep-out zone 0"):
        check_steps(steps, START, cell, GEOMETRY)


def test_the_tcp_may_enter_a_keep_out_only_on_a_step_marked_so() -> None:
    face = Box(min=(0.40, -0.3, 0.0), max=(0.6, 0.3, 0.5))
    cell = CellSpec(keep_out=[face])
    R = np.column_stack([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]])  # TCP z (approach) along +x
    start = make_transform(R, (0.15, 0.0, 0.2))
    push = move("push", (0.26, 0.0, 0.2), R=R)  # TCP at x = 0.41, 1 cm inside
    with pytest.raises(SafetyViolation, match="step 'push'"):
        check_steps([push], start, cell, GEOMETRY)
    check_steps([move("push", (0.26, 0.0, 0.2), R=R, enters_hole=True)], start, cell, GEOMETRY)
    # ... never the flange.
    deep = move("push", (0.45, 0.0, 0.2), R=R, enters_hole=True)
    with pytest.raises(SafetyViolation, match="the flange"):
        check_steps([deep], start, cell, GEOMETRY)


def test_speed_and_acceleration_caps() -> None:
    cell = CellSpec(limits=MotionLimits(max_tcp_speed=0.2, max_tcp_acceleration=1.0))
    with pytest.raises(SafetyViolation, match=r"step 'fast': speed 0.300 m/s .*max_tcp_speed"):
        check_steps([move("fast", (0.2, -0.2, 0.3), speed=0.3)], START, cell, GEOMETRY)
    hard = Step("hard", "move", make_transform(DOWN, (0.2, -0.2, 0.3)), speed=0.1, acceleration=2.0)
    with pytest.raises(SafetyViolation, match="max_tcp_acceleration"):
        check_steps([hard], START, cell, GEOMETRY)


def test_turning_faster_than_the_joint_cap_is_refused() -> None:
    cell = CellSpec(limits=MotionLimits(max_joint_speed=1.0))
    # 90 deg over 1 cm at 0.2 m/s: 31 rad/s.
    twist = move("twist", (0.11, -0.2, 0.4), speed=0.2, R=DOWN @ rot_z(np.pi / 2))
    with pytest.raises(SafetyViolation, match="step 'twist': the tool turns at"):
        check_steps([twist], START, cell, GEOMETRY)
    spin = move("spin", (0.1, -0.2, 0.4), R=DOWN @ rot_z(np.pi / 2))
    with pytest.raises(SafetyViolation, match="rotation speed is unbounded"):
        check_steps([spin], START, cell, GEOMETRY)


def test_unreachable_targets_and_midpoints_are_refused() -> None:
    robot = Reach(radius=0.5)
    with pytest.raises(
        SafetyViolation, match=r"step 'reach': the (target|point \d+% of the way) at .* is not reachable"
    ):
        check_steps([move("reach", (0.45, 0.0, 0.3))], START, CellSpec(), GEOMETRY, robot)
    # Both ends reachable, but the straight line between them passes through the unreachable column over the base.

    class Donut(Reach):
        def is_reachable(self, T) -> bool:
            return bool(np.linalg.norm(np.asarray(T)[:3, 3]) > 0.25)

    with pytest.raises(SafetyViolation, match=r"of the way .* is not reachable"):
        check_steps([move("through_base", (-0.1, 0.2, 0.2))], make_transform(DOWN, (0.1, -0.2, 0.2)), CellSpec(),
                    GEOMETRY, Donut())  # fmt: skip


def test_gripper_width_outside_the_stroke_is_refused() -> None:
    with pytest.raises(SafetyViolation, match="outside the gripper's stroke"):
        check_steps([Step("open_wide", "open", width=0.2)], START, CellSpec(), GEOMETRY)


class Column(Reach):
    """No solution within 0.15 m of the base axis (as a UR's flange), any height."""

    def is_reachable(self, T) -> bool:
        return bool(np.hypot(*np.asarray(T)[:2, 3]) > 0.15)


def test_route_takes_a_transit_round_the_base_but_never_a_work_move() -> None:
    start = make_transform(DOWN, (0.3, -0.05, 0.3))
    across = move("platform_view_P2", (-0.3, 0.05, 0.3), transit=True)
    steps = route([across], start, CellSpec(), GEOMETRY, Column())
    assert [s.name for s in steps] == ["platform_view_P2_via1", "platform_view_P2"]
    assert np.hypot(*steps[0].target[:2, 3]) >= 0.3  # out round the column
    check_steps(steps, start, CellSpec(), GEOMETRY, Column())
    with pytest.raises(SafetyViolation, match="not reachable"):
        route([move("insert", (-0.3, 0.05, 0.3))], start, CellSpec(), GEOMETRY, Column())


def test_the_hand_stays_in_front_of_the_face() -> None:
    face = FacePlane(point=np.array([0.4, 0.0, 0.2]), normal=np.array([1.0, 0.0, 0.0]))
    R = np.column_stack([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]])  # TCP z along +x, into the face
    start = make_transform(R, (0.1, 0.0, 0.2))
    # TCP at 0.39 + fingertips 10 mm further: at the face.
    with pytest.raises(SafetyViolation, match=r"fingertips .* within 5 mm of the face"):
        check_steps([move("approach", (0.24, 0.0, 0.2), R=R)], start, CellSpec(), GEOMETRY, face=face)
    check_steps([move("push", (0.24, 0.0, 0.2), R=R, enters_hole=True)], start, CellSpec(), GEOMETRY, face=face)
    assert face.depth(np.array([0.45, 0.0, 0.0])) == pytest.approx(0.05)
    plane = FacePlane.from_holes([np.array([0.4, -0.1, 0.2]), np.array([0.4, 0.1, 0.2])], [np.array([2.0, 0, 0])] * 2)
    np.testing.assert_allclose(plane.normal, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(plane.point, [0.4, 0.0, 0.2])


def test_a_held_end_already_near_the_face_may_move_away_but_not_nearer() -> None:
    # A reading at the standoff found the cartridge further out than believed: its front end starts 2 mm from
    # the face, inside the margin. Backing away must pass (else the arm is stuck there); going nearer must not.
    face = FacePlane(point=np.array([0.4, 0.0, 0.2]), normal=np.array([1.0, 0.0, 0.0]))
    R_tool_cartridge = np.column_stack([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # axis along +x
    held = InHand(make_transform(R_tool_cartridge), front_length=0.198, rear_length=0.002, diameter=0.032)
    start = make_transform(np.eye(3), (0.2, 0.0, 0.2))
    check_steps([move("back_away", (0.15, 0.0, 0.2), R=np.eye(3))], start, CellSpec(), GEOMETRY, face=face, held=held)
    with pytest.raises(SafetyViolation, match=r"held cartridge's front end .* within 5 mm of the face"):
        check_steps([move("nearer", (0.205, 0.0, 0.2), R=np.eye(3))], start, CellSpec(), GEOMETRY, face=face, held=held)


def _routes(steps: list[Step], start, robot: Reach, face: FacePlane | None = None) -> list:
    """Both entry points, check_steps and route, each of which must refuse before anything moves."""
    return [
        lambda: check_steps(steps, start, CellSpec(), GEOMETRY, robot, face=face),
        lambda: route(steps, start, CellSpec(), GEOMETRY, robot, face=face),
    ]


@pytest.mark.parametrize("where", ["start", "target"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_pose_is_refused_before_anything_moves(where: str, bad: float) -> None:
    robot = Reach()
    broken = START.copy()
    broken[0, 3 if where == "start" else 0] = bad  # a position, or a rotation entry
    start = broken if where == "start" else START
    steps = [move("a", (0.2, -0.2, 0.3))]
    if where == "target":
        steps = [replace(steps[0], T_base_tool=broken)]
    for check in _routes(steps, start, robot):
        with pytest.raises(SafetyViolation, match="not a finite 4x4 pose"):
            check()
    assert robot.moves == 0 and robot.queries == 0  # refused before even the reach queries


@pytest.mark.parametrize(
    "R",
    [
        DOWN * 1.01,  # scaled
        DOWN @ np.array([[1.0, 0.05, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # sheared
        np.diag([1.0, 1.0, -1.0]),  # a reflection: orthonormal, det -1
    ],
    ids=["scaled", "sheared", "reflected"],
)
def test_a_rotation_that_is_not_rigid_is_refused_before_anything_moves(R: np.ndarray) -> None:
    robot = Reach()
    target = START.copy()
    target[:3, :3] = R
    for steps, start in (
        ([move("a", (0.2, -0.2, 0.3))], target),
        ([replace(move("a", (0.2, -0.2, 0.3)), T_base_tool=target)], START),
    ):
        for check in _routes(steps, start, robot):
            with pytest.raises(SafetyViolation, match="not a rigid pose"):
                check()
    assert robot.moves == 0 and robot.queries == 0
    # Float round-off on a real rotation passes.
    wobble = START.copy()
    wobble[:3, :3] = DOWN @ rot_z(1e-3)[:3, :3] + 1e-9
    check_steps([move("a", (0.2, -0.2, 0.3))], wobble, CellSpec(), GEOMETRY, robot)


@pytest.mark.parametrize(
    ("point", "normal", "words"),
    [
        ((0.4, 0.0, 0.2), (np.nan, 0.0, 0.0), "not a finite"),
        ((np.nan, 0.0, 0.2), (1.0, 0.0, 0.0), "not a finite"),
        ((0.4, np.inf, 0.2), (1.0, 0.0, 0.0), "not a finite"),
        ((0.4, 0.0, 0.2), (2.0, 0.0, 0.0), "length 2"),
        ((0.4, 0.0, 0.2), (0.0, 0.0, 0.0), "length 0"),
    ],
)
def test_a_face_plane_that_is_not_finite_and_unit_is_refused(point, normal, words: str) -> None:
    robot = Reach()
    face = FacePlane(point=np.array(point, dtype=float), normal=np.array(normal, dtype=float))
    for check in _routes([move("a", (0.2, -0.2, 0.3))], START, robot, face):
        with pytest.raises(SafetyViolation, match=words):
            check()
    assert robot.moves == 0 and robot.queries == 0


def test_the_all_at_once_check_passes_exactly_what_the_pose_by_pose_check_passes(monkeypatch) -> None:
    from graspfill.control import safety

    rng = np.random.default_rng(3)
    cell = CellSpec(keep_out=[Box(min=(0.1, 0.1, 0.0), max=(0.2, 0.2, 0.3))])
    face = FacePlane(np.array([0.42, 0.0, 0.2]), np.array([1.0, 0.0, 0.0]), half_width=0.3)
    held = InHand(T_tool_cartridge=make_transform(translation=(0.0, 0.0, 0.15)), front_length=0.1,
                  rear_length=0.1, diameter=0.032)  # fmt: skip
    verdicts = {True: [], False: []}
    cases = []
    for _ in range(300):
        start = rng.uniform([-0.4, -0.4, -0.45], [0.5, 0.4, 0.6])
        end = start + rng.normal(0.0, 0.15, 3)
        R = rot_z(rng.uniform(-np.pi, np.pi)) @ DOWN
        poses = safety.interpolate_poses(make_transform(R, start), make_transform(R, end), 20)
        step = move("m", end, R=R, enters_hole=bool(rng.integers(2)), held_may_touch=bool(rng.integers(2)))
        cases.append((step, poses, held if rng.integers(2) else None))
    for fast in (True, False):
        if not fast:
            monkeypatch.setattr(safety, "_all_clear", lambda *a, **k: False)
        for step, poses, hand in cases:
            try:
                safety.check_poses(step, poses, cell, GEOMETRY, face, hand, 0.12)
                verdicts[fast].append(True)
            except SafetyViolation:
                verdicts[fast].append(False)
    assert verdicts[True] == verdicts[False] and 30 < sum(verdicts[True]) < 270


def test_of_several_refusals_the_cell_s_geometry_is_told_before_a_path_s_snag() -> None:
    from graspfill.errors import Cause, more_telling

    speed = SafetyViolation("a turn too fast", cause=Cause.SPEED)
    reach = SafetyViolation("out of reach", cause=Cause.REACH)
    untold = SafetyViolation("something")
    assert more_telling(None, speed) is speed and more_telling(speed, reach) is reach
    assert more_telling(reach, speed) is reach and more_telling(untold, speed) is speed
    assert more_telling(speed, SafetyViolation("a second turn", cause=Cause.SPEED)) is speed  # the first on a tie
