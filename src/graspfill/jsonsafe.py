"""JSON-safe values: numpy arrays and scalars as lists and numbers, paths as text, NaN and infinity as null."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def jsonable(obj: Any) -> Any:
    """JSON-ready copy: numpy scalars/arrays and paths converted, NaN/inf written as null (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy array or scalar, without importing numpy
        return jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def to_json(obj: Any) -> str:
    """JSON text of results with numpy values converted and NaN/inf written as null."""
    return json.dumps(jsonable(obj), indent=2)
