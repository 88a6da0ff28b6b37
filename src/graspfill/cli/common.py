"""Helpers shared by the CLI modules: printing results and JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

console = Console(stderr=True)
"""Progress and human-readable messages go to stderr, so stdout carries only results (JSON)."""


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def to_json(obj: Any) -> str:
    """JSON text of results with numpy values converted and NaN/inf written as null."""
    return json.dumps(_jsonable(obj), indent=2)


def emit_json(obj: Any, out: Path | None = None) -> None:
    """Print JSON on stdout and, when `out` is given, write it there too."""
    text = to_json(obj)
    print(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n", encoding="utf-8")
