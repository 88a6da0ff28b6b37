"""The run's operator hold as the CLI builds it: --step asks on the terminal without a console."""

from __future__ import annotations

import io

import numpy as np
import pytest
from typer.testing import CliRunner

from graspfill.cli.job import _ask_on_terminal
from graspfill.cli.main import app
from graspfill.console.session import ConsoleOptions, Operator
from graspfill.control.types import Step
from graspfill.errors import ConfigError

STEP = Step(name="above_pick", action="move", T_base_tool=np.eye(4), speed=0.25)


@pytest.mark.parametrize(("answer", "go"), [("y\n", True), ("n\n", False), ("\n", False), ("", False)])
def test_step_on_the_terminal_is_a_yes_no_prompt_and_no_answer_is_no(monkeypatch, capsys, answer, go) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(answer))
    assert _ask_on_terminal(STEP) is go
    assert "next motion: above_pick" in capsys.readouterr().err  # stdout carries only results


def test_step_without_a_console_needs_a_prompt_and_with_one_confirms_there() -> None:
    with pytest.raises(ConfigError, match="--step needs"):
        Operator(ConsoleOptions(step=True))
    assert Operator(ConsoleOptions(step=True), ask=lambda step: True).gate.step_mode
    with Operator(ConsoleOptions(port=0, step=True), ask=lambda step: True) as operator:
        assert operator.url is not None and operator.gate._ask is None  # the console's Confirm, not the prompt


def test_step_and_console_are_refused_for_a_run_that_moves_nothing() -> None:
    result = CliRunner().invoke(app, ["run", "--dry-run", "--step"])
    assert result.exit_code != 0
    assert "--step and --console are for a run that moves" in str(result.exception or result.output)
