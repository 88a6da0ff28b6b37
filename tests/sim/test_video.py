from pathlib import Path

import imageio.v2 as imageio

from graspfill.config import load_scenario
from graspfill.wiring import simulated_devices

ROOT = Path(__file__).resolve().parents[2]


def test_overview_recorder_follows_simulated_time_and_writes_a_video(tmp_path: Path) -> None:
    from graspfill.sim.video import OverviewRecorder

    devices = simulated_devices(load_scenario(ROOT / "scenarios" / "lab.yaml"), 0, calibration_board=False)
    try:
        robot = devices.robot
        recorder = OverviewRecorder(devices.sim_cell, robot, fps=10.0, width=96, height=72)
        q = robot.joint_positions()
        q[0] += 0.3
        t0 = robot.elapsed()
        robot.move_joints(q, 1.0, 4.0)
        seconds = robot.elapsed() - t0
        assert abs(len(recorder.frames) - seconds * 10.0) <= 2  # one frame per 0.1 s of simulated time
        path = recorder.save(tmp_path / "overview.gif")
        recorder.close()
    finally:
        devices.close()
    assert len(imageio.mimread(path)) == len(recorder.frames)
