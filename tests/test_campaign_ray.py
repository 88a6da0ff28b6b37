"""Campaigns and dataset shards on a local Ray instance: the same records and summary as the process pool, a
worker killed mid-trial retried once and counted once, a worker that always dies recorded with its cause."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import ray
from typer.testing import CliRunner

from graspfill.campaign import load_records, run_campaign, trial_dir
from graspfill.config import load_scenario
from graspfill.errors import ConfigError
from graspfill.executors.ray_tasks import RayExecutor

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "field.yaml"
# What may differ between two runs of the same trials: wall times, and how they were run.
UNSTABLE = {"mean_wall_s_per_trial", "campaign"}


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    """One small local Ray instance for the module (it takes several seconds to start)."""
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    # The trial functions below live in this test module, which Ray's workers cannot import by name.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray.shutdown()


def cheap_trial(scenario_path: str, seed: int, out_dir: Path, log: str, die_once: str = "", **_: Any) -> dict:
    """A stand-in for run_job: deterministic in the seed, logs every call, writes a file beside its record; with
    `die_once`, the first call for seed 1 kills its own process (no exception, no cleanup: a native crash)."""
    with open(log, "a", encoding="utf-8") as handle:
        handle.write(f"{seed}\n")
    if die_once and seed == 1:
        try:
            os.close(os.open(die_once, os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            pass
        else:
            os._exit(3)
    (Path(out_dir) / "image.txt").write_text(f"seed {seed}\n")
    cartridges = [{"index": k, "color": "yellow", "grasp_ok": (seed + k) % 3 != 0, "fill_ok": seed % 2 == 0,
                   "cycle_s": 10.0 + seed, "reason": None} for k in range(3)]  # fmt: skip
    return {"seed": seed, "conditions": {"face_color": "yellow", "tilt_deg": 5.0 * seed, "lux": 100.0},
            "cartridges": cartridges, "image": str(Path(out_dir) / "image.txt")}  # fmt: skip


def always_dies(scenario_path: str, seed: int, out_dir: Path, log: str, **_: Any) -> dict:
    with open(log, "a", encoding="utf-8") as handle:
        handle.write(f"{seed}\n")
    os._exit(4)


def _calls(log: Path) -> list[int]:
    return [int(v) for v in log.read_text().split()] if log.exists() else []


def _stable(summary: dict[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps({k: v for k, v in summary.items() if k not in UNSTABLE}))


def test_a_campaign_on_ray_equals_the_pools_and_survives_a_killed_worker(local_ray: None, tmp_path: Path) -> None:
    pool_log, ray_log = tmp_path / "pool.log", tmp_path / "ray.log"
    pooled = run_campaign(SCENARIO, 2, 0, 1, tmp_path / "pool", cheap_trial, {"log": str(pool_log)}, progress=False)
    kwargs = {"log": str(ray_log), "die_once": str(tmp_path / "died")}
    executor = RayExecutor(None, memory_mb=200)
    on_ray = run_campaign(SCENARIO, 2, 0, 1, tmp_path / "ray", cheap_trial, kwargs, executor=executor, progress=False)

    assert (tmp_path / "died").exists()  # trial 1's first worker did die
    assert sorted(_calls(ray_log)) == [0, 1, 1]  # ... and the trial ran once more, the others once
    records = load_records(tmp_path / "ray")
    assert [(r["trial"], r["seed"]) for r in records] == [(0, 0), (1, 1)]  # complete, none twice
    assert on_ray["n_errors"] == 0 and on_ray["n_attempts"] == 6
    assert _stable(on_ray) == _stable(pooled)
    assert on_ray["campaign"]["executor"]["kind"] == "ray" and on_ray["campaign"]["executor"]["cluster_cpus"] == 2
    # The files came back to the driver's folder, and the record names them there.
    assert (trial_dir(tmp_path / "ray", 1) / "image.txt").read_text() == "seed 1\n"
    assert records[1]["image"] == str(trial_dir(tmp_path / "ray", 1) / "image.txt")
    assert records[1]["scenario_path"] == str(SCENARIO)

    # Resumed: nothing runs again.
    run_campaign(SCENARIO, 2, 0, 1, tmp_path / "ray", cheap_trial, kwargs, executor=executor, progress=False)
    assert len(_calls(ray_log)) == 3


def test_a_trial_whose_worker_always_dies_is_an_error_with_its_cause(local_ray: None, tmp_path: Path) -> None:
    log = tmp_path / "calls.log"
    executor = RayExecutor(None, memory_mb=200, retries=1)
    kwargs = {"log": str(log)}
    summary = run_campaign(SCENARIO, 1, 7, 1, tmp_path / "c", always_dies, kwargs, executor=executor, progress=False)
    assert _calls(log) == [7, 7]  # the first try and one retry, no more
    (record,) = load_records(tmp_path / "c")
    assert record["trial"] == 0 and record["error"].startswith("WorkerCrashedError: ")
    assert summary["n_errors"] == 1 and summary["errors"][0]["error"] == record["error"]


def test_a_scenario_the_worker_does_not_have_travels_with_the_trial(local_ray: None, tmp_path: Path) -> None:
    """As on another machine: the scenario file is gone by the time the worker runs the trial."""
    from graspfill.campaign.trial import trial_task

    text = SCENARIO.read_text()
    task = ray.remote(trial_task).options(num_cpus=1)
    log = tmp_path / "calls.log"
    gone = str(tmp_path / "nowhere" / "field.yaml")
    record = ray.get(task.remote(str(tmp_path), cheap_trial, 0, gone, text, 4, {"log": str(log)}, "k", {}))
    assert record["scenario_path"] == gone and record["seed"] == 4 and record["trial_key"] == "k"


def test_a_task_no_node_can_hold_is_refused(local_ray: None) -> None:
    with pytest.raises(ConfigError, match="no Ray node can run a task of 64 CPU"), RayExecutor(None, cpus=64):
        pass


def test_dataset_shards_on_ray_write_the_same_files(
    local_ray: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from graspfill.cli.main import app
    from graspfill.synth.grasps import generate

    monkeypatch.setattr("graspfill.synth.runner.GROUP_SIZE", 2)  # two shards of two images
    here, there = tmp_path / "here", tmp_path / "there"
    generate(load_scenario(SCENARIO), here, count=4, seed=9, size=32, workers=1, show_progress=False)
    args = ["data", "grasp", "--scenario", str(SCENARIO), "--count", "4", "--seed", "9", "--size", "32"]
    result = CliRunner().invoke(app, [*args, "--out", str(there), "--ray=", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout[result.stdout.index("{") :])["executor"] == "ray"
    names = sorted(p.name for p in here.iterdir() if p.name != "dataset.json")
    assert len(names) == 4 * 5 + 1  # five files per image, and meta.jsonl
    assert names == sorted(p.name for p in there.iterdir() if p.name != "dataset.json")
    for name in names:
        assert (here / name).read_bytes() == (there / name).read_bytes(), name


def test_cli_campaign_on_ray(local_ray: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from graspfill.cli.main import app

    log = tmp_path / "calls.log"
    runner_module = types.ModuleType("graspfill.runner")

    def run_job(scenario_path: str, seed: int, out_dir: Path, max_cycles: int | None = None) -> dict:
        record = cheap_trial(scenario_path, seed, out_dir, str(log))
        return {**record, "max_cycles": max_cycles}

    runner_module.run_job = run_job  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "graspfill.runner", runner_module)
    monkeypatch.setattr("graspfill.cli.campaign.TRIAL_MEMORY_MB", 200)
    out = tmp_path / "camp"
    args = ["campaign", "--trials", "2", "--max-cycles", "1", "--out", str(out), "--ray="]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert [r["max_cycles"] for r in load_records(out)] == [1, 1]
    assert json.loads((out / "summary.json").read_text())["campaign"]["executor"]["kind"] == "ray"


def test_without_ray_nothing_imports_ray(tmp_path: Path) -> None:
    """A pool campaign, a dataset and the CLI's help run in a fresh interpreter, which then has no Ray loaded."""
    script = f"""
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_campaign import fake_run
from graspfill.campaign import run_campaign
from graspfill.cli.main import app
from graspfill.config import load_scenario
from graspfill.synth.grasps import generate
from typer.testing import CliRunner
run_campaign({str(SCENARIO)!r}, 2, 0, 1, {str(tmp_path / "c")!r}, fake_run, {{"log_dir": {str(tmp_path)!r}}},
             progress=False)
generate(load_scenario({str(SCENARIO)!r}), __import__("pathlib").Path({str(tmp_path / "d")!r}), count=1, size=32,
         show_progress=False)
assert CliRunner().invoke(app, ["campaign", "--help"]).exit_code == 0
loaded = sorted(m for m in sys.modules if m == "ray" or m.startswith("ray."))
assert not loaded, loaded
print("no ray")
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "no ray" in done.stdout, done.stderr[-2000:]
