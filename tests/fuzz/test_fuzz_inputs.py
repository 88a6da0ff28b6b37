"""Random and adversarial files for the scenario loader and the dataset readers: each is either accepted or refused
with the project's own error type (ConfigError, DatasetError), never another exception; what is accepted holds
only finite numbers."""

from __future__ import annotations

import contextlib
import copy
import math
from pathlib import Path
from typing import Any

import yaml
from fuzzing import ADVERSARIAL_FLOATS, FUZZ, tried
from hypothesis import given
from hypothesis import strategies as st

from graspfill.config import Scenario, load_scenario
from graspfill.errors import ConfigError, DatasetError
from graspfill.grasp.datasets import read_cornell_grasps, read_jacquard_grasps
from graspfill.holes.evaluate import read_labels

FIELD = Path(__file__).resolve().parents[2] / "scenarios" / "field.yaml"
BASE = yaml.safe_load(FIELD.read_text())

numbers = st.one_of(st.sampled_from(ADVERSARIAL_FLOATS), st.floats(), st.integers(-(10**12), 10**12))
leaves = st.one_of(numbers, st.text(max_size=12), st.booleans(), st.none())
values = st.recursive(
    leaves,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=8,
)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for key, child in node.items():
            out += _paths(child, (*prefix, key))
    elif isinstance(node, list):
        for i, child in enumerate(node):
            out += _paths(child, (*prefix, i))
    return out


PATHS = _paths(BASE)


def _finite_everywhere(obj: Any) -> bool:
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_finite_everywhere(v) for v in obj.values())
    if isinstance(obj, list | tuple):
        return all(_finite_everywhere(v) for v in obj)
    return True


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(PATHS), values), min_size=1, max_size=3))
def test_scenario_loader_accepts_or_refuses_with_config_error(tmp_path_factory: Any, edits: list) -> None:
    tried("scenario loader")
    data = copy.deepcopy(BASE)
    for path, value in edits:
        node = data
        try:
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):  # an earlier edit replaced a parent: this one has no place
            continue
    f = tmp_path_factory.mktemp("scenario") / "s.yaml"
    f.write_text(yaml.safe_dump(data))
    try:
        scenario = load_scenario(f)
    except ConfigError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(scenario, Scenario) and _finite_everywhere(scenario.model_dump())


@FUZZ
@given(raw=st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_scenario_loader_on_arbitrary_bytes(tmp_path_factory: Any, raw: bytes) -> None:
    tried("scenario bytes")
    f = tmp_path_factory.mktemp("scenario") / "s.yaml"
    f.write_bytes(raw)
    with contextlib.suppress(ConfigError):
        load_scenario(f)


number_text = st.one_of(
    st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "-0", "0", "1e-320", "", " ", "x", "1,5"]),
    st.floats().map(repr),
    st.integers(-(10**6), 10**6).map(str),
)


def _lines(sep: str, width: int) -> st.SearchStrategy[str]:
    line = st.lists(number_text, min_size=width - 1, max_size=width + 1).map(sep.join)
    return st.lists(line, max_size=9).map("\n".join)


@FUZZ
@given(text=_lines(";", 5) | st.text(max_size=200))
def test_jacquard_reader(tmp_path_factory: Any, text: str) -> None:
    tried("jacquard reader")
    f = tmp_path_factory.mktemp("jacquard") / "0_a_grasps.txt"
    f.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        rectangles = read_jacquard_grasps(f)
    except DatasetError:
        return
    assert all(r.width > 0 and r.height > 0 and math.isfinite(r.width + r.height + r.angle) for r in rectangles)


@FUZZ
@given(text=_lines(" ", 2) | st.text(max_size=200))
def test_cornell_reader(tmp_path_factory: Any, text: str) -> None:
    tried("cornell reader")
    f = tmp_path_factory.mktemp("cornell") / "pcd0001cpos.txt"
    f.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        rectangles = read_cornell_grasps(f)
    except DatasetError:
        return
    assert all(r.width > 0 and r.height > 0 and math.isfinite(r.width + r.height) for r in rectangles)


@FUZZ
@given(text=_lines(" ", 5) | st.text(max_size=200))
def test_yolo_label_reader(tmp_path_factory: Any, text: str) -> None:
    tried("yolo label reader")
    f = tmp_path_factory.mktemp("labels") / "img.txt"
    f.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        boxes = read_labels(f, 128, 96)
    except DatasetError:
        return
    assert all(math.isfinite(sum(b)) and b[2] > b[0] and b[3] > b[1] for b in boxes)
