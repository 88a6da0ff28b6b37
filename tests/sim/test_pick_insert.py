"""Physics acceptance of the simulated cell: a scripted pick-and-insert from ground-truth poses.

This checks the cell's physics (grip, transfer, insertion, push to depth), not perception: the script reads the
true cartridge and hole poses, which the real controller never may. The geometric pieces below (grasp pose of a
lying cylinder, the flange pose that puts a held cartridge on a hole axis, the push pose) are what a controller
needs too, with measured poses in place of the true ones; they are written to be read and reused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from graspfill.config import load_scenario
from graspfill.frames import Matrix4, invert, make_transform

ROOT = Path(__file__).resolve().parents[2]
FAST = 0.25  # m/s, transfers
SLOW = 0.05  # m/s, the last centimetres of a pick, an insertion or a push
ACCEL = 1.2  # m/s^2


def grasp_tcp_pose(
    T_world_cartridge: Matrix4,
    *,
    along_axis: float,
    pad_half_length: float,
    support_z: float,
    tool_x_hint: np.ndarray,
) -> Matrix4:
    """Where the tcp goes to grasp a cylinder lying on a surface at height `support_z`, from above.

    Tool z points down, tool x along the cartridge axis (the sign nearer `tool_x_hint`, so the wrist turns
    least), tool y (the finger travel) across it. The tcp sits `along_axis` metres from the centre along tool x,
    at the axis height, raised only as far as needed to keep the pads 1.5 mm off the support (small cartridges).
    """
    axis = T_world_cartridge[:3, 2]
    x = np.array([axis[0], axis[1], 0.0])
    x /= np.linalg.norm(x)
    if x @ tool_x_hint < 0:
        x = -x
    z = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    p = T_world_cartridge[:3, 3] + along_axis * x
    p[2] = max(p[2], support_z + pad_half_length + 0.001 + 0.0015)
    return make_transform(np.column_stack([x, y, z]), p)


def flange_for_tcp(T_world_tcp: Matrix4, T_tool_tcp: Matrix4) -> Matrix4:
    """T_world_tool that puts the tcp at T_world_tcp."""
    return T_world_tcp @ invert(T_tool_tcp)


def flange_for_cartridge_on_axis(
    T_tool_cartridge: Matrix4, T_world_hole: Matrix4, *, front_offset: float, length: float, roll: float
) -> Matrix4:
    """The flange pose that puts a held cartridge on the hole axis with its front end `front_offset` metres
    short of the rim (negative: inside the hole), rolled by `roll` radians about the hole axis.

    `T_tool_cartridge` is the cartridge in the hand (the controller measures it with the wrist camera after the
    lift). Its front end is the one on the tool +x side. Roll 0 points the tool z-axis as nearly straight down
    as the axis allows; the roll is free otherwise and is what makes a pose reachable (see `roll_and_branch`).
    """
    axis = T_world_hole[:3, 2]
    R_tc = T_tool_cartridge[:3, :3]
    sign = 1.0 if R_tc[0, 2] >= 0 else -1.0  # does cartridge z point to its front end (tool +x)?
    centre = T_world_hole[:3, 3] - axis * (front_offset + length / 2.0)
    z_c = sign * axis
    # Roll 0: the frame whose tool z is nearest world down, found on a fine grid of rolls about the axis.
    helper = np.array([0.0, 0.0, 1.0]) if abs(z_c[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x_c = np.cross(helper, z_c)
    x_c /= np.linalg.norm(x_c)
    R_align = np.column_stack([x_c, np.cross(z_c, x_c), z_c])

    def rolled(phi: float) -> np.ndarray:
        c, s = np.cos(phi), np.sin(phi)
        return R_align @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    phis = np.linspace(-np.pi, np.pi, 721)
    down = [-(rolled(p) @ R_tc.T)[2, 2] for p in phis]
    R_wc = rolled(float(phis[int(np.argmax(down))]) + roll)
    return make_transform(R_wc, centre) @ invert(T_tool_cartridge)


def branch_through(
    robot: object,
    poses: list[Matrix4],
    *,
    widths: list[float | None] | None = None,
    held: tuple[str, Matrix4] | None = None,
    max_step: float = 0.5,
    max_branches: int = 8,
    from_here: bool = True,
) -> list[np.ndarray] | None:
    """The joint moves to an arm configuration at `poses[0]` from which IK follows every later pose on one
    branch (no joint jumping more than `max_step` rad between neighbours, which would mean a singularity in
    between), clear of the static world at each pose (fingers at `widths[i]`, a `held` cartridge in the hand).

    With `from_here`, the present arm must get there by joint moves that are clear too: straight, or turning the
    base first with the arm's shape frozen (the paper's clearance waypoint). Returns the joint targets to move
    through (the last one at `poses[0]`), None if no branch works; the arm's own configuration class first."""
    widths = widths or [None] * len(poses)
    q_now = robot.joint_positions()  # type: ignore[attr-defined]

    def clear(q: np.ndarray, i: int) -> bool:
        return robot.collision_free(q, gripper_width=widths[i], held=held)  # type: ignore[attr-defined]

    for q0 in robot.ik_branches(poses[0])[:max_branches]:  # type: ignore[attr-defined]
        if not clear(q0, 0):
            continue
        moves = [q0]
        if from_here and not robot.joint_path_clear(q_now, q0, held=held):  # type: ignore[attr-defined]
            q_turn = q_now.copy()
            q_turn[0] = q0[0]
            if not (robot.joint_path_clear(q_now, q_turn, held=held)  # type: ignore[attr-defined]
                    and robot.joint_path_clear(q_turn, q0, held=held)):  # type: ignore[attr-defined]  # fmt: skip
                continue
            moves = [q_turn, q0]
        q, ok = q0, True
        for i, T in enumerate(poses[1:], start=1):
            q_next = robot.inverse_kinematics(T, q)  # type: ignore[attr-defined]
            ok = q_next is not None and np.abs(q_next - q).max() <= max_step and clear(q_next, i)
            if not ok:
                break
            q = q_next
        if ok:
            return moves
    return None


