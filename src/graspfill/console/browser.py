"""Debian's headless Chromium driven by Playwright, for the console's browser tests and its screenshot: no
browser can be downloaded here, so Playwright is pointed at the system's (`apt install chromium`)."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


def chromium_path() -> Path | None:
    """The system Chromium, or None where it is not installed."""
    if CHROMIUM.is_file():
        return CHROMIUM
    found = shutil.which("chromium")
    return Path(found) if found else None


@contextmanager
def headless_chromium() -> Iterator[Any]:
    """A Playwright browser context on the system Chromium, with a fresh profile folder of its own."""
    from playwright.sync_api import sync_playwright

    executable = chromium_path()
    if executable is None:
        raise FileNotFoundError("no chromium on this machine: bash scripts/setup.sh installs Debian's")
    with tempfile.TemporaryDirectory(prefix="graspfill-chromium-") as profile, sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile, executable_path=str(executable), headless=True, args=ARGS, viewport={"width": 1280, "height": 860}
        )
        try:
            yield context
        finally:
            context.close()
