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
