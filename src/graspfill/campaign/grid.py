"""The scenario grid: variations of a base scenario, as data, expanded into campaign cells.

A grid file names a base scenario and axes; each axis maps level names to an override of the scenario's fields
(a partial scenario: mappings are merged key by key into the base, anything else, lists included, replaces the
base's value). The cells are every combination of one level per axis, in file order (the last axis varying
fastest); each cell's scenario is the base with its levels' overrides applied in axis order and validated as a
`Scenario`, so a bad override fails before anything runs, naming the cell and the key.

```yaml
base: field.yaml            # relative to this file
trials_per_cell: 1
axes:
  face_color:
    yellow: {face: {color: yellow}}
    silver-gray: {face: {color: silver-gray}}
  inclination:
    0-15: {face: {tilt_deg: [0, 15]}}
```
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import Field, ValidationError, field_validator

from graspfill.campaign.files import write_json_atomic
from graspfill.config import Scenario, StrictModel, load_model, load_yaml
from graspfill.errors import ConfigError

GRID_DIR = "grid"
"""Under the campaign folder: one scenario file per cell (what its trials ran) and cells.json."""

Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9._+-]+$")]


class GridSpec(StrictModel):
    base: str
    """The base scenario file, relative to the grid file."""
    trials_per_cell: Annotated[int, Field(ge=1, le=10_000)] = 1
    axes: Annotated[dict[Name, Annotated[dict[Name, dict[str, Any]], Field(min_length=1)]], Field(min_length=1)]

    @field_validator("axes", mode="before")
    @classmethod
    def _names_as_text(cls, v: Any) -> Any:
        """A level named 70 or 1.5 in YAML is a number: use its text."""
        if not isinstance(v, dict):
            return v
        return {str(a): {str(k): o for k, o in lv.items()} if isinstance(lv, dict) else lv for a, lv in v.items()}


@dataclass(frozen=True)
class GridCell:
    index: int
    name: str
    """"axis=level/axis=level/...", the cell's label in records and summaries."""
    levels: dict[str, str]
    scenario: Scenario


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """`base` with `override` applied: mappings merged key by key, any other value replacing the base's."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def load_grid(path: str | Path) -> tuple[GridSpec, list[GridCell]]:
    """The grid file at `path` and its cells, every cell's scenario validated."""
    path = Path(path)
    spec = load_model(path, GridSpec)
    base_path = path.parent / spec.base
    base = load_yaml(base_path)
    if not isinstance(base, dict):
        raise ConfigError(f"{path}: base {base_path} is not a scenario mapping")
    axes = list(spec.axes.items())
    cells = []
    for index, combo in enumerate(itertools.product(*(list(levels) for _, levels in axes))):
        levels = {axis: level for (axis, _), level in zip(axes, combo, strict=True)}
        name = "/".join(f"{axis}={level}" for axis, level in levels.items())
        data = base
        for axis, level in levels.items():
            data = merge(data, spec.axes[axis][level])
        try:
            scenario = Scenario.model_validate({**data, "name": f"{data.get('name', 'scenario')}[{name}]"})
        except ValidationError as err:
            first = err.errors()[0]
            key = ".".join(str(p) for p in first["loc"])
            raise ConfigError(f"{path}: cell {name}: {key}: {first['msg']}") from None
        cells.append(GridCell(index, name, levels, scenario))
    return spec, cells


def write_cells(cells: list[GridCell], out_dir: Path) -> list[Path]:
    """Each cell's scenario as out_dir/grid/cell-NNN.yaml (unchanged files are left as they are), and cells.json
    naming them; returns the scenario files in cell order."""
    folder = Path(out_dir) / GRID_DIR
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for cell in cells:
        target = folder / f"cell-{cell.index:03d}.yaml"
        text = f"# grid cell {cell.name}\n" + yaml.safe_dump(cell.scenario.model_dump(mode="json"), sort_keys=False)
        if not target.is_file() or target.read_text(encoding="utf-8") != text:
            target.write_text(text, encoding="utf-8")
        paths.append(target)
    write_json_atomic(
        folder / "cells.json",
        [
            {"index": c.index, "name": c.name, "levels": c.levels, "scenario": p.name}
            for c, p in zip(cells, paths, strict=True)
        ],
    )
    return paths
