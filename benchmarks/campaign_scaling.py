"""Wall time of one small campaign on the process pool and on a local Ray instance, with 1 and 2 workers.

Each configuration runs the same trials (`graspfill.runner.run_job`, seeds S..S+N-1) into its own folder; the
outcomes of every cartridge must be the same in all four (the script says whether they are). Every trial gets one
torch/OpenMP thread in all four (GRASPFILL_THREADS=1 for the pool, one CPU per Ray task), so that the
configurations differ only in how trials are scheduled. The Ray instance is started by this script
(`ray.init(num_cpus=K)`) and its start-up is timed apart from the campaign.

    GRASPFILL_THREADS=1 .venv/bin/python benchmarks/campaign_scaling.py --trials 4 --max-cycles 2 \\
        --out runs/scaling --json docs/results/campaign_scaling.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import time
from pathlib import Path
from typing import Any

from graspfill._runtime import configure

configure()

from graspfill.campaign import load_records, run_campaign  # noqa: E402
from graspfill.runner import run_job  # noqa: E402

# Wall-clock numbers and how the trials were run: what may differ between configurations.
UNSTABLE = {"mean_wall_s_per_trial", "mean_compute_s", "max_compute_s", "campaign"}


def outcomes(out: Path) -> list[list[tuple[bool, bool, Any]]]:
    """Per trial, per cartridge: (grasp_ok, fill_ok, failure) as the judge recorded them."""
    return [
        [(bool(c.get("grasp_ok")), bool(c.get("fill_ok")), c.get("failure")) for c in r["cartridges"]]
        for r in load_records(out)
    ]


def one(kind: str, workers: int, args: argparse.Namespace) -> dict[str, Any]:
    out = Path(args.out) / f"{kind}-{workers}"
    shutil.rmtree(out, ignore_errors=True)
    kwargs = {"max_cycles": args.max_cycles, "calib_views": args.calib_views}
    executor, ray_start_s = None, None
    if kind == "ray":
        import ray

        from graspfill.executors.ray_tasks import RayExecutor

        started = time.perf_counter()
        ray.init(
            address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False, logging_level="WARNING"
        )
        ray_start_s = time.perf_counter() - started
        executor = RayExecutor(None)
    try:
        started = time.perf_counter()
        summary = run_campaign(
            args.scenario, args.trials, args.seed, workers, out, run_job, kwargs, executor=executor, progress=False
        )
        wall_s = time.perf_counter() - started
    finally:
        if kind == "ray":
            ray.shutdown()
    stable = {k: v for k, v in summary.items() if k not in UNSTABLE}
    return {
        "executor": kind,
        "workers": workers,
        "wall_s": round(wall_s, 1),
        "ray_start_s": None if ray_start_s is None else round(ray_start_s, 1),
        "n_trials": summary["n_trials"],
        "n_errors": summary["n_errors"],
        "n_attempts": summary["n_attempts"],
        "grasp_success_rate": summary["grasp_success_rate"],
        "fill_success_rate": summary["fill_success_rate"],
        "mean_wall_s_per_trial": summary["mean_wall_s_per_trial"],
        "_stable": json.loads(json.dumps(stable)),
        "_outcomes": outcomes(out),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/field.yaml")
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-cycles", type=int, default=2)
    parser.add_argument("--calib-views", type=int, default=8)
    parser.add_argument("--out", default="runs/scaling")
    parser.add_argument("--json", default=None, help="Also write the result here.")
    args = parser.parse_args()

    runs = [one(kind, workers, args) for kind in ("pool", "ray") for workers in (1, 2)]
    same_outcomes = all(r["_outcomes"] == runs[0]["_outcomes"] for r in runs)
    same_summary = all(r["_stable"] == runs[0]["_stable"] for r in runs)
    result = {
        "what": f"{args.trials} trials of {args.scenario}, seeds {args.seed}..{args.seed + args.trials - 1}, "
        f"--max-cycles {args.max_cycles}, --calib-views {args.calib_views}, one thread per trial",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_avg_at_end": os.getloadavg()},
        "runs": [{k: v for k, v in r.items() if not k.startswith("_")} for r in runs],
        "same_cartridge_outcomes": same_outcomes,
        "same_summary_but_wall_times": same_summary,
        "outcomes": runs[0]["_outcomes"],
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
