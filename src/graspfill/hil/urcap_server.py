"""A URCap gripper socket on loopback that answers as the real one does, byte for byte: commands are lines,
replies carry no line end (`ack`, `POS 123`, `FLT 14` in decimal). Options reproduce what a client must survive:
replies split over two TCP segments (inside the number, the hard case), a server that never answers, and a
connection dropped under a command. The fingers behind it are any object with `get(name) -> int` and
`set({name: value})`: the register model of `robotiq_model` for tests, the simulated gripper for a HIL run."""

from __future__ import annotations

import logging
import socket
import threading
import time
from typing import Protocol

from graspfill.hardware.urcap import ACK, REGISTER_MAX, expected_reply

log = logging.getLogger(__name__)


class Fingers(Protocol):
    def get(self, name: str) -> int: ...

    def set(self, values: dict[str, int]) -> None: ...


class UrcapServer:
    """Serve `fingers` on 127.0.0.1 (`port` 0: any free port; see `.port`). Use as a context manager.

    - `split_gap_s`: when set, every reply is sent in two segments, the last byte this many seconds after the rest.
    - `silent`: accept connections and read commands, never answer.
    - `reply_delay_s`: time to answer each command (the URCap's own turnaround).
    - `drop_next`: set to n to close the connection instead of answering the n-th next command.
    """

    def __init__(
        self,
        fingers: Fingers,
        port: int = 0,
        *,
        split_gap_s: float | None = None,
        silent: bool = False,
        reply_delay_s: float = 0.001,
    ) -> None:
        self.fingers = fingers
        self.split_gap_s, self.silent, self.reply_delay_s = split_gap_s, silent, reply_delay_s
        self.drop_next: int | None = None
        self.commands: list[str] = []
        self.connections = 0
        self._listener = socket.create_server(("127.0.0.1", port))
        self.port: int = self._listener.getsockname()[1]
        self._closed = threading.Event()
        self._threads: list[threading.Thread] = []
        self._accepting = threading.Thread(target=self._accept, name="urcap-accept", daemon=True)
        self._accepting.start()

    def __enter__(self) -> UrcapServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._closed.set()
        self._listener.close()
        self._accepting.join(timeout=2.0)
        for t in self._threads:
            t.join(timeout=2.0)

    def _accept(self) -> None:
        self._listener.settimeout(0.05)
        while not self._closed.is_set():
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections += 1
            t = threading.Thread(target=self._serve, args=(conn,), name="urcap-conn", daemon=True)
            self._threads.append(t)
            t.start()

    def _serve(self, conn: socket.socket) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(0.05)
        buffer = b""
        with conn:
            while not self._closed.is_set():
                try:
                    chunk = conn.recv(1024)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buffer += chunk
                while b"\n" in buffer:
                    line, buffer = buffer.split(b"\n", 1)
                    command = line.decode("ascii", errors="replace").strip()
                    self.commands.append(command)
                    if self.drop_next is not None:
                        self.drop_next -= 1
                        if self.drop_next <= 0:
                            self.drop_next = None
                            conn.shutdown(socket.SHUT_RDWR)
                            return
                    reply = None if self.silent else self.answer(command)
                    if reply is not None:
                        self._send(conn, reply.encode("ascii"))

    def answer(self, command: str) -> str | None:
        """The reply to one command line; None (no answer at all) to a line that is no URCap command."""
        kind = expected_reply(command)
        if kind is None:
            log.warning("URCap stand-in: no answer to %r", command)
            return None
        words = command.split()
        if kind == ACK:
            self.fingers.set({n: int(v) for n, v in zip(words[1::2], words[2::2], strict=True)})
            return ACK
        assert words[1] in REGISTER_MAX
        return f"{words[1]} {self.fingers.get(words[1])}"

    def _send(self, conn: socket.socket, reply: bytes) -> None:
        time.sleep(self.reply_delay_s)
        try:
            if self.split_gap_s is None or len(reply) < 2:
                conn.sendall(reply)
                return
            conn.sendall(reply[:-1])
            time.sleep(self.split_gap_s)
            conn.sendall(reply[-1:])
        except OSError:
            pass  # the client went away; it will say so
