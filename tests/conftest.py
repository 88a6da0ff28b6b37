"""Shared test setup: offline-safe environment before any heavy import, and a socket guard fixture."""

from __future__ import annotations

import os
import socket
import tempfile

import pytest

os.environ.setdefault("GRASPFILL_CACHE_DIR", os.path.join(tempfile.gettempdir(), "graspfill-tests"))

from graspfill._runtime import configure

configure()


@pytest.fixture
def no_network(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail any attempt to open a non-loopback connection (proves a code path is offline-safe)."""
    real_connect = socket.socket.connect

    def guarded(self: socket.socket, address: object) -> object:
        host = address[0] if isinstance(address, tuple) else address
        if isinstance(host, str) and (host.startswith("127.") or host in ("localhost", "::1")):
            return real_connect(self, address)
        if self.family == socket.AF_UNIX:
            return real_connect(self, address)
        raise OSError(f"network access attempted in a test that forbids it: {address!r}")

    def no_dns(*args: object, **kwargs: object) -> object:
        host = args[0] if args else kwargs.get("host")
        if host in ("localhost", "127.0.0.1", "::1", None):
            return real_getaddrinfo(*args, **kwargs)
        raise OSError(f"DNS lookup attempted in a test that forbids it: {host!r}")

    real_getaddrinfo = socket.getaddrinfo
    monkeypatch.setattr(socket.socket, "connect", guarded)
    monkeypatch.setattr(socket, "getaddrinfo", no_dns)


@pytest.fixture(scope="session")
def short_field_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One short scored run in the field cell of seed 1 (one cycle, 12 calibration views), its run log served
    live as well: a websocket client connects while it runs and keeps what the server advertised. Shared by the
    runner's and the run log's tests (about 45 s on 2 cores)."""
    import json
    import re
    from pathlib import Path

    from websockets.sync.client import connect

    from graspfill.hw_runner import LogOptions
    from graspfill.runlog.writer import Live
    from graspfill.runner import run_job

    out = tmp_path_factory.mktemp("short-run") / "run"
    advertised: dict[str, str] = {}

    def progress(message: str) -> None:
        found = re.search(r"ws://127\.0\.0\.1:(\d+)", message)
        if found is None:
            return
        with connect(f"ws://127.0.0.1:{found.group(1)}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            for _ in range(5):
                reply = json.loads(ws.recv(timeout=10))
                if reply.get("op") == "advertise":
                    advertised.update({c["topic"]: c["schemaName"] for c in reply["channels"]})
                    return

    root = Path(__file__).resolve().parents[1]
    log = LogOptions(file=True, live=Live(port=0))
    record = run_job(
        root / "scenarios" / "field.yaml", 1, out, max_cycles=1, calib_views=12, log=log, progress=progress
    )
    return {"out": out, "record": record, "advertised": advertised}
