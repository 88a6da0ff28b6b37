"""Campaign: resumable trials, error isolation, spawned workers and the summary numbers (hand-checked)."""

from __future__ import annotations

import json
import os
import sys
import types
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from graspfill._runtime import cpu_threads
from graspfill.campaign import (
    inclination_bin,
    lighting_bin,
    load_records,
    read_record,
    run_campaign,
    summarize,
    trial_dir,
)
from graspfill.errors import ConfigError

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "field.yaml"


def fake_run(
    scenario_path: str,
    seed: int,
    out_dir: Path,
    log_dir: str,
    fail_seed: int | None = None,
    interrupt_flag: str | None = None,
    fail_flag: str | None = None,
    **run_options: Any,
) -> dict[str, Any]:
    """A deterministic stand-in for graspfill.runner.run_job; every call is logged to a file (one line per call)."""
    with open(Path(log_dir) / "calls.log", "a", encoding="utf-8") as log:
        log.write(f"{seed}\n")
    if interrupt_flag is not None and Path(interrupt_flag).exists():
        Path(interrupt_flag).unlink()
        raise KeyboardInterrupt
    if seed == fail_seed and (fail_flag is None or Path(fail_flag).exists()):
        raise ValueError(f"simulated failure at seed {seed}")
    cartridges = [
        {
            "index": k,
            "color": ("yellow", "off-white")[k % 2],
            "diameter_mm": 32.0,
            "grasp_ok": (seed + k) % 3 != 0,
            "fill_ok": seed % 2 == 0,
            "depth_error_mm": 0.1 * seed,
            "centre_error_mm": 1.0,
            "cycle_s": 10.0 + seed,
            "compute_s": 0.1,
            "reason": None if (seed + k) % 3 else "grasp failed",
        }
        for k in range(2)
    ]
    return {
        "scenario": "field",
        "seed": seed,
        "conditions": {"face_color": "silver-gray", "tilt_deg": 10.0 * seed, "lux": 80.0 + 15 * seed},
        "cartridges": cartridges,
        "pid": os.getpid(),
        "threads": os.environ.get("GRASPFILL_THREADS"),
    }


def _calls(log_dir: Path) -> list[int]:
    path = log_dir / "calls.log"
    return [int(line) for line in path.read_text().split()] if path.exists() else []


