"""`graspfill gripper calibrate` against the URCap stand-in on loopback: it writes the finger stops."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from graspfill.config import GripperCalibration, load_model
from graspfill.hil.robotiq_model import Robotiq2F85Model
from graspfill.hil.urcap_server import UrcapServer


def test_gripper_calibrate_writes_the_registers(tmp_path: Path) -> None:
    model = Robotiq2F85Model(open_stop=4, closed_stop=226, clock=lambda: 10 * time.monotonic())
    out = tmp_path / "cell" / "gripper.yaml"
    command = [sys.executable, "-m", "graspfill.cli.main", "gripper", "calibrate", "--host", "127.0.0.1"]
    with UrcapServer(model) as srv:
        run = subprocess.run(
            [*command, "--port", str(srv.port), "--out", str(out), "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["closed_position"] == 226
    saved = load_model(out, GripperCalibration)
    assert (saved.open_position, saved.closed_position, saved.host) == (4, 226, "127.0.0.1")
    assert model.get("POS") == 4  # left open
