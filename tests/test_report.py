"""Report: self-contained report.html with our table values, the paper's numbers and real PNG plots."""

from __future__ import annotations

import base64
import re
from pathlib import Path

from rich.console import Console
from test_campaign import hand_records

from graspfill.campaign import summarize
from graspfill.report import render_run_summary, write_report


def test_report_is_self_contained_with_values_and_plots(tmp_path: Path) -> None:
    records = hand_records()
    summary = summarize(records)
    summary["campaign"] = {"scenario_path": "scenarios/field.yaml", "seed": 0}
    path = write_report(summary, records, tmp_path)
    assert path == tmp_path / "report.html"
    text = path.read_text(encoding="utf-8")

    # Our headline rates and a breakdown row (yellow: 3 attempts, 2/3 grasped), with the paper's beside them.
    assert "75.0%" in text and "50.0%" in text and "10.50" in text
    assert re.search(r"<td>yellow</td><td>3</td><td>66\.7%</td><td>66\.7%</td><td>9\.3</td>", text)
    assert "87.1%" in text and "79.2%" in text and "119.67" in text and "Paper" in text
    assert "Wilson" in text and "SimulationError: boom" in text

    # Three embedded PNGs that decode, and no external resource.
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(images) == 3
    for image in images:
        assert base64.b64decode(image)[:8] == b"\x89PNG\r\n\x1a\n"
    assert "http://" not in text and "https://" not in text


def test_report_with_no_finished_trial(tmp_path: Path) -> None:
    records = [{"trial": 0, "seed": 0, "error": "ValueError: <bad> & worse", "cartridges": []}]
    text = write_report(summarize(records), records, tmp_path).read_text()
    assert "ValueError: &lt;bad&gt; &amp; worse" in text  # escaped, not markup
    assert text.count("data:image/png;base64,") == 3


def test_run_summary_table_has_a_row_per_cartridge() -> None:
    record = hand_records()[1]
    record["scenario"] = "field"
    table = render_run_summary(record)
    assert table.row_count == 2
    console = Console(record=True, width=200)
    console.print(table)
    out = console.export_text()
    assert "grasped 1/2, filled 1/2" in out
    assert "no grasp found" in out and "yellow" in out and "130 lux" in out


def test_run_summary_shows_an_empty_platform_cycle_without_counting_it() -> None:
    record = hand_records()[1]
    record["cartridges"].append({"index": 2, "grasp_ok": False, "fill_ok": False, "cycle_s": 9.0,
                                 "reason": "no grasp detected on the platform", "platform_empty": True})  # fmt: skip
    console = Console(record=True, width=200)
    console.print(render_run_summary(record))
    out = console.export_text()
    assert "platform empty" in out and "grasped 1/2, filled 1/2" in out


def test_run_summary_shows_a_cycle_the_operator_stopped_without_counting_it() -> None:
    record = hand_records()[1]
    record["cartridges"].append({"index": 2, "color": "red", "diameter_mm": 32.0, "grasp_ok": True, "fill_ok": False,
                                 "cycle_s": 4.0, "failure": "operator_stop",
                                 "reason": "stopped from the console; the cartridge was put back"})  # fmt: skip
    console = Console(record=True, width=200)
    console.print(render_run_summary(record))
    out = console.export_text()
    assert "stopped: red 32" in out and "grasped 1/2, filled 1/2" in out and "put back" in out


def test_report_links_each_trials_log_and_shows_one_thumbnail_per_failure_kind(tmp_path: Path) -> None:
    import cv2
    import numpy as np

    records = hand_records()
    records[0]["log"] = {"file": "run.mcap", "live_port": None}
    records[1]["log"] = {"file": "run.mcap", "live_port": None}
    records[0]["cartridges"][1].update(failure="dropped", index=1, thumbnail="thumbnails/cycle_01.jpg")
    records[1]["cartridges"][0].update(
        failure="grasp_failed", index=0, fill_ok=False, thumbnail="thumbnails/cycle_00.jpg"
    )
    records[1]["cartridges"][1].update(failure="grasp_failed", index=1, fill_ok=False)  # a second, no thumbnail
    for trial, cycle, colour in ((0, 1, (255, 0, 0)), (1, 0, (0, 0, 255))):
        folder = tmp_path / "trials" / f"{trial:04d}"
        (folder / "thumbnails").mkdir(parents=True)
        (folder / "run.mcap").write_bytes(b"")
        cv2.imwrite(str(folder / "thumbnails" / f"cycle_{cycle:02d}.jpg"), np.full((24, 32, 3), colour, np.uint8))
    summary = summarize(records)
    summary["campaign"] = {"scenario_path": "scenarios/field.yaml", "seed": 0}
    text = write_report(summary, records, tmp_path).read_text(encoding="utf-8")

    links = re.findall(r'<a href="([^"]+)">run\.mcap</a>', text)
    assert set(links) == {"trials/0000/run.mcap", "trials/0001/run.mcap"}
    assert all((tmp_path / link).is_file() for link in links)
    gallery = text[text.index("<th>Failure kind</th>") :]
    gallery = gallery[: gallery.index("</table>")]
    rows = re.findall(r"<tr><td>([a-z_]+)</td><td>(\d+)</td><td>(.*?)</td></tr>", gallery)
    assert {kind: int(n) for kind, n, _ in rows} == summary["failure_kinds"] == {"grasp_failed": 2, "dropped": 1}
    thumbs = {kind: re.findall(r'src="data:image/jpeg;base64,([A-Za-z0-9+/=]+)"', cell) for kind, _, cell in rows}
    assert {kind: len(found) for kind, found in thumbs.items()} == {"grasp_failed": 1, "dropped": 1}
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(thumbs["dropped"][0]), np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (24, 32, 3) and decoded[..., 0].mean() > 200  # trial 0's (blue in BGR) image
    assert "trial 1, cycle 0" in gallery and 'href="trials/0001/run.mcap"' in gallery
