"""Where a cycle's simulated robot time goes: seconds per step name over whole runs in the simulated cell.

The 20 s cycle target is a question of which moves to speed up; this answers it. Each seed is a full
`graspfill run` (calibration, hole detection, then up to `--cycles` cycles); the robot's clock is read before and
after every step the task controller executes (moves, gripper actions; a detour's via moves are counted under
the step they lead to; a finger opening overlapped with the next move, and straight moves run without stopping
between them, under the last of them). Calibration and the face view before the first cycle are left out.

    .venv/bin/python benchmarks/cycle_profile.py --scenario scenarios/field.yaml --seeds 101 102 --cycles 3

Prints JSON: per step name the total seconds, the count, and the share of the cycles' robot time; and per phase
of the run (`Hooks.phase`: the reach survey, and each cycle's survey, pick, transfer, fill, put_back) the planning
compute: wall seconds inside the safety and follow checks (`Feasibility.check` and `follow`, outermost calls),
IK requests of the simulated arm (`inverse_kinematics`, `ik_branches`; `is_reachable` goes through the first) and
how many of them were solved rather than remembered, collision probes (`collision_free`) asked and computed; each
in total and per cycle. The arm's own IK as it plans a straight move it runs (every 10 ms) is not counted.

And the gap to the arm's limits: each step's least time at the UR3's and the 2F-85's published limits
(`lower_bound_s`: tool travel at 1 m/s, joints' net travel at their top speeds, widths at 150 mm/s, the cell's
accelerations, a stop at every step), per step and as `mean_lower_bound_s` per cycle, with
`cycle_to_bound_ratio` (robot time over the bound) and `cycle_with_standing_to_bound_ratio` (robot time plus
the compute the arm stood still for, `mean_cycle_with_standing_s`, over the bound).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import functools
import json
import tempfile
import time
from collections.abc import Iterator, Sequence
from typing import Any

from graspfill._runtime import configure

configure()

from graspfill import runner  # noqa: E402
from graspfill.control import cycle as cycle_module  # noqa: E402
from graspfill.control.execute import StepRunner  # noqa: E402
from graspfill.control.feasibility import Feasibility  # noqa: E402
from graspfill.control.records import Hooks  # noqa: E402
from graspfill.control.types import Step  # noqa: E402
from graspfill.motion import trapezoid_duration  # noqa: E402
from graspfill.sim.arm import GRIPPER_SPEED_RANGE, UR3_MAX_JOINT_SPEED  # noqa: E402
from graspfill.sim.robot import MAX_TCP_SPEED, SimRobot  # noqa: E402
from graspfill.sim.ur3_ik import FlangeIK  # noqa: E402

PLANNING_COUNTS = {
    "ik_requests": [(SimRobot, "inverse_kinematics"), (SimRobot, "ik_branches")],
    "ik_solved": [(FlangeIK, "_solve"), (FlangeIK, "_ranked_branches")],
    "collision_probes": [(SimRobot, "collision_free")],
    "collision_computed": [(SimRobot, "_query")],
}
"""What the planning profile counts, by the methods counted (those a version of the arm lacks are left out)."""
EXECUTION = [(SimRobot, "plan_linear"), (SimRobot, "plan_linear_path")]
"""The arm's own path planning as it moves (IK every 10 ms of a straight move): not counted as the planner's."""


def lower_bound_s(steps: Sequence[Step], T0: Any, q0: Any, q1: Any, width0: float, width1: float, limits: Any) -> float:
    """The least time the arm and the gripper could take for `steps` at the UR3's and the 2F-85's published
    limits: each straight move's tool travel at 1 m/s and the cell's tool acceleration, the joints' net travel at
    their top speeds (180 deg/s for the base, shoulder and elbow, 360 deg/s for the wrists) and the cell's joint
    acceleration, stopping at every step as the run does; a gripper action its width change at 150 mm/s. A tool's
    turn adds nothing: the joints' net travel bounds it already (its path and a blend could only take longer or
    shorter than the stops assumed; the bound is for this sequence of stops)."""
    if steps[-1].action != "move":
        return abs(width1 - width0) / GRIPPER_SPEED_RANGE[1]
    tool = 0.0
    T_prev = T0
    for step in steps:
        travel = float(((step.target[:3, 3] - T_prev[:3, 3]) ** 2).sum() ** 0.5)
        tool += trapezoid_duration(travel, MAX_TCP_SPEED, limits.max_tcp_acceleration)
        T_prev = step.target
    joints = max(
        trapezoid_duration(abs(float(b - a)), float(v), limits.max_joint_acceleration)
        for a, b, v in zip(q0, q1, UR3_MAX_JOINT_SPEED, strict=True)
    )
    return max(tool, joints)


class PlanningProfile:
    """Planning compute per phase of the run, while installed (`with PlanningProfile() as p`)."""

    def __init__(self) -> None:
        self.phases: collections.defaultdict[str, collections.Counter[str]] = collections.defaultdict(
            collections.Counter
        )
        self.stack: list[str] = []
        self.depth = 0
        self.executing = 0
        self.saved: list[tuple[type, str, Any]] = []

    def _count(self, key: str, fn: Any) -> Any:
        def counted(*args: Any, **kwargs: Any) -> Any:
            if not self.executing:
                self.phases[self.stack[-1] if self.stack else "outside"][key] += 1
            return fn(*args, **kwargs)

        return counted

    def _executing(self, fn: Any) -> Any:
        def executing(*args: Any, **kwargs: Any) -> Any:
            self.executing += 1
            try:
                return fn(*args, **kwargs)
            finally:
                self.executing -= 1

        return executing

    def _timed(self, fn: Any) -> Any:
        def timed(*args: Any, **kwargs: Any) -> Any:
            self.depth += 1
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.depth -= 1
                if self.depth == 0:
                    self.phases[self.stack[-1] if self.stack else "outside"]["check_follow_s"] += (
                        time.perf_counter() - t0
                    )

        return timed

    def _phase(self, fn: Any) -> Any:
        @contextlib.contextmanager
        def phase(hooks: Hooks, name: str, cycle: int | None = None) -> Iterator[None]:
            self.stack.append(name)
            try:
                with fn(hooks, name, cycle):
                    yield
            finally:
                self.stack.pop()

        return phase

    def _patch(self, owner: type, name: str, wrap: Any) -> None:
        fn = owner.__dict__.get(name)
        if fn is None:
            return
        self.saved.append((owner, name, fn))
        setattr(owner, name, functools.wraps(fn)(wrap(fn)))

    def __enter__(self) -> PlanningProfile:
        for key, methods in PLANNING_COUNTS.items():
            for owner, name in methods:
                self._patch(owner, name, lambda fn, key=key: self._count(key, fn))
        for owner, name in EXECUTION:
            self._patch(owner, name, self._executing)
        for name in ("check", "follow"):
            self._patch(Feasibility, name, self._timed)
        self._patch(Hooks, "phase", self._phase)
        return self

    def __exit__(self, *exc: object) -> None:
        for owner, name, fn in reversed(self.saved):
            setattr(owner, name, fn)
        self.saved.clear()

    def table(self, cycles: int) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for phase, counts in sorted(self.phases.items()):
            row: dict[str, Any] = {k: round(v, 2) if isinstance(v, float) else v for k, v in sorted(counts.items())}
            if cycles and phase not in ("face", "reach", "home", "outside"):
                row["per_cycle"] = {k: round(v / cycles, 2) for k, v in sorted(counts.items())}
            out[phase] = row
        return out


def profile(scenario: str, seeds: Sequence[int], cycles: int) -> dict[str, Any]:
    seconds: collections.Counter[str] = collections.Counter()
    bounds: collections.Counter[str] = collections.Counter()
    counts: collections.Counter[str] = collections.Counter()
    in_cycle = {"on": False}
    execute, cycle = StepRunner.run, cycle_module.run_cycle

    def timed_execute(self: StepRunner, steps: Sequence[Step], *args: Any, **kwargs: Any) -> float | None:
        if not in_cycle["on"]:
            return execute(self, steps, *args, **kwargs)
        width = None
        steps = list(steps)
        check_reached = kwargs.get("check_reached", args[2] if len(args) > 2 else ())
        i = 0
        while i < len(steps):  # one at a time, so that each step's time is its own, except what runs as one:
            n = 1  # an opening overlapped with the next move, or straight moves run without stopping between
            if steps[i].action == "open" and steps[i].overlap:
                n = 2
            elif steps[i].action == "move":
                n = self._straight_run(steps, i, check_reached)
            group, i = steps[i : i + n], i + n
            t0, T0, q0 = self.robot.elapsed(), self.robot.tool_pose(), self.robot.joint_positions()
            w0 = self.gripper.state().width
            try:
                width = execute(self, group, *args, **kwargs)
            finally:
                name = group[-1].via_of or group[-1].name
                seconds[name] += self.robot.elapsed() - t0
                counts[name] += 1
                moves = [s for s in group if s.action == "move"] or group[-1:]
                limits = self.feasibility.cell.limits
                w1 = self.gripper.state().width
                bounds[name] += lower_bound_s(moves, T0, q0, self.robot.joint_positions(), w0, w1, limits)
        return width

    def marked_cycle(*args: Any, **kwargs: Any) -> Any:
        in_cycle["on"] = True
        try:
            return cycle(*args, **kwargs)
        finally:
            in_cycle["on"] = False

    outcomes: list[dict[str, Any]] = []
    StepRunner.run = timed_execute  # type: ignore[method-assign]
    cycle_module.run_cycle = marked_cycle
    t_wall = time.perf_counter()
    planning = PlanningProfile()
    try:
        for seed in seeds:
            with tempfile.TemporaryDirectory() as out, planning:
                record = runner.run_job(scenario, seed, out, max_cycles=cycles, save_images=False)
            outcomes += [
                {"seed": seed, "index": c["index"], "fill_ok": c["fill_ok"], "cycle_s": c["cycle_s"],
                 "compute_s": c.get("compute_s")}
                for c in record["cartridges"]
            ]  # fmt: skip
    finally:
        StepRunner.run, cycle_module.run_cycle = execute, cycle  # type: ignore[method-assign]
    total = sum(o["cycle_s"] or 0.0 for o in outcomes)
    bound = sum(bounds.values())
    steps = [
        {"step": name, "seconds": round(s, 2), "count": counts[name], "share": round(s / total, 3) if total else None,
         "lower_bound_s": round(bounds[name], 2)}
        for name, s in seconds.most_common()
    ]  # fmt: skip
    n = len(outcomes)
    standing = sum(o["compute_s"] or 0.0 for o in outcomes)
    return {
        "scenario": scenario,
        "seeds": list(seeds),
        "cycles": len(outcomes),
        "fills": sum(bool(o["fill_ok"]) for o in outcomes),
        "mean_cycle_s": round(total / n, 2) if n else None,
        "mean_cycle_with_standing_s": round((total + standing) / n, 2) if n else None,
        "mean_lower_bound_s": round(bound / n, 2) if n else None,
        "cycle_to_bound_ratio": round(total / bound, 2) if bound else None,
        "cycle_with_standing_to_bound_ratio": round((total + standing) / bound, 2) if bound else None,
        "steps": steps,
        "mean_compute_s": round(sum(o["compute_s"] or 0.0 for o in outcomes) / len(outcomes), 2) if outcomes else None,
        "planning": planning.table(len(outcomes)),
        "outcomes": outcomes,
        "wall_s": round(time.perf_counter() - t_wall, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/field.yaml")
    parser.add_argument("--seeds", type=int, nargs="+", default=[101])
    parser.add_argument("--cycles", type=int, default=3)
    args = parser.parse_args()
    print(json.dumps(profile(args.scenario, args.seeds, args.cycles), indent=2))


if __name__ == "__main__":
    main()
