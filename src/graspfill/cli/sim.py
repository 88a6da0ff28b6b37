"""`graspfill sim ...`: the simulated charging cell."""

from __future__ import annotations

from pathlib import Path

import typer

from graspfill.cli.common import console, emit_json

app = typer.Typer(help="The simulated charging cell (MuJoCo): view a scenario.", no_args_is_help=True)


@app.command("view")
def view_command(
    scenario: Path = typer.Option(..., "--scenario", help="Scenario YAML file (see scenarios/field.yaml)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the randomised cell (same seed, same cell and images)."),
    out: Path = typer.Option(Path("sim_view"), "--out", help="Folder for the PNGs."),
    width: int = typer.Option(640, "--width", min=16, max=4096, help="Image width in pixels."),
    height: int = typer.Option(480, "--height", min=16, max=4096, help="Image height in pixels."),
    board: bool = typer.Option(False, "--board/--no-board", help="Put the ChArUco calibration board in the cell."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Render the cell: an overview, the two viewing points (platform, face) and the wrist camera."""
    from graspfill._runtime import configure

    configure()
    import cv2
    import numpy as np

    from graspfill.config import load_scenario
    from graspfill.sim.camera import CellRenderer
    from graspfill.sim.scene import build_cell

    spec = load_scenario(scenario).for_seed(seed)
    cell = build_cell(spec, seed, calibration_board=board)
    out.mkdir(parents=True, exist_ok=True)
    names = [cell.model.camera(i).name for i in range(cell.model.ncam)]
    views = [n for n in ("overview", "platform_view", "face_view", "wrist_camera") if n in names]
    written = {}
    with CellRenderer(cell.model, width, height) as renderer:
        for name in views:
            r = renderer.render(cell.data, camera=name)
            path = out / f"{name}.png"
            cv2.imwrite(str(path), cv2.cvtColor(r.rgb, cv2.COLOR_RGB2BGR))
            if r.depth is not None and name != "overview":
                valid = r.depth > 0
                scale = np.zeros(r.depth.shape, np.uint8)
                if valid.any():
                    lo, hi = np.percentile(r.depth[valid], [1, 99])
                    scale[valid] = np.clip((r.depth[valid] - lo) / max(hi - lo, 1e-6) * 255, 0, 255).astype(np.uint8)
                colour = cv2.applyColorMap(scale, cv2.COLORMAP_TURBO)
                colour[~valid] = 0
                cv2.imwrite(str(out / f"{name}_depth.png"), colour)
            written[name] = str(path)
    result = {"scenario": spec.name, "seed": seed, "images": written, "conditions": cell.conditions.to_dict()}
    if json_out:
        emit_json(result)
    else:
        console.print(f"wrote {len(written)} views of scenario {spec.name!r} (seed {seed}) to {out}")
