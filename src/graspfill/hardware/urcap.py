"""The Robotiq URCap socket protocol (TCP port 63352 on the UR controller), as the gripper speaks it.

A command is one line of text (`SET POS 128 SPE 255 FOR 100 GTO 1\n`, `GET POS\n`). The reply carries NO line end:
`ack` to a SET, `POS 128` to a GET, the value in decimal (`FLT 14` is fault 0x0E). A reply may also arrive split
over two TCP segments, so it is complete only by its content: `ack`, or the register's name and a number that
cannot take another digit (a register's range bounds its digits: `OBJ 3` is whole, `POS 12` may still become
`POS 123`). Nothing here opens a socket: `robotiq.py` is the client, `graspfill.hil.urcap_server` a stand-in.
"""

from __future__ import annotations

import enum
import re

PORT = 63352

REGISTER_MAX = {
    "ACT": 1,  # activation request (echo)
    "GTO": 1,  # go to the requested position (echo)
    "ATR": 1,  # automatic release
    "ADR": 1,  # automatic release direction
    "STA": 3,  # gSTA: 0 reset, 1 activating, 3 activation complete
    "OBJ": 3,  # gOBJ: 0 moving, 1 contact while opening, 2 contact while closing, 3 at the requested position
    "FLT": 15,  # gFLT: fault code, 0 none
    "POS": 255,  # gPO: actual position
    "PRE": 255,  # gPR: echo of the requested position
    "SPE": 255,  # speed request
    "FOR": 255,  # force request
    "COU": 255,  # motor current
}
"""Every register the URCap socket reads or writes, with its largest value."""

ACK = "ack"


class Reply(enum.Enum):
    """How much of a reply a buffer holds."""

    PARTIAL = "partial"
    """A proper beginning of the expected reply: read on."""
    MAYBE = "maybe"
    """A whole reply unless another digit follows: read on for a short grace period, then take it."""
    COMPLETE = "complete"
    WRONG = "wrong"
    """Not the reply to this command."""


_NUMBER = re.compile(r"[0-9]+")


def expected_reply(command: str) -> str | None:
    """The reply's first word for `command`: `ack` for a SET, the register's name for a GET, None if malformed."""
    words = command.split()
    if len(words) == 2 and words[0] == "GET" and words[1] in REGISTER_MAX:
        return words[1]
    if len(words) >= 3 and len(words) % 2 == 1 and words[0] == "SET":
        names, values = words[1::2], words[2::2]
        if all(n in REGISTER_MAX for n in names) and all(_NUMBER.fullmatch(v) for v in values):
            return ACK
    return None


def classify(expected: str, data: bytes) -> Reply:
    """How far `data` (everything received since the command was sent) is the reply that starts with `expected`.

    A trailing line end is accepted (and ends the reply) in case a URCap version sends one."""
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        return Reply.WRONG
    ended = text.endswith(("\n", "\r"))
    text = text.rstrip("\r\n")
    if expected == ACK:
        if text == ACK:
            return Reply.COMPLETE
        return Reply.PARTIAL if ACK.startswith(text) and not ended else Reply.WRONG
    head = expected + " "
    if len(text) <= len(head):
        return Reply.PARTIAL if head.startswith(text) and not ended else Reply.WRONG
    if not text.startswith(head) or not _NUMBER.fullmatch(digits := text[len(head) :]):
        return Reply.WRONG
    largest = REGISTER_MAX[expected]
    if int(digits) > largest:
        return Reply.WRONG
    if ended or len(digits) >= len(str(largest)) or int(digits) * 10 > largest:
        return Reply.COMPLETE  # no digit can follow (a one-digit register's value is always whole)
    return Reply.MAYBE


def parse_value(expected: str, data: bytes) -> int:
    """The register value of a complete GET reply (decimal)."""
    return int(data.decode("ascii").split()[1])
