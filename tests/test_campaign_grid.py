"""The scenario grid: cells from axes of overrides, validated scenarios per cell, a resumable grid campaign with
rates per cell and per level (Wilson intervals), and the CLI."""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from graspfill.campaign import load_grid, load_records, run_grid_campaign
from graspfill.campaign.grid import merge
from graspfill.cli.common import optional_values
from graspfill.config import load_scenario
from graspfill.errors import ConfigError
from graspfill.rates import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
FIELD = ROOT / "scenarios" / "field.yaml"


def _grid(tmp_path: Path, axes: str, extra: str = "") -> Path:
    path = tmp_path / "grid.yaml"
    path.write_text(f"base: {FIELD}\n{extra}axes:\n{axes}")
    return path


AXES = """\
  face:
    yellow: {face: {color: yellow}}
    gray: {face: {color: silver-gray, tilt_deg: [15, 30]}}
  kind:
    d25: {cartridges: [{diameter_mm: 25, length_mm: 200, mass_g: 125, count: 2}]}
    d32: {}
  light:
    dim: {lighting: {lux: 60}}
"""


def grid_run(scenario_path: str, seed: int, out_dir: Path, log: str) -> dict[str, Any]:
    """A stand-in for run_job that reads the cell's scenario: a yellow face grasps everything, a gray one fills
    nothing; Ø25 cartridges fail every other grasp."""
    with open(log, "a", encoding="utf-8") as handle:
        handle.write(f"{Path(scenario_path).name} {seed}\n")
    scenario = load_scenario(scenario_path)
    yellow = scenario.face.color == "yellow"
    thin = scenario.cartridges[0].diameter_mm == 25
    cartridges = [{"grasp_ok": not (thin and k % 2), "fill_ok": yellow} for k in range(2)]
    return {"seed": seed, "conditions": {"face_color": scenario.face.color}, "cartridges": cartridges}


def test_cells_are_every_combination_of_levels_with_overrides_merged(tmp_path: Path) -> None:
    spec, cells = load_grid(_grid(tmp_path, AXES))
    assert spec.trials_per_cell == 1
    assert [c.name for c in cells] == [
        "face=yellow/kind=d25/light=dim",
        "face=yellow/kind=d32/light=dim",
        "face=gray/kind=d25/light=dim",
        "face=gray/kind=d32/light=dim",
    ]
    gray_thin = cells[2].scenario
    base = load_scenario(FIELD)
    assert gray_thin.face.color == "silver-gray" and gray_thin.face.tilt_deg == (15.0, 30.0)
    assert gray_thin.face.holes == base.face.holes  # a mapping is merged: the face's other keys stay
    assert [c.diameter_mm for c in gray_thin.cartridges] == [25.0] and gray_thin.cartridges[0].count == 2
    assert cells[1].scenario.cartridges == base.cartridges and cells[1].scenario.lighting.lux == 60.0
    assert cells[0].levels == {"face": "yellow", "kind": "d25", "light": "dim"}
    assert merge({"a": {"b": 1, "c": [1, 2]}}, {"a": {"c": [3]}}) == {"a": {"b": 1, "c": [3]}}


def test_a_bad_grid_is_one_line_naming_the_cell_and_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"cell steep=70: face\.tilt_deg: .*<= 60"):
        load_grid(_grid(tmp_path, "  steep:\n    70: {face: {tilt_deg: 70}}\n"))
    with pytest.raises(ConfigError, match=r"cell typo=x: face\.colour: Extra inputs"):
        load_grid(_grid(tmp_path, "  typo:\n    x: {face: {colour: red}}\n"))
    with pytest.raises(ConfigError, match="axes"):
        load_grid(_grid(tmp_path, "  {}\n"))
    with pytest.raises(ConfigError, match="trials_per_cell"):
        load_grid(_grid(tmp_path, AXES, "trials_per_cell: 0\n"))


