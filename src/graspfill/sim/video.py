"""A video of the overview camera while the simulated arm works (`graspfill run --video`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from graspfill.errors import SimulationError
from graspfill.sim.camera import CellRenderer


class OverviewRecorder:
    """Renders the cell's `overview` camera every `1/fps` seconds of simulated time and writes an MP4 (or a GIF).

    It observes the robot's physics stepper by wrapping its `tick`, so frames follow simulated time exactly
    whatever moves the arm (robot, gripper or calibration).
    """

    def __init__(self, cell: Any, robot: Any, fps: float = 10.0, width: int = 480, height: int = 360) -> None:
        self.cell = cell
        self.period = 1.0 / fps
        self.fps = fps
        self.frames: list[np.ndarray] = []
        self._renderer = CellRenderer(cell.model, width, height)
        self._stepper = robot.stepper
        self._next = self._stepper.time
        original = self._stepper.tick

        def tick(*args: Any, **kwargs: Any) -> Any:
            result = original(*args, **kwargs)
            if self._stepper.time >= self._next:
                self._next += self.period
                self.frames.append(self._renderer.render(cell.data, camera="overview", depth=False).rgb)
            return result

        self._original_tick = original
        self._stepper.tick = tick

    def save(self, path: Path) -> Path:
        """Write the frames; MP4 through imageio-ffmpeg, GIF when the suffix is .gif."""
        import imageio.v2 as imageio

        if not self.frames:
            raise SimulationError("no video frame was recorded (the arm never moved)")
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".gif":
            imageio.mimsave(path, self.frames, duration=self.period)
        else:
            imageio.mimsave(path, self.frames, fps=self.fps, codec="libx264", quality=6, macro_block_size=8)
        return path

    def close(self) -> None:
        self._stepper.tick = self._original_tick
        self._renderer.close()
