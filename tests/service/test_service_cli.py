"""`graspfill serve` in another process (answers a client, refuses bad tokens, stops cleanly on Ctrl-C) and
`graspfill export`."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fake_models import make_frame
from typer.testing import CliRunner

from graspfill.cli.main import app
from graspfill.errors import ServiceError
from graspfill.service.client import RemoteGraspDetector, ServiceClient

GRASPFILL = str(Path(sys.executable).with_name("graspfill"))


def test_graspfill_serve_answers_another_process_and_stops_on_ctrl_c(tiny_model: Path, tmp_path: Path) -> None:
    token_file = tmp_path / "token"
    token_file.write_text("edge-board-token\n")
    proc = subprocess.Popen(
        [GRASPFILL, "serve", "--port", "0", "--grasp-model", str(tiny_model), "--token-file", str(token_file)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        lines = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stderr.readline()  # type: ignore[union-attr]
            lines.append(line)
            match = re.search(r"listening on (\S+:\d+)", line)
            if match or not line:
                break
        assert match, "".join(lines)
        address = match.group(1)
        with ServiceClient(address, token="edge-board-token") as client:
            health = client.health()
            assert health.grasps and not health.holes
            (card,) = client.model_info().models
            assert card.role == "grasps" and card.backend == "torch" and card.details["arch"] == "simam-grcnn"
            assert card.name == tiny_model.name and len(card.details["sha256"]) == 64  # a name, not a path
        assert isinstance(RemoteGraspDetector(address, token="edge-board-token").detect_grasps(make_frame()), list)
        with pytest.raises(ServiceError, match="UNAUTHENTICATED"):
            RemoteGraspDetector(address, token="guess").detect_grasps(make_frame())
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "stopped" in err and "Traceback" not in err


def test_serve_needs_a_model_and_a_readable_token_file(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["serve", "--port", "0"])
    assert result.exit_code != 0 and "at least one of --grasp-model and --hole-model" in str(result.exception)
    result = CliRunner().invoke(app, ["serve", "--grasp-model", "x", "--token-file", str(tmp_path / "none")])
    assert "token file" in str(result.exception)


def test_graspfill_export_writes_an_onnx_file(tiny_model: Path, tmp_path: Path) -> None:
    out = tmp_path / "edge" / "grasp.onnx"
    result = CliRunner().invoke(
        app, ["export", "--model", str(tiny_model), "--format", "onnx", "--out", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["kind"] == "grasp" and out.is_file() and summary["max_abs_diff_vs_torch"] < 1e-4