def test_interrupted_campaign_resumes_without_redoing_finished_trials(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    flag = tmp_path / "stop"
    kwargs = {"log_dir": str(tmp_path), "interrupt_flag": str(flag)}
    # Trial 0 finishes, then the flag interrupts trial 1 like a Ctrl-C.
    run_campaign(SCENARIO, 1, 100, 0, out, fake_run, kwargs, progress=False)
    flag.touch()
    with pytest.raises(KeyboardInterrupt):
        run_campaign(SCENARIO, 3, 100, 0, out, fake_run, kwargs, progress=False)
    assert read_record(trial_dir(out, 0) / "run.json") is not None
    assert not (trial_dir(out, 1) / "run.json").exists()
    assert _calls(tmp_path) == [100, 101]

    # A half-written record of trial 2 (a crash mid-write without the atomic rename) is redone, not trusted.
    trial_dir(out, 2).mkdir(parents=True)
    (trial_dir(out, 2) / "run.json").write_text('{"seed": 102, "cartri')
    summary = run_campaign(SCENARIO, 3, 100, 0, out, fake_run, kwargs, progress=False)
    assert _calls(tmp_path) == [100, 101, 101, 102]  # seed 100 ran once in all
    assert summary["n_trials"] == 3 and summary["campaign"]["resumed_trials"] == 1
    assert [r["seed"] for r in load_records(out)] == [100, 101, 102]
    assert json.loads((out / "summary.json").read_text())["n_attempts"] == 6

    # Everything done: a further call runs nothing.
    run_campaign(SCENARIO, 3, 100, 0, out, fake_run, kwargs, progress=False)
    assert len(_calls(tmp_path)) == 4


def test_failed_trial_is_recorded_and_the_rest_finish(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    flag = tmp_path / "fail"
    flag.touch()
    failing = {"log_dir": str(tmp_path), "fail_seed": 11, "fail_flag": str(flag)}
    summary = run_campaign(SCENARIO, 3, 10, 0, out, fake_run, failing, progress=False)
    failed = read_record(trial_dir(out, 1) / "run.json")
    assert failed is not None and failed["error"] == "ValueError: simulated failure at seed 11"
    assert "Traceback" in failed["traceback"]
    assert summary["n_trials"] == 3 and summary["n_errors"] == 1 and summary["n_attempts"] == 4
    assert summary["errors"] == [{"trial": 1, "seed": 11, "error": failed["error"]}]
    # Error records are kept on resume unless asked to retry them.
    run_campaign(SCENARIO, 3, 10, 0, out, fake_run, failing, progress=False)
    assert _calls(tmp_path) == [10, 11, 12]
    flag.unlink()  # whatever made trial 1 fail is fixed
    summary = run_campaign(SCENARIO, 3, 10, 0, out, fake_run, failing, retry_errors=True, progress=False)
    assert _calls(tmp_path) == [10, 11, 12, 11] and summary["n_errors"] == 0


def test_spawned_workers_run_trials_with_their_thread_share(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    summary = run_campaign(SCENARIO, 3, 0, 2, out, fake_run, {"log_dir": str(tmp_path), "fail_seed": 2}, progress=False)
    records = load_records(out)
    assert [r["trial"] for r in records] == [0, 1, 2]
    assert summary["n_errors"] == 1 and "simulated failure" in records[2]["error"]
    finished = records[:2]
    assert all(r["pid"] != os.getpid() for r in finished)
    assert all(r["threads"] == str(max(1, cpu_threads() // 2)) for r in finished)
    assert sorted(_calls(tmp_path)) == [0, 1, 2]


def test_interrupt_in_a_worker_stops_the_pool_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    flag = tmp_path / "stop"
    kwargs = {"log_dir": str(tmp_path), "interrupt_flag": str(flag)}
    run_campaign(SCENARIO, 1, 100, 1, out, fake_run, kwargs, progress=False)
    flag.touch()
    with pytest.raises(KeyboardInterrupt):
        run_campaign(SCENARIO, 3, 100, 1, out, fake_run, kwargs, progress=False)
    summary = run_campaign(SCENARIO, 3, 100, 1, out, fake_run, kwargs, progress=False)
    calls = _calls(tmp_path)
    assert calls.count(100) == 1 and calls.count(101) == 2
    assert summary["n_trials"] == 3 and summary["n_errors"] == 0


def test_resume_refuses_another_campaigns_folder(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    run_campaign(SCENARIO, 1, 5, 0, out, fake_run, {"log_dir": str(tmp_path)}, progress=False)
    with pytest.raises(ConfigError, match="seed 5"):
        run_campaign(SCENARIO, 1, 6, 0, out, fake_run, {"log_dir": str(tmp_path)}, progress=False)


def _cart(color: str, diameter: float, grasp: bool, fill: bool, cycle: float, compute: float) -> dict[str, Any]:
    return {
        "color": color,
        "diameter_mm": diameter,
        "hole_diameter_mm": 45.0,
        "grasp_ok": grasp,
        "fill_ok": fill,
        "cycle_s": cycle,
        "compute_s": compute,
        "depth_error_mm": -0.5 if grasp else None,
        "centre_error_mm": 1.5 if grasp else None,
        "reason": None if grasp else "no grasp found",
    }


def hand_records() -> list[dict[str, Any]]:
    """Two finished runs and one error; the numbers in test_summary_numbers are worked out from these by hand."""
    return [
        {
            "trial": 0,
            "seed": 0,
            "conditions": {"face_color": "silver-gray", "tilt_deg": 5.0, "lux": 100.0},
            "cartridges": [
                _cart("yellow", 32.0, True, True, 10.0, 0.2),
                _cart("off-white", 32.0, True, False, 14.0, 0.3),
            ],
            "calibration": {"translation_error_mm": 0.2, "rotation_error_deg": 0.04},
            "wall_s": 30.0,
        },
        {
            "trial": 1,
            "seed": 1,
            "conditions": {"face_color": "yellow", "tilt_deg": -20.0, "lux": 130.0},
            "cartridges": [
                _cart("yellow", 25.0, False, True, 6.0, 0.1),  # fill_ok without a grasp must not count
                _cart("yellow", 25.0, True, True, 12.0, 0.2),
            ],
            "calibration": {"translation_error_mm": 0.4, "rotation_error_deg": 0.06},
            "wall_s": 50.0,
        },
        {"trial": 2, "seed": 2, "error": "SimulationError: boom", "cartridges": []},
    ]


def test_summary_numbers() -> None:
    s = summarize(hand_records())
    assert (s["n_trials"], s["n_errors"], s["n_attempts"]) == (3, 1, 4)
    assert s["grasp_success_rate"] == pytest.approx(0.75)
    assert s["fill_success_rate"] == pytest.approx(0.5)
    assert s["mean_cycle_s"] == pytest.approx(10.5)
    assert s["median_cycle_s"] == pytest.approx(11.0)
    assert s["mean_compute_s"] == pytest.approx(0.2)
    # Records without `standing_s`: all their compute is time the arm stood still for.
    assert s["mean_standing_s"] == pytest.approx(0.2)
    assert s["mean_cycle_with_standing_s"] == pytest.approx(10.7)
    overlapped = hand_records()
    for record in overlapped:
        for c in record["cartridges"]:
            c["standing_s"] = 0.0  # all of it ran while the arm moved
    assert summarize(overlapped)["mean_cycle_with_standing_s"] == pytest.approx(10.5)
    assert s["mean_abs_depth_error_mm"] == pytest.approx(0.5)
    assert s["calibration"]["mean_translation_error_mm"] == pytest.approx(0.3)
    assert s["failure_reasons"] == {"no grasp found": 1}
    assert s["grasp_success_ci95"] == pytest.approx((0.3006, 0.9544), abs=1e-3)  # Wilson, 3 of 4

    by = s["breakdowns"]
    colour = {row["value"]: row for row in by["cartridge_color"]}
    assert colour["off-white"]["attempts"] == 1 and colour["off-white"]["fill_success_rate"] == 0.0
    assert colour["yellow"]["grasp_success_rate"] == pytest.approx(2 / 3)
    assert colour["yellow"]["fill_success_rate"] == pytest.approx(2 / 3)
    assert colour["yellow"]["mean_cycle_s"] == pytest.approx(28 / 3)
    assert [(r["value"], r["attempts"], r["grasp_success_rate"]) for r in by["cartridge_diameter_mm"]] == [
        ("25", 2, 0.5),
        ("32", 2, 1.0),
    ]
    assert [(r["value"], r["fill_success_rate"]) for r in by["face_color"]] == [("silver-gray", 0.5), ("yellow", 0.5)]
    assert [r["value"] for r in by["inclination_deg"]] == ["0-15", "15-30"]
    assert [r["value"] for r in by["lighting_lux"]] == ["90-120", ">120"]


def test_a_cycle_that_found_the_platform_empty_is_not_an_attempt() -> None:
    records = hand_records()
    empty = {**_cart("yellow", 32.0, False, False, 8.0, 0.1), "color": None, "diameter_mm": None}
    empty.update(reason="no grasp detected on the platform", platform_empty=True)
    records[0]["cartridges"].append(empty)
    s = summarize(records)
    assert s["n_attempts"] == 4 and s["grasp_success_rate"] == pytest.approx(0.75)  # as without it
    assert s["mean_cycle_s"] == pytest.approx(10.5)
    records[0]["cartridges"][-1]["platform_empty"] = False  # something was left: it counts, as a failed grasp
    assert summarize(records)["n_attempts"] == 5


def test_inclination_and_lighting_bins() -> None:
    assert [inclination_bin(v) for v in (0, 14.9, 15, 29.9, 30, 45, 50, None)] == [
        "0-15",
        "0-15",
        "15-30",
        "15-30",
        "30-45",
        "30-45",
        ">45",
        "unknown",
    ]
    assert [lighting_bin(v) for v in (89.9, 90, 120, 120.1, "x")] == ["<90", "90-120", "90-120", ">120", "unknown"]


def test_cli_campaign_with_a_runner(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from graspfill.cli.main import app

    runner_module = types.ModuleType("graspfill.runner")

    def run_job(
        scenario_path: str, seed: int, out_dir: Path, calib: Path | None = None, grasp_model: Path | None = None
    ) -> dict[str, Any]:
        record = fake_run(scenario_path, seed, out_dir, log_dir=str(tmp_path))
        record["calib"], record["grasp_model"] = str(calib), str(grasp_model)
        return record

    runner_module.run_job = run_job  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "graspfill.runner", runner_module)
    calib = tmp_path / "calib.yaml"
    calib.write_text("{}\n")
    out = tmp_path / "camp"
    args = ["campaign", "--scenario", str(SCENARIO), "--trials", "2", "--seed", "3", "--workers", "0"]
    result = CliRunner().invoke(app, [*args, "--out", str(out), "--calib", str(calib), "--json"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.stdout[result.stdout.index("{") :])
    assert printed["n_trials"] == 2 and printed == json.loads((out / "summary.json").read_text())
    assert (out / "report.html").is_file()
    assert read_record(trial_dir(out, 0) / "run.json")["calib"] == str(calib)

    # A grasp model goes to every run; one that is not there is a one-line error before anything runs.
    model = tmp_path / "model"
    model.mkdir()
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "m"), "--grasp-model", str(model)])
    assert result.exit_code == 0, result.output
    assert read_record(trial_dir(tmp_path / "m", 1) / "run.json")["grasp_model"] == str(model)
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "n"), "--grasp-model", str(tmp_path / "none")])
    assert (
        result.exit_code != 0 and "--grasp-model" in str(result.exception) and "does not exist" in str(result.exception)
    )
    assert not (tmp_path / "n").exists()

    # An option the runner does not take is refused before anything runs.
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "b"), "--remote", "localhost:50051"])
    assert result.exit_code != 0 and "--remote" in str(result.exception)

    # Every trial failing is a non-zero exit, after the files are written.
    runner_module.run_job = lambda **kwargs: 1 / 0  # type: ignore[attr-defined]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "d")])
    assert "all 2 trials failed; first: ZeroDivisionError" in str(result.exception)
    assert (tmp_path / "d" / "report.html").is_file()