def test_the_shipped_grid_has_48_valid_cells() -> None:
    spec, cells = load_grid(ROOT / "scenarios" / "grid.yaml")
    assert len(cells) == 48 and list(spec.axes) == ["face_color", "inclination", "lighting", "cartridge", "layout"]
    assert len({c.scenario.model_copy(update={"name": ""}).model_dump_json() for c in cells}) == 48  # all differ


def test_a_grid_campaign_rates_each_cell_and_resumes(tmp_path: Path) -> None:
    grid, out, log = _grid(tmp_path, AXES), tmp_path / "camp", tmp_path / "calls.log"
    summary = run_grid_campaign(grid, 10, 0, out, grid_run, {"log": str(log)}, trials_per_cell=2, progress=False)
    assert summary["n_trials"] == 8 and summary["campaign"]["cells"] == 4
    records = load_records(out)
    assert [(r["trial"], r["seed"]) for r in records] == [(i, 10 + i % 2) for i in range(8)]  # same seeds per cell
    assert records[5]["grid_cell"] == "face=gray/kind=d25/light=dim"
    # Each cell's scenario file is what its trials ran, and loads back as the cell's scenario.
    _, cells = load_grid(grid)
    for cell in cells:
        assert load_scenario(out / "grid" / f"cell-{cell.index:03d}.yaml") == cell.scenario
    rows = {row["cell"]: row for row in summary["grid"]}
    thin_gray = rows["face=gray/kind=d25/light=dim"]
    assert (thin_gray["trials"], thin_gray["attempts"], thin_gray["grasp_successes"]) == (2, 4, 2)
    assert thin_gray["fill_success_rate"] == 0.0 and thin_gray["grasp_success_ci95"] == wilson_interval(2, 4)
    assert rows["face=yellow/kind=d32/light=dim"]["fill_success_rate"] == 1.0
    face = {row["value"]: row for row in summary["grid_levels"]["face"]}
    assert face["yellow"]["attempts"] == 8  # fills need a grasp: 6 of 8 (the Ø25 cell misses every other one)
    assert face["yellow"]["fill_success_ci95"] == wilson_interval(6, 8)
    assert face["gray"]["fill_successes"] == 0
    # Resumed: nothing runs again; another trials_per_cell is another campaign.
    calls = log.read_text().splitlines()
    run_grid_campaign(grid, 10, 0, out, grid_run, {"log": str(log)}, trials_per_cell=2, progress=False)
    assert log.read_text().splitlines() == calls and len(calls) == 8
    with pytest.raises(ConfigError):
        run_grid_campaign(grid, 10, 0, out, grid_run, {"log": str(log)}, trials_per_cell=3, progress=False)


def test_cli_grid_campaign(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from graspfill.cli.main import app

    runner_module = types.ModuleType("graspfill.runner")
    runner_module.run_job = lambda scenario_path, seed, out_dir: grid_run(  # type: ignore[attr-defined]
        scenario_path, seed, out_dir, str(tmp_path / "calls.log")
    )
    monkeypatch.setitem(sys.modules, "graspfill.runner", runner_module)
    grid, out = _grid(tmp_path, AXES), tmp_path / "camp"
    result = CliRunner().invoke(app, ["campaign", "--grid", str(grid), "--workers", "0", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    assert "by grid cell" in result.output and "face=gray/kind=d25/light=dim" in result.output
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["grid"]) == 4 and summary["campaign"]["grid"] == str(grid)
    assert "By grid cell" in (out / "report.html").read_text()
    result = CliRunner().invoke(app, ["campaign", "--grid", str(grid), "--scenario", str(FIELD)])
    assert result.exit_code != 0 and "leave out --scenario" in str(result.exception)


def test_ray_option_may_leave_out_its_address() -> None:
    assert optional_values(["campaign", "--ray"]) == ["campaign", "--ray="]
    assert optional_values(["campaign", "--ray", "--trials", "2"]) == ["campaign", "--ray=", "--trials", "2"]
    assert optional_values(["campaign", "--ray", "auto"]) == ["campaign", "--ray", "auto"]
    assert optional_values(["--out", "x"]) == ["--out", "x"]
