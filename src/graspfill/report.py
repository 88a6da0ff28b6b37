"""Campaign report: a self-contained report.html (tables + base64 PNG plots) and the per-run rich table.

The plots are drawn with matplotlib's Agg canvas on `Figure` objects (no pyplot state), so a report can be written
from any process or thread without a display. The paper's reference numbers are shown beside ours, labelled as
the paper's; they come from a physical UR3 cell, ours from the simulated one.
"""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path
from typing import Any

from rich.markup import escape
from rich.table import Table

from graspfill._runtime import configure
from graspfill.campaign import (
    BREAKDOWNS,
    FILL_CENTRE_LIMIT_MM,
    FILL_DEPTH_LIMIT_MM,
    GRASP_OFFSET_LIMIT_MM,
    PAPER_REFERENCE,
    PROJECT_TARGETS,
)
from graspfill.rates import OPERATOR_KINDS, count, is_attempt
from graspfill.report_logs import failure_gallery, log_link

REPORT_FILE = "report.html"


# ----------------------------------------------------------------------------------------------------------- format
def _pct(value: Any) -> str:
    return "–" if not isinstance(value, int | float) or isinstance(value, bool) else f"{100 * value:.1f}%"


def _num(value: Any, digits: int = 2) -> str:
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        return "–"
    return f"{value:.{digits}f}"


def _ci(interval: Any) -> str:
    if not interval or len(interval) != 2:
        return "–"
    return f"{100 * interval[0]:.1f}–{100 * interval[1]:.1f}%"


def _ok(value: Any) -> str:
    return "yes" if value else "no"


# ----------------------------------------------------------------------------------------------------------- run table
def render_run_summary(record: dict[str, Any]) -> Table:
    """One row per cartridge of a run record (run.json), for `graspfill run` to print; totals in the caption."""
    conditions = record.get("conditions") or {}
    title = f"{record.get('scenario', 'run')} · seed {record.get('seed', '?')}"
    if conditions:
        title += (
            f" · face {conditions.get('face_color', '?')}, tilt {_num(conditions.get('tilt_deg'), 1)}°,"
            f" {_num(conditions.get('lux'), 0)} lux"
        )
    # Narrow enough for an 80-column terminal: retries and compute time are totalled in the caption, the
    # reasons go under the table, one line each (run.json has everything per cartridge).
    table = Table(title=title)
    for name, justify in (
        ("#", "right"),
        ("cartridge", "left"),
        ("hole", "left"),
        ("grasp mm", "left"),
        ("fill", "center"),
        ("depth mm", "right"),
        ("centre mm", "right"),
        ("cycle s", "right"),
    ):
        table.add_column(name, justify=justify)  # type: ignore[arg-type]
    cartridges = [c for c in record.get("cartridges") or [] if isinstance(c, dict)]
    reasons = []
    for row, c in enumerate(cartridges):
        grasped = bool(c.get("grasp_ok"))
        filled = grasped and bool(c.get("fill_ok"))
        index = str(c.get("index", row))
        empty = not is_attempt(c)  # nothing was left to pick, or the operator stopped: recorded, not counted
        name = f"{c.get('color') or '–'} {_num(c.get('diameter_mm'), 0)}".strip(" –") or "–"
        stopped = c.get("failure") in OPERATOR_KINDS
        table.add_row(
            index,
            ("stopped: " + name if stopped else "platform empty") if empty else name,
            str(c.get("hole") or "–"),
            "–" if empty else ("[green]ok[/]" if grasped else "[red]fail[/]") + f" {_num(c.get('grasp_offset_mm'), 1)}",
            "–" if empty else "[green]ok[/]" if filled else "[red]fail[/]",
            _num(c.get("depth_error_mm"), 1),
            _num(c.get("centre_error_mm"), 1),
            _num(c.get("cycle_s"), 1),
        )
        if c.get("reason"):
            reasons.append(f"#{index}: {escape(str(c['reason']))}")
    tally = count(cartridges)
    retries = sum(int(c.get("retries") or 0) for c in cartridges)
    compute = sum(float(c.get("compute_s") or 0.0) for c in cartridges)
    n = tally.attempts
    caption = f"grasped {tally.grasps}/{n}, filled {tally.fills}/{n}, retries {retries}, compute {_num(compute, 1)} s"
    if record.get("wall_s") is not None:
        caption += f", wall {_num(record.get('wall_s'), 1)} s"
    if record.get("error"):
        caption += f" — error: {escape(str(record['error']))}"
    holes = record.get("accounting")
    if isinstance(holes, dict):
        caption += (
            f"\nholes: {holes.get('holes_charged')} charged of {holes.get('holes_chargeable')} chargeable "
            f"({holes.get('holes_in_cell')} in the cell, {holes.get('holes_detected')} detected, "
            f"{holes.get('holes_refused_up_front')} refused up front, {holes.get('cartridges_available')} cartridges)"
        )
        for u in holes.get("uncharged") or []:
            reasons.append(f"{escape(str(u.get('hole')))} uncharged, {u.get('kind')}: {escape(str(u.get('reason')))}")
    table.caption = "\n".join([caption, *reasons])
    return table