def test_cli_campaign_without_runner_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from graspfill.cli.main import app

    monkeypatch.setitem(sys.modules, "graspfill.runner", None)  # makes `import graspfill.runner` fail
    result = CliRunner().invoke(app, ["campaign", "--scenario", str(SCENARIO), "--out", str(tmp_path / "c")])
    assert isinstance(result.exception, ConfigError)
    assert "graspfill.runner.run_job" in str(result.exception)


def _sleep_after_reporting(pids) -> None:  # runs in a spawned worker
    import time

    pids.put(__import__("os").getpid())
    time.sleep(60)


def test_an_interrupted_campaign_ends_its_workers_by_the_pids_they_reported() -> None:
    import multiprocessing

    from graspfill.executors.pool import _terminate_workers

    context = multiprocessing.get_context("spawn")
    pids = context.Queue()
    worker = context.Process(target=_sleep_after_reporting, args=(pids,))
    worker.start()
    pid = pids.get(timeout=60)
    pids.put(pid)  # as the worker left it
    _terminate_workers(pids)
    worker.join(timeout=10)
    assert not worker.is_alive() and worker.exitcode != 0


def _resume_refused(out: Path, kwargs: dict[str, Any], scenario: Path = SCENARIO) -> str:
    with pytest.raises(ConfigError, match="other inputs") as info:
        run_campaign(scenario, 2, 5, 0, out, fake_run, kwargs, progress=False)
    return str(info.value)