def roll_and_branch(
    robot: object, poses_for_roll: object, *, step_deg: float = 10.0, **kw: object
) -> tuple[float, list[np.ndarray]]:
    """The smallest roll about the hole axis (alternating +/-) and the joint moves to an arm configuration from
    which the poses `poses_for_roll(roll)` can be followed in a straight line (see `branch_through`, given `kw`).

    The roll is free for an insertion or a push; near the edge of a UR3's reach, or where the push direction
    lines up with the shoulder axis (a wrist singularity), it is what makes the motion possible."""
    for k in range(int(180 / step_deg) + 1):
        for sgn in (1.0, -1.0) if k else (1.0,):
            roll = np.deg2rad(sgn * k * step_deg)
            moves = branch_through(robot, poses_for_roll(roll), **kw)  # type: ignore[operator, arg-type]
            if moves is not None:
                return float(roll), moves
    raise AssertionError("no roll about the hole axis makes these poses reachable")


def push_flange_pose(T_world_hole: Matrix4, *, tip_depth: float, tip_z: float, roll_hint: np.ndarray) -> Matrix4:
    """Flange pose for pushing with the closed fingertips along the hole axis: tool z = hole axis, the tip centre
    on the axis `tip_depth` metres into the hole (negative: in front of it); tool y as near `roll_hint` as the
    axis allows."""
    z = T_world_hole[:3, 2]
    y = roll_hint - (roll_hint @ z) * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    tip = T_world_hole[:3, 3] + tip_depth * z
    return make_transform(np.column_stack([x, y, z]), tip - tip_z * z)


def along(T: Matrix4, direction: np.ndarray, distance: float) -> Matrix4:
    out = T.copy()
    out[:3, 3] = out[:3, 3] + distance * np.asarray(direction)
    return out


@dataclass
class PickInsertResult:
    grip_slip_mm: float
    final_depth_error_mm: float
    radial_offset_mm: float
    hole_radius_mm: float
    cycle_s: float
    protective_stop: str | None
    grasp: object = None
    """graspfill.sim.judge.GraspJudgement after the lift."""
    fill: object = None
    """graspfill.sim.judge.FillJudgement after the retract."""
    log: list[str] = field(default_factory=list)