# ----------------------------------------------------------------------------------------------------------- plots
def _png(fig: Any) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _figure(width: float, height: float) -> Any:
    configure()  # MPLCONFIGDIR and the Agg backend before matplotlib loads
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height))


def plot_rates_by_condition(summary: dict[str, Any]) -> str:
    """Grouped bars (grasp, fill) for every breakdown; base64 PNG."""
    breakdowns = summary.get("breakdowns") or {}
    names = [name for name in BREAKDOWNS if breakdowns.get(name)]
    cols = 3
    rows = max(1, math.ceil(len(names) / cols))
    fig = _figure(4.2 * cols, 3.2 * rows)
    for k, name in enumerate(names):
        ax = fig.add_subplot(rows, cols, k + 1)
        table = breakdowns[name]
        x = range(len(table))
        grasp = [100 * (row.get("grasp_success_rate") or 0.0) for row in table]
        fill = [100 * (row.get("fill_success_rate") or 0.0) for row in table]
        ax.bar([i - 0.2 for i in x], grasp, width=0.4, label="grasp", color="#4c72b0")
        ax.bar([i + 0.2 for i in x], fill, width=0.4, label="grasp + fill", color="#55a868")
        ax.set_xticks(list(x), [f"{row['value']}\n(n={row['attempts']})" for row in table], fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel("success %")
        ax.set_title(BREAKDOWNS[name][0], fontsize=10)
        ax.axhline(100 * PAPER_REFERENCE["grasp_success_rate"], color="#4c72b0", ls=":", lw=1, label="paper grasp")
        ax.axhline(100 * PAPER_REFERENCE["fill_success_rate"], color="#55a868", ls=":", lw=1, label="paper fill")
        if k == 0:
            handles, labels = ax.get_legend_handles_labels()
            fig.legend(handles, labels, loc="upper center", ncol=4, fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.94))  # leave the top strip for the shared legend
    return _png(fig)


