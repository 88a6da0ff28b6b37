"""`graspfill doctor`: check that this machine can run graspfill (rendering, threads, offline settings, models)."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import typer

from graspfill.cli.common import console, emit_json


def register(app: typer.Typer) -> None:
    app.command("doctor")(doctor)


def doctor(json_out: bool = typer.Option(False, "--json", help="Print the checks as JSON.")) -> None:
    """Check the install: versions, CPU threads, headless MuJoCo rendering, the ultralytics font, offline mode."""
    from graspfill import __version__
    from graspfill._runtime import configure_torch, cpu_threads, preload_triton

    configure_torch()
    checks: dict[str, object] = {"graspfill": __version__, "python": platform.python_version()}
    import torch

    checks["torch"] = torch.__version__
    checks["torch_threads"] = torch.get_num_threads()
    checks["cpu_threads"] = cpu_threads()
    import mujoco

    checks["mujoco"] = mujoco.__version__
    checks["mujoco_gl"] = os.environ.get("MUJOCO_GL")
    try:
        model = mujoco.MjModel.from_xml_string(
            "<mujoco><visual><quality offsamples='0'/></visual><worldbody>"
            "<geom type='plane' size='1 1 0.1'/></worldbody></mujoco>"
        )
        preload_triton()
        with mujoco.Renderer(model, 48, 64) as renderer:
            renderer.update_scene(mujoco.MjData(model))
            renderer.render()
        checks["render"] = "ok"
    except Exception as exc:  # report, do not crash: this is a diagnosis command
        checks["render"] = f"failed: {exc}"
    font = Path(os.environ["YOLO_CONFIG_DIR"]) / "Ultralytics" / "Arial.ttf"
    checks["ultralytics_font"] = "ok" if font.is_file() else f"missing: {font}"
    checks["yolo_offline"] = os.environ.get("YOLO_OFFLINE")
    if json_out:
        emit_json(checks)
        return
    for key, value in checks.items():
        console.print(f"{key:>18}: {value}", highlight=False)
