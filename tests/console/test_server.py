"""The console's server on a real loopback socket: the token on every request, commands working the gate."""

from __future__ import annotations

import json
import threading

import httpx
import numpy as np
import pytest

from graspfill.console.board import Board, face_map
from graspfill.console.server import ConsoleServer
from graspfill.console.session import check_exposure
from graspfill.control.chain import BaseHole
from graspfill.control.operator import OperatorGate
from graspfill.control.types import Step
from graspfill.errors import ConfigError

HEADERS = {"X-Graspfill-Console": "1"}


@pytest.fixture
def served():
    board, gate = Board(), OperatorGate(step_mode=True, poll_s=0.01)
    server = ConsoleServer(board, gate, "127.0.0.1", 0, token="s3cret").start()
    yield board, gate, server.url
    server.close()


def test_every_request_needs_the_token_and_every_command_the_console_header(served) -> None:
    _, gate, url = served
    assert httpx.get(url).status_code == 401
    assert httpx.get(url + "state?token=wrong").status_code == 401
    assert httpx.get(url + "events", headers={"Authorization": "Bearer nope"}).status_code == 401
    assert httpx.get(url + "?token=s3cret").text.startswith("<!doctype html>")
    assert httpx.post(url + "pause?token=s3cret").status_code == 403  # no console header: another site's form
    assert not gate.view().paused
    reply = httpx.post(url + "pause", headers={**HEADERS, "Authorization": "Bearer s3cret"})
    assert reply.status_code == 200 and reply.json()["status"] == "paused" and gate.view().paused


def test_a_confirmation_lets_the_motion_shown_start(served) -> None:
    _, gate, url = served
    step = Step(name="above_pick", action="move", T_base_tool=np.eye(4), speed=0.1)
    done = threading.Event()
    threading.Thread(target=lambda: (gate.before_motion(step), done.set()), daemon=True).start()
    with httpx.stream("GET", url + "events?token=s3cret", timeout=5) as events:
        for line in events.iter_lines():
            if line.startswith("data: ") and json.loads(line[6:])["waiting"]:
                waiting = json.loads(line[6:])["waiting"]
                break
    assert waiting["name"] == "above_pick" and waiting["target_mm"] == [0.0, 0.0, 0.0]
    wrong = httpx.post(url + "confirm?token=s3cret", headers=HEADERS, json={"motion": waiting["awaiting"] + 1})
    assert wrong.status_code == 409 and not done.is_set()
    ok = httpx.post(url + "confirm?token=s3cret", headers=HEADERS, json={"motion": waiting["awaiting"]})
    assert ok.status_code == 200 and done.wait(2)


def test_beyond_loopback_a_token_is_required() -> None:
    with pytest.raises(ConfigError, match="--console-token"):
        check_exposure("0.0.0.0", None)
    check_exposure("0.0.0.0", "t")
    check_exposure("127.0.0.1", None)


def test_the_face_map_is_the_face_as_seen_from_the_robot() -> None:
    inward = np.array([1.0, 0.0, 0.0])
    holes = [BaseHole(np.array([0.4, y, z]), inward, 0.045) for y, z in ((0.1, 0.2), (-0.1, 0.2), (0.0, 0.3))]
    left, right, top = face_map(holes)
    assert left.x_mm == pytest.approx(-100.0) and right.x_mm == pytest.approx(100.0)
    assert left.x_mm < 0 < right.x_mm and top.y_mm > left.y_mm == pytest.approx(right.y_mm)
    assert top.diameter_mm == pytest.approx(45.0)
