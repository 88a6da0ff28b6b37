"""A campaign's files: one run.json per trial, written atomically and read back, and the key of its inputs."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graspfill.jsonsafe import to_json

RunFn = Callable[..., dict[str, Any]]
Record = dict[str, Any]

RUN_FILE = "run.json"
SUMMARY_FILE = "summary.json"
TRIALS_DIR = "trials"


def trial_dir(out_dir: Path, index: int) -> Path:
    """The folder of trial `index`: out_dir/trials/NNNN."""
    return Path(out_dir) / TRIALS_DIR / f"{index:04d}"


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to a temp file beside `path` and rename it over `path`, so readers never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(to_json(obj) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def is_valid_record(record: Any) -> bool:
    """A finished trial: a dict with either an `error` message or a `cartridges` list of dicts."""
    if not isinstance(record, dict):
        return False
    if isinstance(record.get("error"), str):
        return True
    cartridges = record.get("cartridges")
    return isinstance(cartridges, list) and all(isinstance(c, dict) for c in cartridges)


def read_record(path: Path) -> Record | None:
    """The record in `path`, or None when it is missing, unreadable or not a finished trial (it is then redone)."""
    try:
        record = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return record if is_valid_record(record) else None


def load_records(out_dir: Path) -> list[Record]:
    """Every finished trial record under out_dir/trials, in trial order (corrupt or missing ones left out)."""
    root = Path(out_dir) / TRIALS_DIR
    if not root.is_dir():
        return []
    records = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and p.name.isdigit()):
        record = read_record(folder / RUN_FILE)
        if record is not None:
            records.append(record)
    return records


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fingerprint(value: Any) -> Any:
    """What decides a run in one run_kwargs value: a file or folder by the SHA-256 of its contents (a model folder:
    every file in it), a remote service by its address, CA and the models it reports, anything else as text."""
    if isinstance(value, Path):
        if value.is_file():
            return {"file": value.name, "sha256": _file_digest(value)}
        if value.is_dir():
            files = sorted(p for p in value.rglob("*") if p.is_file())
            return {"folder": value.name, "files": {str(p.relative_to(value)): _file_digest(p) for p in files}}
        return {"missing": str(value)}
    if hasattr(value, "fingerprint"):  # graspfill.service.client.Remote (not imported: no grpc needed here)
        return {**value.fingerprint(), "models": value.model_checksums()}
    return str(value)


def campaign_inputs(scenario_path: str | Path, run_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Everything but the seed that determines a trial: the scenario file's content, the run options (calibration,
    models, remote) by content, and, run in process, the models the scenario charges with by default."""
    inputs: dict[str, Any] = {"scenario_sha256": _file_digest(Path(scenario_path))}
    inputs["run_kwargs"] = {k: _fingerprint(v) for k, v in sorted(run_kwargs.items())}
    if "remote" not in run_kwargs:
        from graspfill.config import load_scenario
        from graspfill.wiring import scenario_models

        models = []
        for cell in load_scenario(scenario_path).fixed():  # a variety scenario: each kit's networks
            grasp, holes = scenario_models(cell, run_kwargs.get("grasp_model"), run_kwargs.get("hole_model"))
            models.append({"grasp": _fingerprint(Path(grasp)), "holes": _fingerprint(Path(holes))})
        inputs["models"] = models[0] if len(models) == 1 else models
    return inputs


def trial_key(inputs: dict[str, Any], seed: int) -> str:
    """SHA-256 of a trial's inputs and seed: two trials with the same key ran the same experiment."""
    return hashlib.sha256(json.dumps({"inputs": inputs, "seed": seed}, sort_keys=True).encode()).hexdigest()
