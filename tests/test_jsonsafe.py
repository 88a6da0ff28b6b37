"""JSON-safe values: numpy, paths and non-finite numbers in strict JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from graspfill.jsonsafe import jsonable, to_json


def test_numpy_paths_and_non_finite_numbers_become_strict_json() -> None:
    value = {
        "array": np.array([[1.0, np.nan], [np.inf, 2.0]]),
        "scalars": (np.float64(0.5), np.int64(3), np.bool_(True)),
        "path": Path("runs") / "0001",
        "nan": math.nan,
        7: -math.inf,
        "nested": [{"x": np.float32(1.5)}],
    }
    plain = jsonable(value)
    assert plain == {
        "array": [[1.0, None], [None, 2.0]],
        "scalars": [0.5, 3, True],
        "path": str(Path("runs") / "0001"),
        "nan": None,
        "7": None,
        "nested": [{"x": 1.5}],
    }
    assert type(plain["scalars"][1]) is int
    assert json.loads(to_json(value)) == plain  # strict: json.loads would take NaN, so check the text too
    assert "NaN" not in to_json(value) and "Infinity" not in to_json(value)
