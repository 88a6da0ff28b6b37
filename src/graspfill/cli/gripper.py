"""`graspfill gripper calibrate`: measure where a Robotiq 2F-85's fingers stop, for the width check."""

from __future__ import annotations

from pathlib import Path

import typer

from graspfill.cli.common import console, emit_json

app = typer.Typer(help="The Robotiq 2F-85 on a real UR controller (URCap socket).", no_args_is_help=True)


@app.command("calibrate")
def calibrate_command(
    host: str = typer.Option(..., "--host", help="IP of the UR controller running the Robotiq URCap."),
    port: int = typer.Option(63352, "--port", help="The URCap's socket port."),
    out: Path = typer.Option(Path("cell/gripper.yaml"), "--out", help="Where to write the registers (YAML)."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Open fully, close on nothing, record the position register at each end, leave the gripper open.

    The fingers must be empty: the gripper closes fully. Pass the file to `graspfill run --gripper-calib`."""
    from graspfill.config import GripperCalibration, save_model
    from graspfill.hardware.robotiq import RobotiqGripper

    with RobotiqGripper(host, port) as gripper:
        registers = gripper.calibrate()
    result = GripperCalibration(
        open_position=registers.open_position, closed_position=registers.closed_position, host=host
    )
    save_model(result, out)
    if json_out:
        emit_json({"out": str(out), **result.model_dump()})
    else:
        console.print(
            f"open at {result.open_position}, closed at {result.closed_position}: wrote {out}", highlight=False
        )
