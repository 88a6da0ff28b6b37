"""Looking: moving to a viewing pose, the face survey from P1, a look at the platform, going home."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from graspfill.control.chain import BaseGrasp, BaseHole
from graspfill.control.perceive import grasps_from_frame, holes_from_frame
from graspfill.control.rig import Rig
from graspfill.control.safety import FacePlane
from graspfill.control.state import CycleState, PlatformView
from graspfill.control.types import StepName
from graspfill.errors import InputError, SafetyViolation
from graspfill.frames import Matrix4


def route_to(rig: Rig, state: CycleState, name: str, T: Matrix4) -> CycleState:
    """Move to a viewing pose. Coming back from the face with the hand empty, straight there (the checked move,
    or joint path, the planner finds: 1.5-2 s sooner than by the last clearance waypoint), through P3 when
    that is refused or a cartridge is held. The way through P3 is offered once: a refused look has used it."""
    runner = rig.runner
    if state.back_via is None and _already_at(rig.robot.tool_pose(), T):
        return state  # (the run's reach survey looked from P2 just before the first cycle looks from there)
    view = runner.move_step(name, T)
    ways = [[view]]
    if state.back_via is not None:
        via_p3 = [runner.move_step(StepName.CLEARANCE_P3, state.back_via), view]
        ways = [via_p3] if state.hand.gripping else [[view], via_p3]
    for k, way in enumerate(ways):
        try:
            runner.go(way, state.hand, state.scene)
            return replace(state, back_via=None)
        except SafetyViolation:
            if k + 1 == len(ways):
                raise
    raise AssertionError("unreachable")  # (ways is never empty)


def _already_at(T_now: Matrix4, T: Matrix4, tolerance: float = 1e-4) -> bool:
    """Whether the flange is at `T` already (0.1 mm, 0.1 mrad)."""
    A, B = np.asarray(T_now, dtype=float), np.asarray(T, dtype=float)
    return bool(np.linalg.norm(A[:3, 3] - B[:3, 3]) < tolerance and np.abs(A[:3, :3] - B[:3, :3]).max() < tolerance)


def look_at_face(rig: Rig, state: CycleState) -> tuple[CycleState, list[BaseHole]]:
    """Move to P1, look at the face, return the holes in the base frame (and take the face plane from them).
    A hole whose detection the frame's edge cuts off is looked at again from a view with it in the middle
    (`look_again_at_cut_holes`)."""
    state = route_to(rig, state, StepName.FACE_VIEW_P1, rig.P1)
    holes = holes_from_frame(rig, rig.camera.capture())
    state, holes = look_again_at_cut_holes(rig, state, holes)
    state, holes = look_for_planned_holes(rig, state, holes)
    if holes:
        face = FacePlane.from_holes([h.point for h in holes], [h.axis for h in holes])
        state = replace(state, scene=replace(state.scene, face=face))
    return state, holes


def face_view_on(rig: Rig, point: np.ndarray) -> Matrix4:
    """P1 moved square to its optical axis so that the axis meets `point` (a hole on the face)."""
    V = np.array(rig.P1, dtype=float)
    T_cam = V @ rig.T_tool_camera
    ray, d = T_cam[:3, 2], np.asarray(point, dtype=float) - T_cam[:3, 3]
    V[:3, 3] += d - float(d @ ray) * ray
    return V


def look_again_at_cut_holes(rig: Rig, state: CycleState, holes: list[BaseHole]) -> tuple[CycleState, list[BaseHole]]:
    """Each hole whose detection the frame's edge cut off, looked at again with it in the middle of the frame
    (`face_view_on`): its estimate is replaced by the nearest whole detection there within `hole_match_distance`.
    A look that is refused or blinded leaves the estimate as it was. Measured: at P1 the bottom row of a
    three-row field face lies on the frame's lower edge, its holes read Ø33-34 mm for Ø45 (a box cut by the
    edge), too narrow for the cell's cartridges (variety seed 9000)."""
    holes = list(holes)
    for k in range(len(holes)):
        if not holes[k].cut_off:
            continue
        try:
            state = route_to(rig, state, StepName.FACE_VIEW_P1, face_view_on(rig, holes[k].point))
            fresh = [h for h in holes_from_frame(rig, rig.camera.capture()) if not h.cut_off]
        except (SafetyViolation, InputError):
            state = without_back_via(state)
            continue
        for j, hole in enumerate(holes):
            if not hole.cut_off or not fresh:
                continue
            nearest = min(fresh, key=lambda h, p=hole.point: float(np.linalg.norm(h.point - p)))
            if float(np.linalg.norm(nearest.point - hole.point)) <= rig.config.hole_match_distance:
                holes[j] = nearest
    return state, holes