def plot_cycle_histogram(records: list[dict[str, Any]], summary: dict[str, Any]) -> str:
    """Histogram of simulated cycle time per cartridge, mean and median marked; base64 PNG."""
    cycles = [c["cycle_s"] for c in _cartridges(records) if _finite(c.get("cycle_s"))]
    fig = _figure(6.0, 3.4)
    ax = fig.add_subplot(1, 1, 1)
    if cycles:
        ax.hist(cycles, bins=min(30, max(5, len(cycles) // 3)), color="#8172b2", alpha=0.85)
        for key, style in (("mean_cycle_s", "-"), ("median_cycle_s", "--")):
            value = summary.get(key)
            if _finite(value):
                ax.axvline(value, color="k", ls=style, lw=1, label=f"{key.split('_')[0]} {value:.1f} s")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no cycle times recorded", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("simulated cycle time per cartridge (s)")
    ax.set_ylabel("cartridges")
    ax.set_title(f"Cycle time (paper: {PAPER_REFERENCE['mean_cycle_s']:.2f} s per full cycle)", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def plot_error_scatter(records: list[dict[str, Any]]) -> str:
    """Depth error vs centre error of every grasped cartridge, with the ±2 mm / ±5 mm fill criteria; base64 PNG."""
    points = [
        (c["depth_error_mm"], c["centre_error_mm"], bool(c.get("fill_ok")))
        for c in _cartridges(records)
        if c.get("grasp_ok") and _finite(c.get("depth_error_mm")) and _finite(c.get("centre_error_mm"))
    ]
    fig = _figure(5.4, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    for ok, colour, label in ((True, "#55a868", "fill ok"), (False, "#c44e52", "fill failed")):
        xs = [p[0] for p in points if p[2] == ok]
        ys = [p[1] for p in points if p[2] == ok]
        if xs:
            ax.scatter(xs, ys, s=14, color=colour, label=label, alpha=0.8)
    d, r = FILL_DEPTH_LIMIT_MM, FILL_CENTRE_LIMIT_MM
    negative_centre = any(p[1] < 0 for p in points)
    lower = -r if negative_centre else 0.0
    ax.plot([-d, d, d, -d, -d], [lower, lower, r, r, lower], color="k", lw=1, ls="--", label="fill criteria")
    ax.axvline(-d, color="k", lw=0.5, alpha=0.4)
    ax.axvline(d, color="k", lw=0.5, alpha=0.4)
    ax.axhline(r, color="k", lw=0.5, alpha=0.4)
    if negative_centre:
        ax.axhline(-r, color="k", lw=0.5, alpha=0.4)
    ax.set_xlabel(f"depth error (mm), criterion ±{d:g}")
    ax.set_ylabel(f"centre error (mm), criterion ±{r:g}")
    ax.set_title("Fill accuracy of grasped cartridges", fontsize=10)
    if not points:
        ax.text(0.5, 0.5, "no grasped cartridges", ha="center", va="center", transform=ax.transAxes)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _png(fig)


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _cartridges(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [c for r in records if "error" not in r for c in (r.get("cartridges") or []) if isinstance(c, dict)]


# ----------------------------------------------------------------------------------------------------------- html
_STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;margin:2em auto;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:0.6em 0 1.4em}
th,td{border:1px solid #ccc;padding:3px 9px;text-align:right}
th{background:#f2f2f2} td:first-child,th:first-child{text-align:left}
.paper{color:#7a4b00} .note{color:#555;font-size:0.9em} img{max-width:100%} img.thumb{width:240px}
"""


def _table(headers: list[str], rows: list[list[str]], classes: list[str] | None = None) -> str:
    classes = classes or [""] * len(headers)
    head = "".join(
        f'<th class="{html.escape(cls)}">{html.escape(h)}</th>' if cls else f"<th>{html.escape(h)}</th>"
        for h, cls in zip(headers, classes, strict=True)
    )
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


class Markup(str):
    """A table cell that is HTML already (built from escaped parts), not text to escape."""


def _cell(value: Any) -> str:
    return value if isinstance(value, Markup) else html.escape(str(value))


def _headline(summary: dict[str, Any]) -> str:
    rows = [
        [
            "Grasp success",
            _pct(summary.get("grasp_success_rate")),
            _ci(summary.get("grasp_success_ci95")),
            _pct(PAPER_REFERENCE["grasp_success_rate"]),
            f"≥ {_pct(PROJECT_TARGETS['grasp_success_rate'])}",
        ],
        [
            "Fill success (grasp and fill)",
            _pct(summary.get("fill_success_rate")),
            _ci(summary.get("fill_success_ci95")),
            _pct(PAPER_REFERENCE["fill_success_rate"]),
            f"≥ {_pct(PROJECT_TARGETS['fill_success_rate'])}",
        ],
        [
            "Mean cycle (s)",
            _num(summary.get("mean_cycle_s")),
            "",
            _num(PAPER_REFERENCE["mean_cycle_s"]),
            f"≤ {PROJECT_TARGETS['mean_cycle_s']:g}",
        ],
        ["Median cycle (s)", _num(summary.get("median_cycle_s")), "", "", ""],
        [
            "Mean compute per cycle (s, wall)",
            _num(summary.get("mean_compute_s"), 3),
            "",
            "",
            f"≤ {PROJECT_TARGETS['mean_compute_s']:g}",
        ],
    ]
    return _table(
        ["", "Ours (simulated cell)", "Wilson 95% CI", "Paper (UR3 cell)", "Project target"],
        rows,
        ["", "", "", "paper", ""],
    )


def _holes(summary: dict[str, Any]) -> str:
    """Holes charged of holes chargeable, per cell and over the campaign, and every hole left uncharged."""
    holes = summary.get("holes") or {}
    cells = holes.get("cells") or []
    if not cells:
        return '<p class="note">No cell recorded its holes (run.json without `accounting`).</p>'
    head = _table(
        ["", "Ours", "Wilson 95% CI", "Project target"],
        [
            [
                "Holes charged of holes chargeable",
                f"{holes.get('holes_charged', 0)} / {holes.get('holes_chargeable', 0)} "
                f"({_pct(holes.get('charged_of_chargeable'))})",
                _ci(holes.get("charged_of_chargeable_ci95")),
                f"≥ {_pct(PROJECT_TARGETS['charged_of_chargeable'])}",
            ],
            ["Holes refused up front by the reach survey", str(holes.get("holes_refused_up_front", 0)), "", ""],
            ["Runs that ended with a hole not attempted", str(holes.get("runs_with_holes_not_attempted", 0)), "", ""],
        ],
    )
    counts = ("holes_in_cell", "holes_detected", "holes_reachable", "holes_refused_up_front", "holes_chargeable",
              "holes_charged", "cartridges_available")  # fmt: skip
    per_cell = _table(
        ["Trial", "Seed", "In cell", "Detected", "Reachable", "Refused", "Chargeable", "Charged", "Cartridges"],
        [[str(c.get("trial", "")), str(c.get("seed", "")), *("–" if c.get(k) is None else str(c[k]) for k in counts)]
         for c in cells],
    )  # fmt: skip
    left = holes.get("uncharged") or []
    rows = [[str(u.get(k, "")) for k in ("trial", "seed", "hole", "kind")] + [str(u.get("reason") or "")] for u in left]
    listed = (
        _table(["Trial", "Seed", "Hole", "Kind", "Reason"], rows)
        if left
        else '<p class="note">Every hole of every cell was charged.</p>'
    )
    return f"{head}\n<h3>Per cell</h3>\n{per_cell}\n<h3>Holes left uncharged</h3>\n{listed}"


def _counts(summary: dict[str, Any]) -> str:
    calibration = summary.get("calibration") or {}
    rows = [
        ["Trials", str(summary.get("n_trials", 0))],
        ["Trials that raised an error", str(summary.get("n_errors", 0))],
        ["Cartridge attempts", str(summary.get("n_attempts", 0))],
        ["Grasp successes", str(summary.get("n_grasp_successes", 0))],
        ["Fill successes", str(summary.get("n_fill_successes", 0))],
        ["Mean retries per cartridge", _num(summary.get("mean_retries"))],
        ["Mean grasp offset (mm)", _num(summary.get("mean_grasp_offset_mm"))],
        ["Mean |depth error| (mm)", _num(summary.get("mean_abs_depth_error_mm"))],
        ["Mean centre error (mm)", _num(summary.get("mean_centre_error_mm"))],
        ["Hand-eye translation error (mm, mean)", _num(calibration.get("mean_translation_error_mm"), 3)],
        ["Hand-eye rotation error (deg, mean)", _num(calibration.get("mean_rotation_error_deg"), 3)],
        ["Wall time per trial (s, mean)", _num(summary.get("mean_wall_s_per_trial"), 1)],
    ]
    return _table(["Quantity", "Value"], rows)


def _breakdown_tables(summary: dict[str, Any]) -> str:
    parts = []
    for name, (title, _, _) in BREAKDOWNS.items():
        table = (summary.get("breakdowns") or {}).get(name) or []
        if not table or all(row["value"] == "unknown" for row in table):
            continue  # (a variety's breakdowns, in a campaign of one scenario)
        rows = [
            [
                row["value"],
                str(row["attempts"]),
                _pct(row.get("grasp_success_rate")),
                _pct(row.get("fill_success_rate")),
                _num(row.get("mean_cycle_s"), 1),
            ]
            for row in table
        ]
        parts.append(f"<h3>By {html.escape(title.lower())}</h3>")
        parts.append(_table([title, "Attempts", "Grasp success", "Fill success", "Mean cycle (s)"], rows))
    return "\n".join(parts)


def _grid_table(summary: dict[str, Any]) -> str:
    """Rates per cell of a scenario grid, with Wilson intervals; empty for a campaign without a grid."""
    cells = summary.get("grid") or []
    if not cells:
        return ""
    rows = [
        [
            row["cell"],
            str(row["trials"]),
            str(row["errors"]),
            str(row["attempts"]),
            f"{_pct(row.get('grasp_success_rate'))} ({_ci(row.get('grasp_success_ci95'))})",
            f"{_pct(row.get('fill_success_rate'))} ({_ci(row.get('fill_success_ci95'))})",
        ]
        for row in cells
    ]
    headers = ["Cell", "Trials", "Errors", "Attempts", "Grasp success (95% CI)", "Fill success (95% CI)"]
    return "<h2>By grid cell</h2>\n" + _table(headers, rows)


def _trial_table(records: list[dict[str, Any]]) -> str:
    rows = []
    for r in records:
        carts = [c for c in r.get("cartridges") or [] if isinstance(c, dict)]
        conditions = r.get("conditions") or {}
        rows.append(
            [
                str(r.get("trial", "")),
                str(r.get("seed", "")),
                str(conditions.get("face_color", "–")),
                _num(conditions.get("tilt_deg"), 1),
                _num(conditions.get("lux"), 0),
                f"{sum(bool(c.get('grasp_ok')) for c in carts)}/{len(carts)}",
                f"{sum(bool(c.get('grasp_ok')) and bool(c.get('fill_ok')) for c in carts)}/{len(carts)}",
                _num(r.get("wall_s"), 1),
                Markup(log_link(r)),
                str(r.get("error") or ""),
            ]
        )
    headers = ["Trial", "Seed", "Face", "Tilt (deg)", "Lux", "Grasped", "Filled", "Wall (s)", "Log", "Error"]
    return _table(headers, rows)


def write_report(summary: dict[str, Any], records: list[dict[str, Any]], out_dir: str | Path) -> Path:
    """Write out_dir/report.html (self-contained) and return its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    campaign = summary.get("campaign") or {}
    reasons = summary.get("failure_reasons") or {}
    kinds = summary.get("failure_kinds") or {}
    reason_html = failure_gallery(kinds, records, out) + (
        _table(["Skip / failure reason", "Cartridges"], [[k, str(v)] for k, v in reasons.items()]) if reasons else ""
    )
    images = {
        "rates": plot_rates_by_condition(summary),
        "cycles": plot_cycle_histogram(records, summary),
        "errors": plot_error_scatter(records),
    }
    criteria = (
        f"A grasp succeeds when, after the lift, the cartridge axis lies within ±{GRASP_OFFSET_LIMIT_MM:g} mm of the "
        f"gripper's centre axis. A fill succeeds when the grasp succeeded and the cartridge ends within "
        f"±{FILL_DEPTH_LIMIT_MM:g} mm of the target depth with its axis within ±{FILL_CENTRE_LIMIT_MM:g} mm of the "
        "hole centre. Both rates are over all cartridge attempts, skipped cartridges included (the paper's combined "
        "rate). Intervals are Wilson score 95% intervals."
    )
    title = f"graspfill campaign — {campaign.get('grid') or campaign.get('scenario_path', '')}"
    # Every value below comes from the summary/records and is escaped; the images are base64 (no markup).
    document = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title><style>{_STYLE}</style></head>
<body>
<h1>{html.escape(title)}</h1>
<p class="note">{summary.get("n_trials", 0)} trials, first seed {html.escape(str(campaign.get("seed", "?")))}.
Ours are measured in the simulated MuJoCo cell; the <span class="paper">paper's numbers</span> (Tables 7-9 and the
result analysis) are from its physical UR3 cell and are shown for reference only.</p>
<h2>Headline</h2>
{_headline(summary)}
<p class="note">{html.escape(criteria)}</p>
{_counts(summary)}
<h2>Holes charged per cell</h2>
{_holes(summary)}
<h2>Success by condition (the form of the paper's Tables 7-9)</h2>
<img alt="success rates by condition" src="data:image/png;base64,{images["rates"]}">
{_breakdown_tables(summary)}
{_grid_table(summary)}
{reason_html}
<h2>Cycle time</h2>
<img alt="cycle time histogram" src="data:image/png;base64,{images["cycles"]}">
<h2>Fill accuracy</h2>
<img alt="depth vs centre error" src="data:image/png;base64,{images["errors"]}">
<h2>Trials</h2>
{_trial_table(records)}
</body></html>
"""
    path = out / REPORT_FILE
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(document, encoding="utf-8")
    tmp.replace(path)
    return path
