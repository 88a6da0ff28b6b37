"""The operator's hold on a run: pause after the current motion, resume, stop, and confirm each motion (`--step`).

The step runner asks a `MotionGate` before each motion (a move or a gripper action) starts, after that motion's
safety checks have passed: the operator is shown, and confirms, a motion the checks have accepted, and a gate can
only hold a motion back or end the run; it never makes a refused motion run.

A stop takes effect before the next motion that does not start at the hole (`may_stop_before`): a cartridge half
in a hole, or fingers closed on its rear end, is no place to leave, so the fill runs on to its retract first. The
cycle then puts a held cartridge back where it was picked and the run goes home (`cycle.py`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from graspfill.control.types import Step, StepName

AT_THE_HOLE = frozenset(
    {
        StepName.INSERT, StepName.RELEASE, StepName.LET_GO, StepName.BACK_OFF, StepName.OPEN_FOR_REAR,
        StepName.TURN_FOR_REAR, StepName.BEHIND_REAR, StepName.TAKE_REAR, StepName.CLOSE_ON_REAR, StepName.SLIDE_IN,
        StepName.RELEASE_IN_HOLE, StepName.OPEN_WIDE, StepName.CLEAR_REAR, StepName.CLOSE_FOR_PUSH,
        StepName.PUSH_NEAR, StepName.PUSH, StepName.RETRACT, StepName.BACK_OUT, StepName.OPEN_AFTER_MISS,
        StepName.OPEN_TO_TAKE_FURTHER_IN, StepName.CLOSE_FURTHER_IN,
    }
)  # fmt: skip
"""The steps that start with the cartridge or the fingers in a hole's mouth: from the insertion to the retract."""


def may_stop_before(step: Step) -> bool:
    """Whether a run may stop before `step` (it does not start at the hole)."""
    return step.name not in AT_THE_HOLE and not step.name.startswith("take_further_in")


class StopRequested(Exception):
    """The operator asked the run to stop, raised by a gate before a motion starts. `in_place`: end the run with
    the arm where it is (a motion refused while the run was already stopping, or at the hole)."""

    def __init__(self, reason: str, in_place: bool = False) -> None:
        super().__init__(reason)
        self.reason = reason
        self.in_place = in_place


class MotionGate(Protocol):
    """Asked by the step runner before each motion starts; may block (paused, awaiting confirmation) and raises
    `StopRequested` to end the run."""

    def before_motion(self, step: Step) -> None: ...


Ask = Callable[[Step], bool]
"""Asks the operator whether a motion may start (True: go), e.g. a yes/no prompt on the terminal."""


@dataclass(frozen=True)
class GateView:
    """What the gate is doing, for a console to show."""

    paused: bool
    stop_requested: bool
    stopping: bool
    step_mode: bool
    held: bool
    """The run is waiting in the gate (paused, or for a confirmation)."""
    next_step: Step | None
    """The motion waiting in the gate (or the last let through)."""
    awaiting: int | None
    """The number of the motion awaiting the operator's confirmation (`confirm(number)`), or None."""


class OperatorGate:
    """A `MotionGate` worked from another thread (a console) or a prompt: pause, resume, stop, and with
    `step_mode` a confirmation of each motion, by `ask` (a prompt, on the run's thread) or by `confirm` (from a
    console; a stop asked for while a motion awaits confirmation refuses it)."""

    def __init__(
        self,
        step_mode: bool = False,
        ask: Ask | None = None,
        on_motion: Callable[[Step], None] | None = None,
        on_wait: Callable[[], None] | None = None,
        poll_s: float = 0.2,
    ) -> None:
        self.step_mode, self._ask = step_mode, ask
        self._on_motion, self._on_wait, self._poll_s = on_motion, on_wait, poll_s
        self._cond = threading.Condition()
        self._paused = False
        self._stop_reason: str | None = None
        self._stop_presses = 0
        self._stopping = False
        self._held = False
        self._next: Step | None = None
        self._number = 0
        self._awaiting: int | None = None
        self._confirmed: int | None = None

    def observe(self, on_motion: Callable[[Step], None] | None, on_wait: Callable[[], None] | None = None) -> None:
        """Call `on_motion` as each motion is let through, `on_wait` every `poll_s` while one is held (both on
        the run's thread, so they may read its devices)."""
        self._on_motion, self._on_wait = on_motion, on_wait

    def pause(self) -> None:
        with self._cond:
            self._paused = True
            self._cond.notify_all()

    def resume(self) -> None:
        with self._cond:
            self._paused = False
            self._cond.notify_all()

    def request_stop(self, reason: str = "stopped by the operator") -> None:
        """Stop the run before its next motion that may be stopped before (a pause is lifted for it)."""
        with self._cond:
            if self._stop_reason is None:
                self._stop_reason = reason
            self._stop_presses += 1
            self._paused = False
            self._cond.notify_all()

    def confirm(self, number: int) -> bool:
        """Let motion `number` (as `view().awaiting` showed it) start; False when it is not the one waiting."""
        with self._cond:
            if self._awaiting != number:
                return False
            self._confirmed = number
            self._cond.notify_all()
            return True

    def view(self) -> GateView:
        with self._cond:
            return GateView(
                paused=self._paused,
                stop_requested=self._stop_reason is not None,
                stopping=self._stopping,
                step_mode=self.step_mode,
                held=self._held,
                next_step=self._next,
                awaiting=self._awaiting,
            )

    def before_motion(self, step: Step) -> None:
        with self._cond:
            self._number += 1
            number, self._next, presses = self._number, step, self._stop_presses
        confirmed = not (self.step_mode and self._ask is None)  # else: by `confirm`, from a console
        while True:
            with self._cond:
                confirmed = confirmed or self._confirmed == number
                go = self._decide(step, number, confirmed, presses)
                self._held = not go
            if go:
                break
            if self._on_wait is not None:
                self._on_wait()
            with self._cond:
                self._cond.wait(self._poll_s)
        if self.step_mode and self._ask is not None and not self._ask(step):
            self._refused(step, f"the operator refused the motion '{step.name}'")
        if self._on_motion is not None:
            self._on_motion(step)

    def _decide(self, step: Step, number: int, confirmed: bool, presses: int) -> bool:
        """Under the lock: whether motion `number` may start now (False: wait); raises to stop. `presses`: the
        stop requests made before it came to the gate (one made while it awaits confirmation refuses it)."""
        self._awaiting = None if confirmed else number
        if self._stop_reason is not None and not self._stopping and may_stop_before(step):
            self._stopping, self._awaiting, self._held = True, None, False
            raise StopRequested(self._stop_reason)
        if not confirmed and self._stop_presses > presses:
            # Refused while the run is already stopping, or at the hole: the arm stays where it is.
            self._stopping, self._awaiting, self._held = True, None, False
            raise StopRequested(f"{self._stop_reason}: the motion '{step.name}' was refused", in_place=True)
        return confirmed and not self._paused

    def _refused(self, step: Step, reason: str) -> None:
        with self._cond:
            in_place = self._stopping or not may_stop_before(step)
            self._stopping = True
            if self._stop_reason is None:
                self._stop_reason = reason
        raise StopRequested(reason, in_place=in_place)