@dataclass
class CycleGeometry:
    """The poses of one pick-and-insert, as functions of the roll about the hole axis (free for both the insertion
    and the push), built from the cartridge's pose in the hand and the hole."""

    robot: object
    T_world_hole: Matrix4
    length: float
    diameter: float
    rear_margin: float
    half_extent_x: float
    pad_half_length: float
    tip_z: float
    target_depth: float
    standoff: float = 0.2
    """The tcp this far in front of the rim before inserting (the paper's waypoint)."""

    @property
    def axis(self) -> np.ndarray:
        return self.T_world_hole[:3, 2]

    @property
    def rear_end_after_insert(self) -> float:
        """Depth of the rear face once the hand's front is 3 mm short of the face (negative: outside)."""
        return -(self.half_extent_x + 0.003) - self.rear_margin

    def insertion(self, roll: float, T_hand: Matrix4) -> list[Matrix4]:
        """Flange poses from `standoff` in front to the hand 3 mm short of the face, cartridge on the axis."""
        front_ahead = T_hand[0, 3] + abs(T_hand[0, 2]) * self.length / 2  # cartridge front, ahead of the tcp
        T0 = flange_for_cartridge_on_axis(
            T_hand, self.T_world_hole, front_offset=self.standoff - front_ahead, length=self.length, roll=roll
        )
        travel = self.standoff - self.half_extent_x - 0.003
        return [along(T0, self.axis, travel * f) for f in (0.0, 0.25, 0.5, 0.75, 1.0)]

    def push(self, roll: float) -> list[Matrix4]:
        """Tool along the axis: behind the rear face, taking its rear end, fingertips at the face, pushed home."""
        up = np.array([0.0, 0.0, 1.0])
        hint = np.cos(roll) * up + np.sin(roll) * np.cross(self.axis, up)  # tool y (finger travel) near vertical
        rear = self.rear_end_after_insert
        depths = (rear - 0.02, rear + 2 * self.pad_half_length, -0.003, self.target_depth)
        return [push_flange_pose(self.T_world_hole, tip_depth=d, tip_z=self.tip_z, roll_hint=hint) for d in depths]

    def push_widths(self, max_width: float) -> list[float | None]:
        return [max_width, max_width, self.diameter, 0.0]


def cycle_geometry(robot: object, cell: object, cartridge: int, hole: int) -> CycleGeometry:
    truth, geo = cell.truth, cell.arm.gripper  # type: ignore[attr-defined]
    ct, ht = truth.cartridges[cartridge], truth.holes[hole]
    return CycleGeometry(
        robot=robot,
        T_world_hole=ht.T_world_hole,
        length=ct.length,
        diameter=ct.diameter,
        rear_margin=geo.finger_width / 2 + 0.004,
        half_extent_x=geo.half_extent_x,
        pad_half_length=geo.pad_half_length,
        tip_z=geo.tip_z,
        target_depth=ht.target_charge_depth,
    )


def grasp_pose(robot: object, cell: object, cartridge: int, rear_margin: float) -> Matrix4:
    """The flange pose grasping the cartridge from above, `rear_margin` from its rear (tool -x) end."""
    ct = cell.truth.cartridges[cartridge]  # type: ignore[attr-defined]
    arm = cell.arm  # type: ignore[attr-defined]
    T_cart = cell.truth.T_world_cartridge(ct.body)  # type: ignore[attr-defined]
    support_z = float(cell.scenario.cell.platform_center[2])  # type: ignore[attr-defined]
    T_tcp = grasp_tcp_pose(T_cart, along_axis=0.0, pad_half_length=arm.gripper.pad_half_length,
                           support_z=support_z, tool_x_hint=robot.tool_pose()[:3, 0])  # type: ignore[attr-defined]  # fmt: skip
    T_tcp = along(T_tcp, -T_tcp[:3, 0], ct.length / 2 - rear_margin)
    return flange_for_tcp(T_tcp, arm.T_tool_tcp)


def plannable(robot: object, cell: object, cartridge: int, hole: int) -> bool:
    """Whether this cartridge can go into this hole: the insertion (with the nominal in-hand pose) and the push
    both have a roll and a branch that the arm follows clear of the world. Checked before anything moves."""
    g = cycle_geometry(robot, cell, cartridge, hole)
    ct = cell.truth.cartridges[cartridge]  # type: ignore[attr-defined]
    T_grasp = grasp_pose(robot, cell, cartridge, g.rear_margin)
    T_hand = invert(T_grasp) @ cell.truth.T_world_cartridge(ct.body)  # type: ignore[attr-defined]
    try:
        roll_and_branch(robot, lambda r: g.insertion(r, T_hand), held=(ct.body, T_hand), from_here=False)
        widths = g.push_widths(cell.arm.max_width)  # type: ignore[attr-defined]
        roll_and_branch(robot, g.push, widths=widths, from_here=False)
    except AssertionError:
        return False
    return robot.inverse_kinematics(along(T_grasp, [0, 0, 1], 0.2)) is not None  # type: ignore[attr-defined]


