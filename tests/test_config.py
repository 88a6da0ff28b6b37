from pathlib import Path

import numpy as np
import pytest

from graspfill.config import (
    HOME_WALL_CLEARANCE,
    Box,
    Scenario,
    load_scenario,
    sample,
    save_model,
    wall_clearance_at_home,
)
from graspfill.errors import ConfigError

GOOD = """
name: test
cartridges: {diameter_mm: 32, length_mm: 200, mass_g: 200, colors: [yellow, off-white], count: 6}
face:
  color: silver-gray
  tilt_deg: [0, 30]
  holes: {diameter_mm: 45, depth_mm: 250, rows: 2, cols: 3, spacing_mm: 110}
lighting: {lux: [90, 120]}
camera: {depth_noise: d435i}
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "scenario.yaml"
    p.write_text(text)
    return p


def test_good_scenario_loads_and_samples(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, GOOD))
    assert s.cartridges[0].count == 6 and s.face.holes.count == 6
    assert s.face.tilt_deg == (0.0, 30.0)
    rng = np.random.default_rng(0)
    values = [sample(s.face.tilt_deg, rng) for _ in range(100)]
    assert 0.0 <= min(values) < max(values) <= 30.0
    assert sample(s.cartridges[0].diameter_mm, rng) == 32.0


def test_round_trip_through_yaml(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, GOOD))
    out = save_model(s, tmp_path / "again.yaml")
    assert load_scenario(out) == s


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (GOOD.replace("tilt_deg: [0, 30]", "tilt_deg: steep"), "face.tilt_deg"),
        (GOOD.replace("count: 6", "count: six"), "cartridges.0.count"),
        (GOOD.replace("lighting:", "lightning:"), "lightning"),
        (GOOD.replace("color: silver-gray", "color: plaid"), "face.color"),
        (GOOD.replace("tilt_deg: [0, 30]", "tilt_deg: [30, 0]"), "face.tilt_deg"),
        (GOOD.replace("depth_noise: d435i", "depth_noise: kinect"), "camera.depth_noise"),
    ],
)
def test_bad_scenario_is_one_line_naming_the_key(tmp_path: Path, text: str, needle: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert needle in message and str(path) in message


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="line"):
        load_scenario(write(tmp_path, "face: [unclosed"))
    with pytest.raises(ConfigError, match="mapping"):
        load_scenario(write(tmp_path, "- a\n- b\n"))


def test_one_or_many_cartridge_kinds() -> None:
    one = Scenario.model_validate(
        {
            "cartridges": {"diameter_mm": 7, "length_mm": 60, "mass_g": 5},
            "face": {"holes": {"diameter_mm": 12, "depth_mm": 80, "spacing_mm": 40}},
        }
    )
    assert len(one.cartridges) == 1


def test_a_scenario_names_its_models_and_the_run_s_choice_wins(tmp_path: Path) -> None:
    from graspfill.wiring import DEFAULT_GRASP_MODEL, DEFAULT_HOLE_MODEL, MODELS_DIR, scenario_models

    plain = load_scenario(write(tmp_path, GOOD))
    assert scenario_models(plain) == (DEFAULT_GRASP_MODEL, DEFAULT_HOLE_MODEL)
    named = load_scenario(write(tmp_path, GOOD + "models: {holes: holes-bench}\n"))
    assert scenario_models(named) == (DEFAULT_GRASP_MODEL, MODELS_DIR / "holes-bench")
    assert scenario_models(named, "g", "h") == ("g", "h")
    with pytest.raises(ConfigError, match="holes"):
        load_scenario(write(tmp_path, GOOD + "models: {holes: ../elsewhere}\n"))


def test_the_lab_scenario_s_models_are_shipped() -> None:
    from graspfill.wiring import scenario_models

    lab = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "lab.yaml")
    for model in scenario_models(lab):
        assert (Path(model) / "model.json").is_file(), model


def _every_float_path(model: object, prefix: tuple = ()) -> list[tuple]:
    """The key path of every float in a loaded scenario (tuples by index), to poison one at a time."""
    from pydantic import BaseModel

    out: list[tuple] = []
    if isinstance(model, BaseModel):
        for name in type(model).model_fields:
            out += _every_float_path(getattr(model, name), (*prefix, name))
    elif isinstance(model, list | tuple):
        for i, item in enumerate(model):
            out += _every_float_path(item, (*prefix, i))
    elif isinstance(model, float):
        out.append(prefix)
    return out


def _poisoned(data: dict, path: tuple, value: float) -> dict:
    import copy

    data = copy.deepcopy(data)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


def test_every_float_of_a_scenario_refuses_nan_and_inf(tmp_path: Path) -> None:
    import yaml

    field = Path(__file__).resolve().parents[1] / "scenarios" / "field.yaml"
    scenario = load_scenario(field)
    # With a workspace box stated (the field cell derives its own), and the variety's ranges too.
    scenario = scenario.model_copy(update={"cell": scenario.cell.model_copy(update={"workspace": Box(
        min=(-0.5, -0.5, -0.3), max=(0.6, 0.5, 0.8))})})  # fmt: skip
    variety = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "variety.yaml")
    scenario = scenario.model_copy(update={"variety": variety.variety})
    data = scenario.model_dump(mode="json")
    paths = _every_float_path(scenario)
    assert len(paths) > 60  # every section of the scenario is covered, not a few fields
    for path in paths:
        for value in (float("nan"), float("inf"), float("-inf")):
            f = tmp_path / "poisoned.yaml"
            f.write_text(yaml.safe_dump(_poisoned(data, path, value)))
            with pytest.raises(ConfigError) as info:
                load_scenario(f)
            message = str(info.value)
            assert str(f) in message and "\n" not in message, (path, message)
            assert str(path[0]) in message, (path, message)


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        (("cell", "face_center"), [4200.0, 0.0, 200.0], "face_center"),  # millimetres where metres belong
        (("cell", "workspace"), {"min": [-0.55, -0.55, -0.4], "max": [0.6, 0.55, 750.0]}, "workspace"),
        (("cell", "floor_z"), -450.0, "floor_z"),
        (("face", "holes", "spacing_mm"), 1e9, "spacing_mm"),
        (("face", "relief_mm"), [0.0, 400.0], "relief_mm"),
        (("cell", "platform_half"), [-0.3, 0.2], "platform_half"),
    ],
)
def test_physical_ranges(tmp_path: Path, key: tuple, value: object, needle: str) -> None:
    import yaml

    data = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "field.yaml").model_dump(mode="json")
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(_poisoned(data, key, value)))
    with pytest.raises(ConfigError, match=needle):
        load_scenario(f)


ROOT = Path(__file__).resolve().parents[1]
VARIETY = ROOT / "scenarios" / "variety.yaml"


def test_a_variety_scenario_draws_one_cell_per_seed_within_its_ranges() -> None:
    variety = load_scenario(VARIETY)
    assert variety.variety is not None
    envelope = variety.variety.face_center
    cells = [variety.for_seed(seed) for seed in range(9000, 9040)]
    assert all(c.variety is None and c.variant is not None for c in cells)
    kits = {c.variant["kit"] for c in cells}
    assert kits == {"field", "lab"}
    assert {c.face.holes.rows for c in cells} == {2, 3} and max(c.face.holes.cols for c in cells) >= 3
    assert {c.cell.cartridge_layout for c in cells} == {"scattered", "parallel"}
    for c in cells:
        for value, bounds in zip(c.cell.face_center, (envelope.x, envelope.y, envelope.z), strict=True):
            assert bounds[0] <= value <= bounds[1]
        field = c.variant["kit"] == "field"
        assert {k.diameter_mm for k in c.cartridges} == ({32.0} if field else {7.0, 9.0})
        assert c.face.holes.diameters_mm == ([45.0] if field else [12.0, 14.0])
        assert c.models.holes == ("holes-yolov8n" if field else "holes-yolov8n-lab")
        assert c.variant["cartridges"] == c.cartridge_count
        # A cell a person could build: the face wall clear of the robot at home (drawn again where not).
        assert wall_clearance_at_home(c.cell.face_center, c.cell.face_yaw_deg) >= HOME_WALL_CLEARANCE
    # The same seed draws the same cell; a scenario that is one cell is its own.
    assert variety.for_seed(9003) == variety.for_seed(9003)
    field = load_scenario(ROOT / "scenarios" / "field.yaml")
    assert field.for_seed(9003) is field and [s.variant for s in variety.fixed()] != [None, None]


def test_a_variety_cell_keeps_the_face_wall_clear_of_the_robot_at_home(tmp_path: Path) -> None:
    """An envelope that reaches nearer the robot than the wall may stand: the draws that would put the wall
    within HOME_WALL_CLEARANCE of the home flange are drawn again; one that never clears is refused."""
    text = VARIETY.read_text()
    near = load_scenario(write(tmp_path, text.replace("x: [0.28, 0.32]", "x: [0.20, 0.32]")))
    clearances = [wall_clearance_at_home(c.cell.face_center, c.cell.face_yaw_deg)
                  for c in (near.for_seed(seed) for seed in range(40))]  # fmt: skip
    assert min(clearances) >= HOME_WALL_CLEARANCE
    xs = [near.for_seed(seed).cell.face_center[0] for seed in range(40)]
    assert min(xs) < 0.26  # the envelope's near part is still drawn where the wall clears
    never = load_scenario(write(tmp_path, text.replace("x: [0.28, 0.32]", "x: [0.18, 0.20]")))
    with pytest.raises(ConfigError, match="clear of the robot's home pose"):
        never.for_seed(1)


def test_a_variety_s_bad_ranges_are_refused_naming_the_key(tmp_path: Path) -> None:
    text = VARIETY.read_text()
    bad = text.replace("spacing_mm: [45, 60]", "spacing_mm: [20, 60]")
    with pytest.raises(ConfigError, match=r"variety\.kits\.1\.holes.*10 mm of rock"):
        load_scenario(write(tmp_path, bad))
    bad = text.replace("rows: [2, 3], cols: [2, 3]", "rows: [3, 2], cols: [2, 3]")
    with pytest.raises(ConfigError, match=r"variety\.kits\.0\.holes\.rows"):
        load_scenario(write(tmp_path, bad))
    bad = text.replace("face_colors: [silver-gray", "face_colors: [mauve")
    with pytest.raises(ConfigError, match="face_colors"):
        load_scenario(write(tmp_path, bad))
