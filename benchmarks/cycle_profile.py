"""Where a cycle's simulated robot time goes: seconds per step name over whole runs in the simulated cell.

The 20 s cycle target is a question of which moves to speed up; this answers it. Each seed is a full
`graspfill run` (calibration, hole detection, then up to `--cycles` cycles); the robot's clock is read before and
after every step the task controller executes (moves, gripper actions; a detour's via moves are counted under
the step they lead to; a finger opening overlapped with the next move, and straight moves run without stopping
between them, under the last of them). Calibration and the face view before the first cycle are left out.

    .venv/bin/python benchmarks/cycle_profile.py --scenario scenarios/field.yaml --seeds 101 102 --cycles 3

Prints JSON: per step name the total seconds, the count, and the share of the cycles' robot time.
"""

from __future__ import annotations

import argparse
import collections
import json
import tempfile
import time
from collections.abc import Sequence
from typing import Any

from graspfill._runtime import configure

configure()

from graspfill import runner  # noqa: E402
from graspfill.control import cycle as cycle_module  # noqa: E402
from graspfill.control.execute import StepRunner  # noqa: E402
from graspfill.control.types import Step  # noqa: E402


def profile(scenario: str, seeds: Sequence[int], cycles: int) -> dict[str, Any]:
    seconds: collections.Counter[str] = collections.Counter()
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
            t0 = self.robot.elapsed()
            try:
                width = execute(self, group, *args, **kwargs)
            finally:
                name = group[-1].via_of or group[-1].name
                seconds[name] += self.robot.elapsed() - t0
                counts[name] += 1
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
    try:
        for seed in seeds:
            with tempfile.TemporaryDirectory() as out:
                record = runner.run_job(scenario, seed, out, max_cycles=cycles, save_images=False)
            outcomes += [
                {"seed": seed, "index": c["index"], "fill_ok": c["fill_ok"], "cycle_s": c["cycle_s"]}
                for c in record["cartridges"]
            ]
    finally:
        StepRunner.run, cycle_module.run_cycle = execute, cycle  # type: ignore[method-assign]
    total = sum(o["cycle_s"] or 0.0 for o in outcomes)
    steps = [
        {"step": name, "seconds": round(s, 2), "count": counts[name], "share": round(s / total, 3) if total else None}
        for name, s in seconds.most_common()
    ]
    return {
        "scenario": scenario,
        "seeds": list(seeds),
        "cycles": len(outcomes),
        "fills": sum(bool(o["fill_ok"]) for o in outcomes),
        "mean_cycle_s": round(total / len(outcomes), 2) if outcomes else None,
        "steps": steps,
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