def _face_axes(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """Across the face (level) and up it, as the cell describes the face (before its tilt)."""
    inward = np.asarray(rig.cell.face_inward, dtype=float)
    across = np.cross([0.0, 0.0, 1.0], inward)
    across /= max(float(np.linalg.norm(across)), 1e-9)
    return across, np.cross(inward, across)


def _on_face(rig: Rig, a: np.ndarray, b: np.ndarray) -> float:
    """How far apart two points are across and up the face, ignoring depth (a tilt moves the rows in depth)."""
    across, up = _face_axes(rig)
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return float(np.hypot(d @ across, d @ up))


def planned_points(rig: Rig, holes: list[BaseHole]) -> list[np.ndarray]:
    """Where the drilling plan (`ControllerConfig.hole_grid`, centred on the cell's face centre) puts its holes,
    on the face as the cell describes it (level rows), moved by how far the holes seen lie from the plan's
    places nearest them on average. [] without a plan."""
    grid = rig.config.hole_grid
    if grid is None:
        return []
    rows, cols, spacing = grid
    across, up = _face_axes(rig)
    centre = np.asarray(rig.cell.face_center, dtype=float)
    points = [
        centre + across * (c - (cols - 1) / 2.0) * spacing + up * ((rows - 1) / 2.0 - r) * spacing
        for r in range(rows)
        for c in range(cols)
    ]
    offsets = []
    for hole in holes:
        nearest = min(points, key=lambda p, h=hole.point: _on_face(rig, p, h))
        if _on_face(rig, nearest, hole.point) < spacing / 2.0:
            offsets.append(hole.point - nearest)
    shift = np.mean(offsets, axis=0) if offsets else np.zeros(3)
    return [p + shift for p in points]


def look_for_planned_holes(rig: Rig, state: CycleState, holes: list[BaseHole]) -> tuple[CycleState, list[BaseHole]]:
    """The drilling plan's holes that no detection at P1 lies near (half a spacing across or up the face),
    looked for where the plan puts them (`face_view_on`, at most `max_plan_looks` looks); each whole detection
    found there near a place of the plan that is none of the holes already seen is added. Measured: the bottom
    corners of a three-row field face tilted 29 deg lay below P1's frame, behind the open fingers, and were
    never seen (variety seed 9002)."""
    grid = rig.config.hole_grid
    if grid is None:
        return state, holes
    spacing = grid[2]
    holes = list(holes)
    looks = 0
    planned = planned_points(rig, holes)
    for point in planned:
        if looks >= rig.config.max_plan_looks:
            break
        if any(_on_face(rig, h.point, point) < spacing / 2.0 for h in holes):
            continue
        looks += 1
        try:
            state = route_to(rig, state, StepName.FACE_VIEW_P1, face_view_on(rig, point))
            fresh = [h for h in holes_from_frame(rig, rig.camera.capture()) if not h.cut_off]
        except (SafetyViolation, InputError):
            state = without_back_via(state)
            continue
        for hole in fresh:  # a hole of the plan (not something else the look found) seen for the first time
            of_plan = any(_on_face(rig, p, hole.point) < spacing / 2.0 for p in planned)
            if of_plan and all(_on_face(rig, h.point, hole.point) >= spacing / 2.0 for h in holes):
                holes.append(hole)
    return state, holes


def look_at_platform(rig: Rig, state: CycleState, view: Matrix4) -> tuple[CycleState, list[BaseGrasp]]:
    """Move to a platform view, look, return one grasp per cartridge, best first (kept as the last view).

    A refused move (SafetyViolation) or a blinded frame (InputError) raises with nothing looked at; the way
    back through P3 is used up either way (`without_back_via`)."""
    state = route_to(rig, state, StepName.PLATFORM_VIEW_P2, view)
    frame = rig.camera.capture()
    grasps = grasps_from_frame(rig, frame)
    rig.hooks.emit("grasps_placed", grasps=grasps)
    return replace(state, platform=PlatformView(frame, tuple(grasps))), grasps


def without_back_via(state: CycleState) -> CycleState:
    return replace(state, back_via=None)


def redetect(rig: Rig, state: CycleState, hole: BaseHole) -> tuple[CycleState, BaseHole]:
    """Look at the face again and take the detection nearest the old estimate, if close enough (the old
    estimate when P1 cannot be reached safely from here)."""
    try:
        state = route_to(rig, state, StepName.FACE_VIEW_P1, rig.P1)
        fresh = holes_from_frame(rig, rig.camera.capture())
    except (SafetyViolation, InputError):
        return without_back_via(state), hole
    fresh = [h for h in fresh if not h.cut_off] or fresh  # (a whole detection before one cut off by the edge)
    if not fresh:
        return state, hole
    nearest = min(fresh, key=lambda h: float(np.linalg.norm(h.point - hole.point)))
    if float(np.linalg.norm(nearest.point - hole.point)) <= rig.config.hole_match_distance:
        return state, nearest
    return state, hole


def go_home(rig: Rig, state: CycleState, T_home: Matrix4, q_home: np.ndarray | None) -> CycleState:
    """Back to where the run started: as to a viewing pose (`route_to`), else by a checked joint move to the arm
    configuration the run started in (`q_home`), or another that reaches the home pose (seen: the arm left
    at the face after the last fill, the straight way and the way through P3 both refused)."""
    try:
        return route_to(rig, state, StepName.HOME, T_home)
    except SafetyViolation as exc:
        refused = exc
        state = without_back_via(state)
    feasibility = rig.feasibility
    q_now = feasibility.abilities.joints()
    if q_now is None:
        raise refused
    step = replace(rig.runner.move_step(StepName.HOME, T_home), joint_move=True)
    started = [q_home] if q_home is not None else []
    for q in [*started, *feasibility.branches(T_home, q_now)]:
        if feasibility.problem_at(step, q, None, state.scene) is None and feasibility.joint_move_ok(
            step, q_now, q, None, state.scene
        ):
            rig.runner.run([replace(step, joint_target=q)], state.hand, state.scene)
            return state
    raise refused