def scripted_pick_insert(cell: object, cartridge: int, hole: int, log: list[str] | None = None) -> PickInsertResult:
    """Open, approach, descend, close, lift, transfer to 0.2 m in front of the hole on its axis, insert, release,
    back off, take the cartridge's rear end along the axis, slide it in, release, close, push the rear face to
    depth, retract. Ground truth stands in only where a controller would measure (cartridge, hole, hand)."""
    from graspfill.sim.judge import judge_fill, judge_grasp
    from graspfill.sim.robot import make_sim_robot

    truth, arm = cell.truth, cell.arm  # type: ignore[attr-defined]
    robot, gripper = make_sim_robot(cell.model, cell.data, arm)  # type: ignore[attr-defined]
    robot.set_joint_positions(arm.home_q)
    ct = truth.cartridges[cartridge]
    ht = truth.holes[hole]
    g = cycle_geometry(robot, cell, cartridge, hole)
    axis = g.axis
    log = [] if log is None else log
    t_start = robot.elapsed()
    force = float(np.clip(ct.mass * 500.0, 20.0, 100.0))  # N: 100 N for 200 g, gentle on small cartridges

    def hand_pose() -> Matrix4:
        return invert(robot.tool_pose()) @ truth.T_world_cartridge(ct.body)

    def note(stage: str) -> None:
        depth = truth.charge_depth(ct.body, ht.name)
        stop = f" STOP {robot.protective_stop_reason}" if robot.is_protective_stopped() else ""
        log.append(f"{robot.elapsed():6.2f} s {stage:<22} rear face at depth {depth * 1000:7.1f} mm{stop}")

    # Pick from above, near the rear end, so that much of the cartridge enters the hole before the hand meets
    # the face.
    T_grasp = grasp_pose(robot, cell, cartridge, g.rear_margin)
    T_above = along(T_grasp, [0, 0, 1], 0.2)
    q_above = robot.inverse_kinematics(T_above)
    assert q_above is not None, "pick approach unreachable"
    gripper.open(min(gripper.max_width, ct.diameter + 0.02))
    robot.move_joints(q_above, 2.0, 4.0)
    note("above pick")
    robot.move_linear(T_grasp, SLOW, ACCEL)
    width = gripper.close(force=force)
    note(f"closed at {width * 1000:.1f} mm")
    robot.move_linear(T_above, 0.1, ACCEL)
    note("lifted")
    grasp = judge_grasp(cell)
    log.append(
        f"grasp: {grasp.reason}, offset {grasp.offset_mm:.2f} mm, object detected {gripper.state().object_detected}"
    )
    T_hand_lift = hand_pose()

    # Transfer: the tcp 0.2 m in front of the hole with the cartridge on the hole axis, rolled about the axis
    # until the whole insertion is reachable; the joint move there is checked with the cartridge in the hand.
    roll, moves = roll_and_branch(robot, lambda r: g.insertion(r, T_hand_lift), held=(ct.body, T_hand_lift))
    for q in moves:
        robot.move_joints(q, 1.0, 2.0)
    note(f"in front, roll {np.rad2deg(roll):.0f} deg")
    T_hand_pre = hand_pose()
    # Slip in the grip: where the material point that lay at the tcp after the lift is now, in the tool frame.
    tcp = arm.T_tool_tcp[:, 3]
    slip_vec = (T_hand_pre @ invert(T_hand_lift) @ tcp)[:3] - tcp[:3]
    slip = float(np.linalg.norm(slip_vec) * 1000)
    log.append(f"slip in the grip {np.round(slip_vec * 1000, 2)} mm (tool frame)")
    # Re-aim with the in-hand pose after the transfer (the controller measures it with the wrist camera).
    path = g.insertion(roll, T_hand_pre)
    robot.move_linear(path[0], SLOW, ACCEL)
    robot.move_linear(path[-1], SLOW, ACCEL)
    note("inserted")
    gripper.open(min(gripper.max_width, ct.diameter + 0.006), speed=0.02)
    robot.move_linear(along(robot.tool_pose(), axis, -0.12), SLOW, ACCEL)
    note("released, backed off")

    # Take the rear end with the fingertips along the axis (fully open: a short cartridge whose centre of mass
    # is still outside droops, and the closing fingers lift it back onto the axis), slide it in until the
    # fingertips are 3 mm short of the face, release, close and push the rear face to depth with the tips.
    push_roll, moves = roll_and_branch(robot, g.push, widths=g.push_widths(gripper.max_width))
    behind, take, at_face, T_push = g.push(push_roll)
    gripper.open()
    for q in moves:
        robot.move_joints(q, 1.0, 4.0)
    robot.move_linear(take, SLOW, ACCEL)
    width = gripper.close(force=force)
    note(f"took rear end at {width * 1000:.1f} mm")
    log.append(f"hand pose {np.round(hand_pose()[:3, 3] * 1000, 1)} mm, roll {np.rad2deg(push_roll):.0f}")
    robot.move_linear(at_face, SLOW, ACCEL)
    # Open fully (slowly): with the fingers above and below it, the cartridge rests on the lower one, which would
    # drag it back out on the way back unless it drops clear.
    gripper.open(speed=0.02)
    robot.move_linear(along(at_face, axis, -(2 * g.pad_half_length + 0.01)), SLOW, ACCEL)  # pads clear of it
    gripper.close(force=force)
    note("slid in, released")
    # Slow for the last centimetre: a fast tip kicks a light cartridge on past the target depth.
    robot.move_linear(along(T_push, axis, -0.01), 0.03, ACCEL)
    robot.move_linear(T_push, 0.005, ACCEL)
    note("pushed")
    robot.move_linear(behind, FAST, ACCEL)  # back out to where the push began (checked reachable)
    note("retracted")

    depth = truth.charge_depth(ct.body, ht.name)
    T_c = truth.T_world_cartridge(ct.body)
    rel = T_c[:3, 3] - ht.rim_center
    radial = float(np.linalg.norm(rel - (rel @ axis) * axis) * 1000)
    return PickInsertResult(
        grip_slip_mm=slip,
        final_depth_error_mm=(depth - ht.target_charge_depth) * 1000,
        radial_offset_mm=radial,
        hole_radius_mm=ht.diameter * 500,
        cycle_s=robot.elapsed() - t_start,
        protective_stop=robot.protective_stop_reason,
        grasp=grasp,
        fill=judge_fill(cell, ct.body, ht.name),
        log=log,
    )