def test_resume_refuses_to_mix_trials_run_with_other_inputs(tmp_path: Path) -> None:
    """Same folder, seed and scenario file name, but something else that decides the trials changed."""
    scenario = tmp_path / "field.yaml"
    scenario.write_text(SCENARIO.read_text())
    calib = tmp_path / "calib.yaml"
    calib.write_text("T_tool_camera: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\nmethod: park\nn_views: 10\n")
    model = tmp_path / "grasp-model"
    model.mkdir()
    (model / "weights.pt").write_bytes(b"weights v1")
    kwargs = {"log_dir": str(tmp_path), "calib": calib, "grasp_model": model}
    out = tmp_path / "camp"
    run_campaign(scenario, 2, 5, 0, out, fake_run, kwargs, progress=False)
    run_campaign(scenario, 2, 5, 0, out, fake_run, kwargs, progress=False)  # unchanged: resumes, runs nothing
    assert _calls(tmp_path) == [5, 6]
    key = read_record(trial_dir(out, 0) / "run.json")["trial_key"]
    assert len(key) == 64 and key != read_record(trial_dir(out, 1) / "run.json")["trial_key"]

    calib.write_text(calib.read_text().replace("n_views: 10", "n_views: 12"))  # another calibration, same file
    _resume_refused(out, kwargs, scenario)
    calib.write_text(calib.read_text().replace("n_views: 12", "n_views: 10"))
    (model / "weights.pt").write_bytes(b"weights v2")  # retrained model, same folder
    _resume_refused(out, kwargs, scenario)
    (model / "weights.pt").write_bytes(b"weights v1")
    scenario.write_text(SCENARIO.read_text().replace("lux:", "lux:  ", 1) + "\n# another cell\n")
    _resume_refused(out, kwargs, scenario)
    scenario.write_text(SCENARIO.read_text())
    _resume_refused(out, {**kwargs, "hole_model": model})  # another model named
    run_campaign(scenario, 2, 5, 0, out, fake_run, kwargs, progress=False)  # all restored: resumes again
    assert _calls(tmp_path) == [5, 6]

    record = read_record(trial_dir(out, 1) / "run.json")
    del record["trial_key"]
    (trial_dir(out, 1) / "run.json").write_text(json.dumps(record))
    assert "records none" in _resume_refused(out, kwargs, scenario)


