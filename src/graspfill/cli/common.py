"""Helpers shared by the CLI modules: printing results and JSON."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer
from rich.console import Console

from graspfill.jsonsafe import to_json

console = Console(stderr=True)
"""Progress and human-readable messages go to stderr, so stdout carries only results (JSON)."""


TRUST_PICKLED_HELP = (
    "Load a pickled ultralytics .pt hole model. A pickle can run any code it holds: only for a file from a source "
    "you trust (convert it once with `graspfill holes convert`)."
)


def finite(
    lo: float | None = None, hi: float | None = None, *, above: float | None = None
) -> Callable[[float | None], float | None]:
    """A Typer callback refusing a float option that is NaN, infinite or outside [lo, hi] (or not above `above`);
    click's own ranges let NaN through, since every comparison with NaN is false."""
    bounds = [f">= {lo}" if lo is not None else "", f"<= {hi}" if hi is not None else ""]
    bounds.append(f"> {above}" if above is not None else "")
    wanted = " and ".join(b for b in bounds if b) or "any finite value"

    def check(value: float | None) -> float | None:
        if value is None:
            return value
        ok = math.isfinite(value) and (lo is None or value >= lo) and (hi is None or value <= hi)
        if not ok or (above is not None and not value > above):
            raise typer.BadParameter(f"must be a finite number {wanted}, got {value}")
        return value

    return check


def emit_json(obj: Any, out: Path | None = None) -> None:
    """Print JSON on stdout and, when `out` is given, write it there too."""
    text = to_json(obj)
    print(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n", encoding="utf-8")


REMOTE_HELP = "HOST:PORT of `graspfill serve`: detect there instead of in this process."
TOKEN_FILE_HELP = "File holding the bearer token of the --remote service."
TLS_CA_HELP = "PEM CA that signed the --remote service's certificate: connect with TLS."
TLS_CERT_HELP = "PEM certificate of this client, for a --remote service that asks for mutual TLS (with --tls-key)."
TLS_KEY_HELP = "PEM private key of --tls-cert."


def remote_service(
    remote: str | None,
    token_file: Path | None = None,
    tls_ca: Path | None = None,
    tls_cert: Path | None = None,
    tls_key: Path | None = None,
) -> Any:
    """A `graspfill.service.client.Remote` from the CLI's remote options (None without --remote); the token and
    certificate files are read here once, so a wrong path fails before anything runs."""
    from graspfill.errors import InputError

    if remote is None:
        given = [n for n, v in (("token-file", token_file), ("tls-ca", tls_ca), ("tls-cert", tls_cert)) if v]
        if given:
            raise InputError(f"--{given[0]} is for a --remote service; give --remote HOST:PORT")
        return None
    from graspfill.service.client import Remote

    spec = Remote(remote, token_file, tls_ca, tls_cert, tls_key)
    spec.token()
    spec.credentials()
    return spec


OPTIONAL_VALUE_OPTIONS = ("--ray",)
"""Options whose value may be left out (`--ray` alone: Ray's default cluster); Typer has no such options."""


def optional_values(argv: list[str]) -> list[str]:
    """`argv` with each option of OPTIONAL_VALUE_OPTIONS that is given no value (last, or before another option)
    written as `--option=`, the empty value."""
    out = []
    for i, arg in enumerate(argv):
        following = argv[i + 1] if i + 1 < len(argv) else None
        if arg in OPTIONAL_VALUE_OPTIONS and (following is None or following.startswith("-")):
            out.append(f"{arg}=")
        else:
            out.append(arg)
    return out
