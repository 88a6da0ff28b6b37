"""Can the arm charge every hole of a cell layout? Plans each hole's transfer and fill, before anything moves.

A design-time check of where the face and the platform sit relative to the robot (the question to answer before
bolting a UR3 down in front of a face): for each sampled cell of a scenario (its face tilt) and each hole, the task
controller's own planner plans the move to P3 and the whole fill (insertion, taking the rear end, push to depth)
for a cartridge picked on the platform, with the same safety checks, IK follow checks and collision queries as a
run. Unlike a run it reads the simulator's hole poses and the true camera mount: it measures the layout, not the
perception. Nothing is simulated forward; the arm is placed at P2 by inverse kinematics, then
where following the pick's moves and the move to P3 leaves it.

    .venv/bin/python benchmarks/cell_reach.py --scenario scenarios/field.yaml --seeds 100 101 102 103
    .venv/bin/python benchmarks/cell_reach.py --face-center 0.35 0.15 0.03 --face-yaw 30

Prints JSON: per cell and hole whether a fill was planned, and the refusal where not.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from graspfill._runtime import configure

configure()

from graspfill.config import load_scenario  # noqa: E402
from graspfill.control.chain import BaseGrasp, BaseHole  # noqa: E402
from graspfill.control.controller import TaskController  # noqa: E402
from graspfill.control.feasibility import Scene  # noqa: E402
from graspfill.control.phases.fill_plan import plan_fill  # noqa: E402
from graspfill.control.phases.transfer import plan_clearance  # noqa: E402
from graspfill.control.safety import FacePlane, SafetyViolation  # noqa: E402
from graspfill.control.settings import ControllerConfig  # noqa: E402
from graspfill.control.state import CycleState, Hand  # noqa: E402
from graspfill.control.steps import plan_pick  # noqa: E402
from graspfill.control.types import InfeasiblePlan  # noqa: E402
from graspfill.errors import GraspfillError  # noqa: E402
from graspfill.wiring import simulated_devices  # noqa: E402


def _place(robot: Any, T: np.ndarray) -> bool:
    q = robot.inverse_kinematics(T, robot.joint_positions())
    if q is None:
        return False
    robot.set_joint_positions(q)
    return True


def _grasps(scenario: Any) -> list[BaseGrasp]:
    """A cartridge lying across the platform at its centre, and one along it nearer the face."""
    cell, c = scenario.cell, scenario.cartridges[0]
    d = c.diameter_mm / 1000.0
    cx, cy, cz = cell.platform_center
    hx, hy = cell.platform_half
    out = []
    for dx, dy, yaw in ((0.0, 0.0, 0.0), (hx / 2, hy / 2, np.pi / 2)):
        out.append(BaseGrasp(np.array([cx + dx, cy + dy, cz + d]), yaw, d, 1.0, cell.view_distance))
    return out


def reach_of_cell(scenario: Any, seed: int) -> dict[str, Any]:
    devices = simulated_devices(scenario, seed, calibration_board=False)
    try:
        cell = devices.sim_cell
        robot = devices.robot
        ctrl = TaskController(
            robot,
            devices.gripper,
            devices.camera,
            None,  # type: ignore[arg-type]  # no perception: the holes come from the simulator
            None,  # type: ignore[arg-type]
            None,  # type: ignore[arg-type]
            cell.arm.T_tool_camera_true,
            scenario.cell,
            ControllerConfig.for_scenario(scenario, geometry=cell.arm),
        )
        holes = [BaseHole(h.rim_center, h.axis, h.diameter) for h in cell.truth.holes]
        rig = ctrl.rig
        empty = CycleState(scene=Scene(face=FacePlane.from_holes([h.point for h in holes], [h.axis for h in holes])))
        length = scenario.cartridges[0].length_mm / 1000.0
        q_home = robot.joint_positions()
        views = {"P1": robot.is_reachable(ctrl.P1), "P2": robot.is_reachable(ctrl.P2)}
        rows: list[dict[str, Any]] = []
        for name, hole in zip((h.name for h in cell.truth.holes), holes, strict=True):
            reasons = []
            ok = False
            for grasp in _grasps(scenario):
                # The arm's configuration at each stage is the one a run would arrive in: home, P2, the pick's
                # moves followed from there, the move to P3 followed from the lift.
                robot.set_joint_positions(q_home)
                try:
                    if not _place(robot, ctrl.P2):
                        reasons.append("P2 not reachable")
                        continue
                    pick, hand = plan_pick(
                        grasp, length, rig.geometry, rig.params, scenario.cell.limits, ctrl.P2[:3, :3],
                        front_toward=hole.point,
                    )  # fmt: skip
                    T_lift = pick[-1].target
                    checked = rig.feasibility.check(pick, ctrl.P2, None, empty.scene)
                    _, q_lift = rig.feasibility.follow(checked, ctrl.P2, robot.joint_positions(), None, empty.scene)
                    held = empty.with_hand(Hand.holding(hand))
                    held, p3, q_p3 = plan_clearance(rig, held, hole, hand, T_lift, start=(T_lift, q_lift))
                    plan_fill(rig, held, hole, hand, T_lift, start=(p3[-1].target, q_p3))
                    ok = True
                    break
                except (SafetyViolation, InfeasiblePlan, GraspfillError) as exc:
                    reasons.append(str(exc)[:200])
            rows.append({"hole": name, "point": [round(float(v), 3) for v in hole.point], "ok": ok,
                         "refusals": [] if ok else reasons[:2]})  # fmt: skip
        return {"seed": seed, "tilt_deg": round(float(cell.truth.face_tilt_deg), 1), "views": views, "holes": rows}
    finally:
        devices.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="scenarios/field.yaml")
    ap.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103])
    ap.add_argument("--face-center", type=float, nargs=3, default=None, help="override the cell's face centre (m)")
    ap.add_argument("--face-yaw", type=float, default=None, help="override the cell's face yaw (deg)")
    ap.add_argument("--platform-center", type=float, nargs=3, default=None)
    args = ap.parse_args()
    scenario = load_scenario(args.scenario)
    cell = scenario.cell
    overrides: dict[str, Any] = {}
    if args.face_center is not None:
        overrides["face_center"] = tuple(args.face_center)
    if args.face_yaw is not None:
        overrides["face_yaw_deg"] = args.face_yaw
    if args.platform_center is not None:
        overrides["platform_center"] = tuple(args.platform_center)
    if overrides:
        scenario = scenario.model_copy(update={"cell": cell.model_copy(update=overrides)})
    t0 = time.perf_counter()
    cells = [reach_of_cell(scenario, s) for s in args.seeds]
    n = sum(len(c["holes"]) for c in cells)
    k = sum(h["ok"] for c in cells for h in c["holes"])
    c = scenario.cell
    out = {
        "scenario": args.scenario,
        "face_center": list(c.face_center),
        "face_yaw_deg": c.face_yaw_deg,
        "platform_center": list(c.platform_center),
        "holes_planned": k,
        "holes": n,
        "cells": cells,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