class _FakeRemote:
    """What the campaign asks of a remote service (graspfill.service.client.Remote): who it is, what it runs."""

    def __init__(self, address: str, sha256: str) -> None:
        self.address, self.sha256 = address, sha256

    def fingerprint(self) -> dict[str, Any]:
        return {"address": self.address, "tls_ca": None}

    def model_checksums(self) -> list[dict[str, str]]:
        return [{"role": "grasps", "name": "m", "sha256": self.sha256}]

    def __str__(self) -> str:
        return self.address


def test_resume_refuses_another_remote_service_or_its_other_models(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    kwargs = {"log_dir": str(tmp_path), "remote": _FakeRemote("jetson:50051", "a" * 64)}
    run_campaign(SCENARIO, 2, 5, 0, out, fake_run, kwargs, progress=False)
    _resume_refused(out, {**kwargs, "remote": _FakeRemote("other:50051", "a" * 64)})
    _resume_refused(out, {**kwargs, "remote": _FakeRemote("jetson:50051", "b" * 64)})
    run_campaign(SCENARIO, 2, 5, 0, out, fake_run, kwargs, progress=False)
    assert _calls(tmp_path) == [5, 6]


def test_cli_campaign_passes_the_remote_with_its_token_file_and_ca(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from graspfill.cli.main import app
    from graspfill.service.client import Remote

    seen: list[Any] = []
    runner_module = types.ModuleType("graspfill.runner")

    def run_job(scenario_path: str, seed: int, out_dir: Path, remote: Any = None) -> dict[str, Any]:
        seen.append(remote)
        return fake_run(scenario_path, seed, out_dir, log_dir=str(tmp_path))

    runner_module.run_job = run_job  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "graspfill.runner", runner_module)
    monkeypatch.setattr(Remote, "model_checksums", lambda self: [{"role": "grasps", "sha256": "c" * 64}])
    token, ca = tmp_path / "token", tmp_path / "ca.pem"
    token.write_text("very-secret-token\n")
    ca.write_text("-----BEGIN CERTIFICATE-----\nMIIB\n-----END CERTIFICATE-----\n")
    out = tmp_path / "camp"
    args = ["campaign", "--scenario", str(SCENARIO), "--trials", "1", "--workers", "0", "--out", str(out)]
    remote = ["--remote", "127.0.0.1:50051", "--token-file", str(token), "--tls-ca", str(ca)]
    result = CliRunner().invoke(app, [*args, *remote])
    assert result.exit_code == 0, result.output
    assert seen == [Remote("127.0.0.1:50051", token, ca)]
    written = (out / "summary.json").read_text() + (trial_dir(out, 0) / "run.json").read_text()
    assert "very-secret-token" not in written  # paths are recorded, never the token
    result = CliRunner().invoke(app, [*args, "--token-file", str(token)])
    assert result.exit_code != 0 and "--remote" in str(result.exception)


def test_holes_charged_of_chargeable_per_cell_and_every_hole_left_uncharged() -> None:
    records = hand_records()
    records[0]["accounting"] = {
        "holes_in_cell": 6, "holes_detected": 6, "holes_reachable": 5, "holes_refused_up_front": 1,
        "holes_chargeable": 5, "holes_charged": 4, "cartridges_available": 6,
        "uncharged": [
            {"hole": "hole_6", "kind": "refused_up_front", "reason": "out of the arm's reach", "attempted": False},
            {"hole": "hole_2", "kind": "not_attempted", "reason": "never tried: the run ended", "attempted": False},
        ],
    }  # fmt: skip
    records[1]["accounting"] = {
        "holes_in_cell": 4, "holes_detected": 3, "holes_reachable": 3, "holes_refused_up_front": 0,
        "holes_chargeable": 3, "holes_charged": 3, "cartridges_available": 3,
        "uncharged": [{"hole": "hole_1", "kind": "not_detected", "reason": "not found", "attempted": False}],
    }  # fmt: skip
    holes = summarize(records)["holes"]
    assert (holes["holes_charged"], holes["holes_chargeable"]) == (7, 8)
    assert holes["charged_of_chargeable"] == pytest.approx(7 / 8)
    assert holes["charged_of_chargeable_ci95"][0] < 7 / 8 < holes["charged_of_chargeable_ci95"][1]
    assert holes["holes_refused_up_front"] == 1 and holes["runs_with_holes_not_attempted"] == 1
    assert holes["uncharged_kinds"] == {"refused_up_front": 1, "not_attempted": 1, "not_detected": 1}
    assert [(u["trial"], u["hole"]) for u in holes["uncharged"]] == [(0, "hole_6"), (0, "hole_2"), (1, "hole_1")]
    assert [c["holes_charged"] for c in holes["cells"]] == [4, 3]
    # A record written before the accounting is left out of it, and said to be.
    del records[1]["accounting"]
    assert summarize(records)["holes"]["cells_without"] == 1
