"""The operator console of a short simulated run, in a real headless Chromium (Debian's, driven by Playwright).

One run of the lab cell (6 calibration views, up to 2 cycles) is watched and worked from the page: the face map
appears with every hole pending, Pause holds the robot after its current motion (the simulated robot's clock
stands still) until Resume, a hole turns charged, and Stop with a cartridge in the hand ends the run with the
cartridge put back (the judge says where it lies) and the arm at home.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from graspfill.console.browser import chromium_path
from graspfill.control.operator import AT_THE_HOLE

pytest.importorskip("playwright", reason="playwright (the dev extra) is not installed: bash scripts/setup.sh")
from playwright.sync_api import TimeoutError as PlaywrightTimeout

if chromium_path() is None:
    pytest.skip("Debian's chromium is not installed: bash scripts/setup.sh installs it", allow_module_level=True)

LAB = Path(__file__).resolve().parents[2] / "scenarios" / "lab.yaml"


def _clock(page) -> float:
    return float(page.evaluate("() => state.robot_s"))


def _held_still(page, seconds: float = 1.0) -> float:
    """The robot's clock, read on the page over `seconds` while the run waits in the gate: it must not move."""
    try:
        page.wait_for_function("() => state && state.waiting !== null && state.status === 'paused'", timeout=120_000)
    except PlaywrightTimeout:
        raise AssertionError(f"not held: {page.evaluate('() => JSON.stringify(state)')}") from None
    time.sleep(0.3)  # the gate reads the clock as it starts to hold, then every 0.2 s
    first, wall = _clock(page), float(page.evaluate("() => state.wall_s"))
    time.sleep(seconds)
    page.wait_for_function(f"() => state.wall_s > {wall + seconds * 0.8}")  # fresh snapshots came meanwhile
    assert _clock(page) == first, "the robot's clock advanced while paused"
    return first


@pytest.mark.slow
def test_the_console_shows_the_run_and_pause_resume_and_stop_work_the_robot(tmp_path: Path) -> None:
    from graspfill.console.browser import headless_chromium
    from graspfill.console.session import ConsoleOptions, Operator
    from graspfill.runner import run_job

    result: dict = {}
    with Operator(ConsoleOptions(port=0)) as operator:
        assert operator.url is not None
        run = threading.Thread(
            target=lambda: result.setdefault(
                "record", run_job(LAB, 0, tmp_path / "run", max_cycles=2, calib_views=6, operator=operator)
            ),
            daemon=True,
        )
        run.start()
        with headless_chromium() as browser:
            page = browser.new_page()
            page.goto(operator.url)
            # The face map, as soon as the face is surveyed: pause there, before the first pick.
            page.wait_for_selector("circle.hole", timeout=120_000)
            page.click("#pause")
            paused_at = _held_still(page)
            states = page.eval_on_selector_all("circle.hole", "cs => cs.map(c => c.dataset.state)")
            assert len(states) >= 2 and set(states) == {"pending"}
            assert page.text_content("#waiting").startswith("held before: ")
            page.click("#resume")
            page.wait_for_function(f"() => state.robot_s > {paused_at}", timeout=60_000)
            # The first cycle charges its hole.
            page.wait_for_selector("circle.hole[data-state='charged']", timeout=180_000)
            assert page.text_content("#charged") == "1"
            # The next cartridge in the hand: pause, then stop from there.
            page.wait_for_function("() => state.in_hand && state.cycle === 1", timeout=120_000)
            page.click("#pause")
            _held_still(page, 0.5)
            held_before = page.evaluate("() => state.waiting.name")
            assert held_before not in AT_THE_HOLE and page.text_content("#in-hand") == "cartridge", held_before
            assert page.locator("circle.hole[data-state='charging']").count() == 1
            page.click("#stop")
            page.wait_for_function("() => state.status === 'finished'", timeout=120_000)
            assert "put back" in page.text_content("#finished")
            assert page.locator("circle.hole[data-state='charging']").count() == 0
        run.join(60)
    record = result["record"]
    summary, last = record["summary"], record["cartridges"][-1]
    assert summary["stop_kind"] == "operator_stop" and "stopped from the console" in summary["stopped"]
    assert last["failure"] == "operator_stop" and last["back_on_platform"] is True, last
    assert summary["end_from_home_mm"] < 2.0
    assert summary["attempts"] == 1 and summary["fill_success_rate"] == 1.0  # the stopped cycle is not counted


def test_with_step_the_page_shows_the_motion_waiting_and_confirm_lets_it_start() -> None:
    import numpy as np

    from graspfill.console.board import Board
    from graspfill.console.browser import headless_chromium
    from graspfill.console.server import ConsoleServer
    from graspfill.control.operator import OperatorGate
    from graspfill.control.types import Step
    from graspfill.frames import make_transform

    board, gate = Board(), OperatorGate(step_mode=True, poll_s=0.02)
    gate.observe(lambda step: board.on_motion(step, robot_s=1.5))
    step = Step(name="above_pick", action="move", T_base_tool=make_transform(np.eye(3), (0.1, -0.3, 0.25)), speed=0.8)
    let_through = threading.Event()
    threading.Thread(target=lambda: (gate.before_motion(step), let_through.set()), daemon=True).start()
    server = ConsoleServer(board, gate, "127.0.0.1", 0, token="t0ken").start()
    try:
        with headless_chromium() as browser:
            page = browser.new_page()
            page.goto(server.url + "?token=t0ken")
            page.wait_for_selector("#confirm:not([disabled])", timeout=20_000)
            assert page.text_content("#status") == "awaiting confirmation"
            assert "above_pick" in page.text_content("#waiting") and "(+0.100, -0.300, +0.250)" in page.text_content(
                "#waiting"
            )
            assert not let_through.is_set()
            page.click("#confirm")
            assert let_through.wait(5)
            page.wait_for_function("() => state.motion && state.motion.name === 'above_pick' && !state.waiting")
    finally:
        server.close()
