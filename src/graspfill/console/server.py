"""The operator console's web server: a Starlette app served by uvicorn on a background thread.

`GET /` is the page (`static/console.html`, plain HTML and JS), `GET /events` streams the board's snapshot as
server-sent events, `GET /state` is one snapshot, `GET /image.jpg` the latest wrist-camera image with its
detections; `POST /pause`, `/resume`, `/stop` and `/confirm` work the run's gate. With a token, every request
(the event stream too) must carry it (`?token=` or `Authorization: Bearer`); a POST must also carry the header
`X-Graspfill-Console`, which a page of another site cannot send without the server's leave (no CORS here).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import threading
import time
from collections.abc import AsyncIterator
from importlib import resources
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Route
from starlette.types import ASGIApp, Receive, Scope, Send

from graspfill.console.board import Board
from graspfill.console.session import check_exposure
from graspfill.control.operator import OperatorGate
from graspfill.errors import ConfigError

POST_HEADER = "x-graspfill-console"
STREAM_PERIOD_S = 0.1


class TokenGuard:
    """ASGI middleware: every HTTP request carries the token, and every POST the console's header."""

    def __init__(self, app: ASGIApp, token: str | None) -> None:
        self.app, self.token = app, token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            request = Request(scope)
            problem = self._problem(request)
            if problem is not None:
                await JSONResponse({"error": problem[1]}, status_code=problem[0])(scope, receive, send)
                return
        await self.app(scope, receive, send)

    def _problem(self, request: Request) -> tuple[int, str] | None:
        if self.token:
            given = request.query_params.get("token", "")
            bearer = request.headers.get("authorization", "")
            if bearer.lower().startswith("bearer "):
                given = bearer[7:]
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return 401, "missing or wrong console token"
        if request.method == "POST" and request.headers.get(POST_HEADER) != "1":
            return 403, f"a console command needs the header {POST_HEADER}: 1"
        return None


def console_app(
    board: Board, gate: OperatorGate, token: str | None = None, closing: threading.Event | None = None
) -> ASGIApp:
    """The console's ASGI app for `board` and `gate`; event streams end when `closing` is set."""
    page = resources.files("graspfill.console").joinpath("static/console.html").read_text(encoding="utf-8")
    closing = closing or threading.Event()

    def snapshot() -> dict[str, Any]:
        return board.snapshot(gate.view())

    async def index(request: Request) -> Response:
        return HTMLResponse(page, headers={"Cache-Control": "no-store"})

    async def state(request: Request) -> Response:
        return JSONResponse(snapshot())

    async def image(request: Request) -> Response:
        jpeg, number = board.image()
        if jpeg is None:
            return Response(status_code=204)
        return Response(jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store", "X-Image": str(number)})

    async def events(request: Request) -> Response:
        async def stream() -> AsyncIterator[str]:
            last, quiet_since = "", time.monotonic()
            while not closing.is_set() and not await request.is_disconnected():
                text = json.dumps(snapshot())
                if text != last:
                    last, quiet_since = text, time.monotonic()
                    yield f"data: {text}\n\n"
                elif time.monotonic() - quiet_since > 10.0:
                    quiet_since = time.monotonic()
                    yield ": still here\n\n"  # a comment: keeps proxies from closing a quiet stream
                await asyncio.sleep(STREAM_PERIOD_S)

        return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"})

    async def pause(request: Request) -> Response:
        gate.pause()
        return JSONResponse(snapshot())

    async def resume(request: Request) -> Response:
        gate.resume()
        return JSONResponse(snapshot())

    async def stop(request: Request) -> Response:
        gate.request_stop("stopped from the console")
        return JSONResponse(snapshot())

    async def confirm(request: Request) -> Response:
        try:
            number = int((await request.json())["motion"])
        except (ValueError, KeyError, TypeError):
            return JSONResponse({"error": 'send {"motion": N}, N the number of the motion shown'}, status_code=400)
        if not gate.confirm(number):
            return JSONResponse({"error": f"motion {number} is not the one awaiting confirmation"}, status_code=409)
        return JSONResponse(snapshot())

    app = Starlette(
        routes=[
            Route("/", index),
            Route("/state", state),
            Route("/image.jpg", image),
            Route("/events", events),
            Route("/pause", pause, methods=["POST"]),
            Route("/resume", resume, methods=["POST"]),
            Route("/stop", stop, methods=["POST"]),
            Route("/confirm", confirm, methods=["POST"]),
        ],
    )
    return TokenGuard(app, token)


class ConsoleServer:
    """uvicorn serving the console of `board` and `gate` on a background thread; `port` 0 takes a free one (see
    `port` once started). Refuses, before listening, an address beyond loopback without a token."""

    def __init__(
        self, board: Board, gate: OperatorGate, host: str = "127.0.0.1", port: int = 8765, token: str | None = None
    ) -> None:
        import uvicorn

        check_exposure(host, token)
        self._closing = threading.Event()
        app = console_app(board, gate, token, self._closing)
        config = uvicorn.Config(
            app, host=host, port=port, log_level="warning", access_log=False, timeout_graceful_shutdown=1
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, name="graspfill-console", daemon=True)
        self.host = host

    def start(self, timeout: float = 10.0) -> ConsoleServer:
        self._thread.start()
        end = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > end:
                raise ConfigError(f"the console could not listen on {self.host} (is the port free?)")
            time.sleep(0.02)
        return self

    @property
    def port(self) -> int:
        return int(self._server.servers[0].sockets[0].getsockname()[1])

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def close(self) -> None:
        self._closing.set()
        self._server.should_exit = True
        self._thread.join(5.0)
