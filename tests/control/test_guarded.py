"""Checked moves outside a cycle (control.guarded): a protective stop is a project error with its cause."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import CELL, GEOMETRY, FakeRobot

from graspfill import errors
from graspfill.control.guarded import CheckedMoves
from graspfill.frames import make_transform


def test_a_protective_stop_on_a_checked_move_is_a_one_line_project_error() -> None:
    robot = FakeRobot(stop_after_moves=1)
    moves = CheckedMoves.for_cell(robot, CELL, GEOMETRY)
    target = make_transform(np.diag([1.0, -1.0, -1.0]), (0.18, -0.15, 0.40))
    with pytest.raises(errors.ProtectiveStop, match=r"protective stop during step 'calibration_view'.*clear the stop"):
        moves.move_to(target, 0.1, 1.0)
    assert isinstance(errors.ProtectiveStop("x"), errors.GraspfillError)  # what the CLI prints as one line
