"""A screenshot of the operator console in the middle of a simulated run, in Debian's headless Chromium.

    .venv/bin/python scripts/console_screenshot.py --out docs/console.png

It runs the lab cell (seed 0, 6 calibration views, up to 2 cycles) with the console on a free loopback port,
waits until a hole is charged and the next cartridge is in the hand, takes the picture, then presses Stop (the
cartridge is put back and the arm goes home) so the run ends.
"""

from __future__ import annotations

import argparse
import threading
from pathlib import Path
from tempfile import TemporaryDirectory

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "console.png", help="PNG to write")
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "lab.yaml")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    from graspfill.console.browser import headless_chromium
    from graspfill.console.session import ConsoleOptions, Operator
    from graspfill.runner import run_job

    with TemporaryDirectory(prefix="graspfill-screenshot-") as tmp, Operator(ConsoleOptions(port=0)) as operator:
        assert operator.url is not None
        run = threading.Thread(
            target=run_job,
            args=(args.scenario, args.seed, Path(tmp) / "run"),
            kwargs={"max_cycles": 2, "calib_views": 6, "operator": operator},
            daemon=True,
        )
        run.start()
        with headless_chromium() as browser:
            page = browser.new_page()
            page.goto(operator.url)
            page.wait_for_selector("circle.hole[data-state='charged']", timeout=300_000)
            page.wait_for_function("() => state.in_hand && state.phase === 'transfer'", timeout=300_000)
            page.wait_for_function("() => document.getElementById('camera').complete", timeout=10_000)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out), full_page=True)
            page.click("#stop")
            page.wait_for_function("() => state.status === 'finished'", timeout=300_000)
        run.join(60)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
