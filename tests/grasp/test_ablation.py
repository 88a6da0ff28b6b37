"""The ablation report (benchmarks/grasp_ablation.py): per-image outcomes, seeds paired, and a verdict only where
the interval says so."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from benchmark_module import load_benchmark


def _ablation():
    return load_benchmark("grasp_ablation")


def _row(arch: str, seed: int, field: list[int], lab: list[int]) -> dict:
    scales = {"field": field, "lab": lab}
    row = {"arch": arch, "channels": 16, "input_size": 160, "px_per_diameter": 8.0, "seed": seed,
           "variant": f"{arch}-c16-160-p8", "scales": {}}  # fmt: skip
    for name, outcomes in scales.items():
        row["scales"][name] = {"iou_accuracy": sum(outcomes) / len(outcomes), "n_images": len(outcomes),
                               "successes": outcomes}  # fmt: skip
    accuracies = [s["iou_accuracy"] for s in row["scales"].values()]
    row["balanced"], row["worst"] = sum(accuracies) / 2, min(accuracies)
    return row


def test_a_consistent_gain_is_a_verdict_and_a_mixed_one_is_not() -> None:
    ablation = _ablation()
    ten = [1] * 10
    rows = [
        _row("simam-grcnn", 1, ten, [1] * 9 + [0]),
        _row("simam-grcnn", 2, ten, [1] * 8 + [0] * 2),
        _row("simam-grcnn", 3, ten, [1] * 9 + [0]),
        _row("grcnn", 1, ten, [1] * 5 + [0] * 5),
        _row("grcnn", 2, ten, [1] * 4 + [0] * 6),
        _row("grcnn", 3, ten, [1] * 6 + [0] * 4),
    ]
    (result,) = ablation.compare(rows, "simam-grcnn", "grcnn")
    assert result["seeds"] == [1, 2, 3]
    assert result["lab"]["verdict"] == "simam-grcnn better" and result["lab"]["t95"][0] > 0
    assert result["lab"]["mcnemar"]["discordant"] == [11, 0] and result["lab"]["mcnemar"]["p_two_sided"] < 0.01
    assert result["field"]["verdict"] == "no difference shown" and result["field"]["mean_difference"] == 0.0
    variants = ablation.summarise(rows)
    assert variants["grcnn-c16-160-p8"]["lab"]["mean"] == pytest.approx(0.5)
    assert variants["grcnn-c16-160-p8"]["lab"]["sd"] == pytest.approx(0.1)
    # One seed each: no interval, so no verdict, however large the difference.
    (single,) = ablation.compare([rows[0], rows[3]], "simam-grcnn", "grcnn")
    assert single["lab"]["t95"] is None and single["lab"]["verdict"] == "no difference shown"


def test_the_report_evaluates_every_run_on_every_scale(tiny_run, tmp_path: Path, capsys) -> None:
    data, run, _ = tiny_run
    runs, test = tmp_path / "runs", tmp_path / "test"
    for arch in ("simam-grcnn", "grcnn"):  # the same network under two names: no difference to find
        copy = runs / f"{arch}-s1"
        shutil.copytree(run, copy)
        config = json.loads((copy / "config.json").read_text())
        config["model"]["arch"] = arch
        (copy / "config.json").write_text(json.dumps(config))
    for scale in ("field", "lab"):
        shutil.copytree(data, test / scale)
    out = tmp_path / "ablation.json"
    assert _ablation().main(["--runs", str(runs), "--test", str(test), "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == report
    assert len(report["runs"]) == 2 and {r["scales"]["lab"]["n_images"] for r in report["runs"]} == {8}
    (comparison,) = report["comparison"]
    assert comparison["lab"]["mcnemar"]["discordant"] == [0, 0] and comparison["lab"]["mean_difference"] == 0.0
    assert report["best_on_both_scales"] in report["variants"]
