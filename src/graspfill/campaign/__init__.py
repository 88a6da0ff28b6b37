"""Evaluation campaigns: repeat one grasp-and-fill run over many seeds, resumably, and summarise the outcomes.

Trial `i` runs `run_fn(scenario_path=..., seed=seed + i, out_dir=out_dir/"trials"/f"{i:04d}", **run_kwargs)` and its
record (the run's `run.json` contents) is written atomically to that folder as soon as the trial ends, so a campaign
that is interrupted resumes where it stopped: trials with a valid `run.json` are not run again. A trial that raises is
recorded as an error (type, message, traceback) and the campaign goes on.

`summarize` turns the records into the numbers of the paper's Tables 7-9: success rates over all cartridge attempts,
with Wilson 95% intervals, and breakdowns by cartridge colour and size, hole size, face colour, inclination and
lighting, and per cell of a scenario grid (`run_grid_campaign`, `graspfill.campaign.grid`). Trials run on an
executor (`graspfill.executors`: this process, spawned processes, or Ray). The definitions are in docs/campaign.md.
"""

from graspfill.campaign.files import RUN_FILE, SUMMARY_FILE, load_records, read_record, trial_dir
from graspfill.campaign.grid import GridCell, GridSpec, load_grid
from graspfill.campaign.run import TrialSpec, run_campaign, run_grid_campaign, run_plan
from graspfill.campaign.summary import (
    BREAKDOWNS,
    FILL_CENTRE_LIMIT_MM,
    FILL_DEPTH_LIMIT_MM,
    GRASP_OFFSET_LIMIT_MM,
    PAPER_REFERENCE,
    PROJECT_TARGETS,
    breakdown,
    grid_cells,
    grid_levels,
    inclination_bin,
    lighting_bin,
    summarize,
)

__all__ = [
    "BREAKDOWNS",
    "FILL_CENTRE_LIMIT_MM",
    "FILL_DEPTH_LIMIT_MM",
    "GRASP_OFFSET_LIMIT_MM",
    "PAPER_REFERENCE",
    "PROJECT_TARGETS",
    "RUN_FILE",
    "SUMMARY_FILE",
    "GridCell",
    "GridSpec",
    "TrialSpec",
    "breakdown",
    "grid_cells",
    "grid_levels",
    "inclination_bin",
    "lighting_bin",
    "load_grid",
    "load_records",
    "read_record",
    "run_campaign",
    "run_grid_campaign",
    "run_plan",
    "summarize",
    "trial_dir",
]
