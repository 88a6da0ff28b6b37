import subprocess
import sys
from pathlib import Path

from graspfill import __version__

GRASPFILL = [sys.executable, "-m", "graspfill.cli.main"]


def test_version() -> None:
    out = subprocess.run([*GRASPFILL, "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"graspfill {__version__}"


def test_help_lists_commands() -> None:
    out = subprocess.run([*GRASPFILL, "--help"], capture_output=True, text=True, check=True)
    assert "doctor" in out.stdout


def test_project_error_is_one_line_without_traceback(tmp_path: Path) -> None:
    # A scenario error surfaces through a real command once one takes --scenario; until then use the config API
    # through `python -c` the way the CLI's run() wraps it.
    bad = tmp_path / "bad.yaml"
    bad.write_text("face: {color: plaid}\n")
    code = (
        "import sys; from graspfill.cli import main; from graspfill.config import load_scenario;"
        "path = sys.argv[1]; main.app.command('probe')(lambda: load_scenario(path));"
        "sys.argv = ['graspfill', 'probe']; main.run()"
    )
    out = subprocess.run([sys.executable, "-c", code, str(bad)], capture_output=True, text=True)
    assert out.returncode != 0
    assert "Traceback" not in out.stderr
    assert "ConfigError" in out.stderr and "bad.yaml" in out.stderr


def test_hardware_run_without_a_controller_is_one_line(tmp_path: Path) -> None:
    calib = tmp_path / "calib.yaml"
    calib.write_text("T_tool_camera: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\nmethod: park\nn_views: 10\n")
    out = subprocess.run(
        [
            *GRASPFILL,
            "run",
            "--robot",
            "ur",
            "--robot-host",
            "127.0.0.1",
            "--camera",
            "realsense",
            "--calib",
            str(calib),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0 and "Traceback" not in out.stderr and "HardwareError" in out.stderr
    try:
        import rtde_receive  # noqa: F401
    except ImportError:  # the hardware extra is not installed: the error names the fix
        assert "graspfill[hardware]" in out.stderr
    else:  # the real ur_rtde finds no controller on this machine
        assert "UR controller at 127.0.0.1 is unreachable" in out.stderr


def test_plan_is_a_command() -> None:
    out = subprocess.run([*GRASPFILL, "plan", "--help"], capture_output=True, text=True, check=True)
    assert "--scenario" in out.stdout and "--out" in out.stdout


def test_a_variety_scenario_is_refused_on_a_real_cell_in_one_line(tmp_path: Path) -> None:
    calib = tmp_path / "calib.yaml"
    calib.write_text("T_tool_camera: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\nmethod: park\nn_views: 10\n")
    variety = Path(__file__).resolve().parents[1] / "scenarios" / "variety.yaml"
    out = subprocess.run(
        [*GRASPFILL, "run", "--robot", "ur", "--robot-host", "127.0.0.1", "--camera", "realsense",
         "--calib", str(calib), "--scenario", str(variety)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "ConfigError" in out.stderr and "variety scenario" in out.stderr