def _pair(cell: object) -> tuple[int, int]:
    """The first cartridge and the first hole it fits (3 mm of clearance or more) that the arm can serve."""
    from graspfill.sim.robot import make_sim_robot

    truth = cell.truth  # type: ignore[attr-defined]
    robot, _ = make_sim_robot(cell.model, cell.data, cell.arm)  # type: ignore[attr-defined]
    robot.set_joint_positions(cell.arm.home_q)  # type: ignore[attr-defined]
    for c, ct in enumerate(truth.cartridges):
        for h, ht in sorted(enumerate(truth.holes), key=lambda ih: (ih[1].diameter, ih[0])):
            if ht.diameter > ct.diameter + 0.003 and plannable(robot, cell, c, h):
                return c, h
    raise AssertionError("no cartridge/hole pair of this cell is within the arm's reach")


@pytest.mark.parametrize("scenario", ["field", "lab"])
def test_scripted_pick_and_insert_reaches_target_depth(scenario: str) -> None:
    from graspfill.sim.scene import build_cell

    cell = build_cell(load_scenario(ROOT / "scenarios" / f"{scenario}.yaml"), seed=3)
    c, h = _pair(cell)
    res = scripted_pick_insert(cell, c, h)
    assert res.protective_stop is None, res.protective_stop
    assert res.grip_slip_mm < 2.0, res
    assert abs(res.final_depth_error_mm) < 2.0, res
    assert res.radial_offset_mm < res.hole_radius_mm, res
    assert res.grasp.ok and res.grasp.cartridge == cell.truth.cartridges[c].body, res.grasp
    assert res.fill.inside and abs(res.fill.depth_error_mm) < 2.0, res.fill


if __name__ == "__main__":  # measure: python tests/sim/test_pick_insert.py [seed]
    import sys
    import time

    from graspfill.sim.robot import make_sim_robot
    from graspfill.sim.scene import build_cell

    seed = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    for name in ("field", "lab"):
        cell = build_cell(load_scenario(ROOT / "scenarios" / f"{name}.yaml"), seed=seed)
        robot, _ = make_sim_robot(cell.model, cell.data, cell.arm)
        t = time.perf_counter()
        for _ in range(200):  # 2 s of robot time holding still: physics alone
            robot.stepper.tick()
        idle = 2.0 / (time.perf_counter() - t)
        cell = build_cell(load_scenario(ROOT / "scenarios" / f"{name}.yaml"), seed=seed)
        c, h = _pair(cell)
        t = time.perf_counter()
        res = scripted_pick_insert(cell, c, h)
        wall = time.perf_counter() - t
        print("\n".join(res.log))
        print(
            f"{name}: cycle {res.cycle_s:.1f} s of robot time in {wall:.2f} s wall ({res.cycle_s / wall:.1f}x real "
            f"time; physics alone {idle:.0f}x); slip {res.grip_slip_mm:.2f} mm; depth error "
            f"{res.final_depth_error_mm:+.2f} mm; centre {res.radial_offset_mm:.1f} mm; fill ok {res.fill.ok}"  # type: ignore[attr-defined]
        )
