"""Fixtures of the hole tests: a tiny drawn YOLO dataset in tmp_path."""

from __future__ import annotations

from pathlib import Path

import pytest
from holes_synth import make_hole_dataset


@pytest.fixture
def hole_dataset(tmp_path: Path) -> Path:
    return make_hole_dataset(tmp_path / "holes")
