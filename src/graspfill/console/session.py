"""The operator's hold on one run: the gate the controller asks before each motion and, with `--console`, the
board the page shows and the server that serves it."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from graspfill.addresses import is_loopback
from graspfill.console.board import Board
from graspfill.control.operator import Ask, OperatorGate
from graspfill.control.records import CycleEvent, Hooks, RunReport
from graspfill.errors import ConfigError

if TYPE_CHECKING:
    from graspfill.console.server import ConsoleServer

TOKEN_ENV = "GRASPFILL_CONSOLE_TOKEN"


def check_exposure(host: str, token: str | None) -> None:
    """Refuse to serve beyond loopback without a token: the console moves the robot (Resume, Confirm)."""
    if not is_loopback(host) and not token:
        raise ConfigError(
            f"the console on {host} would let anyone on the network resume or confirm motions: "
            f"pass --console-token (or {TOKEN_ENV}), or serve on 127.0.0.1"
        )


@dataclass(frozen=True)
class ConsoleOptions:
    port: int | None = None
    """Serve the console on this port (0: any free one); None: no console."""
    host: str = "127.0.0.1"
    token: str | None = None
    step: bool = False
    """Ask the operator to confirm each motion before it starts (in the console, else by `ask`)."""

    def check(self) -> None:
        """Refuse options that cannot work, before anything is connected."""
        if self.port is not None:
            check_exposure(self.host, self.token)


class Operator:
    """Pause, resume, stop and `--step` for one run; `close()` when the run is over."""

    def __init__(self, options: ConsoleOptions, ask: Ask | None = None) -> None:
        options.check()
        with_console = options.port is not None
        if options.step and not with_console and ask is None:
            raise ConfigError("--step needs a terminal to ask on, or --console PORT to confirm in")
        self.gate = OperatorGate(step_mode=options.step, ask=None if with_console else ask)
        self.board = Board() if with_console else None
        self.server: ConsoleServer | None = None
        if self.board is not None and options.port is not None:
            try:
                from graspfill.console.server import ConsoleServer
            except ImportError as exc:
                raise ConfigError(f"--console needs the console extra (graspfill[console]): {exc}") from None
            self.server = ConsoleServer(self.board, self.gate, options.host, options.port, options.token).start()

    @property
    def url(self) -> str | None:
        return None if self.server is None else self.server.url

    def hooks(self, base: Hooks, clock: Callable[[], float]) -> Hooks:
        """`base` with the gate, and the board fed by every hook; `clock` is the robot's (read on the run's
        thread only)."""
        board = self.board
        if board is None:
            return replace(base, gate=self.gate)
        self.gate.observe(lambda step: board.on_motion(step, clock()), lambda: board.on_wait(clock()))

        def after_lift(event: CycleEvent) -> Mapping[str, Any] | None:
            board.after_lift(event)
            return base.after_lift(event) if base.after_lift else None

        return replace(
            base,
            gate=self.gate,
            after_lift=after_lift,
            on_holes=_both(base.on_holes, board.on_holes),
            on_detections=_both(base.on_detections, board.on_detections),
            on_outcome=_both(base.on_outcome, board.on_outcome),
        )

    def note(self, message: str) -> None:
        if self.board is not None:
            self.board.note(message)

    def finished(self, report: RunReport) -> None:
        if self.board is not None:
            self.board.finished(report)

    def close(self) -> None:
        if self.server is not None:
            self.server.close()

    def __enter__(self) -> Operator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _both(first: Callable[..., None] | None, second: Callable[..., None]) -> Callable[..., None]:
    if first is None:
        return second

    def call(*args: Any) -> None:
        first(*args)
        second(*args)

    return call
