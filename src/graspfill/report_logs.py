"""What a campaign report shows of its trials' run logs: a link to each trial's `run.mcap`, and each kind of
failure with one thumbnail (the view of the cell at the end of a cycle that failed that way), linked to its log.

Links are relative to the campaign folder (`trials/NNNN/run.mcap`), so the report works wherever the folder is
copied; thumbnails are embedded (base64 JPEG), like the report's plots.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

from graspfill.campaign.files import trial_dir


def log_href(record: dict[str, Any]) -> str | None:
    """The trial's run log, relative to the campaign folder; None when the trial wrote none."""
    name = (record.get("log") or {}).get("file")
    trial = record.get("trial")
    if not name or not isinstance(trial, int):
        return None
    return (trial_dir(Path(), trial) / str(name)).as_posix()


def log_link(record: dict[str, Any]) -> str:
    """An HTML link to the trial's log, or a dash."""
    href = log_href(record)
    return "–" if href is None else f'<a href="{html.escape(href)}">{html.escape(Path(href).name)}</a>'


def failure_gallery(kinds: dict[str, int], records: list[dict[str, Any]], out_dir: Path) -> str:
    """A table of the failure kinds (`summary["failure_kinds"]`: kind -> cartridges) with one thumbnail each."""
    if not kinds:
        return ""
    rows = []
    for kind, n in kinds.items():
        example = _example(kind, records, out_dir)
        rows.append(f"<tr><td>{html.escape(kind)}</td><td>{n}</td><td>{example}</td></tr>")
    head = "<tr><th>Failure kind</th><th>Cartridges</th><th>One of them (the cell at the cycle's end)</th></tr>"
    return f"<table><thead>{head}</thead><tbody>{''.join(rows)}</tbody></table>"


def _example(kind: str, records: list[dict[str, Any]], out_dir: Path) -> str:
    """The first cartridge that failed as `kind` and has a thumbnail: its image, trial, cycle and log link."""
    for record in records:
        trial = record.get("trial")
        if "error" in record or not isinstance(trial, int):
            continue
        for c in record.get("cartridges") or []:
            if not isinstance(c, dict) or c.get("fill_ok") or _kind(c) != kind or not c.get("thumbnail"):
                continue
            path = trial_dir(out_dir, trial) / str(c["thumbnail"])
            try:
                data = base64.b64encode(path.read_bytes()).decode("ascii")
            except OSError:
                continue
            where = f"trial {trial}, cycle {c.get('index')}"
            image = f'<img class="thumb" alt="{html.escape(kind)}: {where}" src="data:image/jpeg;base64,{data}">'
            return f"{image}<br>{html.escape(where)}, log {log_link(record)}"
    return "–"


def _kind(cartridge: dict[str, Any]) -> str:
    """As the campaign summary counts it: the controller's failure kind, else the judge's verdict."""
    return str(cartridge.get("failure") or "judged_not_filled")
